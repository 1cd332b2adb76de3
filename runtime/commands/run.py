"""``npmo run``: the operator's launch at a real UR3 workcell.

In this order, and nothing moves before the last step's confirmation:
1. validate the config (``backend: ur3``) and its calibration (cross-checked against the mount
   and the grid the config names), and the target scenario;
2. connect to the controller and the camera (every call under a watchdog) and print what was
   found: controller, safety status, where the pad is, the camera and a frame's statistics;
3. print what will happen: the objects and their targets, the planner, the limits, the first
   path (home), checked against the workspace box, the speed limits and reachability;
4. ask the operator to type ``move``; anything else ends the session without motion.
Then the cycle runs as in the dry run, recorded to rerun; ``p`` pauses, ``r`` resumes, ``a``
aborts (the arm stops at once). Any fault stops the arm first, then it is recorded, then the
operator is asked: after a protective stop ``unlock`` unlocks it (the script is started again
and the session goes on from home), after another fault ``retry`` reconnects and goes on;
anything else ends the session. Exit codes: 0 solved, 1 ended on a fault, 130 aborted.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import sys
from collections.abc import Sequence

from npmo.logs import session_logging
from npmo.policies.warm_up import compile_kernels, notify_stderr

from ._common import UsageError, add_set_option, check_live_viewer, load_runtime_config, refuse_existing, write_json

CONFIRM_WORD = "move"
MAX_RESUMES = 5  # unlocks and retries per session


def register(sub) -> None:
    p = sub.add_parser("run", help="run the cycle at the real UR3 workcell (asks before the arm moves)",
                       description="Validate the workcell config and calibration, connect to the UR3 and the depth "
                                   "camera, show what was found and what will happen, ask the operator to type "
                                   f"'{CONFIRM_WORD}', then run the perceive-plan-push cycle until the target is reached.")
    add_workcell_options(p)
    p.add_argument("--target", metavar="FILE", required=True,
                   help="target scenario (.yaml, e.g. from npmo capture-target --config)")
    p.add_argument("--index", type=int, default=0, help="instance within the target file (default 0)")
    p.add_argument("--record", metavar="FILE.rrd", help="record the session here (default: "
                                                      "recordings/run-<UTC time>.rrd beside the config; never overwritten)")
    p.add_argument("--no-record", action="store_true", help="do not record the session")
    p.add_argument("--viewer", action="store_true",
                   help="watch the session live in rerun's native viewer while its recording is written (needs a display)")
    p.add_argument("--json", metavar="OUT", help="also write the session summary as JSON")
    p.set_defaults(func=run)


def add_workcell_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, metavar="FILE", help="the workcell config (e.g. configs/ur3_sr300.yaml)")
    add_set_option(p)


def load_workcell_config(path: str, settings: Sequence[str] = ()):
    config = load_runtime_config(path, settings)
    if config.backend != "ur3":
        raise UsageError(f"{path}: backend: {config.backend!r} is not a real workcell (want ur3; the dry run is npmo sim)")
    return config


def open_checked_workcell(config, client_log_path: str | None = None):
    """The workcell's backends with the calibration validated (one-line errors), not connected."""
    from npmo.calibration.errors import CalibrationError
    from npmo.runtime.config import ConfigError
    from npmo.runtime.workcell_session import open_workcell

    try:
        return open_workcell(config, client_log_path)
    except (ConfigError, CalibrationError) as exc:
        raise UsageError(str(exc)) from None


def connect_or_explain(cell) -> None:
    from npmo.drivers.errors import DriverError

    try:
        cell.connect()
    except DriverError as exc:
        raise UsageError(f"could not connect: {exc}") from None


def _load_target(args, config):
    from npmo.policies.instance_files import InstanceFileError, read_instances

    path = args.target
    try:
        problems = read_instances(path)
    except InstanceFileError as exc:
        raise UsageError(str(exc)) from None
    if not 0 <= args.index < len(problems):
        raise UsageError(f"{path}: no instance {args.index} (the file holds {len(problems)})")
    problem = problems[args.index]
    ws = config.workspace
    if problem.grid_size != ws.grid_size or abs(problem.cell_size - ws.cell_size_m) > 1e-9:
        raise UsageError(f"{path}: the scenario's grid ({problem.grid_size} cells of {problem.cell_size} m) is not the "
                         f"workcell's ({ws.grid_size} cells of {ws.cell_size_m} m; {config.source}: workspace)")
    return problem, path


