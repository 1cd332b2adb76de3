"""End to end in MuJoCo: the cycle on the simulated workcell, recorded, checked against ground truth."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from npmo.policies.instance_files import write_instances  # noqa: E402
from npmo.policies.problem import Problem  # noqa: E402
from npmo.runtime.cli import main  # noqa: E402
from npmo.runtime.config import PlannerSettings, RuntimeConfig  # noqa: E402
from npmo.runtime.replay import read_session  # noqa: E402
from npmo.runtime.sim_session import ground_truth_at_target, run_sim_session  # noqa: E402
from npmo.sim_backend.workcell import SimWorkcell  # noqa: E402


def rect(w: int, h: int):
    return tuple((a, b) for a in range(w) for b in range(h))


# a bar across the narrow axis, a turn, and a square: three pushes for greedy
SCENE = Problem(shapes=[rect(8, 2), rect(5, 5), rect(6, 4)], initial=[(15, 15, 0), (40, 20, 0), (45, 45, 0)],
                target=[(15, 30, 0), (30, 40, 6), (25, 50, 0)])
GREEDY = RuntimeConfig(planner=PlannerSettings(name="greedy", budget_seconds=None))


def _rerun() -> str:
    return str(Path(sys.executable).parent / "rerun")


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    record = tmp_path_factory.mktemp("sim") / "session.rrd"
    lines: list[str] = []
    result = run_sim_session(SCENE, GREEDY, record=str(record), status=lines.append)
    return result, record, lines


def test_the_cycle_puts_every_object_at_its_target_in_mujoco(session):
    result, _, lines = session
    s = result.session
    assert result.at_target, (s.reason, result.off_target)
    planned = [c for c in s.cycles if c.primitive != "correct"]  # and corrective pushes, at most 2 an object
    assert s.outcome.value == "solved" and len(planned) == 3 and s.pushes <= 3 + 2 * 3 and s.mismatches == 0
    assert len(lines) == s.pushes and all("push" in line for line in lines)
    assert all(c.move == "reached" and c.sim_seconds > 0 for c in s.cycles)


def test_the_recording_verifies_and_reads_back(session):
    result, record, _ = session
    subprocess.run([_rerun(), "rrd", "verify", str(record)], check=True, capture_output=True)
    log = read_session(record)
    assert log.complete and log.outcome == "solved"
    assert len(log.actions) == result.session.pushes
    assert any(src == "VERIFY" and dst == "DONE" for _, src, dst, _ in log.transitions)
    assert {"perceive", "plan", "execute"} <= set(log.timings)


def test_ground_truth_lets_identical_shapes_trade_places():
    twins = Problem(shapes=[rect(3, 3), rect(3, 3)], initial=[(20, 20, 0), (40, 40, 0)], target=[(40, 40, 0), (20, 20, 0)])
    cell = SimWorkcell.build(twins)
    assert ground_truth_at_target(cell, twins) == (True, [])
    other = Problem(shapes=[rect(3, 3), rect(4, 2)], initial=[(20, 20, 0), (40, 40, 0)], target=[(40, 40, 0), (20, 20, 0)])
    ok, off = ground_truth_at_target(SimWorkcell.build(other), other)
    assert not ok and off == ["object 0", "object 1"]


def test_npmo_sim_command_runs_records_and_refuses_to_overwrite(tmp_path, capsys):
    scenario = tmp_path / "scene.yaml"
    small = Problem(shapes=[rect(4, 4)], initial=[(20, 20, 0)], target=[(30, 24, 0)])
    write_instances(str(scenario), [small])
    record, out = tmp_path / "run.rrd", tmp_path / "run.json"
    code = main(["sim", "--scenario", str(scenario), "--planner", "greedy", "--record", str(record), "--json", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "every object at its target" in text and "perceive" in text and record.exists() and out.exists()
    before = record.read_bytes()
    assert main(["sim", "--scenario", str(scenario), "--record", str(record)]) == 2
    assert "exists" in capsys.readouterr().err and record.read_bytes() == before
    assert main(["replay", str(record), "--summary"]) == 0
    assert "solved" in capsys.readouterr().out


def test_npmo_sim_names_a_bad_config_key_in_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("motion:\n  slide_speed: fast\n")
    assert main(["sim", "--objects", "3", "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "motion.slide_speed" in err and str(bad) in err


def test_npmo_sim_refuses_a_real_workcell_config_in_one_line(tmp_path, capsys):
    real = tmp_path / "ur3.yaml"
    real.write_text("backend: ur3\nrobot:\n  host: 127.0.0.1\ncalibration_file: handeye.yaml\n")
    assert main(["sim", "--objects", "3", "--config", str(real), "--realtime"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "npmo run" in err and str(real) in err
