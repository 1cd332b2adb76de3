"""The cycle's state machine over fake backends: closed loop, mismatches, limits, faults, pause, Ctrl-C.

The arm, camera and perceiver are fakes at the drivers' seams (the MuJoCo end-to-end run is in
test_sim_runtime.py): the fake world moves an object where the plan said unless a test disturbs
it, and the fake perceiver reports that world, each object's continuous pose the centre of its grid
pose unless a test moves it below the cell (``FakeWorld.sub_cell``).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np
import pytest

from npmo.calibration.continuous_pose import ContinuousPose, body_radius_m, of_grid_pose
from npmo.calibration.tool import CAMERA_OFFSET_XYZ_M
from npmo.calibration.workspace import Workspace
from npmo.drivers import ArmMode, ArmState, CameraIntrinsics, DepthFrame, MoveOutcome, MoveResult, SafetyFlags, SafetyLimits
from npmo.drivers.interfaces import Arm, DepthCamera
from npmo.policies.grid_world import GridWorld
from npmo.policies.planners import make_planner
from npmo.policies.problem import Problem
from npmo.runtime.config import CycleSettings, PerceptionSettings, RuntimeConfig
from npmo.runtime.cycle import CycleParts, Outcome, RearrangementCycle
from npmo.runtime.path_check import PathChecker
from npmo.runtime.states import TRANSITIONS, Failure, IllegalTransition, Phase, StateMachine

SHAPES = [tuple((a, b) for a in range(4) for b in range(4)), tuple((a, b) for a in range(6) for b in range(2)),
          tuple((a, b) for a in range(3) for b in range(3))]
PROBLEM = Problem(shapes=SHAPES, initial=[(10, 10, 0), (30, 20, 0), (50, 50, 0)],
                  target=[(40, 40, 0), (12, 50, 0), (20, 20, 0)])


class FakeWorld:
    """Where the objects really are; a push moves the pushed object where the plan predicted."""

    def __init__(self, problem: Problem):
        self.poses = [tuple(p) for p in problem.initial]
        self.cycle: RearrangementCycle | None = None
        self.disturb: dict[int, tuple[int, int, int, int]] = {}  # push index -> (object, dx, dy, dr) after it
        self.pushes = 0
        # object -> (dx m, dy m, dyaw deg) of its body from its grid pose's centre; None: perception
        # gives no continuous pose at all (only the cell)
        self.sub_cell: dict[int, tuple[float, float, float]] | None = {}
        self.sigma: tuple[float, float] = (0.0002, 0.3)  # one-sigma m, deg of every estimate
        self.stays_off: set[int] = set()  # objects a corrective push does not move

    def continuous(self, problem: Problem, i: int, pose) -> ContinuousPose | None:
        if self.sub_cell is None or pose is None:
            return None
        exact = of_grid_pose(problem.shapes[i], tuple(pose), problem.cell_size)
        dx, dy, dyaw = self.sub_cell.get(i, (0.0, 0.0, 0.0))
        return ContinuousPose(exact.x_m + dx, exact.y_m + dy, (exact.yaw_deg + dyaw) % 360.0, *self.sigma)

    def push_done(self) -> None:
        correction = self.cycle._correction
        if correction is not None:  # a corrective push: the body lands where it belongs, unless told otherwise
            from npmo.calibration.continuous_pose import rounded

            if correction.obj not in self.stays_off:
                if self.sub_cell and correction.obj in self.sub_cell:
                    del self.sub_cell[correction.obj]
                self.poses[correction.obj] = rounded(self.cycle.p.problem.shapes[correction.obj], correction.goal,
                                                     self.cycle.p.problem.cell_size)
            self.pushes += 1
            return
        predicted = self.cycle._action.predicted.poses
        self.poses = [tuple(int(v) for v in p) for p in predicted]
        if self.pushes in self.disturb:
            i, dx, dy, dr = self.disturb[self.pushes]
            x, y, r = self.poses[i]
            self.poses[i] = (x + dx, y + dy, (r + dr) % 24)
        self.pushes += 1


class FakeArm(Arm):
    def __init__(self, world: FakeWorld):
        self.world = world
        self.connected = False
        self.tcp = np.eye(4)
        self.tcp[:3, :3] = np.diag([1.0, -1.0, -1.0])
        self.tcp[:3, 3] = (0.31, 0.0, 0.30)
        from npmo.sim_backend.scene import SceneConfig

        self.q = np.array(SceneConfig().home_q)
        self.paths: list[list] = []
        self.stops = 0
        self.outcomes: dict[int, MoveOutcome] = {}  # move index -> outcome instead of reaching
        self.interrupt_at: int | None = None

    def connect(self) -> None:
        self.connected = True

    def close(self) -> None:
        self.connected = False

    @property
    def is_connected(self) -> bool:
        return self.connected

    def state(self) -> ArmState:
        return ArmState(self.tcp.copy(), self.q.copy(), np.zeros(6), ArmMode.IDLE, SafetyFlags(), 0.0)

    def move_path(self, waypoints) -> MoveResult:
        k = len(self.paths)
        self.paths.append(list(waypoints))
        if self.interrupt_at == k:
            raise KeyboardInterrupt
        outcome = self.outcomes.get(k, MoveOutcome.REACHED)
        if outcome is MoveOutcome.REACHED:
            self.tcp = waypoints[-1].T_base_tcp.copy()
            if any(w.press_force is not None for w in waypoints):  # a press: the object moved
                self.world.push_done()
        return MoveResult(outcome, "fake", 0.01, len(waypoints), self.state())

    def stop(self) -> None:
        self.stops += 1


class FakeCamera(DepthCamera):
    K = CameraIntrinsics(8, 6, 5.0, 5.0, 3.5, 2.5)

    def connect(self) -> None:
        pass

    def close(self) -> None:
        pass

    @property
    def is_connected(self) -> bool:
        return True

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.K

    def read(self) -> DepthFrame:
        self.reads = getattr(self, "reads", 0) + 1  # a live camera's timestamps move on (30 fps)
        return DepthFrame(np.full((6, 8), 0.4, np.float32), self.K, self.reads / 30.0)


@dataclass
class FakeEstimate:
    name: str
    pose: tuple | None
    confidence: float = 1.0
    equivalent_rotations: tuple = ()
    continuous: ContinuousPose | None = None
    interchangeable_with: tuple = ()


@dataclass
class FakeResult:
    objects: tuple
    layout: object = True
    diagnostics: tuple = ()
    occupancy: np.ndarray = field(default_factory=lambda: np.zeros((64, 64), np.int8))
    look_at: tuple = ()

    @property
    def ok(self) -> bool:  # as PerceptionResult.ok
        return self.layout is not None and not any(d.blocking for d in self.diagnostics)


class FakePerceiver:
    def __init__(self, world: FakeWorld, problem: Problem):
        self.world, self.problem = world, problem
        self.blind = False
        self.looks = 0
        self.views: list[int] = []  # frames fused per perceive call

    def perceive(self, frame, T_base_cam, prior=None, extra_views=()):
        self.looks += 1
        self.views.append(1 + len(extra_views))
        if self.blind:
            from npmo.perception.result import Diagnostic, DiagnosticKind

            return FakeResult(tuple(FakeEstimate(n, None, 0.0) for n in self.problem.names), layout=None,
                              diagnostics=(Diagnostic(DiagnosticKind.MISSING, "object 0 not found"),))
        estimates = tuple(FakeEstimate(n, p, continuous=self.world.continuous(self.problem, i, p))
                          for i, (n, p) in enumerate(zip(self.problem.names, self.world.poses)))
        from npmo.perception.result import Diagnostic, DiagnosticKind
        from npmo.policies.footprint import footprint_cells

        g = self.problem.grid_size
        off = [e.name for i, e in enumerate(estimates)
               if any(not (0 <= a < g and 0 <= b < g) for a, b in footprint_cells(self.problem.shapes[i], *e.pose))]
        if off:
            return FakeResult(estimates, layout=None, diagnostics=tuple(
                Diagnostic(DiagnosticKind.OFF_WORKSPACE, f"{n} lies partly off the grid", (n,)) for n in off))
        return FakeResult(estimates)


class FakeRecorder:
    def __init__(self):
        self.calls: list[str] = []
        self.summaries: list[dict] = []

    def __getattr__(self, name):
        def call(*args, **kwargs):
            self.calls.append(name)
        return call

    def summary(self, summary: dict) -> None:
        self.summaries.append(summary)


@pytest.fixture(scope="module")
def checker():
    return PathChecker(SafetyLimits())


def make_cycle(checker, config: RuntimeConfig = RuntimeConfig(), problem: Problem = PROBLEM, planner: str = "greedy",
               recording: bool = True, workspace: Workspace | None = None, faults: tuple = ()):
    """The cycle on the fakes; ``faults``: :class:`npmo.runtime.fault_injection.Fault` s injected at
    the camera, the arm and the planner (the returned arm is the fake under them)."""
    from npmo.runtime.fault_injection import FaultyArm, FaultyCamera, FaultyPlanner

    world = FakeWorld(problem)
    arm = FakeArm(world)
    perceiver = FakePerceiver(world, problem)
    recorder = FakeRecorder() if recording else None
    plan = make_planner(planner)
    plan.reset(GridWorld(problem), seed=0)
    camera = FakeCamera()
    parts = CycleParts(problem=problem, workspace=workspace or Workspace(), arm=FaultyArm(arm, faults) if faults else arm,
                       camera=FaultyCamera(camera, faults) if faults else camera, camera_pose=lambda q: np.eye(4),
                       perceiver=perceiver, planner=FaultyPlanner(plan, faults) if faults else plan,
                       object_height=0.015, checker=checker, recorder=recorder,
                       camera_in_pad_xy=CAMERA_OFFSET_XYZ_M[:2])
    cycle = RearrangementCycle(parts, config)
    world.cycle = cycle
    return cycle, world, arm, perceiver, recorder


def _phases(cycle):
    return [t.target for t in cycle.machine.history]


def _grid_steps(problem: Problem, planner: str = "greedy") -> int:
    world = GridWorld(problem)
    p = make_planner(planner)
    p.reset(world, seed=0)
    s = world.initial_state()
    while not s.done:
        world.step(s, *p.act(s.copy()))
    return s.steps


def test_closed_loop_solves_with_the_planners_steps_and_only_table_transitions(checker):
    cycle, world, arm, perceiver, recorder = make_cycle(checker)
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED and result.mismatches == 0
    assert result.pushes == _grid_steps(PROBLEM) == len(result.cycles)
    assert world.poses == [tuple(p) for p in PROBLEM.target]
    assert _phases(cycle)[:4] == [Phase.CONNECT, Phase.HOME, Phase.PERCEIVE, Phase.PLAN]
    assert _phases(cycle)[-1] is Phase.DONE
    for t in cycle.machine.history:
        assert t.target in TRANSITIONS[t.source] and t.reason
    assert recorder.summaries and recorder.summaries[-1]["outcome"] == "solved"
    assert {"start_cycle", "transition", "depth", "layouts", "action", "timings"} <= set(recorder.calls)
    assert all(set(c.timings) >= {"plan", "execute", "perceive"} for c in result.cycles)


def test_without_a_recorder_the_same_session_runs_and_no_record_stage_is_counted(checker):
    recorded, *_ = make_cycle(checker)
    unrecorded, *_ = make_cycle(checker, recording=False)
    a, b = recorded.run(), unrecorded.run()
    assert b.outcome is Outcome.SOLVED and b.pushes == a.pushes
    assert [t.reason for t in b.transitions] == [t.reason for t in a.transitions]
    assert all("record" in c.timings for c in a.cycles) and not any("record" in c.timings for c in b.cycles)


def test_a_disturbed_push_is_a_counted_mismatch_and_the_next_plan_starts_from_what_was_seen(checker):
    cycle, world, arm, perceiver, _ = make_cycle(checker)
    world.disturb = {0: (2, 3, 0, 0)}  # the first push also nudges object 2 three cells
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED
    assert result.mismatches == 1 and result.cycles[0].mismatch and "object 2" in result.cycles[0].mismatch
    assert all(c.mismatch is None for c in result.cycles[1:])
    verify = [t for t in cycle.machine.history if t.source is Phase.VERIFY and t.target is Phase.PLAN]
    assert "mismatch: object 2" in verify[0].reason


def disturb_once(cycle, disturb) -> list:
    """Wrap the cycle's push chooser: ``disturb(chosen)`` is called for each push chosen until it
    returns True (it then set up what the fake world does to that push). Returns every push chosen."""
    chosen_all: list = []
    orig = cycle.chooser.choose
    done = [False]

    def choose(layout, pushes, continuous=None):
        chosen = orig(layout, pushes, continuous)
        chosen_all.append(chosen)
        if not done[0]:
            done[0] = bool(disturb(chosen))
        return chosen

    cycle.chooser.choose = choose
    return chosen_all


def test_a_push_that_left_its_object_short_is_not_offered_again_from_where_it_ended(checker):
    cycle, world, arm, perceiver, _ = make_cycle(checker)
    # the first push jams: its object ends one cell short of the plan
    chosen = disturb_once(cycle, lambda push: world.disturb.update({0: (push.obj, 1, 0, 0)}) or True)
    result = cycle.run()
    assert result.cycles[0].mismatch and result.cycles[0].name in result.cycles[0].mismatch
    first = [(c.obj, c.prim) for c in chosen]
    assert first[1] != first[0]  # the planner was not offered the jammed push again
    assert result.outcome is Outcome.SOLVED


def test_an_object_bumped_partly_off_the_grid_is_pushed_back_inside_and_the_session_goes_on(checker):
    cycle, world, arm, perceiver, _ = make_cycle(checker)
    bumped: list[int] = []

    def bump(push) -> bool:  # the first push bumps another object to x = 1: a 3- or 4-cell body then leaves the grid
        j = next(i for i in range(3) if i != push.obj)
        bumped.append(j)
        world.disturb = {0: (j, 1 - world.poses[j][0], 0, 0)}
        return True

    disturb_once(cycle, bump)
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED, result.reason
    name = PROBLEM.names[bumped[0]]
    pulled = [t for t in cycle.machine.history if "partly off the grid: pushing it back" in t.reason]
    assert len(pulled) == 1 and name in pulled[0].reason
    assert any(c.primitive == "correct" and c.name == name for c in result.cycles)


def test_an_object_bumped_off_the_grid_again_after_a_push_that_went_as_planned_is_pulled_back_again(checker):
    """The pull-back limit counts pull-backs between planner's pushes that go as predicted: a body
    bumped off twice, with a good push between, comes back both times (limit 1)."""
    config = RuntimeConfig().replace(cycle=CycleSettings(max_corrections=1))
    cycle, world, arm, perceiver, _ = make_cycle(checker, config)
    bumped: list[int] = []
    planner_pushes = [0]

    def bump(push):
        planner_pushes[0] += 1
        if planner_pushes[0] not in (1, 3):
            return None  # the first and third planner pushes bump a neighbour, the second goes as planned
        j = next(i for i in range(3) if i != push.obj and world.poses[i][0] > 5)
        bumped.append(j)
        return (j, 1 - world.poses[j][0], 0, 0)  # to x = 1: a 3- or 4-cell body then leaves the grid

    _disturb_every_push(cycle, world, bump)
    result = cycle.run()
    pulled = [t for t in cycle.machine.history if "partly off the grid: pushing it back" in t.reason]
    assert len(bumped) == 2 and len(pulled) == 2, [t.reason for t in cycle.machine.history]
    assert result.outcome is Outcome.SOLVED, result.reason


def test_a_push_that_stops_short_by_less_than_a_cell_is_corrected_not_counted_as_a_mismatch(checker):
    cycle, world, arm, perceiver, _ = make_cycle(checker)
    shorted: list[int] = []

    def stop_short(push) -> bool:
        if push.path[-1][0] == push.path[0][0]:
            return False  # wait for a push that moves along x
        shorted.append(push.obj)
        step = 1 if push.path[-1][0] > push.path[0][0] else -1
        # the body stops 2.5 mm short: rounded, on the cell before the predicted one
        world.disturb = {world.pushes: (push.obj, -step, 0, 0)}
        world.sub_cell[push.obj] = (step * 0.002, 0.0, 0.0)
        return True

    disturb_once(cycle, stop_short)
    result = cycle.run()
    assert shorted and result.outcome is Outcome.SOLVED, result.reason
    name = PROBLEM.names[shorted[0]]
    short = [t for t in cycle.machine.history if "short of its predicted pose" in t.reason]
    assert len(short) == 1 and name in short[0].reason
    assert result.mismatches == 0  # corrected onto the plan's pose, verified against it: no replan
    assert any(c.primitive == "correct" and c.name == name for c in result.cycles)


@pytest.mark.parametrize("body_off_m, nudge", [(-0.0025, True), (0.0, False)])
def test_a_neighbour_nudged_less_than_a_cell_keeps_its_pose_and_is_no_mismatch(checker, body_off_m, nudge):
    """After the first push a neighbour is seen one cell along x: its body 2.0 mm from its expected
    pose (brushed, or where the cells round either way) keeps that pose, no mismatch; its body on
    the new cell's centre (4.5 mm off, a real bump) is a mismatch as before."""
    cycle, world, arm, perceiver, _ = make_cycle(checker)
    bumped: list[int] = []

    def bump_a_neighbour(push) -> bool:
        j = next(k for k in range(len(PROBLEM.shapes)) if k != push.obj)
        bumped.append(j)
        world.disturb = {world.pushes: (j, 1, 0, 0)}  # rounded a cell along x
        world.sub_cell[j] = (body_off_m, 0.0, 0.0)
        return True

    disturb_once(cycle, bump_a_neighbour)
    result = cycle.run()
    assert bumped
    assert (result.mismatches == 0) is nudge, result.mismatches
    assert (cycle.counts.nudges >= 1) is nudge


