"""The emulated controller's state: registers, TCP motion, program, safety, the event log.

``Controller`` is shared by the RTDE, dashboard and script servers (each in its own threads);
every access goes through ``Controller.lock``. ``tick()`` is called at the control rate by the
process' stepping thread: it fires due faults, advances the TCP motion and runs one iteration of
the emulated control script (``ScriptProgram``), which follows the register protocol of
ur_rtde 1.6.5's ``rtde_control.script``:

* the command id arrives in ``input_int_register_0`` (+ the script's int register offset), its
  arguments in ``input_double_register_0..`` and ``input_int_register_1..``;
* ``output_int_register_0`` is 1 ("ready for a command") while the command register is 0, and 2
  ("done with command") once a command has been processed; the client then clears the command
  register (0) and the script answers 1 again;
* ``output_int_register_2`` carries the async progress word: bit 15 = an async operation is
  running, bits 0-14 its progress (the index of the path waypoint being executed), bits 16-22 a
  write counter, bits 24-30 the operation id (incremented each time an operation starts);
* ``output_int_register_1`` / ``output_double_register_0..5`` carry query results (is_steady,
  get_tcp_offset, ...).

Only a subset of the commands moves anything (movel, movej, move_path, stopl, stopj, set_tcp,
stop_script); the others are logged and acknowledged without effect.
"""

from __future__ import annotations

import json
import math
import re
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from .kinematics import HOME_SEED, JointTracker, as_pose, matrix_to_pose, pose_to_matrix
from .motion import LinearSegment, Motion

# ---- UR enumerations
ROBOT_MODE_POWER_OFF = 3
ROBOT_MODE_IDLE = 5
ROBOT_MODE_RUNNING = 7
SCRIPT_START_DELAY_S = 0.03  # s from an upload to the program running (a real controller compiles it first)
ROBOT_MODE_NAMES = {-1: "NO_CONTROLLER", 0: "DISCONNECTED", 1: "CONFIRM_SAFETY", 2: "BOOTING", 3: "POWER_OFF",
                    4: "POWER_ON", 5: "IDLE", 6: "BACKDRIVE", 7: "RUNNING", 8: "UPDATING_FIRMWARE"}
SAFETY_MODE_NORMAL = 1
SAFETY_MODE_PROTECTIVE_STOP = 3
SAFETY_MODE_NAMES = {1: "NORMAL", 2: "REDUCED", 3: "PROTECTIVE_STOP", 4: "RECOVERY", 5: "SAFEGUARD_STOP",
                     6: "SYSTEM_EMERGENCY_STOP", 7: "ROBOT_EMERGENCY_STOP", 8: "VIOLATION", 9: "FAULT"}
# safety_status_bits
SAFETY_BIT_NORMAL = 1 << 0
SAFETY_BIT_PROTECTIVE_STOPPED = 1 << 2
SAFETY_BIT_STOPPED_DUE_TO_SAFETY = 1 << 10
# robot_status_bits
ROBOT_STATUS_POWER_ON = 1 << 0
ROBOT_STATUS_PROGRAM_RUNNING = 1 << 1
# runtime_state
RUNTIME_STOPPED = 1
RUNTIME_PLAYING = 2
RUNTIME_PAUSED = 4
RUNTIME_NAMES = {0: "STOPPING", 1: "STOPPED", 2: "PLAYING", 3: "PAUSING", 4: "PAUSED", 5: "RESUMING"}

# the control script's handshake values in output_int_register_0
READY_FOR_CMD = 1
DONE_WITH_CMD = 2

