"""The real UR3 behind the :class:`~npmo.drivers.Arm` interface, through ur-rtde 1.6.5.

State comes from ``RTDEReceiveInterface`` with a short explicit variable list; motion is one
asynchronous ``moveL`` over the whole path of blended waypoints, watched at the state rate
until it ends, however it ends; ``stopL`` stops it. Both clients live in child processes
(:mod:`~npmo.drivers.controller_process`), so every call has a hard watchdog; the dashboard
(:mod:`~npmo.drivers.dashboard`) is the independent way to stop the program when the control
link is stuck.

What this backend guarantees, because the client does not:
- every path is checked against the :class:`~npmo.drivers.limits.SafetyLimits` (and the
  runtime's reachability check, when given) before anything is sent; speeds, accelerations and
  blends are clamped to those limits again when the path is encoded (ur-rtde's own caps are
  far above safe use of a UR3 beside objects);
- a state is trusted only while the receive side is connected and its controller timestamp
  advances (after a dropped connection the client keeps returning the last values);
- a protective or emergency stop, a lost connection, a stale state, a contact force over the
  limit, a move running past its time: the arm is stopped first (``stopL``, else the
  dashboard's ``stop``), then the move ends with that outcome;
- a protective stop is unlocked only by :meth:`URArm.unlock_protective_stop`, which the
  operator's command calls after the operator confirmed; it then builds new control and receive
  clients (the control script is uploaded again) and polls until the program runs.

Frames: npmo's base frame is the controller's ``base`` frame and ``tool0`` its flange; the
controller's TCP is set at connect to ``T_tool0_tcp`` (the pad), so every pose here is the pad's.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from npmo.quoting import shown

from .controller_process import ClientSpec, ControllerProcess
from .dashboard import DashboardConnection
from .errors import ControllerTimeout, DriverError, NotConnectedError, PathRejected
from .interfaces import Arm
from .limits import SafetyLimits, check_waypoints
from .types import ArmMode, ArmState, MotionTrace, MoveOutcome, MoveResult, SafetyFlags, Waypoint
from .ur_pose import pose_matrix, pose_vector

# What the backend reads, nothing more (each variable is parsed at the controller's rate).
RECEIVE_VARIABLES = ("timestamp", "actual_TCP_pose", "target_TCP_pose", "actual_q", "actual_qd",
                     "actual_TCP_force", "robot_mode", "safety_status_bits", "runtime_state")
SNAPSHOT_GETTERS = ("isConnected", "getTimestamp", "getActualTCPPose", "getTargetTCPPose", "getActualQ",
                    "getActualQd", "getActualTCPForce", "getRobotMode", "getSafetyStatusBits", "getRuntimeState")

# safety_status_bits (RTDE guide): which bits mean what for the cycle
_PROTECTIVE_BITS = (1 << 2) | (1 << 4)  # protective stopped, safeguard stopped
_EMERGENCY_BITS = (1 << 5) | (1 << 6) | (1 << 7)  # system / robot / emergency stopped
_FAULT_BITS = (1 << 8) | (1 << 9)  # violation, fault
ROBOT_MODE_RUNNING = 7
RUNTIME_PLAYING = 2
_MOVING_QD = 1e-3  # rad/s: any joint faster than this is moving
CLOCK_DRIFT = 1e-3  # s/s the controller's clock may fall behind this machine's before samples count as old


@dataclass(frozen=True)
class URSettings:
    """How to reach and watch the controller (the config's ``robot`` section)."""

    host: str
    frequency_hz: float | None = None  # None: the controller's rate (125 Hz CB3, 500 Hz e-Series)
    connect_timeout_s: float = 5.0
    command_timeout_s: float = 2.0
    move_timeout_margin_s: float = 5.0
    stale_state_s: float = 0.1
    stop_deceleration: float = 1.0  # m/s^2, stopL
    T_tool0_tcp: np.ndarray = field(default_factory=lambda: np.eye(4))
    reach_tolerance_m: float = 0.002  # a path ends REACHED only this close to its last waypoint
    program_start_timeout_s: float = 10.0  # after an unlock: how long to wait for the script to run
    # A path moveL uploads the control script again with the path in it (ur_rtde 1.6.5), and the
    # client waits up to 5 s for that script to start: the watchdog on that call allows as much.
    path_start_timeout_s: float = 6.0
    poll_hz: float = 100.0  # how often a move is watched
    trace_hz: float = 50.0
    client_log_path: str | None = None  # ur_rtde's console messages (None: this process's console)


@dataclass(frozen=True)
class _Sample:
    connected: bool
    timestamp: float
    T_tcp: np.ndarray
    target_tcp: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    force: np.ndarray
    robot_mode: int
    safety_bits: int
    runtime_state: int


def safety_flags(bits: int) -> SafetyFlags:
    return SafetyFlags(protective_stop=bool(bits & _PROTECTIVE_BITS), emergency_stop=bool(bits & _EMERGENCY_BITS),
                       fault=bool(bits & _FAULT_BITS))


def planned_duration(start: np.ndarray, waypoints: list[Waypoint]) -> float:
    """Seconds a trapezoidal-profile moveL through ``waypoints`` takes, stopping at each (an upper bound)."""
    total, previous = 0.0, np.asarray(start, dtype=float)
    for wp in waypoints:
        p = np.asarray(wp.T_base_tcp, dtype=float)[:3, 3]
        length = float(np.linalg.norm(p - previous))
        v, a = wp.speed, wp.acceleration
        total += length / v + v / a if length > v * v / a else 2.0 * math.sqrt(length / a)
        previous = p
    return total


class URArm(Arm):
    """A UR3 over ur-rtde. ``path_check(waypoints, state)`` (the runtime's reachability check)
    raises PathRejected for a path the arm must not try; it runs after the limit checks."""

    def __init__(self, settings: URSettings, limits: SafetyLimits,
                 path_check: Callable[[list[Waypoint], ArmState], None] | None = None) -> None:
        self.settings, self.limits, self._path_check = settings, limits, path_check
        frequency = -1.0 if settings.frequency_hz is None else float(settings.frequency_hz)
        self._receive_spec = ClientSpec("receive", settings.host, frequency, RECEIVE_VARIABLES, SNAPSHOT_GETTERS,
                                        log_path=settings.client_log_path)
        self._control_spec = ClientSpec("control", settings.host, frequency, log_path=settings.client_log_path)
        self._receive: ControllerProcess | None = None
        self._control: ControllerProcess | None = None
        self._dashboard = DashboardConnection(settings.host, timeout_s=settings.command_timeout_s)
        self._stops = 0  # stop() calls so far: a move ends STOPPED if one arrives after it began
        self._last_timestamp: float | None = None
        self._freshest: tuple[float, float] | None = None  # (host minus controller clock, when), freshest sample
        self.connect_seconds: dict[str, float] = {}  # how long each connection took (check-hardware reports it)
        self.controller_info: dict[str, str] = {}

    # -- connection ---------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._receive is not None and self._receive.alive and self._control is not None and self._control.alive

    def connect(self) -> None:
        if self.is_connected:
            return
        try:
            t0 = time.perf_counter()
            self._dashboard.connect()
            self.controller_info = {"polyscope": self._dashboard.polyscope_version(),
                                    "robot_mode": self._dashboard.robot_mode(),
                                    "safety": self._dashboard.safety_status()}
            self.connect_seconds["dashboard"] = time.perf_counter() - t0
            self._build_clients()
        except DriverError:
            self.close()
            raise

    def _build_clients(self) -> None:
        s = self.settings
        for name in ("_receive", "_control"):
            link = getattr(self, name)
            if link is not None:
                link.kill()
        self._receive = ControllerProcess(self._receive_spec)
        self._control = ControllerProcess(self._control_spec)
        self._receive.launch()
        self._control.launch()
        t0 = time.monotonic()
        try:
            self._receive.wait_ready(s.connect_timeout_s)
            self._control.wait_ready(max(0.05, s.connect_timeout_s - (time.monotonic() - t0)))
        except DriverError:  # nothing to stop yet: end both children at once
            for link in (self._receive, self._control):
                link.kill(grace_s=0.0)
            self._receive = self._control = None
            raise
        self.connect_seconds["receive"] = self._receive.started_in_s or 0.0
        self.connect_seconds["control"] = self._control.started_in_s or 0.0
        if not self._control.call("setTcp", pose_vector(s.T_tool0_tcp), timeout_s=s.command_timeout_s):
            raise DriverError(f"{s.host}: the controller refused the TCP offset {pose_vector(s.T_tool0_tcp)}")
        self._last_timestamp, self._freshest = None, None
        self._wait_for_fresh_state()

    def _wait_for_fresh_state(self) -> None:
        deadline = time.monotonic() + self.settings.connect_timeout_s
        first = self._sample().timestamp
        while self._sample().timestamp == first:
            if time.monotonic() > deadline:
                raise ControllerTimeout(f"{self.settings.host}: the RTDE stream's timestamp did not advance "
                                        f"within {self.settings.connect_timeout_s:g} s of connecting")
            time.sleep(0.002)

    def close(self) -> None:
        try:
            if self._control is not None and self._control.alive:
                self._stop_linear_quietly()
                try:  # end our control script: the controller is left as it was found, not running it
                    self._control.call("stopScript", timeout_s=self.settings.command_timeout_s)
                except DriverError:
                    pass
        finally:
            for link in (self._control, self._receive):
                if link is not None:
                    link.close(timeout_s=min(1.0, self.settings.command_timeout_s))
            self._control = self._receive = None
            self._dashboard.close()

    def reconnect(self) -> None:
        """New control and receive clients in new processes (about a second); the dashboard stays."""
        self._build_clients()

    def clear_fault(self) -> None:
        """The cycle's RECOVER after a controller fault: rebuild dead links (never unlocks a stop)."""
        if not self.is_connected:
            self.close()
            self.connect()

    # -- state --------------------------------------------------------------------------------
    def _require_connected(self) -> None:
        if not self.is_connected:
            raise NotConnectedError(f"the UR arm at {self.settings.host} is not connected")

    def _control_link(self) -> ControllerProcess:
        """The control client's process; NotConnectedError when there is none."""
        if self._control is None:
            raise NotConnectedError(f"the UR arm at {self.settings.host} is not connected")
        return self._control

    def _sample(self, timeout_s: float | None = None) -> _Sample:
        if self._receive is None:
            raise NotConnectedError(f"the UR arm at {self.settings.host} is not connected")
        v = self._receive.call("snapshot", timeout_s=timeout_s or self.settings.command_timeout_s)
        connected, ts, tcp, target, q, qd, force, mode, bits, runtime = v
        return _Sample(bool(connected), float(ts), pose_matrix(tcp), pose_matrix(target), np.asarray(q, dtype=float),
                       np.asarray(qd, dtype=float), np.asarray(force, dtype=float)[:3], int(mode), int(bits), int(runtime))

    def _fresh_sample(self, timeout_s: float | None = None) -> _Sample:
        """A sample that is live: the link is connected and the sample is no older than
        ``stale_state_s``. Its age is how far this machine's clock minus the controller's has risen
        above the smallest such offset seen (the freshest sample), which may creep up by
        ``CLOCK_DRIFT`` for the two clocks' drift. A changed timestamp alone proves nothing: after a
        stalled stream the first new sample differs from the last one, and is old."""
        s = self._sample(timeout_s)
        now = time.monotonic()
        host = self.settings.host
        if not s.connected:
            raise DriverError(f"{host}: the RTDE connection dropped (the client keeps only the last values)")
        if self._last_timestamp is not None and s.timestamp < self._last_timestamp:
            raise DriverError(f"{host}: the controller clock went back from {self._last_timestamp:.3f} s to "
                              f"{s.timestamp:.3f} s (a restarted controller?)")
        self._last_timestamp = s.timestamp
        offset = now - s.timestamp
        if self._freshest is None:
            self._freshest = (offset, now)
            return s
        best, at = self._freshest
        age = offset - (best + CLOCK_DRIFT * (now - at))
        if age <= 0.0:
            self._freshest = (offset, now)
        elif age > self.settings.stale_state_s:
            raise ControllerTimeout(f"{host}: the robot state is stale: the controller's sample (its clock at "
                                    f"{s.timestamp:.3f} s) is {age:.2f} s old (limit {self.settings.stale_state_s:g} s)")
        return s

    def _state_of(self, s: _Sample) -> ArmState:
        flags = safety_flags(s.safety_bits)
        if not flags.ok or s.robot_mode != ROBOT_MODE_RUNNING:
            mode = ArmMode.STOPPED
        elif np.any(np.abs(s.qd) > _MOVING_QD):
            mode = ArmMode.MOVING
        else:
            mode = ArmMode.IDLE
        return ArmState(s.T_tcp, s.q, s.qd, mode, flags, s.timestamp, s.force)

    def state(self) -> ArmState:
        self._require_connected()
        return self._state_of(self._fresh_sample())

    def program_running(self) -> bool:
        self._require_connected()
        return bool(self._control_link().call("isProgramRunning", timeout_s=self.settings.command_timeout_s))

    # -- motion -------------------------------------------------------------------------------
    def _encode(self, waypoints: list[Waypoint]) -> list[list[float]]:
        """ur-rtde's path rows ``[x, y, z, rx, ry, rz, speed, acceleration, blend]``, clamped to the
        limits; the last blend is 0 (the path ends at rest on its last waypoint)."""
        lim = self.limits
        rows = []
        for k, wp in enumerate(waypoints):
            blend = 0.0 if k == len(waypoints) - 1 else min(wp.blend, lim.max_blend)
            rows.append(pose_vector(wp.T_base_tcp) + [min(wp.speed, lim.max_tcp_speed),
                                                      min(wp.acceleration, lim.max_tcp_acceleration), blend])
        return rows

    def move_path(self, waypoints: list[Waypoint]) -> MoveResult:
        self._require_connected()
        stops_before = self._stops  # a stop() from now on (even during the checks) ends this move
        start = self.state()
        check_waypoints(waypoints, self.limits, start_position=start.T_base_tcp[:3, 3])
        pressing = [k for k, wp in enumerate(waypoints) if wp.press_force is not None]
        if pressing:  # pressing by position instead could press with tens of newtons
            raise PathRejected(f"waypoint {pressing[0]}: a force-bounded press ({waypoints[pressing[0]].press_force:g} N) "
                               "needs the UR's force mode, which this backend does not drive yet; set "
                               "motion.press_force_n: null to press by position")
        if self._path_check is not None:
            self._path_check(waypoints, start)
        if not start.safety.ok:
            outcome = MoveOutcome.PROTECTIVE_STOP if start.safety.protective_stop else MoveOutcome.FAULT
            return MoveResult(outcome, f"not moving: the controller reports {start.safety}", 0.0, 0, start)
        try:
            if not self.program_running():
                return MoveResult(MoveOutcome.FAULT, "not moving: the control script is not running on the controller",
                                  0.0, 0, start)
        except DriverError as exc:
            return self._faulted(f"before moving: {exc}", time.perf_counter(), 0, [])
        return self._watch(waypoints, start, stops_before)

    def _watch(self, waypoints: list[Waypoint], start: ArmState, stops_before: int) -> MoveResult:
        s = self.settings
        stopped = lambda: self._stops != stops_before  # noqa: E731
        budget = planned_duration(start.T_base_tcp[:3, 3], waypoints) + s.move_timeout_margin_s
        end = np.asarray(waypoints[-1].T_base_tcp, dtype=float)[:3, 3]
        trace: list[tuple] = []
        t0 = time.perf_counter()
        if stopped():
            return self._ended(MoveOutcome.STOPPED, "stop() was called before the path started", t0, 0, trace)
        try:
            if not self._start_path(waypoints):
                return self._ended(MoveOutcome.FAULT, "the controller refused the path", t0, 0, trace)
        except DriverError as exc:
            return self._faulted(f"starting the path: {exc}", t0, 0, trace)
        period, trace_period = 1.0 / s.poll_hz, 1.0 / s.trace_hz
        # a read that takes longer than a stale state would be is a fault in itself
        read_timeout = min(s.command_timeout_s, max(0.05, 2.0 * s.stale_state_s))
        next_trace, done, last_motion, previous = t0, 0, t0, start.T_base_tcp[:3, 3]
        while True:
            time.sleep(period)
            now = time.perf_counter()
            try:
                sample = self._fresh_sample(read_timeout)
                progress = int(self._control_link().call("getAsyncOperationProgress", timeout_s=read_timeout))
            except DriverError as exc:
                return self._faulted(f"during the path: {exc}", t0, done, trace)
            if now >= next_trace and (not trace or sample.timestamp > trace[-1][0]):
                trace.append((sample.timestamp, sample.target_tcp[:3, 3], sample.T_tcp[:3, 3], sample.q))
                next_trace = now + trace_period
            if progress >= 0:
                done = max(done, min(progress, len(waypoints)))
            flags = safety_flags(sample.safety_bits)
            if not flags.ok:  # the controller stopped the arm itself; stopL makes sure of the program
                outcome = MoveOutcome.PROTECTIVE_STOP if flags.protective_stop and not flags.emergency_stop else MoveOutcome.FAULT
                self._stop_linear_quietly()
                return self._ended(outcome, f"the controller reports {flags} mid-path", t0, done, trace)
            force = float(np.linalg.norm(sample.force))
            if force > self.limits.max_contact_force:
                self._stop_linear_quietly()
                return self._ended(MoveOutcome.PROTECTIVE_STOP, f"contact force {force:.0f} N above the "
                                   f"{self.limits.max_contact_force:g} N limit: stopped", t0, done, trace)
            if stopped():
                self._stop_linear_quietly()
                return self._ended(MoveOutcome.STOPPED, "stop() was called", t0, done, trace)
            if np.any(np.abs(sample.qd) > _MOVING_QD) or np.linalg.norm(sample.T_tcp[:3, 3] - previous) > 1e-5:
                last_motion = now
            previous = sample.T_tcp[:3, 3]
            distance = float(np.linalg.norm(sample.T_tcp[:3, 3] - end))
            if progress < 0 and distance <= s.reach_tolerance_m and now - last_motion > 2 * period:
                return self._ended(MoveOutcome.REACHED, "path done", t0, len(waypoints), trace)
            if progress < 0 and now - last_motion > 0.5 and now - t0 > 0.5:
                if sample.runtime_state != RUNTIME_PLAYING:
                    return self._ended(MoveOutcome.FAULT, "the control script stopped mid-path "
                                       f"(runtime state {sample.runtime_state}), {distance * 1e3:.1f} mm short",
                                       t0, done, trace)
                return self._ended(MoveOutcome.FAULT, f"the controller ended the path {distance * 1e3:.1f} mm "
                                   "from its last waypoint", t0, done, trace)
            if now - t0 > budget:
                self._stop_linear_quietly()
                return self._ended(MoveOutcome.FAULT, f"the path ran past its {budget:.1f} s budget: stopped",
                                   t0, done, trace)

    def _start_path(self, waypoints: list[Waypoint]) -> bool:
        """The asynchronous moveL. ur_rtde 1.6.5 re-uploads its control script with each path and
        can send the path before that script runs, which refuses it with nothing moved: then, and
        only while the arm is at rest with no safety stop and the script runs again, once more."""
        s = self.settings
        timeout = max(s.command_timeout_s, s.path_start_timeout_s)
        rows = self._encode(waypoints)
        if self._control_link().call("moveL", rows, True, timeout_s=timeout):
            return True
        deadline = time.monotonic() + s.path_start_timeout_s
        while time.monotonic() < deadline:
            state = self._state_of(self._fresh_sample())
            if not state.safety.ok or state.mode is ArmMode.MOVING:
                return False
            if self.program_running():
                return bool(self._control_link().call("moveL", rows, True, timeout_s=timeout))
            time.sleep(0.02)
        return False

    def stop(self) -> None:
        """Decelerate now (safe from another thread): ``stopL`` at once, queued behind at most one
        short call on the control link; a move under way, or one being checked, ends STOPPED."""
        self._stops += 1
        if self._control is not None and self._control.alive:
            self._stop_linear_quietly()

    def _stop_linear_quietly(self, timeout_s: float | None = None, fallback: bool = True) -> bool:
        """``stopL``; if the control link cannot, the dashboard's ``stop`` ends the program instead
        (unless ``fallback`` is False). True when one of them confirmed it."""
        s = self.settings
        control = self._control
        t = timeout_s or s.command_timeout_s
        if control is not None and control.alive:
            try:  # a disconnected client's stopL returns quietly without sending anything: ask first and after
                if control.call("isConnected", timeout_s=t):
                    control.call("stopL", float(min(s.stop_deceleration, self.limits.max_tcp_acceleration)), timeout_s=t)
                    if control.call("isConnected", timeout_s=t):
                        return True
            except DriverError:
                pass
        return self._dashboard_stop() if fallback else False

    def _dashboard_stop(self) -> bool:
        """The program stopped from the dashboard; True when the controller answered "Stopped"."""
        for attempt in range(2):  # the second time on a new connection: the last way to stop the arm
            try:
                if attempt:
                    self._dashboard.close()
                if self._dashboard.stop_program().lower().startswith("stopped"):
                    return True
            except DriverError:
                pass
        return False

    def _faulted(self, reason: str, t0: float, done: int, trace: list) -> MoveResult:
        """A link failed mid-move: the dashboard's program stop, else stopL if the control link
        still answers (after a drop the control client may have reconnected on its own to a script
        that is not running, where stopL returns quietly having done nothing: the dashboard's
        "Stopped" is the confirmation to trust); drop the links, report; say so loudly when neither
        was confirmed."""
        confirmed = self._dashboard_stop()  # first: one line on its own socket, the quickest stop there is
        if not confirmed:
            confirmed = self._stop_linear_quietly(timeout_s=min(0.5, self.settings.command_timeout_s), fallback=False)
        for link in (self._control, self._receive):
            if link is not None:  # unconfirmed: give the control child the moment it needs to stop the arm itself
                link.kill(grace_s=0.0 if confirmed else 0.3)
        if not confirmed:
            reason += "; ARM NOT CONFIRMED STOPPED (neither stopL nor the dashboard's stop answered): check the arm"
        return MoveResult(MoveOutcome.FAULT, reason, time.perf_counter() - t0, done, None,
                          *self._trace_summary(trace))

    def _ended(self, outcome: MoveOutcome, reason: str, t0: float, done: int, trace: list) -> MoveResult:
        try:
            final = self._state_of(self._sample())
        except DriverError:
            final = None
        return MoveResult(outcome, reason, time.perf_counter() - t0, done, final, *self._trace_summary(trace))

    @staticmethod
    def _trace_summary(trace: list) -> tuple[float | None, MotionTrace]:
        if not trace:
            return None, MotionTrace.empty()
        t = np.array([x[0] for x in trace])
        commanded = np.array([x[1] for x in trace]).reshape(-1, 3)
        measured = np.array([x[2] for x in trace]).reshape(-1, 3)
        q = np.array([x[3] for x in trace]).reshape(-1, 6)
        rms = float(np.sqrt(np.mean(np.sum((commanded - measured) ** 2, axis=1))))
        return rms, MotionTrace(t, commanded, measured, q)

    # -- after a protective stop (the operator's command, after the operator confirmed) -------
    def safety_status(self) -> str:
        """The dashboard's safety status (e.g. NORMAL, PROTECTIVE_STOP); works without the RTDE links."""
        return self._dashboard.safety_status()

    def robot_mode(self) -> str:
        return self._dashboard.robot_mode()

    def unlock_protective_stop(self) -> str:
        """Unlock, close the popup, build new clients (the script is uploaded again) and poll until
        the program runs; returns the controller's answer. Raises DriverError when it will not run."""
        s = self.settings
        answer = self._dashboard.unlock_protective_stop()
        if "releas" not in answer.lower():
            raise DriverError(f"{s.host}: the controller did not unlock the protective stop: {shown(answer)}")
        self._dashboard.close_safety_popup()
        self._build_clients()
        deadline = time.monotonic() + s.program_start_timeout_s
        while not self.program_running():
            if time.monotonic() > deadline:
                raise DriverError(f"{s.host}: the control script is not running {s.program_start_timeout_s:g} s after the unlock")
            time.sleep(0.05)
        return answer
