"""``npmo calibrate handeye --config FILE``: the wrist camera's mount and the grid on the table.

Runs the hand-eye procedure in MuJoCo (``backend: mujoco``) or on the workcell (``backend:
workcell``), then writes the calibration file (never over an older one).

At the workcell, ``--workcell FILE`` names the ``backend: ur3`` runtime config that gives the robot
(host, TCP offset, timeouts), the camera and the safety limits, the same file ``npmo run`` takes.
The command connects (under the config's timeouts), reads where the arm is, plans the views, lists
them and moves only after the operator types ``yes`` at a terminal. Input that is not a terminal
(a pipe, a file, a service) never confirms: "no terminal: not moving". A calibration sweeps the
arm through a dozen tilted poses above the table, so the word must come from a person watching
it (the tests run the command under a pseudo-terminal). After the views the arm returns to its
start pose (also when a view fails), then the file is written and checked against the workcell
config's mount and grid tolerances (the check ``npmo run`` makes).
"""

from __future__ import annotations

import argparse
import os
import sys

from ._common import UsageError, add_set_option, load_handeye_config, progress_bar, refuse_existing


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="calibrate the wrist camera (hand-eye) and locate the grid on the table",
                       description="Calibration procedures that write the calibration file the runtime trusts.")
    what = p.add_subparsers(dest="what", metavar="WHAT")
    what.required = True
    h = what.add_parser("handeye", help="hand-eye calibration with a ChArUco board (simulation or workcell)",
                        description="Plan views above the ChArUco board, capture and detect it, solve the camera's mount on the "
                                    "flange and the board's (and grid's) place on the table, and write a calibration file.")
    h.add_argument("--config", required=True, metavar="FILE", help="calibration configuration (YAML, e.g. configs/calibration-sim.yaml)")
    add_set_option(h)
    h.add_argument("-o", "--output", metavar="FILE.yaml",
                   help="calibration file to write (default <output_dir>/handeye-<UTC time>.yaml); never overwritten")
    h.add_argument("--images", metavar="DIR", help="also save each view's image as PNG in DIR (a new folder)")
    h.add_argument("--workcell", metavar="FILE", help="backend workcell: the workcell's runtime config (backend: ur3, "
                                                      "e.g. configs/ur3_sr300.yaml): robot, camera and safety limits")
    h.add_argument("--color-recording", metavar="NAME.frames",
                   help="backend workcell with camera.driver: recorded: the colour frames to replay, in view order "
                        "(the depth comes from camera.recording)")
    h.set_defaults(func=run_handeye_command)


def confirm_on_terminal(planned) -> bool:
    """The operator's go-ahead before the real arm moves: the plan is listed, ``yes`` is required,
    typed at a terminal (input that is not a terminal never confirms; end of input or Ctrl-C refuse)."""
    print(f"The arm will move through {len(planned)} views above the board and back:", file=sys.stderr)
    for v in planned:
        p = v.T_base_pad[:3, 3]
        print(f"  view {v.index:2d}: pad at ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) m, camera tilt {v.tilt_deg:4.1f} deg",
              file=sys.stderr)
    if not sys.stdin.isatty():
        print("no terminal to confirm on: not moving", file=sys.stderr)
        return False
    try:
        answer = input("Workspace clear, speed limits set, hand on the stop? Type yes to move: ")
    except (EOFError, KeyboardInterrupt):
        print("", file=sys.stderr)
        return False
    return answer.strip().lower() == "yes"


def _workcell(config, args):
    """The connected calibration workcell for ``--workcell`` (one-line errors), or a UsageError."""
    from npmo.drivers.errors import DriverError
    from npmo.runtime.config import ConfigError
    from npmo.runtime.workcell_calibration import open_calibration_workcell

    from .run import load_workcell_config

    if not args.workcell:
        raise UsageError(f"{config.path}: backend: workcell needs --workcell FILE: the workcell's runtime config "
                         "(backend: ur3, e.g. configs/ur3_sr300.yaml) with its robot, camera and safety limits")
    wc = load_workcell_config(args.workcell)
    try:
        cell = open_calibration_workcell(wc, args.color_recording)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    print(f"npmo calibrate handeye: workcell {wc.source}; connecting to {wc.robot.host} and the {wc.camera.driver} camera",
          file=sys.stderr, flush=True)
    try:
        cell.connect()
    except DriverError as exc:
        raise UsageError(f"could not connect: {exc}") from None
    return wc, cell


def _check_for_runtime(wc, output: str) -> str:
    """Whether ``npmo run`` with ``wc`` will accept the calibration just written (a line to print)."""
    from npmo.calibration.errors import CalibrationError
    from npmo.runtime.config import ConfigError
    from npmo.runtime.workcell_config import load_workcell_calibration

    try:
        load_workcell_calibration(wc.replace(calibration_file=os.path.abspath(output)))
    except (ConfigError, CalibrationError) as exc:
        return f"WARNING: npmo run with {wc.source} will refuse this calibration: {exc}"
    return f"npmo run with {wc.source} accepts it (set its calibration_file to {os.path.abspath(output)})"