# command ids of ur_rtde 1.6.5's rtde_control.script (process_cmd)
COMMAND_NAMES = {
    1: "movej", 2: "movej_ik", 3: "movel", 4: "movel_fk", 6: "force_mode", 7: "force_mode_stop",
    8: "zero_ftsensor", 9: "speedj", 10: "speedl", 11: "servoj", 12: "servoc", 15: "speed_stop",
    16: "servo_stop", 17: "set_payload", 18: "teach_mode", 19: "end_teach_mode",
    20: "force_mode_set_damping", 21: "force_mode_set_gain_scaling", 24: "servol", 25: "tool_contact",
    26: "get_steptime", 27: "get_actual_joint_positions_history", 28: "get_target_waypoint",
    29: "set_tcp", 30: "get_inverse_kin_args", 31: "protective_stop", 33: "stopl", 34: "stopj",
    35: "set_watchdog", 36: "is_pose_within_safety_limits", 37: "is_joints_within_safety_limits",
    38: "get_joint_torques", 39: "pose_trans", 40: "get_tcp_offset", 41: "start_jog", 42: "stop_jog",
    43: "get_forward_kinematics_default", 44: "get_forward_kinematics_args", 45: "move_path",
    46: "get_inverse_kin_default", 47: "is_steady", 51: "move_until_contact", 52: "freedrive_mode",
    53: "end_freedrive_mode", 54: "get_freedrive_status", 56: "ft_rtde_input_enable",
    57: "enable_external_ft_sensor", 58: "get_actual_tool_flange_pose", 59: "set_gravity",
    60: "get_inverse_kin_has_solution_default", 61: "get_inverse_kin_has_solution_args",
    62: "start_contact_detection", 63: "stop_contact_detection", 64: "read_contact_detection",
    65: "set_target_payload", 66: "direct_torque", 67: "get_mass_matrix",
    68: "get_coriolis_and_centrifugal_torques", 69: "get_target_joint_accelerations", 70: "get_jacobian",
    71: "get_jacobian_time_derivative", 255: "stop_script",
}
# processed and answered with "ready" (no "done") by the script's main loop
REALTIME_COMMANDS = frozenset({24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71})

PROTECTIVE_STOP_DECELERATION = 10.0  # m/s^2: the TCP halts within a few mm
PROGRAM_END_DECELERATION = 4.0


@dataclass
class PathEntry:
    kind: str  # "movel" | "movej" | "movep" | "progress"
    target: list[float] = field(default_factory=list)
    is_pose: bool = True
    a: float = 1.2
    v: float = 0.25
    r: float = 0.0
    progress: int = 0


_CALL = re.compile(r"^\s*(movel|movej|movep)\s*\((.*)\)\s*$")
_PROGRESS = re.compile(r"^\s*signal_async_progress\(\s*(-?\d+)\s*\)\s*$")
_KWARG = re.compile(r"\b(a|v|r|t)\s*=\s*([-+0-9.eE]+)")


def parse_move_path(script: str) -> list[PathEntry]:
    """The moves ur_rtde injected into ``exec_move_path()`` (after ``# inject move path``)."""
    lines = script.splitlines()
    out: list[PathEntry] = []
    inside = False
    for line in lines:
        if re.match(r"^\s*def exec_move_path\(\)\s*:", line):
            inside = True
            continue
        if not inside:
            continue
        if re.match(r"^\s*(def|thread)\s", line) or re.match(r"^\s{0,4}end\s*$", line):
            break
        m = _PROGRESS.match(line)
        if m:
            out.append(PathEntry("progress", progress=int(m.group(1))))
            continue
        m = _CALL.match(line)
        if m:
            args = m.group(2)
            vec = re.search(r"(p?)\[([^\]]*)\]", args)
            if not vec:
                continue
            e = PathEntry(m.group(1), [float(x) for x in vec.group(2).split(",")], is_pose=vec.group(1) == "p")
            for k, val in _KWARG.findall(args[vec.end():]):
                if k in ("a", "v", "r"):
                    setattr(e, k, float(val))
            out.append(e)
    return out