def _record_path(args, config) -> str | None:
    if args.no_record:
        return None
    if args.record:
        if not args.record.endswith(".rrd"):
            raise UsageError(f"{args.record}: a recording must be a .rrd file")
        return args.record
    folder = os.path.join(os.path.dirname(os.path.abspath(config.source)), "..", "recordings")
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    return os.path.normpath(os.path.join(folder, f"run-{stamp}.rrd"))


def plan_lines(problem, target_path, config, record, first_path) -> list[str]:
    s, m = config.safety, config.motion
    home = first_path[-1].T_base_tcp[:3, 3]
    return [
        f"target {target_path}: {problem.num_objects} objects ({', '.join(problem.names)}), {len(problem.walls)} wall cells",
        f"planner {config.planner.name}, {config.planner.budget_seconds or 'default'} s per decision; at most "
        f"{config.cycle.max_cycles} cycles",
        f"limits: pad inside {list(s.workspace_min)}..{list(s.workspace_max)} m, speed <= {s.max_tcp_speed} m/s "
        f"(travel {m.travel_speed}, slide {m.slide_speed}), acceleration <= {s.max_tcp_acceleration} m/s^2, "
        f"contact force <= {s.max_contact_force} N",
        f"first motion: {len(first_path)} waypoints to home ({home[0]:+.3f}, {home[1]:+.3f}, {home[2]:+.3f}) m at "
        f"{max(w.speed for w in first_path)} m/s, checked against the box, the speed limits and reachability",
        f"recording: {record or 'off'}",
        "keys while running: p pause, r resume, a abort (the arm stops at once)",
    ]


def default_client_log() -> str:
    """Where ur_rtde's console chatter goes when there is no recording to put it beside."""
    import tempfile

    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    return os.path.join(tempfile.gettempdir(), f"npmo-ur_rtde-{stamp}-{os.getpid()}.log")


def run(args: argparse.Namespace) -> int:
    from npmo.drivers.errors import DriverError, PathRejected
    from npmo.runtime.operator_console import confirm

    config = load_workcell_config(args.config, args.set)
    problem, target_path = _load_target(args, config)
    record = _record_path(args, config)
    refuse_existing(record, "recording", make_folders=True)
    refuse_existing(args.json)
    if args.viewer:
        check_live_viewer(record)
    if record is not None:
        os.makedirs(os.path.dirname(os.path.abspath(record)), exist_ok=True)
    compile_kernels(notify_stderr)  # before the hardware is opened: said when slow (a first run)
    cell = open_checked_workcell(config, default_client_log() if record is None else record + ".ur_rtde.log")
    print(f"npmo run: config {config.source}; connecting to {config.robot.host} and the {config.camera.driver} camera",
          flush=True)
    connect_or_explain(cell)
    try:
        try:
            for line in cell.report():
                print(f"  {line}", flush=True)
            problems = cell.not_ready()
            if problems:
                print(f"npmo run: not starting: {'; '.join(problems)}", flush=True)
                return 1
            first = cell.first_motion(config.scene.object_height_m)
        except PathRejected as exc:
            print(f"npmo run: not starting: the first motion is refused: {exc}", flush=True)
            return 1
        except DriverError as exc:
            print(f"npmo run: not starting: the hardware failed: {exc}", flush=True)
            return 1
        lines = plan_lines(problem, target_path, config, record, first)
        if not confirm(lines, CONFIRM_WORD, sys.stdin, sys.stdout):
            print("npmo run: not confirmed; nothing moved", flush=True)
            return 1
        return _run_confirmed(args, config, cell, problem, target_path, record)
    finally:
        cell.close()


