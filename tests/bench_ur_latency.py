"""Command latencies of the ur-rtde arm backend against the loopback UR controller emulator, and how
long each injected fault takes to end a move. Run with ``./scripts/bench-ur`` (``--help``).

Every figure is wall-clock time in this process: the backend's calls cross a pipe to the child
process hosting the ur_rtde client, which talks RTDE/dashboard over loopback to the emulator's
process. The direct in-process ur_rtde read is measured in the same run, so the price of the
watchdog process is a ratio measured on one machine at one time. Not a pass/fail test: the
machines are shared and noisy.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from npmo.drivers.limits import SafetyLimits  # noqa: E402
from npmo.drivers.types import Waypoint  # noqa: E402
from npmo.drivers.ur_rtde_arm import URArm, URSettings  # noqa: E402
from test_ur_rtde_arm import START, make_settings  # noqa: E402  (the backend tests' arm and pose)
from ur_emulator import EmulatedController  # noqa: E402


def _settings(host: str, **kw) -> URSettings:
    return make_settings(host, **{"stale_state_s": 0.15, **kw})


def _path(arm: URArm, dx: float, speed: float = 0.1) -> list[Waypoint]:
    t = arm.state().T_base_tcp.copy()
    t[0, 3] += dx
    return [Waypoint(t, speed=speed, acceleration=0.5)]


def _stats(samples_s: list[float]) -> dict:
    ms = np.asarray(samples_s) * 1e3
    return {"n": int(ms.size), "median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
            "max_ms": float(ms.max())}


def _timed(fn, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def bench_commands(n: int, progress) -> dict:
    rows: dict[str, dict] = {}
    with EmulatedController(initial_pose=START, unlock_delay_s=0.0) as emu:
        connects = []
        for _ in range(3):
            arm = URArm(_settings(emu.host), SafetyLimits())
            t0 = time.perf_counter()
            arm.connect()
            connects.append(time.perf_counter() - t0)
            arm.close()
        rows["connect (dashboard + receive + control, script upload)"] = _stats(connects)
        progress("connect")
        import rtde_receive

        direct = rtde_receive.RTDEReceiveInterface(emu.host, -1.0, ["timestamp", "actual_TCP_pose"])
        rows["direct in-process ur_rtde getActualTCPPose (no watchdog)"] = _stats(_timed(direct.getActualTCPPose, n))
        direct.disconnect()
        with URArm(_settings(emu.host), SafetyLimits()) as arm:
            rows["state() (10 getters in one call, freshness checked)"] = _stats(_timed(arm.state, n))
            rows["isProgramRunning"] = _stats(_timed(arm.program_running, max(20, n // 5)))
            ctl = arm._control
            rows["getAsyncOperationProgress"] = _stats(_timed(
                lambda: ctl.call("getAsyncOperationProgress", timeout_s=1.0), max(20, n // 5)))
            rows["dashboard robotmode"] = _stats(_timed(arm._dashboard.robot_mode, max(20, n // 5)))
            progress("reads")
            starts, overheads, stops = [], [], []
            for k in range(6):
                rowsL = arm._encode(_path(arm, 0.02 if k % 2 == 0 else -0.02))
                t0 = time.perf_counter()
                assert ctl.call("moveL", rowsL, True, timeout_s=5.0)
                starts.append(time.perf_counter() - t0)
                emu.wait_for(lambda s: not s["moving"], timeout_s=5.0, interval_s=0.005)
            rows["moveL(path, async) accepted (script re-upload included)"] = _stats(starts)
            for k in range(6):
                path = _path(arm, 0.03 if k % 2 == 0 else -0.03)
                from npmo.drivers.ur_rtde_arm import planned_duration

                plan = planned_duration(arm.state().T_base_tcp[:3, 3], path)
                result = arm.move_path(path)
                assert result.reached, result.reason
                overheads.append(result.duration_s - plan)
            rows["move_path: duration beyond the planned profile (3 cm)"] = _stats(overheads)
            progress("moves")
            for k in range(5):
                rowsL = arm._encode(_path(arm, 0.05 if k % 2 == 0 else -0.05))
                ctl.call("moveL", rowsL, True, timeout_s=5.0)
                emu.wait_for(lambda s: s["moving"], timeout_s=5.0, interval_s=0.002)
                time.sleep(0.15)
                t0 = time.perf_counter()
                ctl.call("stopL", 1.0, timeout_s=2.0)
                emu.wait_for(lambda s: not s["moving"], timeout_s=5.0, interval_s=0.002)
                stops.append(time.perf_counter() - t0)
            rows["stopL at 0.1 m/s until the emulated TCP is at rest (1 m/s^2)"] = _stats(stops)
            t0 = time.perf_counter()
            arm.reconnect()
            rows["reconnect (new receive + control processes)"] = _stats([time.perf_counter() - t0])
            progress("stops")
    return rows


def bench_faults(progress) -> list[dict]:
    """Each fault injected mid-path; how the move ended and how long after the fault it returned."""
    out = []

    def one(name: str, inject, settings_kw=None):
        with EmulatedController(initial_pose=START, unlock_delay_s=0.0) as emu:
            with URArm(_settings(emu.host, **(settings_kw or {})), SafetyLimits()) as arm:
                path = _path(arm, 0.08, speed=0.05)
                t_start = emu.state()["t"]  # the emulator's clock, as its event log
                inject(emu)
                result = arm.move_path(path)
                t_end = emu.state()["t"]
                faults = [e["t"] for e in emu.events(kind="fault") if e["t"] >= t_start and e.get("fault") != "cleared"]
                t_fault = max(t_start, faults[0]) if faults else t_start
                st = emu.wait_for(lambda s: not s["moving"], timeout_s=5.0)
                out.append({"fault": name, "outcome": result.outcome.value, "reason": result.reason,
                            "returned_after_fault_s": round(t_end - t_fault, 3),
                            "arm_at_rest": not st["moving"], "program_running": st["program_running"]})
        progress(name)

    one("protective stop at 40 % of the path", lambda emu: emu.inject_protective_stop(at_fraction=0.4))
    one("RTDE connection dropped at 0.3 s", lambda emu: emu.inject_drop(services=("rtde",), after_s=0.3))
    one("RTDE stream stalled at 0.3 s", lambda emu: emu.inject_stall(after_s=0.3))
    one("contact force 80 N (limit 60 N) at 0.3 s", lambda emu: emu.inject_contact_force(80.0, after_s=0.3))
    one("control script stops answering", lambda emu: emu.inject_script_fault("no_answer"),
        {"command_timeout_s": 0.5, "path_start_timeout_s": 1.0})
    def connect_to_silence(name: str, **emulator_kw) -> None:
        with EmulatedController(initial_pose=START, **emulator_kw) as emu:
            if not emulator_kw:
                emu.inject_silent(services=("rtde",))
            arm = URArm(_settings(emu.host, connect_timeout_s=1.0), SafetyLimits())
            t0 = time.perf_counter()
            try:
                arm.connect()
                outcome, reason = "connected", ""
            except Exception as exc:  # noqa: BLE001
                outcome, reason = type(exc).__name__, str(exc)
            out.append({"fault": name, "outcome": outcome, "reason": reason,
                        "returned_after_fault_s": round(time.perf_counter() - t0, 3), "arm_at_rest": True,
                        "program_running": False})
        progress(name)

    connect_to_silence("silent controller at connect (timeout 1 s)", silent=True)
    connect_to_silence("silent RTDE port at connect, dashboard answering (timeout 1 s)")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--reads", type=int, default=500, help="samples per read latency (default 500)")
    p.add_argument("--json", metavar="OUT", help="write the results as JSON (never overwritten)")
    p.add_argument("--plot", metavar="OUT.png", help="bar chart of the medians and p95s (never overwritten)")
    args = p.parse_args(argv)
    for path in (args.json, args.plot):
        if path and os.path.exists(path):
            print(f"bench-ur: error: {path} exists; not overwritten", file=sys.stderr)
            return 2
    load = os.getloadavg()[0]

    def progress(step: str) -> None:
        print(f"  ... {step} done", file=sys.stderr, flush=True)

    rows = bench_commands(args.reads, progress)
    faults = bench_faults(progress)
    print(f"UR backend latencies against the emulator (loopback), {platform.node()}, load {load:.2f}")
    print(f"| {'call':66s} | n | median ms | p95 ms | max ms |")
    print(f"|{'-' * 68}|---|---|---|---|")
    for name, r in rows.items():
        print(f"| {name:66s} | {r['n']} | {r['median_ms']:.3f} | {r['p95_ms']:.3f} | {r['max_ms']:.3f} |")
    print("\n| fault injected mid-path | outcome | returned after (s) | arm at rest | script running | reason |")
    print("|---|---|---|---|---|---|")
    for f in faults:
        print(f"| {f['fault']} | {f['outcome']} | {f['returned_after_fault_s']} | {f['arm_at_rest']} | "
              f"{f['program_running']} | {f['reason'][:110]} |")
    if args.json:
        with open(args.json, "x") as fh:
            json.dump({"load": load, "calls": rows, "faults": faults}, fh, indent=1)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        names = list(rows)
        med = [rows[k]["median_ms"] for k in names]
        p95 = [rows[k]["p95_ms"] for k in names]
        fig, ax = plt.subplots(figsize=(10, 0.45 * len(names) + 1.5))
        y = np.arange(len(names))
        ax.barh(y, p95, color="#cfd8e3", label="p95")
        ax.barh(y, med, color="#35618f", label="median")
        ax.set_yticks(y, names, fontsize=8)
        ax.set_xscale("log")
        ax.set_xlabel("ms (log)")
        ax.set_title(f"ur-rtde backend vs the loopback emulator (load {load:.2f})")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
    return 0


if __name__ == "__main__":
    sys.exit(main())