class ScriptProgram:
    """The uploaded rtde_control script, emulated as a register state machine (no URScript)."""

    def __init__(self, ctl: "Controller", text: str) -> None:
        self.ctl = ctl
        self.text = text
        m = re.search(r"reg_offset_int\s*=\s*(\d+)", text)
        self.off_i = int(m.group(1)) if m else 0
        m = re.search(r"reg_offset_float\s*=\s*(\d+)", text)
        self.off_f = int(m.group(1)) if m else 0
        self.path = parse_move_path(text)
        self.executing_cmd = False
        self.keep_running = True
        self.blocked: str | None = None  # the main thread waits in a synchronous move / stop
        self.async_motion = False  # the move thread runs
        self.async_stop = False  # the stop thread runs
        self.wr_count = 0
        self.op_id = 0
        self.hung = False  # fault: the script no longer answers
        self.started_at = ctl.now()
        self.signalled_ready = False

    # ---- register helpers (offset like the script's read_input_*_reg)
    def in_int(self, i: int) -> int:
        return self.ctl.in_int[i + self.off_i]

    def in_float(self, i: int) -> float:
        return self.ctl.in_double[i + self.off_f]

    def out_int(self, i: int, v: int) -> None:
        self.ctl.out_int[i + self.off_i] = int(v)

    def out_float(self, i: int, v: float) -> None:
        self.ctl.out_double[i + self.off_f] = float(v)

    def pose_in(self, i: int = 0) -> np.ndarray:
        return np.array([self.in_float(i + k) for k in range(6)])

    def write_async_progress(self, value: int) -> None:
        self.wr_count = self.wr_count + 1 if self.wr_count < 127 else 0
        if value == 0:
            self.op_id = self.op_id + 1 if self.op_id < 127 else 0
        reg = self.wr_count * 65536 + self.op_id * 16777216
        if value >= 0:
            reg += min(value, 32767) + 32768
        self.out_int(2, reg)

    # ---- the main loop, one iteration per control tick
    def step(self) -> None:
        if not self.keep_running:
            return
        if self.hung:
            cmd = self.in_int(0)
            if cmd != getattr(self, "_ignored", 0):
                self._ignored = cmd
                if cmd:
                    self.ctl.log("command_unanswered", id=cmd, name=COMMAND_NAMES.get(cmd, f"unknown_{cmd}"))
            return
        if not self.signalled_ready:
            self.signalled_ready = True
            self.write_async_progress(-1)  # reset_async_progress()
            self.out_int(0, READY_FOR_CMD)
            self.ctl.log("program", state="ready", offset_int=self.off_i, offset_float=self.off_f)
            return
        if self.blocked is not None:
            return
        cmd = self.in_int(0)
        if cmd in REALTIME_COMMANDS:
            self.process(cmd)
            self.out_int(0, READY_FOR_CMD)
        elif cmd == 0:
            self.executing_cmd = False
            self.out_int(0, READY_FOR_CMD)
        elif not self.executing_cmd:
            self.executing_cmd = True
            self.keep_running = self.process(cmd)
            if not self.keep_running:
                self.ctl.end_program("stop_script")
            elif self.blocked is None:
                self.out_int(0, DONE_WITH_CMD)

    def unblock(self) -> None:
        """A synchronous move or stop finished: signal_done_with_cmd()."""
        if self.blocked is not None:
            self.blocked = None
            self.out_int(0, DONE_WITH_CMD)

    def stop_async_move(self) -> None:
        if self.async_motion:
            self.async_motion = False
            self.ctl.kill_motion()
            self.write_async_progress(-1)

    def _start_move(self, segments: list[LinearSegment], asynchronous: bool) -> None:
        self.stop_async_move()
        if asynchronous:
            self.async_motion = True
            self.write_async_progress(0)
            self.ctl.start_motion(segments, owner="async")
        else:
            self.blocked = "move"
            self.ctl.start_motion(segments, owner="sync")

    def motion_finished(self, owner: str) -> None:
        if owner == "async" and self.async_motion:
            self.async_motion = False
            self.write_async_progress(-1)
        elif owner == "sync" and self.blocked == "move":
            self.unblock()
        elif owner == "async_stop" and self.async_stop:
            self.async_stop = False
            self.write_async_progress(-1)
        elif owner == "sync_stop" and self.blocked == "stop":
            self.unblock()

    def progress(self, owner: str, index: int) -> None:
        if owner == "async" and self.async_motion:
            self.write_async_progress(index)

    def process(self, cmd: int) -> bool:
        ctl = self.ctl
        name = COMMAND_NAMES.get(cmd, f"unknown_{cmd}")
        ints = [self.in_int(i) for i in range(1, 8)]
        floats = [self.in_float(i) for i in range(0, 18)]
        ctl.log("command", id=cmd, name=name, ints=ints, doubles=floats)
        if cmd == 255:
            ctl.log("program", state="stop_script received")
            return False
        if cmd in (3, 2):  # movel / movej_ik: a TCP pose
            pose, v, a, asynchronous = self.pose_in(0), self.in_float(6), self.in_float(7), self.in_int(1) == 1
            self._start_move([LinearSegment(ctl.tcp_pose.copy(), pose, v, a)], asynchronous)
        elif cmd in (1, 4):  # movej / movel_fk: joints -> TCP via FK, then a straight line
            q, v, a, asynchronous = self.pose_in(0), self.in_float(6), self.in_float(7), self.in_int(1) == 1
            pose = ctl.fk_tcp(q)
            if pose is None:
                ctl.log("unsupported", id=cmd, name=name, reason="no joint model")
            else:
                if cmd == 1:  # joint speeds: a crude TCP speed (0.3 m per rad)
                    v, a = 0.3 * v, 0.3 * a
                self._start_move([LinearSegment(ctl.tcp_pose.copy(), pose, v, a)], asynchronous)
        elif cmd == 45:
            asynchronous = self.in_int(1) == 1
            self._start_move(self._path_segments(), asynchronous)
        elif cmd in (33, 34):  # stopl / stopj
            rate, asynchronous = self.in_float(0), self.in_int(1) == 1
            stop_move = True
            if self.async_stop:
                self.async_stop = False
                stop_move = False
                self.write_async_progress(-1)
            if stop_move:
                self.stop_async_move()
            if asynchronous:
                self.async_stop = True
                self.write_async_progress(0)
                ctl.stop_motion(rate, owner="async_stop")
            else:
                self.blocked = "stop"
                ctl.stop_motion(rate, owner="sync_stop")
        elif cmd == 29:
            ctl.set_tcp(self.pose_in(0))
        elif cmd == 40:
            for k, v in enumerate(ctl.tcp_offset):
                self.out_float(k, v)
        elif cmd == 47:
            self.out_int(1, 0 if ctl.moving() else 1)
        elif cmd == 58:
            for k, v in enumerate(ctl.flange_pose()):
                self.out_float(k, v)
        elif cmd == 38:
            for k in range(6):
                self.out_float(k, 0.0)
        elif cmd == 31:
            ctl.protective_stop("protective_stop command")
        elif cmd in (60, 61):
            self.out_int(1, 1)
        else:
            ctl.log("unsupported", id=cmd, name=name)
        return True

    def _path_segments(self) -> list[LinearSegment]:
        segments: list[LinearSegment] = []
        pose = self.ctl.tcp_pose.copy()
        progress: int | None = None
        for e in self.path:
            if e.kind == "progress":
                progress = e.progress
                continue
            target = np.array(e.target) if e.is_pose else self.ctl.fk_tcp(e.target)
            if target is None:
                self.ctl.log("unsupported", name="path movej without joint model")
                continue
            segments.append(LinearSegment(pose, target, e.v, e.a, progress=progress))
            progress = None
            pose = target
        return segments