def _run_confirmed(args, config, cell, problem, target_path, record) -> int:
    from npmo.runtime.cycle import Outcome, RearrangementCycle
    from npmo.runtime.operator_console import KeyboardControl
    from npmo.runtime.recording import SessionRecorder
    from npmo.runtime.workcell_session import cycle_parts

    recorder = None
    if record is not None:  # its folder was made before connecting
        info = {"backend": "ur3", "host": config.robot.host, "camera": config.camera.driver, "target": target_path,
                "objects": problem.num_objects, "planner": config.planner.name, "config": config.source,
                "calibration": cell.calibration.path, "settings": config.to_dict()}
        ws = cell.workspace
        recorder = SessionRecorder(record, session_info=info, T_base_grid=ws.T_base_grid, cell_size=ws.cell_size,
                                   grid_size=ws.grid_size, objects=problem.named_colors(),
                                   object_height_m=config.scene.object_height_m, live_viewer=args.viewer)
    sessions = []
    try:
        with session_logging(record, recorder):  # FILE.rrd.log beside the recording, and the records in it
            for attempt in range(MAX_RESUMES + 1):
                cycle = RearrangementCycle(cycle_parts(problem, cell, recorder, seed=attempt), config,
                                           status=lambda line: print(line, flush=True), recover_arm_faults=False)
                with KeyboardControl(on_pause=cycle.request_pause, on_resume=cycle.resume,
                                     on_abort=cycle.request_abort, input_stream=sys.stdin, output_stream=sys.stdout):
                    result = cycle.run()
                sessions.append(result)
                print(f"npmo run: {result.outcome.value}: {result.reason}", flush=True)
                if result.outcome is not Outcome.FAULT or attempt == MAX_RESUMES \
                        or not _resume_after_fault(cell, result.reason):
                    break
    finally:
        if recorder is not None:
            recorder.close()
    last = sessions[-1]
    pushes = sum(s.pushes for s in sessions)
    print(f"npmo run: {pushes} pushes over {len(sessions)} session(s); recording {record or 'off'}", flush=True)
    if args.json:
        write_json(args.json, {"sessions": [s.to_json() for s in sessions], "recording": record}, indent=1)
    return {Outcome.SOLVED: 0, Outcome.INTERRUPTED: 130}.get(last.outcome, 1)


def _controller_status(cell) -> tuple[str, str]:
    """(safety status, robot mode) from the dashboard: it answers when the RTDE links are gone."""
    from npmo.drivers.errors import DriverError

    try:
        return cell.arm.safety_status(), cell.arm.robot_mode()
    except DriverError as exc:
        return f"unknown ({exc})", "unknown"


def _resume_after_fault(cell, reason: str) -> bool:
    """The arm is already stopped. Ask the operator; unlock or reconnect only when told to."""
    from npmo.drivers.errors import DriverError
    from npmo.runtime.operator_console import ask

    safety, mode = _controller_status(cell)
    print(f"npmo run: the controller reports safety {safety}, robot mode {mode}", flush=True)
    upper = safety.upper()
    if "EMERGENCY" in upper or "FAULT" in upper or "VIOLATION" in upper:
        print("npmo run: an emergency stop or a safety fault: release it at the pendant, power the arm on and "
              "start npmo run again; nothing is resumed from here", flush=True)
        return False
    if "PROTECTIVE" in upper or "SAFEGUARD" in upper:
        for _ in range(3):
            answer = ask(f"protective stop ({reason}). Inspect the workcell and clear the cause. Type 'unlock' to "
                         "unlock it and go on from home, or 'abort' to end", ("unlock", "abort"), sys.stdin, sys.stdout)
            if answer != "unlock":
                return False
            try:
                print(f"npmo run: {cell.arm.unlock_protective_stop()}; the control script runs again", flush=True)
                return True
            except DriverError as exc:  # e.g. within the controller's 5 s after the stop: ask again
                print(f"npmo run: could not unlock: {exc}", flush=True)
        return False
    answer = ask(f"the session ended on a fault: {reason}. Type 'retry' to reconnect and go on from home, or "
                 "'abort' to end", ("retry", "abort"), sys.stdin, sys.stdout)
    if answer != "retry":
        return False
    try:
        cell.arm.close()
        cell.arm.connect()
    except DriverError as exc:
        print(f"npmo run: could not reconnect: {exc}", flush=True)
        return False
    return True