@pytest.mark.parametrize("turn_deg, nudge", [(12.0, True), (22.0, False)])
def test_an_unmoved_cube_read_a_bin_further_on_is_a_nudge_within_its_small_turn(checker, turn_deg, nudge):
    """A 4.5 mm cube's cells are the same at bins 0 and 1: read at bin 1 after a neighbour's push,
    its body turned 12 deg (within the 18 deg that move none of its points 1 mm) keeps its pose,
    no mismatch; turned 22 deg it is a mismatch (MuJoCo: 20 objects seed 6, a cube read as bins
    23, 0, 1 in turn)."""
    scene = Problem(shapes=[SHAPES[2], ((0, 0),)], initial=[(50, 50, 0), (20, 20, 0)], target=[(30, 40, 0), (8, 8, 0)])
    cycle, world, arm, perceiver, _ = make_cycle(checker, problem=scene)

    def turn_the_cube(push) -> bool:
        assert push.obj == 0, "the test wants the cube unmoved by the first push"
        world.disturb = {world.pushes: (1, 0, 0, 1)}  # read a bin further on
        world.sub_cell[1] = (0.0, 0.0, turn_deg - 15.0)  # the body turn_deg from bin 0
        return True

    disturb_once(cycle, turn_the_cube)
    result = cycle.run()
    assert (result.mismatches == 0) is nudge, result.mismatches
    assert (cycle.counts.nudges >= 1) is nudge


