"""The simulated UR3 behind the :class:`~npmo.drivers.Arm` interface.

``move_path`` does what the real controller does with a Cartesian path: the path is checked
first (safety limits, then IK along the whole path: an unreachable pose is a rejection, not a
motion), then it is interpolated at 500 Hz under its speed and acceleration, IK is solved each
tick (warm-started), the joint position actuators get the reference with velocity feed-forward,
and physics steps. A contact force at the pad or a joint torque over its limit, or the TCP
leaving the workspace box, is a protective stop: the arm holds where it is and refuses to move
until ``clear_protective_stop()`` (the operator's unlock on a real UR).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from npmo.calibration.robot_model import (T_BASE_LINK_BASE, UR3_TORQUE_LIMITS_NM, ToolDownIK, default_limits,
                                          pose_errors, ur3_urdf_path)
from npmo.drivers.errors import NotConnectedError, PathRejected
from npmo.drivers.interfaces import Arm
from npmo.drivers.limits import SafetyLimits, check_waypoints
from npmo.drivers.types import ArmMode, ArmState, MotionTrace, MoveOutcome, MoveResult, SafetyFlags, Waypoint

from .trajectory import CartesianTrajectory
from .workcell import SimWorkcell


class TrackingIK:
    """Per-tick IK for streaming: damped least squares on the pad frame's Jacobian (pinocchio),
    warm from the last tick's solution. The whole path was solved beforehand with placo's
    ToolDownIK every centimetre, so each tick only corrects a sub-millimetre step."""

    def __init__(self, tool, damping: float = 1e-3):
        import pinocchio as pin

        self._pin = pin
        self.model = pin.buildModelFromUrdf(str(ur3_urdf_path()))
        tool0 = self.model.getFrameId("tool0")
        frame = self.model.frames[tool0]
        self.pad = self.model.addFrame(pin.Frame("pad", frame.parentJoint, tool0,
                                                 frame.placement * pin.SE3(tool.T_tool0_pad()), pin.FrameType.OP_FRAME))
        self.data = self.model.createData()
        self.damping = damping
        limits = default_limits()
        self.lo = np.asarray(limits.position_lower)
        self.hi = np.asarray(limits.position_upper)

    def solve(self, T_base_target: np.ndarray, q: np.ndarray, iterations: int = 2) -> np.ndarray:
        pin, model, data = self._pin, self.model, self.data
        target = T_BASE_LINK_BASE @ T_base_target  # pinocchio's world is base_link
        damp = self.damping**2 * np.eye(6)
        for _ in range(iterations):
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacement(model, data, self.pad)
            pad = data.oMf[self.pad]
            e_pos = target[:3, 3] - pad.translation
            r_err = target[:3, :3] @ pad.rotation.T
            e_rot = 0.5 * np.array([r_err[2, 1] - r_err[1, 2], r_err[0, 2] - r_err[2, 0], r_err[1, 0] - r_err[0, 1]])
            jac = pin.getFrameJacobian(model, data, self.pad, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            dq = jac.T @ np.linalg.solve(jac @ jac.T + damp, np.concatenate([e_pos, e_rot]))
            q = np.clip(q + dq, self.lo, self.hi)
        return q


@dataclass(frozen=True)
class SimArmConfig:
    realtime: bool = False  # pace physics to the wall clock (demos); else as fast as possible (tests)
    max_angular_speed: float = 0.8  # rad/s of the pad about its axis
    ik_iterations_per_tick: int = 2
    path_check_step_m: float = 0.01  # IK is checked at least this densely along the path
    settle_s: float = 0.3  # at most this long after the last waypoint for the arm to come to rest
    reach_tolerance_m: float = 0.0015
    # Pressing into an object top, the stiff position servo stops short of the commanded depth
    # (about 13 N per mm): in contact, the pad may end up to this far above its target.
    press_shortfall_m: float = 0.004
    trace_rate_hz: float = 50.0  # MoveResult.trace samples (commanded and measured TCP, joints)
    # The controller's period: a UR e-Series streams joint targets and runs its safety checks at
    # 500 Hz (CB3: 125 Hz). Physics may step finer (SceneConfig.timestep); the targets, the IK and
    # the safety checks run once per period, as on the controller.
    control_period_s: float = 0.002
    # A press has hold of a top once its plunger is this far in; it has lost the top (the pad slid
    # off a part that stopped, and would ram its side) when, still pressing, it is back out to this.
    press_held_m: float = 0.0015
    press_lost_m: float = 0.0003
    # Or when the pad, pressing, meets sideways resistance beyond what friction on a top can give
    # (a few newtons at the press force): it is pushing a jammed part's side, or a wall. Stopping
    # here keeps a push that went wrong far below the 60 N contact limit (the UR's TCP force
    # estimate serves the same check at the workcell).
    press_side_force_n: float = 10.0
    # Or when the pressed part stops (jammed against a neighbour or a wall) and the pad starts to
    # slide over its top: the sideways force reaches what the pad's friction can hold at the force
    # it presses with (pad friction x normal force; rubber on ABS ~1.0, ``ToolSpec.pad_friction``).
    # Sliding a pressed tile takes table friction x press force (0.3 x 3 N); a pad that kept going
    # slid 27 mm over a 9 mm wide tile until it pressed its edge and flipped it (10 objects seed 9).
    # Stopping at this fraction of the pad's grip, held this long, stops the push with the pad
    # still near where it pressed: at the slide speed it slides ~1.5 mm in 40 ms, friction x height
    # (0.3 x 5 mm) short of a one-cell bar's edge from its axis. Pushes that went well met the grip
    # for 10 ms at most; stopping at 10 ms stopped them too (10 objects seed 1: 36 pushes, not 11).
    press_slip_fraction: float = 0.75
    press_slip_s: float = 0.04
    # A stop (stop(), a lost press) decelerates as the workcell backend's stopL does
    # (``UrRtdeArmConfig.stop_deceleration``): the pad's speed at this many m/s^2; its turn at
    # ``stop_angular_deceleration`` rad/s^2. Holding the joints at once instead stopped a pad
    # turning at 0.8 rad/s within a tick: 12 Nm at the wrist, a protective stop of the sim's own
    # making. The turn is stopped within 0.1 s (under 2 Nm at the wrist): braked at 1 rad/s^2
    # over 0.8 s, the pad, still sliding, ran into a part's side at 120 N (20 objects seed 10).
    stop_deceleration: float = 1.0
    stop_angular_deceleration: float = 10.0
    torque_limits: tuple[float, ...] = UR3_TORQUE_LIMITS_NM


class SimArm(Arm):
    def __init__(self, workcell: SimWorkcell, limits: SafetyLimits = SafetyLimits(), config: SimArmConfig = SimArmConfig()):
        self.cell = workcell
        self.limits = limits
        self.config = config
        self._connected = False
        self._stop = threading.Event()
        self._moving = False
        self._protective_stop = False
        self._fault = False
        self._trace: list[tuple] = []  # (time, commanded, measured, q) of the move under way
        self._ik = ToolDownIK(workcell.tool)
        self._tracking_ik = TrackingIK(workcell.tool)
        model = workcell.model
        ids = workcell.index.actuator_ids
        self._kp = model.actuator_gainprm[ids, 0].copy()
        self._kv = -model.actuator_biasprm[ids, 2].copy()

    # -- connection -----------------------------------------------------------------------
    def connect(self) -> None:
        self._connected = True

    def close(self) -> None:
        if self._connected:
            self.stop()
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def _require(self) -> None:
        if not self._connected:
            raise NotConnectedError("the simulated arm is not connected; call connect() first")

    # -- state ----------------------------------------------------------------------------
    def _pad_pose(self) -> np.ndarray:
        d, i = self.cell.data, self.cell.index
        t = np.eye(4)
        t[:3, :3] = d.site_xmat[i.pad_site_id].reshape(3, 3)
        t[:3, 3] = d.site_xpos[i.pad_site_id]
        return t

    def _pad_force(self) -> np.ndarray:
        """Total contact force on the pad (N, base frame)."""
        m, d = self.cell.model, self.cell.data
        pad = self.cell.index.pad_geom_id
        total = np.zeros(3)
        f6 = np.zeros(6)
        for k in range(d.ncon):
            c = d.contact[k]
            if c.geom1 != pad and c.geom2 != pad:
                continue
            mujoco.mj_contactForce(m, d, k, f6)
            frame = c.frame.reshape(3, 3)  # rows: normal, tangent 1, tangent 2
            total += frame.T @ f6[:3] * (1.0 if c.geom2 == pad else -1.0)
        return total

    def state(self) -> ArmState:
        self._require()
        with self.cell.lock:
            d, i = self.cell.data, self.cell.index
            mode = ArmMode.MOVING if self._moving else (ArmMode.STOPPED if (self._protective_stop or self._fault) else ArmMode.IDLE)
            return ArmState(
                T_base_tcp=self._pad_pose(), q=d.qpos[i.arm_qpos_adr].copy(), qd=d.qvel[i.arm_dof_adr].copy(),
                mode=mode, safety=SafetyFlags(protective_stop=self._protective_stop, fault=self._fault),
                timestamp=float(d.time), tcp_force=self._pad_force(),
            )

    def clear_protective_stop(self) -> None:
        """The operator's unlock after a protective stop (the arm holds where it stopped)."""
        self._protective_stop = False

    def clear_fault(self) -> None:
        """Clear a controller fault (not a protective stop: that is the operator's unlock)."""
        self._fault = False

    def stop(self) -> None:
        self._stop.set()

    # -- motion ---------------------------------------------------------------------------
    def _check_reachable(self, trajectory: CartesianTrajectory, q_start: np.ndarray) -> None:
        """IK along the whole path before moving; raises PathRejected at the first failure."""
        step_t = max(1e-3, self.config.path_check_step_m / max(self.limits.max_tcp_speed, 1e-6))
        times = np.arange(0.0, trajectory.duration + step_t, step_t)
        samples = [trajectory.sample(min(float(t), trajectory.duration)) for t in times]
        failure = self._ik.first_unreachable([target for target, _ in samples], q_start)
        if failure is not None:
            k, result = failure
            target, done = samples[k]
            p = np.round(target[:3, 3], 4).tolist()
            raise PathRejected(f"waypoint {done}: pose at {p} m is not "
                               f"reachable with the tool (IK error {result.position_error_m * 1000:.1f} mm)")

    def _safety_trip(self, pad_force: np.ndarray | None = None) -> str | None:
        """Why the controller would stop now (None: nothing); ``pad_force``: the pad's contact force
        when the caller has it for this step already."""
        d, i = self.cell.data, self.cell.index
        force = np.linalg.norm(self._pad_force() if pad_force is None else pad_force)
        if force > self.limits.max_contact_force:
            return f"contact force {force:.0f} N at the pad exceeds {self.limits.max_contact_force:.0f} N"
        torque = np.abs(d.actuator_force[i.actuator_ids])
        cap = self.limits.max_joint_torque_fraction * np.asarray(self.config.torque_limits)
        over = np.flatnonzero(torque > cap)
        if over.size:
            j = int(over[0])
            return f"joint {j} torque {torque[j]:.1f} Nm exceeds {cap[j]:.1f} Nm"
        p = d.site_xpos[i.pad_site_id]
        if not self.limits.inside_box(p):
            return f"TCP at {np.round(p, 4).tolist()} m left the workspace box"
        return None

    def _hold(self) -> None:
        d, i = self.cell.data, self.cell.index
        d.ctrl[i.actuator_ids] = d.qpos[i.arm_qpos_adr]

    def _brake(self, substeps: int) -> str | None:
        """Decelerate to rest along the way the arm was moving (every joint's speed ramped down
        together, over the time the stop decelerations give the pad's speed and turn), then hold;
        the safety checks run every tick. Returns why the controller stopped it meanwhile, if it did."""
        m, d, i = self.cell.model, self.cell.data, self.cell.index
        dt = m.opt.timestep * substeps
        qd = d.qvel[i.arm_dof_adr].copy()
        jac_p, jac_r = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jac_p, jac_r, i.pad_site_id)
        v = float(np.linalg.norm(jac_p[:, i.arm_dof_adr] @ qd))
        w = float(np.linalg.norm(jac_r[:, i.arm_dof_adr] @ qd))
        ticks = int(np.ceil(max(v / self.config.stop_deceleration, w / self.config.stop_angular_deceleration) / dt))
        q_ref = d.qpos[i.arm_qpos_adr].copy()
        for k in range(ticks):
            qd_ref = qd * (1.0 - (k + 1) / ticks)
            q_ref = q_ref + qd_ref * dt
            d.ctrl[i.actuator_ids] = q_ref + (self._kv / self._kp) * qd_ref
            for _ in range(substeps):
                mujoco.mj_step(m, d)
            trip = self._safety_trip()
            if trip is not None:
                self._protective_stop = True
                self._hold()
                return trip
        self._hold()
        return None

    def _stopped(self, outcome: MoveOutcome, reason: str, substeps: int, t_wall: float, done: int,
                 errors_sq: list[float]) -> MoveResult:
        """A stop that is not the controller's: brake (see :meth:`_brake`), then report ``outcome``,
        or the protective stop that braking ran into."""
        trip = self._brake(substeps)
        if trip is not None:
            return self._result(MoveOutcome.PROTECTIVE_STOP, f"{trip} (while stopping: {reason})", t_wall, done,
                                errors_sq)
        return self._result(outcome, reason, t_wall, done, errors_sq)

    def move_path(self, waypoints: list[Waypoint]) -> MoveResult:
        self._require()
        t_wall = time.perf_counter()
        if self._protective_stop or self._fault:
            return MoveResult(MoveOutcome.PROTECTIVE_STOP if self._protective_stop else MoveOutcome.FAULT,
                              "a protective stop is active: clear it before moving", 0.0, 0, self.state())
        with self.cell.lock:
            mujoco.mj_forward(self.cell.model, self.cell.data)
            start = self._pad_pose()
            q = self.cell.index.arm_q(self.cell.data)
        check_waypoints(list(waypoints), self.limits, start_position=start[:3, 3])
        trajectory = CartesianTrajectory(start, list(waypoints), self.config.max_angular_speed)
        self._check_reachable(trajectory, q)
        self._stop.clear()
        self._moving = True
        press = [self.cell.config.plunger_hold_force if wp.press_force is None else wp.press_force for wp in waypoints]
        try:
            return self._run(trajectory, q, press, t_wall)
        finally:
            self._moving = False
            self._press(self.cell.config.plunger_hold_force)

    def _press(self, force: float) -> None:
        """The plunger's force (N) toward the table: the press of force mode, or the hold."""
        with self.cell.lock:
            self.cell.data.ctrl[self.cell.index.plunger_actuator_id] = force

    def _run(self, trajectory: CartesianTrajectory, q_ref: np.ndarray, press: list[float], t_wall: float) -> MoveResult:
        """Stream the trajectory; ``press``: per waypoint, the plunger's force on the way to it."""
        m, d, i = self.cell.model, self.cell.data, self.cell.index
        substeps = max(1, int(round(self.config.control_period_s / m.opt.timestep)))
        dt = m.opt.timestep * substeps  # one control tick
        t0_sim = d.time
        errors_sq: list[float] = []
        self._trace = []
        trace_every = max(1, int(round(1.0 / (self.config.trace_rate_hz * dt))))
        done = 0
        tick = 0
        settle_ticks = int(self.config.settle_s / dt)
        n_ticks = int(np.ceil(trajectory.duration / dt))
        n_waypoints = len(press)
        qd_ref = np.zeros(6)
        held = False  # the press has had hold of a top during this move
        grip = self.config.press_slip_fraction * float(self.cell.tool.pad_friction[0])
        slip_ticks_limit = max(1, int(round(self.config.press_slip_s / dt)))
        slip_ticks = 0  # consecutive ticks the pressing pad's side force was at its grip
        while True:
            t = (tick + 1) * dt
            target, done = trajectory.sample(min(t, trajectory.duration))
            if tick < n_ticks:
                q_next = self._tracking_ik.solve(target, q_ref, self.config.ik_iterations_per_tick)
                qd_ref = (q_next - q_ref) / dt
                q_ref = q_next
            else:
                qd_ref = np.zeros(6)
            with self.cell.lock:
                d.ctrl[i.actuator_ids] = q_ref + (self._kv / self._kp) * qd_ref
                d.ctrl[i.plunger_actuator_id] = press[min(done, n_waypoints - 1)]
                for _ in range(substeps):
                    mujoco.mj_step(m, d)
                measured = d.site_xpos[i.pad_site_id].copy()
                force = press[min(done, n_waypoints - 1)]
                stroke = -float(d.qpos[i.plunger_qpos_adr])  # how far the plunger is pushed in
                if force <= self.cell.config.plunger_hold_force:
                    held = False
                elif stroke >= self.config.press_held_m:
                    held = True
                elif held and stroke <= self.config.press_lost_m:
                    return self._stopped(MoveOutcome.PRESS_LOST, f"the pad lost the pressed top (its plunger back out "
                                         f"to {stroke * 1e3:.1f} mm while pressing): stopped", substeps, t_wall, done,
                                         errors_sq)
                pad_force = self._pad_force()  # once a tick: the press check and the safety check share it
                if force > self.cell.config.plunger_hold_force:
                    side = float(np.linalg.norm(pad_force[:2]))
                    if side > self.config.press_side_force_n:
                        return self._stopped(MoveOutcome.PRESS_LOST, f"the pressing pad met {side:.0f} N of sideways "
                                             "resistance (a jammed part's side, or a wall): stopped", substeps, t_wall,
                                             done, errors_sq)
                    normal = float(pad_force[2])
                    slip_ticks = slip_ticks + 1 if held and normal > 0 and side >= grip * normal else 0
                    if slip_ticks >= slip_ticks_limit:
                        return self._stopped(MoveOutcome.PRESS_LOST, f"the pressed part stopped ({side:.1f} N sideways "
                                             f"at {normal:.1f} N of press: the pad's grip; it would slide over the top): "
                                             "stopped", substeps, t_wall, done, errors_sq)
                trip = self._safety_trip(pad_force)
                if trip is not None:
                    self._protective_stop = True
                    self._hold()
                    return self._result(MoveOutcome.PROTECTIVE_STOP, trip, t_wall, done, errors_sq)
                if self._stop.is_set():
                    self._stop.clear()
                    return self._stopped(MoveOutcome.STOPPED, "stop() was called", substeps, t_wall, done, errors_sq)
            if tick < n_ticks:
                errors_sq.append(float(np.sum((measured - target[:3, 3]) ** 2)))
            if tick % trace_every == 0:
                self._trace.append((float(d.time), target[:3, 3].copy(), measured, d.qpos[i.arm_qpos_adr].copy()))
            tick += 1
            if self.config.realtime:
                lag = (d.time - t0_sim) - (time.perf_counter() - t_wall)
                if lag > 0:
                    time.sleep(lag)
            if tick >= n_ticks:
                final_err = self._final_error(target)
                if (final_err < self.config.reach_tolerance_m and np.max(np.abs(d.qvel[i.arm_dof_adr])) < 0.02) \
                        or tick >= n_ticks + settle_ticks:
                    if final_err < self.config.reach_tolerance_m:
                        return self._result(MoveOutcome.REACHED, "path completed", t_wall, n_waypoints, errors_sq)
                    self._fault = True
                    self._hold()
                    return self._result(MoveOutcome.FAULT, f"the pad ended {final_err * 1000:.1f} mm from the last "
                                        "waypoint", t_wall, done, errors_sq)

    def _final_error(self, target: np.ndarray) -> float:
        """Distance from the pad to ``target``, not counting a press's shortfall: the part of the
        error along +z while the pad pushes down on something, up to ``press_shortfall_m``."""
        err = self._pad_pose()[:3, 3] - target[:3, 3]
        if self._pad_force()[2] > 0.5 and 0.0 < err[2]:
            err[2] = max(0.0, err[2] - self.config.press_shortfall_m)
        return float(np.linalg.norm(err))

    def _result(self, outcome: MoveOutcome, reason: str, t_wall: float, done: int, errors_sq: list[float]) -> MoveResult:
        rms = float(np.sqrt(np.mean(errors_sq))) if errors_sq else None
        samples = self._trace
        trace = MotionTrace(np.array([s[0] for s in samples]), np.array([s[1] for s in samples]).reshape(-1, 3),
                            np.array([s[2] for s in samples]).reshape(-1, 3),
                            np.array([s[3] for s in samples]).reshape(-1, 6)) if samples else MotionTrace.empty()
        return MoveResult(outcome, reason, time.perf_counter() - t_wall, done, self.state(), rms, trace)