def _save_images(outcome, folder: str) -> None:
    import cv2

    os.makedirs(folder)
    for c in outcome.captured:
        cv2.imwrite(os.path.join(folder, f"view_{c.plan.index:02d}.png"), c.image[:, :, ::-1])


def format_outcome(outcome) -> str:
    s = outcome.solution
    ws = outcome.workspace
    t = s.T_tool0_camera[:3, 3] * 1000
    lines = [
        f"views used {s.views} of {len(outcome.planned)} planned; method {s.method} (refined); "
        f"simulated/real motion {outcome.motion_seconds:.1f} s, {outcome.wall_seconds:.1f} s wall",
        f"T_tool0_camera translation ({t[0]:.2f}, {t[1]:.2f}, {t[2]:.2f}) mm, uncertainty {s.translation_std_mm:.3f} mm / "
        f"{s.rotation_std_deg:.4f} deg",
        f"reprojection error median {s.reprojection_px_median:.3f} px, RMS {s.reprojection_px_rms:.3f}, max {s.reprojection_px_max:.3f}",
        "per view (RMS px): " + ", ".join(f"{v.index}: {v.rms_px:.3f}" for v in s.per_view),
    ]
    g = ws.workspace.T_base_grid[:3, 3]
    lines.append(f"grid origin ({g[0]:.4f}, {g[1]:.4f}, {g[2]:.4f}) m, yaw {__import__('math').degrees(ws.workspace.yaw_of_grid()):.3f} deg"
                 + ("" if outcome.table is None else f"; board {ws.board_above_table_mm:+.2f} mm over the depth plane"))
    dropped = [c for c in outcome.captured if c.dropped]
    for c in dropped:
        lines.append(f"dropped view {c.plan.index}: {c.dropped}")
    for i, r in s.dropped_views:
        lines.append(f"dropped view {i}: {r}")
    return "\n".join(lines)


def run_handeye_command(args: argparse.Namespace) -> int:
    from npmo.calibration.calibration_file import default_output_path, load_calibration, write_calibration
    from npmo.calibration.errors import CalibrationError
    from npmo.calibration.procedure import outcome_to_calibration

    config = load_handeye_config(args.config, args.set)
    if config.backend == "mujoco" and (args.workcell or args.color_recording):
        raise UsageError(f"{config.path}: backend: mujoco calibrates in simulation; --workcell and --color-recording "
                         "are for backend: workcell")
    output = args.output or default_output_path(config.output_dir)
    refuse_existing(output, "calibration file", make_folders=True)  # write_calibration makes the folder
    refuse_existing(args.images, "image folder")
    try:
        if config.backend == "mujoco":
            from npmo.sim_backend.sim_calibration import run_sim_calibration

            print(f"npmo calibrate handeye: simulated workcell, {config.views.count} views ...", file=sys.stderr, flush=True)
            with progress_bar(config.views.count, "hand-eye views") as bar:
                def progress(done, total, what):
                    if what != "moving":
                        bar.update(1)
                        bar.set_postfix_str(what)

                run = run_sim_calibration(config, progress=progress)
            outcome = run.outcome
            kind = "simulation"
        else:
            from npmo.calibration.procedure import run_handeye

            if args.color_recording and not args.workcell:
                raise UsageError("--color-recording needs --workcell FILE")
            wc, cell = _workcell(config, args)
            try:
                outcome = run_handeye(config, cell.rig(), confirm=confirm_on_terminal)
            finally:
                cell.close()
            run, kind = None, "workcell"
        if args.images:
            _save_images(outcome, args.images)
        images = outcome.source if not args.images else f"{os.path.abspath(args.images)} ({outcome.source})"
        cal = outcome_to_calibration(outcome, config, kind, images)
        if run is not None:  # simulation: the truth to compare with
            cal.source["simulation"] = {"true_mount_error_mm": run.translation_error_mm, "true_mount_error_deg": run.rotation_error_deg}
        write_calibration(output, cal)
        load_calibration(output)  # what the runtime will read: check it now
    except CalibrationError as exc:
        raise UsageError(str(exc)) from None
    print(format_outcome(outcome))
    if run is not None:
        print(f"against the simulated truth: mount {run.translation_error_mm:.3f} mm, {run.rotation_error_deg:.4f} deg "
              f"(nominal was {run.nominal_mount_error_mm:.2f} mm, {run.nominal_mount_error_deg:.2f} deg off); grid origin "
              f"{run.workspace_origin_error_mm:.3f} mm, yaw {run.workspace_yaw_error_deg:.4f} deg, height {run.workspace_height_error_mm:+.3f} mm")
    print(f"calibration file: {output}")
    if kind == "workcell":
        print(_check_for_runtime(wc, output))
    return 0