def test_a_cube_within_the_tolerance_of_its_target_on_the_next_bin_is_at_its_target(checker):
    """A cube turned 10 deg on its target cell rounds to bin 1, not its target's bin 0; within its
    small-body tolerance (18 deg) it is at its target for the planner: no planner's push turns it by
    the bin, and the session ends DONE (the fake world then holds it 5 deg off: within DONE's margin
    of its uncertainty, a 4.5 mm top's yaw floor being 5.4 deg)."""
    scene = Problem(shapes=[((0, 0),), SHAPES[2]], initial=[(8, 8, 1), (50, 50, 0)], target=[(8, 8, 0), (30, 40, 0)])
    cycle, world, _, _, _ = make_cycle(checker, problem=scene)
    world.sub_cell = {0: (0.0, 0.0, -5.0)}  # bin 1's 15 deg, less 5: 10 deg from its target
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED, result.reason
    assert not [c for c in result.cycles if c.name == "object 0" and c.primitive != "correct"]


def test_a_press_that_lost_its_top_goes_home_looks_again_and_does_not_count_as_a_recovery(checker):
    cycle, world, arm, perceiver, _ = make_cycle(checker)
    arm.outcomes = {1: MoveOutcome.PRESS_LOST}  # move 0 is home, move 1 the first push
    result = cycle.run()
    assert any(w.press_force is not None for w in arm.paths[1])
    assert result.outcome is Outcome.SOLVED, result.reason
    lost = [t for t in cycle.machine.history if t.source is Phase.EXECUTE and t.target is Phase.HOME]
    assert len(lost) == 1 and "home, look again" in lost[0].reason
    assert result.recoveries == 0