class Controller:
    """Everything the servers share. Call methods with ``lock`` held unless noted."""

    def __init__(self, *, initial_pose=None, controller_version=(5, 11, 1, 108318), frequency: float | None = None,
                 unlock_delay_s: float = 5.0, joint_model: bool = True, remote_control: bool = True,
                 measured_lag_s: float = 0.0, event_log_path: str | None = None) -> None:
        self.lock = threading.RLock()
        self._log_file = open(event_log_path, "a", buffering=1) if event_log_path else None
        self.t0 = time.monotonic()
        self.version = tuple(int(x) for x in controller_version)
        self.e_series = self.version[0] >= 5
        self.frequency = float(frequency) if frequency else (500.0 if self.e_series else 125.0)
        self.unlock_delay_s = float(unlock_delay_s)
        self.remote_control = bool(remote_control)
        self.measured_lag_s = float(measured_lag_s)
        self._events: list[dict] = []
        # registers (48 int / double each way, bit registers 0..127 packed)
        self.in_int = [0] * 48
        self.in_double = [0.0] * 48
        self.out_int = [0] * 48
        self.out_double = [0.0] * 48
        self.in_bits = 0
        self.out_bits = 0
        self.inputs: dict[str, object] = {}
        # kinematics
        self.tracker: JointTracker | None = None
        if joint_model:
            try:
                self.tracker = JointTracker()
            except Exception as exc:  # no pinocchio / URDF: q held
                self.log("warning", message=f"joint model unavailable: {exc}")
        self.tcp_offset = np.zeros(6)
        if initial_pose is None:
            q0 = np.array(HOME_SEED)
            pose = matrix_to_pose(self.tracker.fk(q0)) if self.tracker else np.array([0.354, 0.112, 0.368, math.pi, 0, 0])
        else:
            pose = as_pose(initial_pose)
            q0 = np.array(HOME_SEED)
            if self.tracker:
                q0, _ = self.tracker.solve(pose_to_matrix(pose))
        self.q = np.asarray(q0, dtype=float)
        self.qd = np.zeros(6)
        self.tcp_pose = pose
        self.tcp_speed = np.zeros(6)
        self.tcp_force = np.zeros(6)  # N, N m at the TCP: zero but for an injected contact
        self._history: list[tuple[float, np.ndarray]] = []
        self.motion: Motion | None = None
        self.motion_owner: str | None = None
        self._motion_frozen: list[LinearSegment] | None = None
        # robot state
        self.robot_mode = ROBOT_MODE_RUNNING
        self.safety_mode = SAFETY_MODE_NORMAL
        self.safety_bits = SAFETY_BIT_NORMAL
        self.runtime_state = RUNTIME_STOPPED
        self.program: ScriptProgram | None = None
        self.opaque_program = False  # a loaded .urp played from the dashboard
        self.loaded_program: str | None = None
        self.protective_stop_t: float | None = None
        self.speed_slider = 1.0
        self.scripts: list[str] = []
        # faults
        self._timers: list[tuple[float, str, dict]] = []
        # A real controller compiles an uploaded script before it runs (tens of ms for ur_rtde's
        # 42 kB one). Starting at once would read a command register the client has not cleared yet
        # (its stop_script, sent just before the upload on the RTDE socket) and stop itself again.
        self.script_start_delay_s = SCRIPT_START_DELAY_S
        self._pending_script: tuple[float, str] | None = None
        self._pstop_fraction: float | None = None
        self._pstop_armed_motion: Motion | None = None
        self.script_fault: str | None = None  # "no_answer" | "no_start"
        self.hooks: dict[str, object] = {}  # server-side fault hooks (set by the process)

    # ---- clock and log
    def now(self) -> float:
        return time.monotonic() - self.t0

    def log(self, kind: str, **data) -> None:
        data = {"t": round(self.now(), 6), "kind": kind, **data}
        with self.lock:
            self._events.append(data)
            if self._log_file is not None:
                self._log_file.write(json.dumps(data, default=str) + "\n")

    def events(self, since: int = 0) -> list[dict]:
        with self.lock:
            return list(self._events[since:])

    # ---- kinematics helpers
    def fk_tcp(self, q) -> np.ndarray | None:
        if self.tracker is None:
            return None
        return matrix_to_pose(self.tracker.fk(np.asarray(q, dtype=float)) @ pose_to_matrix(self.tcp_offset))

    def flange_pose(self) -> np.ndarray:
        return matrix_to_pose(pose_to_matrix(self.tcp_pose) @ np.linalg.inv(pose_to_matrix(self.tcp_offset)))

    def set_tcp(self, offset) -> None:
        flange = pose_to_matrix(self.flange_pose())
        self.tcp_offset = np.asarray(offset, dtype=float).copy()
        self.tcp_pose = matrix_to_pose(flange @ pose_to_matrix(self.tcp_offset))
        self.log("tcp_offset", offset=self.tcp_offset.tolist())

    def moving(self) -> bool:
        return self.motion is not None and not self.motion.done

    # ---- motion
    def start_motion(self, segments: list[LinearSegment], owner: str) -> None:
        self.motion = Motion(segments, self.now())
        self.motion_owner = owner
        self.log("motion", state="start", owner=owner, segments=len(segments),
                 targets=[s.end.round(6).tolist() for s in segments])
        if segments and segments[0].progress is not None and self.program:
            self.program.progress(owner, segments[0].progress)
        if self._pstop_fraction is not None and self._pstop_armed_motion is None:
            self._pstop_armed_motion = self.motion
        if not segments:
            self._finish_motion()

    def stop_motion(self, rate: float, owner: str) -> None:
        if self.moving():
            self.motion.stop(self.now(), rate)
            self.motion_owner = owner
            self.log("motion", state="stopping", owner=owner, deceleration=rate)
        else:
            self.motion = Motion([], self.now())
            self.motion_owner = owner
            self._finish_motion()

    def kill_motion(self) -> None:
        """The thread running the move was killed: the arm decelerates, nobody waits for it."""
        if self.moving():
            self.motion.stop(self.now(), PROTECTIVE_STOP_DECELERATION)
        self.motion_owner = None

    def _finish_motion(self) -> None:
        owner = self.motion_owner
        self.motion_owner = None
        self.log("motion", state="end", owner=owner, pose=self.tcp_pose.round(6).tolist())
        if self.program and owner:
            self.program.motion_finished(owner)

    # ---- program
    def upload_script(self, text: str) -> None:
        self.scripts.append(text)
        self.log("script_upload", chars=len(text), index=len(self.scripts) - 1,
                 path_moves=len([e for e in parse_move_path(text) if e.kind != "progress"]))
        if self.safety_mode != SAFETY_MODE_NORMAL or self.robot_mode != ROBOT_MODE_RUNNING:
            self.log("program", state="not started", reason=SAFETY_MODE_NAMES.get(self.safety_mode, "robot not running"))
            return
        if self.program is not None or self.opaque_program:
            self.end_program("replaced by a new script")
        if self.script_fault == "no_start":
            self.log("program", state="not started", reason="fault no_start")
            return
        if self.script_start_delay_s > 0:
            self._pending_script = (self.now() + self.script_start_delay_s, text)
            return
        self._start_program(text)

    def _start_program(self, text: str) -> None:
        self._pending_script = None
        if self.safety_mode != SAFETY_MODE_NORMAL or self.robot_mode != ROBOT_MODE_RUNNING:
            self.log("program", state="not started", reason=SAFETY_MODE_NAMES.get(self.safety_mode, "robot not running"))
            return
        self.program = ScriptProgram(self, text)
        if self.script_fault == "no_answer":
            self.program.hung = True
        self.runtime_state = RUNTIME_PLAYING
        self.log("program", state="started")

    def end_program(self, reason: str, deceleration: float = PROGRAM_END_DECELERATION) -> None:
        self._pending_script = None  # a script still compiling never starts
        if self.program is None and not self.opaque_program and self.runtime_state == RUNTIME_STOPPED:
            return
        self.program = None
        self.opaque_program = False
        self.runtime_state = RUNTIME_STOPPED
        if self.moving():
            self.motion.stop(self.now(), deceleration)
        self.motion_owner = None
        self.log("program", state="stopped", reason=reason)

    def program_running(self) -> bool:
        return self.runtime_state == RUNTIME_PLAYING

    def pause_program(self) -> bool:
        if self.runtime_state != RUNTIME_PLAYING:
            return False
        self.runtime_state = RUNTIME_PAUSED
        if self.moving():
            m = self.motion
            self._motion_frozen = [s for s in m.segments[m.index:]]
            m.stop(self.now(), PROGRAM_END_DECELERATION)
        self.log("program", state="paused")
        return True

    def resume_program(self) -> None:
        self.runtime_state = RUNTIME_PLAYING
        if self._motion_frozen:
            segs, pose = [], self.tcp_pose.copy()
            for s in self._motion_frozen:
                segs.append(LinearSegment(pose, s.end, s.speed, s.acceleration, s.progress))
                pose = s.end
            self.motion = Motion(segs, self.now())
        self._motion_frozen = None
        self.log("program", state="resumed")

    # ---- safety
    def protective_stop(self, reason: str) -> None:
        if self.safety_mode == SAFETY_MODE_PROTECTIVE_STOP:
            return
        self.safety_mode = SAFETY_MODE_PROTECTIVE_STOP
        self.safety_bits = SAFETY_BIT_PROTECTIVE_STOPPED | SAFETY_BIT_STOPPED_DUE_TO_SAFETY
        self.protective_stop_t = self.now()
        self.log("fault", fault="protective_stop", reason=reason, pose=self.tcp_pose.round(6).tolist())
        self.end_program("protective stop", deceleration=PROTECTIVE_STOP_DECELERATION)
        self._pstop_fraction = None
        self._pstop_armed_motion = None

    def unlock_protective_stop(self) -> tuple[bool, str]:
        if self.safety_mode != SAFETY_MODE_PROTECTIVE_STOP:
            return True, "Protective stop releasing"
        if self.now() - (self.protective_stop_t or 0.0) < self.unlock_delay_s:
            return False, ("Cannot unlock protective stop until 5s after occurrence. "
                           "Always inspect cause of protective stop before unlocking")
        self.safety_mode = SAFETY_MODE_NORMAL
        self.safety_bits = SAFETY_BIT_NORMAL
        self.protective_stop_t = None
        self.log("safety", state="protective stop released")
        return True, "Protective stop releasing"

    # ---- faults
    def schedule(self, after_s: float, kind: str, **kw) -> None:
        self._timers.append((self.now() + max(0.0, float(after_s)), kind, kw))

    def arm_protective_stop_at_fraction(self, fraction: float) -> None:
        self._pstop_fraction = float(fraction)
        self._pstop_armed_motion = self.motion if self.moving() else None

    def _run_fault(self, kind: str, kw: dict) -> None:
        if kind == "protective_stop":
            self.protective_stop(kw.get("reason", "injected"))
        else:
            hook = self.hooks.get(kind)
            if hook is not None:
                hook(**kw)

    # ---- inputs from RTDE
    def set_input(self, name: str, value) -> None:
        m = re.match(r"^input_(int|double|bit)_register_(\d+)$", name)
        if m:
            i = int(m.group(2))
            if m.group(1) == "int":
                self.in_int[i] = int(value)
            elif m.group(1) == "double":
                self.in_double[i] = float(value)
            else:
                self.in_bits = self.in_bits | (1 << i) if value else self.in_bits & ~(1 << i)
        elif name == "input_bit_registers0_to_31":
            self.in_bits = (self.in_bits & ~0xFFFFFFFF) | int(value)
        elif name == "input_bit_registers32_to_63":
            self.in_bits = (self.in_bits & ~(0xFFFFFFFF << 32)) | (int(value) << 32)
        else:
            self.inputs[name] = value
            if name == "speed_slider_fraction" and self.inputs.get("speed_slider_mask", 0):
                self.speed_slider = float(value)

    # ---- the control tick
    def tick(self) -> None:
        with self.lock:
            t = self.now()
            if self._pending_script is not None and self._pending_script[0] <= t:
                self._start_program(self._pending_script[1])
            if self._timers:
                due = [x for x in self._timers if x[0] <= t]
                self._timers = [x for x in self._timers if x[0] > t]
                for _, kind, kw in due:
                    self._run_fault(kind, kw)
            if self.motion is not None:
                m = self.motion
                started = m.step(t)
                if m.last_pose is not None:
                    self.tcp_pose = m.last_pose
                    self.tcp_speed = m.last_speed
                for idx in started:
                    if self.program and self.motion_owner:
                        self.program.progress(self.motion_owner, idx)
                if (self._pstop_fraction is not None and self._pstop_armed_motion is m
                        and m.fraction() >= self._pstop_fraction):
                    self.protective_stop(f"injected at {self._pstop_fraction:.2f} of the move")
                if m.done and self.motion is m:
                    self.motion = None
                    self.tcp_speed = np.zeros(6)
                    self._finish_motion()
            if self.program is not None and self.runtime_state == RUNTIME_PLAYING:
                self.program.step()
            if self.tracker is not None:
                T = pose_to_matrix(self.flange_pose())
                q_new, _ = self.tracker.step(self.q, T, iterations=2)
                dt = 1.0 / self.frequency
                self.qd = (q_new - self.q) / dt if self.moving() else np.zeros(6)
                self.q = q_new
            if self.measured_lag_s > 0:
                self._history.append((t, self.tcp_pose.copy()))
                while len(self._history) > 2 and self._history[1][0] <= t - self.measured_lag_s:
                    self._history.pop(0)

    # ---- RTDE outputs
    def robot_status_bits(self) -> int:
        bits = ROBOT_STATUS_POWER_ON if self.robot_mode >= ROBOT_MODE_IDLE else 0
        if self.runtime_state == RUNTIME_PLAYING:
            bits |= ROBOT_STATUS_PROGRAM_RUNNING
        return bits

    def actual_pose(self) -> np.ndarray:
        if self.measured_lag_s > 0 and self._history:
            return self._history[0][1]
        return self.tcp_pose

    def output_value(self, name: str):
        """The value of an RTDE output variable now (lock held)."""
        v = _OUTPUT_GETTERS.get(name)
        if v is not None:
            return v(self)
        m = re.match(r"^(input|output)_(int|double|bit)_register_(\d+)$", name)
        if m:
            i = int(m.group(3))
            if m.group(2) == "int":
                return (self.in_int if m.group(1) == "input" else self.out_int)[i]
            if m.group(2) == "double":
                return (self.in_double if m.group(1) == "input" else self.out_double)[i]
            bits = self.in_bits if m.group(1) == "input" else self.out_bits
            return bool(bits >> i & 1)
        return None  # a known name without a model: zeros of its type

    def state(self) -> dict:
        with self.lock:
            return {
                "t": self.now(),
                "tcp_pose": self.tcp_pose.tolist(),
                "tcp_speed": self.tcp_speed.tolist(),
                "q": self.q.tolist(),
                "moving": self.moving(),
                "tcp_offset": self.tcp_offset.tolist(),
                "safety_mode": self.safety_mode,
                "safety_status_bits": self.safety_bits,
                "robot_mode": self.robot_mode,
                "runtime_state": self.runtime_state,
                "program_running": self.program_running(),
                "script_program": self.program is not None,
                "control_ready": self.out_int[0],
                "async_progress_word": self.out_int[2],
                "loaded_program": self.loaded_program,
                "scripts_uploaded": len(self.scripts),
                "frequency": self.frequency,
                "version": list(self.version),
            }


