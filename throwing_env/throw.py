"""One throw, start to landing: CDMP -> inverse kinematics -> MuJoCo -> landing point.

:class:`ThrowSimulator` owns one compiled model, one ``MjData`` and one IK solver, so it is
not thread-safe; make one per thread (see :func:`throwing_env.batch.throw_batch`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import rollout
from scipy.interpolate import CubicSpline

from throwing_env.cdmp import CDMP
from throwing_env.kinematics import ArmIK
from throwing_env.layout import DEFAULT_LAYOUT, PlanarThrowLayout
from throwing_env.physics import NOMINAL, PhysicsParams
from throwing_env.robot import ARM_JOINTS, CUP_INNER, compile_model

#: The trajectory keeps running this long after tau while the primitive settles on its goal (s).
SETTLE_TIME = 0.25
#: Joint references come from IK at every this many control samples, cubic-spline interpolated.
IK_STRIDE = 16
#: A throw whose IK misses a knot by more than this is invalid (m, rad).
IK_POSITION_TOL, IK_ORIENTATION_TOL = 1e-3, 1e-2
#: The ball counts as released once it is this far from the cup's rest point and stays out (m).
RELEASE_DISTANCE = 0.06
#: Longest simulated flight after the swing (s).
MAX_FLIGHT_TIME = 3.0
FLIGHT_CHUNK = 150  # physics steps simulated at a time while waiting for the landing
HIT_RADIUS = 0.09  # a hit is a landing error <= 0.09 m (paper, section 4.2)

#: The joint friction the servo's feed-forward compensates: the nominal (URDF) damping.
MODELLED_JOINT_DAMPING = NOMINAL.joint_damping

# URDF velocity limits of the arm joints (rad/s); MuJoCo's URDF import drops them.
VELOCITY_LIMITS = np.array([2.7, 3.66, 4.58, 4.58, 1.95, 1.76, 1.76])
#: A throw is invalid (``torque_limit``) once one joint's total torque has been at its URDF
#: effort limit (the actuator clamp) for longer than this, in total over the throw (s).
TORQUE_SATURATION_TOL = 0.02


@dataclass
class ThrowResult:
    """What happened in one throw (see ``TalosThrowEnv`` for the meaning of each field)."""

    valid: bool
    invalid_reason: str
    landing: np.ndarray  # (distance, height) where the ball crossed the target height
    error: float
    hit: bool
    released: bool
    release_time: float
    release_velocity: np.ndarray  # (vx, vz) in m/s
    max_tracking_error: float
    velocity_limit_ratio: float
    torque_limit_ratio: float
    torque_saturation: float
    torque_saturation_time: float
    ik_error: float
    n_physics_steps: int
    trajectory: dict[str, np.ndarray] | None = field(default=None, repr=False)

    def info(self) -> dict:
        out = {
            "valid": self.valid,
            "invalid_reason": self.invalid_reason,
            "landing": self.landing.copy(),
            "error": self.error,
            "hit": self.hit,
            "released": self.released,
            "release_time": self.release_time,
            "release_velocity": self.release_velocity.copy(),
            "max_tracking_error": self.max_tracking_error,
            "velocity_limit_ratio": self.velocity_limit_ratio,
            "torque_limit_ratio": self.torque_limit_ratio,
            "torque_saturation": self.torque_saturation,
            "torque_saturation_time": self.torque_saturation_time,
            "ik_error": self.ik_error,
            "n_physics_steps": self.n_physics_steps,
        }
        if self.trajectory is not None:
            out["trajectory"] = self.trajectory
        return out


@functools.cache
def _compiled(physics: PhysicsParams, layout: PlanarThrowLayout = DEFAULT_LAYOUT):
    return compile_model(physics, start_configuration(layout))


@functools.cache
def start_configuration(layout: PlanarThrowLayout = DEFAULT_LAYOUT) -> np.ndarray:
    """Arm joints at the layout's start pose, converged in the null space as well."""
    ik = ArmIK()
    position, rotation = _pose_matrix(layout, layout.start.x, layout.start.z, layout.start.rot_y)
    seed = np.array([-0.26, 2.37, 2.13, -1.96, 0.66, 0.74, -0.39])  # found by a global search
    q, pe, oe = ik.solve(position, rotation, seed, max_iters=3000, min_iters=2000)
    if pe > 1e-6 or oe > 1e-6:
        raise RuntimeError(f"start pose not reachable (errors {pe:.2g} m, {oe:.2g} rad)")
    return q