def test_a_push_that_lost_its_press_stays_masked_through_a_pull_back(checker):
    """The first push loses its press and, in doing so, bumps a neighbour partly off the grid: the
    pull-back that follows goes as planned, but says nothing of the push that failed, which the
    planner is not offered again from that layout."""
    cycle, world, arm, perceiver, _ = make_cycle(checker)
    arm.outcomes = {1: MoveOutcome.PRESS_LOST}
    chosen = disturb_once(cycle, lambda push: False)  # records every push chosen
    original = arm.move_path

    def lose_and_bump(waypoints):
        result = original(waypoints)
        if result.outcome is MoveOutcome.PRESS_LOST:
            j = next(i for i in range(3) if i != chosen[0].obj)
            x, y, r = world.poses[j]
            world.poses[j] = (1, y, r)  # a 3- or 4-cell body at x = 1 leaves the grid
        return result

    arm.move_path = lose_and_bump
    unmasked_after: list[int] = []  # pushes chosen so far, each time the failed pushes were unmasked
    unmask = cycle.chooser.push_as_predicted
    cycle.chooser.push_as_predicted = lambda: unmasked_after.append(len(chosen)) or unmask()
    masked_when_chosen: list[bool] = []
    choose = cycle.chooser.choose

    def choose_noting_the_mask(*args, **kwargs):
        masked_when_chosen.append((chosen[0].obj, chosen[0].prim) in cycle.chooser._failed if chosen else False)
        return choose(*args, **kwargs)

    cycle.chooser.choose = choose_noting_the_mask
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED, result.reason
    assert any("partly off the grid: pushing it back" in t.reason for t in cycle.machine.history)
    assert masked_when_chosen[1] and 1 not in unmasked_after  # still masked when the planner was asked again
    assert (chosen[1].obj, chosen[1].prim) != (chosen[0].obj, chosen[0].prim)


def _disturb_every_push(cycle, world, disturbance) -> None:
    """Each push chosen, the fake world applies ``disturbance(push)`` after it: (object, dx, dy, dr),
    or None for nothing."""
    orig = cycle.chooser.choose

    def choose(*args, **kwargs):
        chosen = orig(*args, **kwargs)
        d = disturbance(chosen) if hasattr(chosen, "obj") else None
        if d is not None:
            world.disturb[world.pushes] = d
        return chosen

    cycle.chooser.choose = choose


def test_consecutive_mismatches_stop_in_fault(checker):
    """Pushes whose own object ends off the plan, in a row, stop the session."""
    config = RuntimeConfig().replace(cycle=CycleSettings(max_consecutive_mismatches=2))
    cycle, world, arm, _, _ = make_cycle(checker, config)
    _disturb_every_push(cycle, world, lambda push: (push.obj, 1, 0, 0))
    result = cycle.run()
    assert result.outcome is Outcome.FAULT and "2 pushes in a row" in result.reason
    assert result.failure is Failure.MISMATCH_STREAK
    assert arm.stops >= 1 and cycle.machine.phase is Phase.FAULT


def test_pushes_that_only_move_a_neighbour_are_mismatches_but_no_streak(checker):
    """A push that takes its object where planned but moves a neighbour a cell is a mismatch to plan
    from, not a failed push: three in a row do not reach a streak limit of two."""
    config = RuntimeConfig().replace(cycle=CycleSettings(max_consecutive_mismatches=2))
    cycle, world, arm, _, _ = make_cycle(checker, config)
    moved: list[int] = []

    def neighbour(push):
        if len(moved) == 3:
            return None  # from then on the pushes go as planned
        moved.append(next(i for i in range(3) if i != push.obj))
        return (moved[-1], 1, 0, 0)

    _disturb_every_push(cycle, world, neighbour)
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED, result.reason
    assert len(moved) == 3 and [c.mismatch is not None for c in result.cycles[:3]] == [True] * 3


def test_a_rotation_that_looks_the_same_is_not_a_mismatch(checker):
    cycle, world, _, perceiver, _ = make_cycle(checker)
    world.disturb = {0: (0, 0, 0, 6)}
    original = perceiver.perceive

    def symmetric(frame, T, prior=None, extra_views=()):
        res = original(frame, T, prior, extra_views)
        objs = tuple(replace(o, equivalent_rotations=(0, 6, 12, 18)) if i == 0 else o for i, o in enumerate(res.objects))
        return replace(res, objects=objs)

    perceiver.perceive = symmetric
    result = cycle.run()
    assert result.mismatches == 0 and result.outcome is Outcome.SOLVED


def test_blind_perception_looks_again_from_other_viewpoints_then_recovers_then_faults(checker):
    config = RuntimeConfig().replace(perception=PerceptionSettings(max_attempts=3), cycle=CycleSettings(max_recoveries=1))
    cycle, world, arm, perceiver, _ = make_cycle(checker, config)
    perceiver.blind = True
    result = cycle.run()
    assert result.outcome is Outcome.FAULT and "perception failed 3 times" in result.reason and result.recoveries == 1
    assert result.failure is Failure.PERCEPTION
    # 6 looks, each followed by views from above where the missing objects were expected, fused with it
    assert perceiver.looks == 12 and result.pushes == 0
    assert perceiver.views[0] == 1 and perceiver.views[1] > 1
    looks_from = {tuple(np.round(p[-1].T_base_tcp[:3, 3], 3)) for p in arm.paths}
    assert len(looks_from) >= 3  # home and two other viewpoints
    assert Phase.RECOVER in _phases(cycle)


def test_pushes_the_checker_refuses_are_refused_until_a_fault_and_never_reach_the_arm(checker):
    tight = SafetyLimits(workspace_min=(0.15, -0.30, 0.05), workspace_max=(0.58, 0.30, 0.40))  # no pressing allowed
    cycle, world, arm, _, _ = make_cycle(PathChecker(tight), RuntimeConfig().replace(safety=tight))
    result = cycle.run()
    assert result.outcome is Outcome.FAULT and "the arm's path check refuses its press-slip" in result.reason
    assert "leaves the workspace box" in result.reason
    assert result.failure is Failure.PATH_REFUSED
    assert result.pushes == 0
    assert all(w.T_base_tcp[2, 3] >= 0.05 for p in arm.paths for w in p), "a refused path reached the arm"


def test_a_protective_stop_mid_push_faults_with_the_arm_stopped(checker):
    cycle, world, arm, _, _ = make_cycle(checker)
    arm.outcomes = {1: MoveOutcome.PROTECTIVE_STOP}  # move 0 is home, move 1 the first push
    result = cycle.run()
    assert result.outcome is Outcome.FAULT and "protective_stop" in result.reason
    assert result.failure is Failure.PROTECTIVE_STOP
    assert arm.stops >= 1 and result.pushes == 1


