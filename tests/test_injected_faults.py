"""Faults injected at the camera, the arm and the planner (:mod:`npmo.runtime.fault_injection`) on
the cycle's fakes: each ends safely (the arm stopped, no DONE the world contradicts) and the loop
recovers where it can: a dropped or stalled frame is looked at again, a planner that raised once
is asked again, a controller fault mid-push is recovered; one that keeps failing ends the session
in the fault's class."""

from __future__ import annotations

import pytest

from npmo.runtime.fault_injection import FAULT_KINDS, Fault
from npmo.runtime.session_log import Outcome
from npmo.runtime.states import Failure, Phase

from test_cycle import PROBLEM, _phases, checker, make_cycle  # noqa: F401 -- checker: the fixture

pytest_plugins: list[str] = []


def _reasons(cycle) -> list[str]:
    return [t.reason for t in cycle.machine.history]


def _solved_truly(result, world) -> bool:
    return result.outcome is Outcome.SOLVED and [tuple(p) for p in world.poses] == [tuple(t) for t in PROBLEM.target]


@pytest.mark.parametrize("kind, said", [
    ("camera_drop", "camera: no depth frame within the timeout"),
    ("camera_freeze", "a stalled stream"),
])
def test_a_frame_lost_or_stalled_after_a_push_is_looked_at_again(checker, kind, said):
    cycle, world, arm, _, _ = make_cycle(checker, faults=(Fault(kind, at=3),))  # the look after the 2nd push
    result = cycle.run()
    assert _solved_truly(result, world), result.reason
    assert any(said in r for r in _reasons(cycle)), _reasons(cycle)
    assert cycle.p.camera.seam.struck == [kind]


def test_a_camera_that_stays_stalled_ends_the_session_stopped_never_done(checker):
    cycle, world, arm, _, _ = make_cycle(checker, faults=(Fault("camera_freeze", at=2, count=10000),))
    result = cycle.run()
    assert result.outcome is Outcome.FAULT and result.failure is Failure.PERCEPTION
    assert Phase.DONE not in _phases(cycle) and arm.stops >= 1
    assert "a stalled stream" in result.reason


@pytest.mark.parametrize("at", [1, 2])  # the first decision; the second, planned ahead on a thread during a push
def test_a_planner_that_raised_once_is_asked_again(checker, at):
    lines: list[str] = []
    cycle, world, _, _, _ = make_cycle(checker, faults=(Fault("planner_raise", at=at),))
    cycle.log.status = lines.append
    result = cycle.run()
    assert _solved_truly(result, world), result.reason
    assert cycle.p.planner.seam.struck == ["planner_raise"]
    if at == 1:  # asked in the open (a plan ahead's failure is dropped for the fresh call quietly)
        assert any("the planner raised (RuntimeError" in line for line in lines), lines


def test_a_planner_that_keeps_raising_is_a_planner_fault_with_the_arm_stopped(checker):
    cycle, world, arm, _, _ = make_cycle(checker, faults=(Fault("planner_raise", at=1, count=10000),))
    result = cycle.run()
    assert result.outcome is Outcome.FAULT and result.failure is Failure.PLANNER and arm.stops >= 1
    assert "the planner raised 2 times: RuntimeError" in result.reason
    assert not arm.paths or all(not any(w.press_force for w in p) for p in arm.paths)  # it never pushed


def test_a_controller_fault_mid_push_is_recovered_and_the_push_made_again(checker):
    cycle, world, arm, _, _ = make_cycle(checker, faults=(Fault("arm_fault", at=1),))
    result = cycle.run()
    assert _solved_truly(result, world), result.reason
    assert result.recoveries == 1 and Phase.RECOVER in _phases(cycle)
    assert any("controller fault mid-path (injected: arm_fault)" in r for r in _reasons(cycle))


def test_every_fault_kind_is_known_to_the_config():
    from npmo.runtime.config import FaultSettings

    assert set(FaultSettings.model_fields["kind"].annotation.__args__) == set(FAULT_KINDS)


@pytest.mark.parametrize("kind, problem", [
    ("camera_nan", "NaN or infinite pixels"),
    ("camera_wrong_size", "its intrinsics say 6x8"),
])
def test_a_garbled_frame_is_one_perception_refuses(kind, problem, monkeypatch):
    from npmo.perception.frame_checks import frame_problem
    from npmo.runtime.fault_injection import FaultyCamera
    from npmo.runtime import fault_injection

    from test_cycle import FakeCamera

    monkeypatch.setattr(fault_injection, "NAN_PATCH_PX", 2)  # the fake's frame is 8 x 6
    monkeypatch.setattr(fault_injection, "SHORT_ROWS", 2)
    camera = FaultyCamera(FakeCamera(), (Fault(kind, at=2),))
    assert frame_problem(camera.read()) is None
    assert problem in (frame_problem(camera.read()) or "")
    assert frame_problem(camera.read()) is None  # once


def test_faults_are_set_in_the_config_and_a_wrong_one_is_one_line():
    from npmo.runtime.config import ConfigError, DEFAULT_CONFIG_PATH, apply_overrides, load_config

    config = apply_overrides(load_config(DEFAULT_CONFIG_PATH), ["sim.faults=[{kind: arm_fault, at: 2}]"])
    assert [(f.kind, f.at, f.count) for f in config.sim_section().faults] == [("arm_fault", 2, 1)]
    assert load_config(DEFAULT_CONFIG_PATH).sim_section().faults == []  # none unless asked for
    with pytest.raises(ConfigError) as bad:
        apply_overrides(load_config(DEFAULT_CONFIG_PATH), ["sim.faults=[{kind: gremlins}]"])
    assert "sim.faults" in str(bad.value) and "\n" not in str(bad.value), str(bad.value)


@pytest.mark.parametrize("outcome, within, off_table, struck, want", [
    ("solved", True, False, True, "recovered"), ("solved", False, False, True, "wrong_result"),
    ("solved", True, False, False, "not_struck"), ("fault", False, False, True, "stopped_safely"),
    ("not_reached", False, False, True, "stopped_safely"), ("fault", False, True, True, "unsafe_stop"),
])
def test_the_fault_bench_verdicts(outcome, within, off_table, struck, want):
    from npmo.runtime.fault_bench import verdict

    assert verdict(outcome, within, off_table, struck) == want
