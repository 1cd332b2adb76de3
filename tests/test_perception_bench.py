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