def test_a_controller_fault_recovers_by_going_home_and_looking_again(checker):
    cycle, world, arm, _, _ = make_cycle(checker)
    arm.outcomes = {1: MoveOutcome.FAULT}
    result = cycle.run()
    assert result.recoveries == 1 and result.outcome is Outcome.SOLVED


def test_ctrl_c_stops_the_arm_records_the_end_and_propagates(checker):
    cycle, world, arm, _, recorder = make_cycle(checker)
    arm.interrupt_at = 2
    with pytest.raises(KeyboardInterrupt):
        cycle.run()
    assert arm.stops >= 1
    assert cycle.machine.phase is Phase.FAULT and "Ctrl-C" in cycle.machine.history[-1].reason
    assert recorder.summaries[-1]["outcome"] == "interrupted"


def test_pause_holds_at_a_phase_boundary_until_resumed(checker):
    cycle, world, arm, _, _ = make_cycle(checker)
    cycle.request_pause()
    threading.Timer(0.3, cycle.resume).start()
    t0 = time.perf_counter()
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED and time.perf_counter() - t0 >= 0.3
    phases = _phases(cycle)
    k = phases.index(Phase.PAUSED)
    assert phases[k + 1] is Phase.HOME


def test_abort_stops_the_arm_at_once_and_ends_interrupted(checker):
    cycle, world, arm, _, _ = make_cycle(checker)
    cycle.request_pause()
    threading.Timer(0.2, cycle.request_abort).start()  # from another thread, as the keyboard does
    result = cycle.run()
    assert result.outcome is Outcome.INTERRUPTED and "aborted by the operator" in result.reason
    assert result.failure is Failure.OPERATOR
    assert arm.stops >= 1 and result.pushes == 0
    assert _phases(cycle)[-1] is Phase.FAULT


def test_abort_between_pushes_ends_before_the_next_push(checker):
    cycle, world, arm, _, _ = make_cycle(checker)
    original = arm.move_path
    calls = []

    def move_then_abort(waypoints):
        calls.append(1)
        result = original(waypoints)
        if len(calls) == 2:  # home, then the first push: abort right after it
            cycle.request_abort()
        return result

    arm.move_path = move_then_abort
    result = cycle.run()
    assert result.outcome is Outcome.INTERRUPTED and result.pushes == 1 and len(calls) == 2


def test_cycle_limit_faults(checker):
    config = RuntimeConfig().replace(cycle=CycleSettings(max_cycles=1))
    cycle, *_ = make_cycle(checker, config)
    result = cycle.run()
    assert result.outcome is Outcome.FAULT and "limit of 1 cycles" in result.reason and result.pushes == 1
    assert result.failure is Failure.PUSH_LIMIT


def test_a_planner_with_nothing_to_do_faults_and_says_why(checker):
    walled = Problem(shapes=[SHAPES[2]], initial=[(10, 10, 0)], target=[(40, 40, 0)],
                     walls=tuple((30, j) for j in range(64)))
    cycle, *_ = make_cycle(checker, problem=walled)
    result = cycle.run()
    assert result.outcome is Outcome.FAULT and "the planner found no action" in result.reason
    assert result.failure is Failure.PLANNER
    assert "cannot reach the target" in result.reason


def test_the_table_refuses_a_transition_it_does_not_list():
    m = StateMachine()
    with pytest.raises(IllegalTransition):
        m.go(Phase.EXECUTE, "no plan yet")
    m.go(Phase.CONNECT, "start")
    assert m.phase is Phase.CONNECT
    for phase in Phase:
        if phase not in (Phase.DONE, Phase.FAULT, Phase.IDLE):
            assert Phase.FAULT in TRANSITIONS[phase], f"{phase} cannot fault"


def test_an_object_hidden_from_home_is_looked_at_from_above_and_the_layout_completed(checker):
    cycle, world, arm, perceiver, _ = make_cycle(checker)
    original = perceiver.perceive
    home = np.array(RuntimeConfig().motion.home_position_m)

    def hidden_from_home(frame, T, prior=None, extra_views=()):
        res = original(frame, T, prior, extra_views)
        if world.pushes >= 1 and np.allclose(arm.tcp[:3, 3], home, atol=1e-6):  # after the first push, from home only
            from npmo.perception.result import Diagnostic, DiagnosticKind

            objs = tuple(replace(o, pose=None, confidence=0.0) if i == 2 else o for i, o in enumerate(res.objects))
            return replace(res, objects=objs, layout=None, diagnostics=(Diagnostic(DiagnosticKind.MISSING, "object 2 not found"),))
        return res

    perceiver.perceive = hidden_from_home
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED and result.recoveries == 0
    assert not any(t.target is Phase.PERCEIVE and t.source in (Phase.PERCEIVE, Phase.VERIFY) for t in cycle.machine.history)
    above = [p[-1].T_base_tcp[:3, 3] for p in arm.paths if len(p) == 1 and not np.allclose(p[-1].T_base_tcp[:3, 3], home)]
    assert above, "no look from above"


def test_twins_swapped_by_perception_keep_the_identities_the_plan_expects(checker):
    twins = Problem(shapes=[SHAPES[2], SHAPES[2], SHAPES[1]], initial=[(10, 10, 0), (40, 40, 0), (30, 20, 0)],
                    target=[(20, 45, 0), (45, 10, 0), (12, 50, 0)])
    cycle, world, arm, perceiver, _ = make_cycle(checker, problem=twins)
    original = perceiver.perceive

    def swapped(frame, T, prior=None, extra_views=()):
        res = original(frame, T, prior, extra_views)
        objs = list(res.objects)
        # identical shapes of one colour: perception says either may be either
        objs[0], objs[1] = (replace(objs[0], pose=objs[1].pose, continuous=objs[1].continuous,
                                    interchangeable_with=(objs[1].name,)),
                            replace(objs[1], pose=objs[0].pose, continuous=objs[0].continuous,
                                    interchangeable_with=(objs[0].name,)))
        return replace(res, objects=tuple(objs))

    perceiver.perceive = swapped
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED and result.mismatches == 0


@pytest.mark.parametrize("cells, solved", [(4, True), (40, False)])
def test_a_small_blob_beside_an_object_is_tolerated_a_large_one_is_not(checker, cells, solved):
    from npmo.perception.result import Diagnostic, DiagnosticKind

    cycle, world, arm, perceiver, _ = make_cycle(checker)
    original = perceiver.perceive

    def with_blob(frame, T, prior=None, extra_views=()):
        res = original(frame, T, prior, extra_views)
        if world.pushes >= 1:
            blob = Diagnostic(DiagnosticKind.UNEXPECTED_BLOB, "unexplained blob", ("object 0",), tuple((0, k) for k in range(cells)))
            return replace(res, diagnostics=(blob,))
        return res

    perceiver.perceive = with_blob
    result = cycle.run()
    assert (result.outcome is Outcome.SOLVED) is solved
    assert (cycle.counts.doubts_settled > 0) is solved


# -- done means done: "at target" on the continuous pose ------------------------------------------

def _never_done(cycle) -> None:
    assert Phase.DONE not in _phases(cycle), "DONE declared"
    assert cycle.machine.phase is Phase.FAULT