def _v(x) -> list[float]:
    return [float(a) for a in x]


_OUTPUT_GETTERS = {
    "timestamp": lambda c: c.now(),
    "actual_TCP_pose": lambda c: _v(c.actual_pose()),
    "actual_TCP_force": lambda c: _v(c.tcp_force),
    "target_TCP_pose": lambda c: _v(c.tcp_pose),
    "actual_TCP_speed": lambda c: _v(c.tcp_speed),
    "target_TCP_speed": lambda c: _v(c.tcp_speed),
    "actual_q": lambda c: _v(c.q),
    "target_q": lambda c: _v(c.q),
    "actual_qd": lambda c: _v(c.qd),
    "target_qd": lambda c: _v(c.qd),
    "robot_mode": lambda c: c.robot_mode,
    "safety_mode": lambda c: c.safety_mode,
    "safety_status": lambda c: c.safety_mode,
    "safety_status_bits": lambda c: c.safety_bits,
    "robot_status_bits": lambda c: c.robot_status_bits(),
    "runtime_state": lambda c: c.runtime_state,
    "speed_scaling": lambda c: c.speed_slider,
    "target_speed_fraction": lambda c: c.speed_slider,
    "actual_digital_output_bits": lambda c: int(c.inputs.get("standard_digital_output", 0)),
    "joint_mode": lambda c: [255] * 6,  # JOINT_RUNNING_MODE
    "joint_temperatures": lambda c: [30.0] * 6,
    "actual_main_voltage": lambda c: 48.0,
    "actual_robot_voltage": lambda c: 48.0,
    "actual_joint_voltage": lambda c: [48.0] * 6,
    "actual_execution_time": lambda c: 0.5,
    "output_bit_registers0_to_31": lambda c: c.out_bits & 0xFFFFFFFF,
    "output_bit_registers32_to_63": lambda c: c.out_bits >> 32 & 0xFFFFFFFF,
    "input_bit_registers0_to_31": lambda c: c.in_bits & 0xFFFFFFFF,
    "input_bit_registers32_to_63": lambda c: c.in_bits >> 32 & 0xFFFFFFFF,
    "payload": lambda c: 0.0,
    "tool_mode": lambda c: 255,
}
