"""``npmo check-hardware``: connect to the workcell's controller and camera, report, never move.

Validates the config and the calibration, connects to the UR3 (dashboard, RTDE receive, RTDE
control: the control script is uploaded, which starts a program but moves nothing) and the depth
camera, prints what was found, times a few state reads, and says whether the first motion a run
would make (home) passes the path checks. Exit 0 when everything answered and the arm is ready to
move, 1 when it is not (safety stop, script not running, pad outside the box, first motion
refused, the hardware stopped answering during the report), 2 on a config, calibration or
connection error.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ._common import refuse_existing, write_json
from .run import add_workcell_options, connect_or_explain, default_client_log, load_workcell_config, open_checked_workcell


def register(sub) -> None:
    p = sub.add_parser("check-hardware", help="connect to the workcell's UR3 and camera and report, without moving",
                       description="Connect to the controller and the depth camera named in a workcell config, "
                                   "report what was found and whether a run could start; the arm never moves.")
    add_workcell_options(p)
    p.add_argument("--reads", type=int, default=50, help="state reads to time (default 50)")
    p.add_argument("--json", metavar="OUT", help="also write the report as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from npmo.drivers.errors import DriverError, PathRejected

    refuse_existing(args.json)
    config = load_workcell_config(args.config, args.set)
    log = default_client_log()
    cell = open_checked_workcell(config, log)
    print(f"npmo check-hardware: config {config.source}; connecting to {config.robot.host} "
          f"and the {config.camera.driver} camera (no motion)", flush=True)
    connect_or_explain(cell)
    problems: list[str] = []
    report: dict = {"config": config.source, "host": config.robot.host}
    try:
        lines = cell.report()
        for line in lines:
            print(f"  {line}")
        report["found"] = lines
        latencies = []
        for _ in range(max(1, args.reads)):
            t0 = time.perf_counter()
            cell.arm.state()
            latencies.append(time.perf_counter() - t0)
        ms = np.array(latencies) * 1e3
        print(f"  state read: median {np.median(ms):.2f} ms, p95 {np.percentile(ms, 95):.2f} ms over {len(ms)} reads")
        report["state_read_ms"] = {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95))}
        problems += cell.not_ready()
        try:
            cell.first_motion(config.scene.object_height_m)
        except PathRejected as exc:
            problems.append(f"the first motion (home) is refused: {exc}")
    except DriverError as exc:
        problems.append(f"the hardware stopped answering: {exc}")
    finally:
        cell.close()
    report["problems"] = problems
    for p in problems:
        print(f"  NOT READY: {p}")
    print(f"npmo check-hardware: {'ready: npmo run would ask to move' if not problems else 'not ready'} "
          f"(ur_rtde's own messages: {log})")
    if args.json:
        write_json(args.json, report, indent=1)
    return 0 if not problems else 1