def test_a_grid_layout_at_target_with_an_object_2_3_mm_off_is_not_done_and_names_it(checker):
    cycle, world, arm, _, recorder = make_cycle(checker)
    world.sub_cell = {1: (0.0023, 0.0, 0.0)}  # beside its target by half a cell: rounds onto it
    world.stays_off = {1}  # and the corrective pushes do not move it
    result = cycle.run()
    assert world.poses == [tuple(p) for p in PROBLEM.target]  # the grid layout is at target
    _never_done(cycle)
    assert result.outcome is Outcome.NOT_REACHED and not result.solved
    assert result.failure is Failure.NOT_REACHED
    # 2.3 mm is past half a cell: the body rounds onto the next cell, whatever the layout keeps
    assert "object 1 is 2.3 mm and 0.0 deg off its target (not on its target cell) (tolerance 2 mm, 3 deg)" \
        in result.reason
    assert "object 0" not in result.reason and "object 2" not in result.reason
    errors = {e["name"]: e for e in result.to_json()["final_errors"]}
    assert errors["object 1"]["position_error_mm"] == pytest.approx(2.3) and not errors["object 1"]["within_tolerance"]
    assert errors["object 0"]["position_error_mm"] == pytest.approx(0.0) and errors["object 0"]["within_tolerance"]
    assert recorder.summaries[-1]["outcome"] == "not_reached" and len(recorder.summaries[-1]["final_errors"]) == 3
    corrections = RuntimeConfig().cycle.max_corrections
    assert [c.primitive for c in result.cycles].count("correct") == corrections
    assert arm.stops >= 1 and result.pushes == _grid_steps(PROBLEM) + corrections  # it stopped, it did not push on


def test_an_object_turned_beyond_the_tolerance_is_not_done(checker):
    cycle, world, _, _, _ = make_cycle(checker)
    world.sub_cell = {2: (0.0, 0.0, -8.0)}  # the 3x3 body's yaw tolerance is 6 deg (TargetError.yaw_tolerance)
    world.stays_off = {2}
    result = cycle.run()
    _never_done(cycle)
    assert "object 2 is 0.0 mm and 8.0 deg off its target" in result.reason


def test_objects_within_the_tolerance_are_done_and_the_reason_says_how_far_off(checker):
    cycle, world, _, _, _ = make_cycle(checker)
    lines: list[str] = []
    cycle.log.status = lines.append
    # 1.25 mm, 1.5 deg; 1.2 mm (sigma 0.2 mm, 0.3 deg; with perception's floor 0.36 mm, 0.58 deg: within by 2 sigmas)
    world.sub_cell = {0: (0.00075, -0.001, 1.5), 2: (0.0, 0.0012, 0.0)}
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED and _phases(cycle)[-1] is Phase.DONE and result.failure is None
    assert "within the tolerance" in result.reason and "worst 1.3 mm, 1.5 deg" in result.reason
    assert not any(c.primitive == "correct" for c in result.cycles)
    assert any("home (worst" in line for line in lines), lines  # the status lines say how far off
    assert all(e["within_tolerance"] for e in result.to_json()["final_errors"])


def test_an_estimate_within_the_tolerance_by_less_than_its_uncertainty_is_corrected_first(checker):
    """1.8 mm off, uncertain by 0.2 mm: the body may be 2.1 mm off (MuJoCo had one so), so not done yet."""
    cycle, world, _, _, _ = make_cycle(checker)
    world.sub_cell = {2: (0.0, 0.0018, 0.0)}
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED
    assert [c.name for c in result.cycles if c.primitive == "correct"] == ["object 2"]


def test_without_sub_cell_poses_the_grid_layout_at_target_is_not_confirmed_and_not_done(checker):
    cycle, world, _, _, _ = make_cycle(checker)
    world.sub_cell = None  # perception gives only cells (before the sub-cell fit)
    result = cycle.run()
    assert world.poses == [tuple(p) for p in PROBLEM.target]
    _never_done(cycle)
    assert result.outcome is Outcome.NOT_REACHED
    assert all(f"object {i} is not confirmed: perception gave no sub-cell pose" in result.reason for i in range(3))
    assert all(e["position_error_mm"] is None and not e["confirmed"] for e in result.to_json()["final_errors"])


def test_an_estimate_more_uncertain_than_the_tolerance_does_not_confirm(checker):
    cycle, world, _, _, _ = make_cycle(checker)
    world.sigma = (0.0025, 0.3)  # 2.5 mm one-sigma: it cannot tell 2 mm
    result = cycle.run()
    _never_done(cycle)
    assert "not confirmed: its pose is uncertain by 2.5 mm" in result.reason


def _sharper_when_close(world, perceiver, close_sigma=(0.0002, 0.3), disagree: bool = False) -> list[int]:
    """The perceiver's estimates get ``close_sigma`` when views from close above are fused (a
    small top's yaw, barely measurable from home, is measured there); ``disagree``: those fused
    looks put object 0 a cell off. Returns the frames fused per such call."""
    original, fused = perceiver.perceive, []

    def perceive(frame, T, prior=None, extra_views=()):
        if not extra_views:
            return original(frame, T, prior, extra_views)
        fused.append(1 + len(extra_views))
        home_sigma, world.sigma = world.sigma, close_sigma
        try:
            res = original(frame, T, prior, extra_views)
        finally:
            world.sigma = home_sigma
        if disagree:  # the body a cell further on, its grid pose and its continuous one
            o = res.objects[0]
            x, y, r = o.pose
            moved = None if o.continuous is None else replace(o.continuous, x_m=o.continuous.x_m + PROBLEM.cell_size)
            res = replace(res, objects=(replace(o, pose=(x + 1, y, r), continuous=moved),) + tuple(res.objects[1:]))
        return res

    perceiver.perceive = perceive
    return fused


def test_objects_unconfirmed_from_home_are_looked_at_from_close_above_then_done(checker):
    cycle, world, arm, perceiver, _ = make_cycle(checker)
    world.sigma = (0.0002, 4.0)  # from home every yaw is uncertain by 4 deg: 2 sigma exceeds the tolerance
    fused = _sharper_when_close(world, perceiver)
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED and result.failure is None
    assert fused and cycle.counts.close_looks >= 1
    close_z = RuntimeConfig().motion.close_look_height_m
    assert any(len(p) == 1 and p[0].T_base_tcp[2, 3] == pytest.approx(close_z) for p in arm.paths)
    assert not any(c.primitive == "correct" for c in result.cycles)  # nothing was off: only uncertain