def _pose_matrix(
    layout: PlanarThrowLayout, x: float, z: float, rot_y: float
) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(rot_y), np.sin(rot_y)
    rotation = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    base = np.empty(9)
    mujoco.mju_quat2Mat(base, np.asarray(layout.base_quaternion, dtype=float))
    return np.array([x, layout.plane_y, z]), rotation @ base.reshape(3, 3)


class ThrowSimulator:
    """Executes planar CDMP throws on one compiled model."""

    def __init__(self, physics: PhysicsParams, layout: PlanarThrowLayout = DEFAULT_LAYOUT) -> None:
        self.physics, self.layout = physics, layout
        self.model, self.ids, self.gains = _compiled(physics, layout)
        self.data = mujoco.MjData(self.model)
        self.dmp = CDMP()
        self.ik = ArmIK()
        self.q_start = start_configuration(layout)
        self.dt = self.model.opt.timestep
        self.force_limit = self.model.jnt_actfrcrange[[self.model.joint(n).id for n in ARM_JOINTS], 1]
        self._rollout = rollout.Rollout(nthread=0)
        self._nq, self._nv = self.model.nq, self.model.nv
        self._nsens = self.model.nsensordata  # rows of _run: state, then sensordata (cup first)
        self.initial_state = self._settled_state()

    # ----------------------------------------------------------------- set-up
    def _settled_state(self) -> np.ndarray:
        """Robot at the start pose, ball resting in the cup after a short settling phase."""
        m, d, ids = self.model, self.data, self.ids
        mujoco.mj_resetData(m, d)
        d.qpos[ids.arm_qpos] = self.q_start
        mujoco.mj_forward(m, d)
        d.qpos[ids.ball_qpos : ids.ball_qpos + 3] = d.site_xpos[ids.cup_site] + [0, 0, 0.002]
        d.qpos[ids.ball_qpos + 3 : ids.ball_qpos + 7] = [1, 0, 0, 0]
        d.ctrl[:] = self.q_start
        for _ in range(int(0.4 / self.dt)):
            mujoco.mj_step(m, d)
        d.time = 0.0
        # The cup floor's axes in the world (stick and hinge axis), for the ball's start offset.
        self._cup_axes = d.site_xmat[ids.cup_site].reshape(3, 3)[:, :2].copy()
        state = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
        mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        return state

    def start_state(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """The settled start state; with ``release_variability`` the ball sits off the cup
        centre by a seeded offset (clipped to the room the cup leaves)."""
        std = self.physics.release_variability
        if rng is None or std <= 0:
            return self.initial_state
        room = CUP_INNER / 2 - self.physics.ball_radius - 1e-3
        offset = np.clip(std * rng.standard_normal(2), -room, room)
        state = self.initial_state.copy()
        i = 1 + self.ids.ball_qpos
        state[i : i + 3] += self._cup_axes @ offset
        return state

    def controls(self, q_ref: np.ndarray, qd_ref: np.ndarray) -> np.ndarray:
        """Position-servo commands with velocity feed-forward for the designed damping ``kv``
        plus the joint's viscous friction as the controller models it (the URDF's nominal
        ``joint_damping``): without it the servo fights 1 Nm s/rad of friction with tracking
        error, which alone saturates the 3 Nm wrist. A gap's other damping is not compensated."""
        ctrl = q_ref + ((self.gains.kv + MODELLED_JOINT_DAMPING) / self.gains.kp) * qd_ref
        return np.clip(ctrl, self.model.actuator_ctrlrange[:, 0], self.model.actuator_ctrlrange[:, 1])

    # ---------------------------------------------------------------- planning
    def plan(self, theta: np.ndarray, rng: np.random.Generator | None = None):
        """Joint references for ``theta``: ``(times, q_ref, qd_ref, ik_error, cartesian_traj)``
        or raises ``_Invalid``."""
        layout = self.layout
        tau = float(theta[layout.tau])
        if rng is not None and self.physics.execution_noise > 0:
            tau *= 1.0 + self.physics.execution_noise * rng.standard_normal()
            theta = theta.copy()
            theta[layout.tau] = tau
        traj = self.dmp.integrate(layout.to_full(theta), dt=self.dt, duration=tau + SETTLE_TIME)
        path = layout.planar_path(traj)
        n = len(traj.times)
        knots = np.unique(np.round(np.linspace(0, n - 1, int(np.ceil((n - 1) / IK_STRIDE)) + 1)).astype(int))
        q_knots = np.empty((len(knots), 7))
        worst_p = worst_o = 0.0
        for i, k in enumerate(knots):
            position, rotation = _pose_matrix(layout, *path[k])
            # Warm start: the start pose, then linear extrapolation of the last two knots.
            guess = (
                self.q_start if i == 0 else q_knots[i - 1] if i == 1 else 2 * q_knots[i - 1] - q_knots[i - 2]
            )
            q, pe, oe = self.ik.solve(
                position,
                rotation,
                np.clip(guess, self.ik.lower, self.ik.upper),
                max_iters=25,
                min_iters=0,
                tol=1e-4,
            )
            worst_p, worst_o = max(worst_p, pe), max(worst_o, oe)
            if pe > IK_POSITION_TOL or oe > IK_ORIENTATION_TOL:
                raise _Invalid(
                    "ik_failure",
                    f"pose at t = {traj.times[k]:.3f} s unreachable (IK error {pe:.3g} m, {oe:.3g} rad)",
                )
            q_knots[i] = q
        spline = CubicSpline(traj.times[knots], q_knots, axis=0, bc_type="clamped")
        q_ref, qd_ref = spline(traj.times), spline(traj.times, 1)
        if rng is not None and self.physics.execution_noise > 0:
            bump = np.sin(np.pi * traj.times / traj.times[-1])[:, None]
            q_ref = q_ref + 0.1 * self.physics.execution_noise * rng.standard_normal(7) * bump
        return traj.times, q_ref, qd_ref, max(worst_p, worst_o), path

    # -------------------------------------------------------------- execution
    def execute(
        self,
        theta: np.ndarray,
        target: np.ndarray,
        rng: np.random.Generator | None = None,
        record: bool = False,
    ) -> ThrowResult:
        """Throw ``theta`` (already validated and inside the bounds) at ``target``."""
        target = np.asarray(target, dtype=float)
        try:
            times, q_ref, qd_ref, ik_error, path = self.plan(theta, rng)
        except _Invalid as invalid:
            return _invalid_result(invalid.reason, invalid.detail)
        velocity_ratio = float(np.max(np.abs(qd_ref) / VELOCITY_LIMITS))
        if velocity_ratio > 1.0:
            joint = int(np.argmax(np.max(np.abs(qd_ref) / VELOCITY_LIMITS, axis=0)))
            return _invalid_result(
                "velocity_limit",
                f"{ARM_JOINTS[joint]} needs {velocity_ratio:.2f} x its velocity limit",
                velocity_ratio=velocity_ratio,
                ik_error=ik_error,
            )
        ctrl = self.controls(q_ref, qd_ref)
        start = self.start_state(rng)

        # The swing, then the held end pose in chunks until the ball comes down.
        states = [self._run(start, ctrl)]
        hold = np.repeat(ctrl[-1:], FLIGHT_CHUNK, axis=0)
        landing = self._find_landing(states[0], target)
        offset, max_chunks = 0, int(np.ceil(MAX_FLIGHT_TIME / (FLIGHT_CHUNK * self.dt)))
        for _ in range(max_chunks):
            if landing is not None:
                break
            offset += len(states[-1]) - 1  # the new chunk is searched together with the last state
            states.append(self._run(states[-1][-1, : -self._nsens], hold))
            found = self._find_landing(np.concatenate([states[-2][-1:], states[-1]]), target)
            landing = None if found is None else (found[0] + offset, found[1])
        states = np.concatenate(states)
        if not np.all(np.isfinite(states)) or np.abs(states[:, 1 + self._nq : -self._nsens]).max() > 1e3:
            return _invalid_result(
                "unstable", "the simulation diverged", velocity_ratio=velocity_ratio, ik_error=ik_error
            )
        return self._result(states, q_ref, times, target, landing, ik_error, path, record, rng)

    def _run(self, state: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
        """Roll out ``ctrl`` from ``state``; rows are the state after each step followed by the
        sensordata (cup position, then the arm joints' total actuator torques)."""
        n = len(ctrl)
        out = np.empty((1, n, len(state)))
        cup = np.empty((1, n, self._nsens))
        self._rollout.rollout(
            [self.model],
            [self.data],
            state[None],
            ctrl[None],
            nstep=n,
            skip_checks=True,
            state=out,
            sensordata=cup,
        )
        return np.concatenate([out[0], cup[0]], axis=1)

    def _ball(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        i = 1 + self.ids.ball_qpos
        j = 1 + self._nq + self.ids.ball_dof
        return states[:, i : i + 3], states[:, j : j + 3]

    def _find_landing(self, states: np.ndarray, target: np.ndarray) -> tuple[int, float] | None:
        """Index and fraction of the first step where the ball comes down through the target
        height (or reaches the floor); ``None`` if it has not yet. Release is judged later, in
        :meth:`_result`: a ball that never left the cup cannot come down through the height."""
        ball, vel = self._ball(states)
        height = target[1]
        floor = self.physics.ball_radius + 1e-3
        down = (vel[1:, 2] < 0) & (ball[:-1, 2] >= height) & (ball[1:, 2] < height)
        on_floor = ball[1:, 2] <= floor
        candidates = np.flatnonzero(down | on_floor)
        if len(candidates) == 0:
            return None
        k = int(candidates[0])
        if not down[k]:  # on the floor before coming down through the height
            return k, 1.0
        z0, z1 = ball[k, 2], ball[k + 1, 2]
        return k, float((z0 - height) / (z0 - z1))

    def executed_limits(self, states: np.ndarray) -> dict:
        """Limits measured on the executed motion (rows of :meth:`_run`, any length): peak joint
        velocity / URDF limit, peak total joint torque / URDF effort limit (<= 1: the clamp
        bounds it), the fraction of steps with some joint at the clamp, the longest total time
        one joint spent there, and the reason the throw is invalid (``""`` if none)."""
        velocity = np.abs(states[:, 1 + self._nq + self.ids.arm_dof]) / VELOCITY_LIMITS
        sensors = states[:, len(states[0]) - self._nsens :]
        torque = np.abs(sensors[:, self.ids.torque_sensor]) / self.force_limit
        at_clamp = torque >= 1.0 - 1e-9
        saturation_time = float(at_clamp.sum(axis=0).max() * self.dt)
        out = {
            "velocity_limit_ratio": float(velocity.max()),
            "torque_limit_ratio": float(torque.max()),
            "torque_saturation": float(np.mean(at_clamp.any(axis=1))),
            "torque_saturation_time": saturation_time,
            "reason": "",
        }
        if out["velocity_limit_ratio"] > 1.0:
            k, j = np.unravel_index(np.argmax(velocity), velocity.shape)
            out["reason"] = (
                f"velocity_limit: {ARM_JOINTS[j]} reached {velocity[k, j]:.2f} x its velocity limit "
                f"at t = {(k + 1) * self.dt:.3f} s"
            )
        elif saturation_time > TORQUE_SATURATION_TOL:
            j = int(np.argmax(at_clamp.sum(axis=0)))
            out["reason"] = (
                f"torque_limit: {ARM_JOINTS[j]} at its effort limit for {saturation_time:.3f} s "
                f"(tolerance {TORQUE_SATURATION_TOL} s)"
            )
        return out

    def _result(self, states, q_ref, times, target, landing, ik_error, path, record, rng=None):
        ids, dt, n_swing = self.ids, self.dt, len(q_ref)
        limits = self.executed_limits(states)
        ball, ball_vel = self._ball(states)
        cup = states[:, len(states[0]) - self._nsens :][:, :3]
        # Release: the last moment the ball was near the cup, during the swing or after.
        near = np.linalg.norm(ball - cup, axis=1) < RELEASE_DISTANCE
        released = not near[-1]
        release_index = min(int(np.flatnonzero(near)[-1]) + 1 if near.any() else 0, len(states) - 1)

        if landing is None:
            point, error = np.array([np.inf, np.inf]), np.inf
        else:
            k, frac = landing
            p = ball[k] + frac * (ball[k + 1] - ball[k])
            point = np.array([p[0], p[2]])
            if rng is not None and self.physics.landing_noise > 0:  # what a camera would report
                point = point + self.physics.landing_noise * rng.standard_normal(2)
            error = float(np.linalg.norm(point - target))
        qpos_arm = states[:n_swing, 1 + ids.arm_qpos]
        tracking = float(np.max(np.abs(qpos_arm - q_ref)))
        valid = landing is not None and released
        reason = "" if valid else ("no_release" if not released else "no_landing")
        if limits["reason"]:  # executed, but not as a TALOS arm could: no landing counts
            valid, reason = False, limits["reason"]
            point, error = np.array([np.inf, np.inf]), np.inf
        trajectory = None
        if record:
            end = len(states) if landing is None else landing[0] + 2  # stop the film at the landing
            states, ball = states[:end], ball[:end]
            trajectory = {
                "time": np.arange(len(states)) * dt,
                "qpos": states[:, 1 : 1 + self._nq].copy(),
                "joint_reference": q_ref,
                "reference_time": times,
                "spoon_path": path,  # (x, z, rot_y) of the hand in the base frame
                "ball_position": ball.copy(),
                # Total arm joint torques (servo + gravity compensation, after the clamp), Nm.
                "joint_torque": states[:, len(states[0]) - self._nsens :][:, ids.torque_sensor].copy(),
            }
        return ThrowResult(
            valid=valid,
            invalid_reason=reason,
            landing=point,
            error=error,
            hit=bool(valid and error <= HIT_RADIUS),
            released=released,
            release_time=release_index * dt if released else float("inf"),
            release_velocity=ball_vel[release_index, [0, 2]].copy(),
            max_tracking_error=tracking,
            velocity_limit_ratio=limits["velocity_limit_ratio"],
            torque_limit_ratio=limits["torque_limit_ratio"],
            torque_saturation=limits["torque_saturation"],
            torque_saturation_time=limits["torque_saturation_time"],
            ik_error=ik_error,
            n_physics_steps=len(states),
            trajectory=trajectory,
        )


class _Invalid(Exception):
    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason, self.detail = reason, detail


def _invalid_result(
    reason: str, detail: str, velocity_ratio: float = float("inf"), ik_error: float = float("inf")
) -> ThrowResult:
    """A throw that was not executed (or diverged)."""
    missing = np.array([np.inf, np.inf])
    return ThrowResult(
        valid=False,
        invalid_reason=f"{reason}: {detail}",
        landing=missing,
        error=float("inf"),
        hit=False,
        released=False,
        release_time=float("inf"),
        release_velocity=missing,
        max_tracking_error=float("inf"),
        velocity_limit_ratio=velocity_ratio,
        torque_limit_ratio=float("inf"),
        torque_saturation=float("inf"),
        torque_saturation_time=float("inf"),
        ik_error=ik_error,
        n_physics_steps=0,
    )
