"""``npmo bench perception`` (:mod:`npmo.runtime.perception_bench`): one rendered layout scored
end to end, and the command's one-line refusals before any rendering."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from npmo.runtime.cli import main  # noqa: E402


def test_bench_perception_scores_a_rendered_layout(tmp_path, capsys):
    out = tmp_path / "perception.json"
    assert main(["bench", "perception", "--layouts", "1", "--seed", "3", "--no-sweep", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "pose exact (cell and rotation bin)" in printed and f"json: {out}" in printed
    r = json.loads(out.read_text())
    assert r["layouts"] == 1 and r["noise_sweep"] == [] and len(r["results"]) == 1
    row = r["results"][0]
    assert 5 <= row["objects"] <= 20 and r["objects"] == row["objects"]
    assert row["pose_exact"] + row["missing"] <= row["objects"] and 0.0 <= row["iou"] <= 1.0
    assert row["camera_pose_error_m"] < 1e-3  # the camera's pose from the joints and the mount


def test_bench_perception_refuses_a_plot_without_the_sweep(tmp_path, capsys):
    args = ["bench", "perception", "--layouts", "1", "--json", str(tmp_path / "p.json")]
    assert main(args + ["--no-sweep", "--plot", str(tmp_path / "p.png")]) == 2
    assert "--plot needs the noise sweep" in capsys.readouterr().err
    assert main(args + ["--plot", str(tmp_path / "p.svg")]) == 2
    assert "expected a .png file" in capsys.readouterr().err
    assert not os.listdir(tmp_path)


def test_bench_perception_hard_suite_scores_each_kind(tmp_path, capsys):
    out = tmp_path / "hard.json"
    assert main(["bench", "perception", "--suite", "hard", "--layouts", "3", "--seed", "5", "--no-sweep",
                 "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "recall (objects found / present)" in printed and "latency per fused look" in printed
    r = json.loads(out.read_text())
    assert r["suite"] == "hard" and r["color"] and [row["kind"] for row in r["results"]] == ["initial", "pushed", "bars"]
    assert set(r["kinds"]) == {"initial", "pushed", "bars"} and r["noise_sweep"] == []
    for row in r["results"]:
        assert row["found"] + row["missing"] == row["objects"] and row["pose_exact"] <= row["found"]
        assert row["settled_mm"] < 0.1  # what was placed is where the truth was read (it came to rest)
        assert row["views"] >= 1 and set(row["position_error_mm"]) == {"median", "p95", "max"}
    assert r["recall"] == sum(row["found"] for row in r["results"]) / r["objects"]
    assert 0 < r["latency_ms_median"] and "total" in r["timings_ms_median"]


def test_bench_perception_refuses_depth_only_on_the_standard_suite(tmp_path, capsys):
    assert main(["bench", "perception", "--depth-only", "--json", str(tmp_path / "p.json")]) == 2
    assert "--depth-only is for --suite hard" in capsys.readouterr().err