def test_every_object_unconfirmed_from_home_gets_a_close_look_before_any_correction(checker):
    """Five objects far apart, each uncertain from home: more view points than one close look
    takes (CLOSER_VIEWS), so the cycle looks closer again until each has had its view; none is
    corrected on home's estimate, and the session ends DONE."""
    from npmo.runtime.observer import CLOSER_VIEWS

    cells = [(8, 8, 0), (8, 50, 0), (50, 8, 0), (50, 50, 0), (30, 30, 0)]
    spread = Problem(shapes=[SHAPES[2]] * 5, initial=[(x + 2, y + 2, 0) for x, y, _ in cells], target=cells)
    cycle, world, _, perceiver, _ = make_cycle(checker, problem=spread)
    world.sigma = (0.0002, 4.0)
    viewed: list[np.ndarray] = []  # the points views above were taken at, for the next fused look
    views_above, perceive = cycle.observer._views_above, perceiver.perceive

    def record_views(points, height_m=None):
        viewed.extend(points)
        return views_above(points, height_m)

    def sharper_where_viewed(frame, T, prior=None, extra_views=()):
        res = perceive(frame, T, prior, extra_views)
        if not extra_views:
            return res
        seen = [o if o.continuous is None or min(np.linalg.norm(cycle.observer.expected_xy([i]) - q) for q in viewed) > 0.03
                else replace(o, continuous=replace(o.continuous, sigma_xy_m=0.0002, sigma_yaw_deg=0.3))
                for i, o in enumerate(res.objects)]
        viewed.clear()
        return replace(res, objects=tuple(seen))

    cycle.observer._views_above, perceiver.perceive = record_views, sharper_where_viewed
    result = cycle.run()
    assert len(cells) > CLOSER_VIEWS
    assert result.outcome is Outcome.SOLVED, result.reason
    assert cycle.counts.close_looks >= len(cells)
    assert not any(c.primitive == "correct" for c in result.cycles)


def test_a_close_look_that_contradicts_the_layout_is_not_taken(checker):
    cycle, world, _, perceiver, _ = make_cycle(checker)
    world.sigma = (0.0002, 4.0)
    fused = _sharper_when_close(world, perceiver, disagree=True)
    result = cycle.run()
    assert fused and Phase.DONE not in _phases(cycle)
    assert result.outcome is Outcome.NOT_REACHED
    # uncertain by its fit's 0.2 mm and perception's floor of 0.3 mm together
    # (and its yaw by its fit's 4 deg and the floor of a 4 x 4 tile's size, 1.4 deg)
    assert "object 0 is 0.0 mm and 0.0 deg off its target, uncertain by 0.4 mm and 4.3 deg" in result.reason


def test_a_close_look_less_certain_than_the_look_leaves_the_estimates_as_they_were(checker):
    """Per object the sharper estimate is kept: a top seen obliquely at a close view's edge can
    come out less certain than from home (a 4.5 mm cube at 31 deg where home said 6)."""
    cycle, world, _, perceiver, _ = make_cycle(checker)
    world.sigma = (0.0002, 4.0)
    fused = _sharper_when_close(world, perceiver, close_sigma=(0.0002, 30.0))
    result = cycle.run()
    assert fused and result.outcome is Outcome.NOT_REACHED
    assert "uncertain by 0.4 mm and 4.3 deg" in result.reason and "30.0 deg" not in result.reason


def test_a_small_body_turned_past_half_a_bin_on_its_target_cell_is_corrected_not_done(checker):
    """A 1 x 2 tile turned 8.3 deg moves its corners under 1 mm (11 deg would), but it rounds onto
    the next rotation bin: ground truth has it off its target cell, so DONE on the layout's cell
    (which keeps it on its target) would be wrong (MuJoCo: 10 objects seed 14). Its yaw tolerance
    stops at half a bin, and it is corrected first."""
    tile = Problem(shapes=[((0, 0), (1, 0)), SHAPES[2]], initial=[(10, 10, 0), (50, 50, 0)],
                   target=[(30, 40, 0), (20, 20, 0)])
    cycle, world, _, _, _ = make_cycle(checker, problem=tile)
    world.sub_cell = {0: (0.0, 0.0, 8.3)}
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED
    assert [c.name for c in result.cycles if c.primitive == "correct"] == ["object 0"]


def test_a_small_bodys_yaw_tolerance_stops_at_half_a_bin():
    from npmo.runtime.target_check import Tolerance, target_error

    tile = Problem(shapes=[((0, 0), (1, 0)), ((0, 0),)], initial=[(10, 10, 0), (20, 20, 0)],
                   target=[(10, 10, 0), (20, 20, 0)])
    tol = Tolerance(0.002, 3.0)
    # a 1 x 2 tile's corners allow 11 deg, but the next bin covers other cells: 7.5; a 4.5 mm
    # cube's allow 18 deg, and every bin covers its one cell: 18
    for i, want in ((0, 7.5), (1, 18.0)):
        e = target_error(tile, i, tile.target[i], ContinuousPose(0.0, 0.0, 0.0), 0.0045)
        assert body_radius_m(tile.shapes[i], 0.0045) < 0.0052
        assert e.yaw_tolerance(tol) == pytest.approx(want, abs=0.1), (i, e.yaw_tolerance(tol))


def test_done_takes_a_perceived_pose_as_uncertain_by_at_least_perceptions_systematic_error():
    from npmo.runtime.config import PerceptionSettings
    from npmo.runtime.target_check import SigmaFloor, Tolerance, check_targets, target_error

    tile = Problem(shapes=[tuple((a, b) for a in range(3) for b in range(3))], initial=[(10, 10, 0)],
                   target=[(10, 10, 0)])
    tol, cell = Tolerance(0.002, 3.0), 0.0045
    at = of_grid_pose(tile.shapes[0], (10, 10, 0), cell)
    seen = ContinuousPose(at.x_m + 0.0016, at.y_m, at.yaw_deg, 0.0001, 0.2)  # 1.6 mm off, its fit sure to 0.1 mm
    assert check_targets(tile, tile.target, [seen], cell, tol).done  # the fit's sigma alone: 1.8 mm, within
    floored = check_targets(tile, tile.target, [seen], cell, tol, SigmaFloor.of(PerceptionSettings()))
    assert not floored.done and [e.index for e in floored.off_sub_cell()] == [0]  # 1.6 + 2 x 0.32 mm: a correction
    # ground truth has no uncertainty and no floor: a body 1.9 mm off is within
    truth = ContinuousPose(at.x_m + 0.0019, at.y_m, at.yaw_deg)
    assert target_error(tile, 0, tile.target[0], truth, cell).within(tol)


def test_a_small_tiles_yaw_is_uncertain_by_at_least_the_floor_of_its_size():
    """The yaw floor grows as a body shrinks (the position floor at its far end): a 1 x 2 tile read
    2.5 deg off its target, its fit sure to 0.5 deg, is not DONE (MuJoCo had such a tile 9.1 deg off:
    20 objects, seed 6), nor read 1 deg off; read 0.3 deg off it is. A 60 mm bar's floor stays near
    the configured 0.5 deg."""
    from npmo.runtime.config import PerceptionSettings
    from npmo.runtime.target_check import SigmaFloor, Tolerance, check_targets

    floor = SigmaFloor.of(PerceptionSettings())
    assert floor.yaw_floor_deg(body_radius_m(((0, 0), (0, 1)), 0.0045)) == pytest.approx(3.45, abs=0.05)
    assert floor.yaw_floor_deg(0.03) == pytest.approx(0.76, abs=0.05)
    tile = Problem(shapes=[((0, 0), (0, 1))], initial=[(10, 10, 0)], target=[(10, 10, 0)])
    tol, cell = Tolerance(0.002, 3.0), 0.0045
    at = of_grid_pose(tile.shapes[0], (10, 10, 0), cell)

    def done(yaw_off: float) -> bool:
        seen = ContinuousPose(at.x_m, at.y_m, at.yaw_deg + yaw_off, 0.0001, 0.5)
        return check_targets(tile, tile.target, [seen], cell, tol, floor).done

    assert not done(2.5) and not done(1.0) and done(0.3)


