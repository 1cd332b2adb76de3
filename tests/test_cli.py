import json
import pickle

import pytest

from npmo.runtime.cli import build_parser, main


def test_every_subcommand_has_help(capsys):
    parser = build_parser()
    for argv in (["--help"], ["plan", "--help"], ["generate", "--help"], ["stats", "--help"],
                 ["bench", "--help"], ["bench", "grid", "--help"], ["bench", "planner", "--help"]):
        with pytest.raises(SystemExit) as exc:
            parser.parse_args(argv)
        assert exc.value.code == 0
        assert "usage:" in capsys.readouterr().out


def test_plan_prints_before_and_after(capsys):
    assert main(["plan", "--objects", "5", "--seed", "2", "--planner", "greedy"]) == 0
    out = capsys.readouterr().out
    assert "before" in out and "after" in out and "solved in" in out


def test_generate_writes_and_never_overwrites(tmp_path, capsys):
    out = tmp_path / "g.pkl"
    assert main(["generate", "--objects", "5", "--count", "2", "--seed", "1", "-o", str(out), "--no-stats"]) == 0
    data = out.read_bytes()
    assert len(pickle.loads(data)) == 2
    assert main(["generate", "--objects", "5", "--count", "3", "--seed", "1", "-o", str(out), "--no-stats"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0]
    assert out.read_bytes() == data


def test_bad_instance_file_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("objects:\n  - name: a\n    rect: [2, 2]\n    initial: [1.5, 3, 0]\n    target: [10, 10, 0]\n")
    assert main(["plan", "--instances", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.yaml" in err[0] and "Traceback" not in err[0]


def test_bench_planner_json_replays(tmp_path, capsys):
    inst = tmp_path / "i.pkl"
    assert main(["generate", "--objects", "5", "--count", "3", "--seed", "4", "-o", str(inst), "--no-stats"]) == 0
    out = tmp_path / "r.json"
    assert main(["bench", "planner", "--planner", "greedy", "--instances", str(inst), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    from npmo.policies.benchmark import replay_actions
    from npmo.policies.instance_files import read_instances

    problems = read_instances(str(inst))
    for row in report["instances"]:
        for key in ("file", "index", "objects", "solved", "steps", "reward", "path_length", "lower_bound",
                    "decision_seconds", "actions"):
            assert key in row
        if row["feasible"]:
            p = problems[row["index"]]
            assert replay_actions(p, row["actions"]) == (row["solved"], row["steps"], row["reward"], row["path_length"])
    assert "5" in report["summary"] and "all" in report["summary"]
    assert "SR, not infeasible" in capsys.readouterr().out


def _solved_instance(tmp_path):
    path = tmp_path / "solved.yaml"
    path.write_text("objects:\n  - name: a\n    rect: [2, 2]\n    initial: [10, 10, 0]\n    target: [10, 10, 0]\n"
                    "  - name: b\n    rect: [3, 1]\n    initial: [30, 30, 0]\n    target: [30, 30, 0]\n")
    return path


def test_an_instance_already_at_its_targets_is_solved_in_no_moves(tmp_path, capsys):
    path = _solved_instance(tmp_path)
    assert main(["plan", "--instances", str(path), "--planner", "greedy"]) == 0
    out = capsys.readouterr().out
    assert "already solved" in out and "move  1" not in out
    report_path = tmp_path / "r.json"
    assert main(["bench", "planner", "--planner", "greedy", "--instances", str(path), "--json", str(report_path)]) == 0

    def no_constants(name):
        raise AssertionError(f"{name} in the JSON: not strict JSON")

    report = json.loads(report_path.read_text(), parse_constant=no_constants)
    row = report["instances"][0]
    assert (row["solved"], row["steps"], row["actions"]) == (True, 0, [])


def test_json_outputs_are_strict_and_never_replace_a_file(tmp_path):
    from npmo.runtime.commands._common import write_json

    path = tmp_path / "x.json"
    write_json(str(path), {"rate": float("nan"), "rows": [1.0, float("inf")]})
    written = json.loads(path.read_text())
    assert {k: v for k, v in written.items() if k != "provenance"} == {"rate": None, "rows": [1.0, None]}
    with pytest.raises(FileExistsError):
        write_json(str(path), {"other": 1})
    assert json.loads(path.read_text())["rate"] is None and [p.name for p in tmp_path.iterdir()] == ["x.json"]


def test_a_benchmark_json_says_where_and_with_what_it_was_measured(tmp_path, capsys):
    out = tmp_path / "grid.json"
    assert main(["bench", "grid", "--objects", "3", "--instances", "1", "--states", "1", "--json", str(out)]) == 0
    prov = json.loads(out.read_text())["provenance"]
    assert prov["cores"] >= 1 and len(prov["load_average"]) == 3 and prov["host"]
    assert prov["packages"]["numpy"] and prov["packages"]["mujoco"] and prov["python"].startswith("3.")
    assert prov["commit"] is None or len(prov["commit"]) == 40
    assert prov["started_utc"] <= prov["utc"]


def test_provenance_names_the_code_a_run_started_with(monkeypatch):
    from npmo import results

    checkouts = iter([{"commit": "a" * 40, "dirty": False, "utc": "2026-01-01T00:00:00Z"},
                      {"commit": "b" * 40, "dirty": True, "utc": "2026-01-01T01:00:00Z"}])
    monkeypatch.setattr(results, "_checkout", lambda: next(checkouts))
    monkeypatch.setattr(results, "_AT_START", None)
    results.capture_start()
    prov = results.provenance()
    assert prov["commit"] == "a" * 40 and prov["dirty"] is False
    assert prov["checkout_at_write"]["commit"] == "b" * 40


def test_planner_success_rates_come_with_wilson_intervals():
    from npmo.policies.benchmark import EpisodeRecord, format_table, summarize

    records = [EpisodeRecord(file="f", index=k, objects=5, solved=k < 14, steps=6 if k < 14 else 50, reward=0,
                             path_length=10, lower_bound=5, feasible=True, infeasible_objects=[]) for k in range(20)]
    summary = summarize(records)
    lo, hi = summary["5"]["sr_all_interval_95"]
    assert lo < 0.7 < hi and abs(lo - 0.481) < 0.01 and abs(hi - 0.855) < 0.01
    assert "48-85%" in format_table(summary, "x")


def test_a_usage_error_is_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["plan", "--objects", "many"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--objects" in err[0] and "--help" in err[0], err


def test_output_into_a_closed_pipe_ends_quietly():
    """A command writing more than a pipe holds to a reader that went away (``| head -1``)."""
    import subprocess
    import sys

    script = ("import sys\n"
              "import npmo.runtime.commands.plan as plan\n"
              "plan.run = lambda args: [print('line', k) for k in range(200000)] and 0\n"
              "from npmo.runtime.cli import main\n"
              "sys.exit(main(['plan']))\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    proc.stdout.readline()
    proc.stdout.close()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 141 and err == b"", err


def test_a_full_disk_is_one_line(monkeypatch, capsys):
    import errno

    import npmo.runtime.commands.plan as plan

    def full(args):
        raise OSError(errno.ENOSPC, "No space left on device", "out.json")

    monkeypatch.setattr(plan, "run", full)
    assert main(["plan"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["npmo plan: error: No space left on device: out.json"], err


def test_a_usage_error_quoting_a_huge_or_escaped_option_stays_one_short_printable_line(capsys):
    from npmo.runtime.cli import LONGEST_USAGE_ERROR, main

    with pytest.raises(SystemExit) as done:
        main(["plan", "--objects", "\x1b[2J" + "9" * 100000])
    err = capsys.readouterr().err
    assert done.value.code == 2 and err.count("\n") == 1 and "\x1b" not in err, err[:300]
    assert len(err) < LONGEST_USAGE_ERROR + 60 and "\\x1b[2J" in err