def test_a_body_perceived_within_the_tolerance_but_not_by_perceptions_error_is_corrected(checker):
    cycle, world, _, _, _ = make_cycle(checker)
    world.sub_cell = {1: (0.0, 0.0015, 0.0)}  # 1.5 mm beside: 1.5 + 2 x 0.2 mm was within 2 mm
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED
    assert [c.name for c in result.cycles if c.primitive == "correct"] == ["object 1"]


def test_a_half_cell_error_is_corrected_with_one_short_push_then_done(checker):
    cycle, world, arm, _, _ = make_cycle(checker)
    world.sub_cell = {1: (0.0, 0.0021, 0.0), 2: (0.0, 0.0, 8.0)}  # 2.1 mm beside; turned 8 deg
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED and result.failure is None
    corrections = [c for c in result.cycles if c.primitive == "correct"]
    assert [c.name for c in corrections] == ["object 1", "object 2"]  # the furthest off first, one push each
    assert result.pushes == _grid_steps(PROBLEM) + 2 and result.mismatches == 0
    # object 1's push slides the pressed point by the error (2.1 mm along -y), pressing; it turns nothing
    path = [p for p in arm.paths if any(w.press_force is not None for w in p)][-2]
    pressed = [w for w in path if w.press_force is not None]
    slide = pressed[-1].T_base_tcp[:3, 3] - pressed[0].T_base_tcp[:3, 3]
    assert np.linalg.norm(slide) == pytest.approx(0.0021, abs=2e-5)


def test_the_episodes_limit_counts_the_planners_pushes_and_corrections_finish_them(checker):
    """The episode's limit (T_max: the paper's and the grid world's) counts the planner's steps: a
    session that used all of them on the grid still makes its corrective pushes (the low-level
    policy's, bounded per object by ``cycle.max_corrections``) and ends DONE; ``pushes`` counts
    both. One step fewer allowed, it ends at the limit, saying so."""
    cycle, world, arm, _, _ = make_cycle(checker)
    world.sub_cell = {1: (0.0, 0.0021, 0.0)}
    cycle.world.t_max = _grid_steps(PROBLEM)
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED, result.reason
    corrections = [c for c in result.cycles if c.primitive == "correct"]
    assert corrections and result.pushes == _grid_steps(PROBLEM) + len(corrections)
    assert cycle.counts.planner_pushes == _grid_steps(PROBLEM) and cycle.counts.corrections == len(corrections)
    short, _, _, _, _ = make_cycle(checker)
    short.world.t_max = _grid_steps(PROBLEM) - 1
    limited = short.run()
    assert limited.outcome is Outcome.FAULT and limited.failure is Failure.PUSH_LIMIT
    assert f"{_grid_steps(PROBLEM) - 1} planner's pushes without finishing" in limited.reason


def test_a_tolerance_not_below_half_a_cell_is_refused_for_the_grid():
    from npmo.runtime.config import ConfigError

    fine = Problem(shapes=[SHAPES[2]], initial=[(10, 10, 0)], target=[(20, 20, 0)], cell_size=0.003)
    with pytest.raises(ConfigError, match=r"perception.target_tolerance_mm: 2 mm is not below half a cell \(1.5 mm"):
        make_cycle(PathChecker(SafetyLimits()), problem=fine, workspace=Workspace(cell_size=0.003))
    make_cycle(PathChecker(SafetyLimits()), RuntimeConfig().replace(perception=PerceptionSettings(target_tolerance_mm=1.4)),
               problem=fine, workspace=Workspace(cell_size=0.003))


def test_only_objects_perception_cannot_tell_apart_take_the_planned_identities():
    """Identical shapes of different colours are told apart by perception: the tracker leaves its
    assignment alone; of one colour (interchangeable), it gives each the seen pose nearest its expected one."""
    from npmo.runtime.observer import identity_order, interchangeable_groups

    seen, expected = [(40, 40, 0), (10, 10, 0), (30, 20, 0)], [(10, 10, 0), (40, 40, 0), (30, 20, 0)]
    apart = FakeResult((FakeEstimate("a", seen[0]), FakeEstimate("b", seen[1]), FakeEstimate("c", seen[2])))
    assert interchangeable_groups(apart) == [] and identity_order([], seen, expected) == [0, 1, 2]
    alike = FakeResult((FakeEstimate("a", seen[0], interchangeable_with=("b",)),
                        FakeEstimate("b", seen[1], interchangeable_with=("a",)), FakeEstimate("c", seen[2])))
    groups = interchangeable_groups(alike)
    assert groups == [[0, 1]] and identity_order(groups, seen, expected) == [1, 0, 2]


def test_plans_made_while_the_arm_pushes_are_used_when_the_push_goes_as_predicted(checker):
    """With ``cycle.plan_ahead`` every decision after the first is planned while the push before it
    runs; pushes that go as predicted use it, and the session is the one planned without it."""
    cycle, world, arm, _, recorder = make_cycle(checker)
    result = cycle.run()
    ahead = result.counts
    assert result.outcome is Outcome.SOLVED and ahead is not None
    # the first decision has no push before it; the last push's plan ahead, from the solved layout,
    # is not needed (the look says DONE), nor discarded
    assert ahead.plans_ahead_used == result.pushes - 1 and ahead.plans_ahead_discarded == 0
    off = RuntimeConfig().replace(cycle=CycleSettings(plan_ahead=False))
    plain, plain_world, *_ = make_cycle(checker, off)
    unplanned = plain.run()
    assert [(c.object, c.primitive) for c in unplanned.cycles] == [(c.object, c.primitive) for c in result.cycles]
    assert unplanned.counts is not None and unplanned.counts.plans_ahead_used == 0
    assert recorder.summaries[-1]["plans_ahead"] == {"used": result.pushes - 1, "discarded": 0}


def test_a_plan_made_ahead_is_discarded_when_the_look_after_the_push_disagrees(checker):
    cycle, world, arm, _, _ = make_cycle(checker)
    world.disturb = {0: (2, 3, 0, 0)}  # the first push also nudges object 2 three cells: not as predicted
    result = cycle.run()
    assert result.outcome is Outcome.SOLVED and result.mismatches == 1 and result.counts is not None
    assert result.counts.plans_ahead_discarded == 1  # the one made during the first push
    assert result.counts.plans_ahead_used == result.pushes - 2
