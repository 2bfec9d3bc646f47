"""One throw, start to landing: CDMP -> inverse kinematics -> MuJoCo -> landing point.

:class:`ThrowSimulator` owns one compiled model, one ``MjData`` and one IK solver, so it is
not thread-safe; make one per thread (see :func:`throwing_env.batch.throw_batch`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import rollout

from throwing_env.cdmp import CDMP
from throwing_env.kinematics import ArmChain, ArmIK, solve_many
from throwing_env.layout import DEFAULT_LAYOUT, PlanarThrowLayout
from throwing_env.physics import NOMINAL, PhysicsParams
from throwing_env.robot import ARM_JOINTS, CUP_INNER, compile_model
from throwing_env.spline import clamped_spline, knot_indices

#: The trajectory keeps running this long after tau while the primitive settles on its goal (s).
SETTLE_TIME = 0.25
#: A throw whose IK misses a knot by more than this is invalid (m, rad).
IK_POSITION_TOL, IK_ORIENTATION_TOL = 1e-3, 1e-2
#: The ball counts as released once it is this far from the cup's rest point and stays out (m).
RELEASE_DISTANCE = 0.06
#: Longest simulated flight after the swing (s).
MAX_FLIGHT_TIME = 3.0
#: Physics steps of each ``mujoco.rollout`` call after the swing while the ball is still
#: in the cup (once it is out, calls are sized by its ballistic flight time).
SEGMENT = 96
HIT_RADIUS = 0.09  # a hit is a landing error <= 0.09 m (paper, section 4.2)

#: The joint friction the servo's feed-forward compensates: the nominal (URDF) damping.
MODELLED_JOINT_DAMPING = NOMINAL.joint_damping
#: A throw is invalid (``torque_limit``) once one joint's total torque has been at its URDF
#: effort limit (the actuator clamp) for longer than this, in total over the throw (s).
TORQUE_SATURATION_TOL = 0.02

# URDF velocity limits of the arm joints (rad/s); MuJoCo's URDF import drops them.
VELOCITY_LIMITS = np.array([2.7, 3.66, 4.58, 4.58, 1.95, 1.76, 1.76])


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


_POWERS = np.array([(a, b, c) for a in range(4) for b in range(4 - a) for c in range(4 - a - b)]).T


def _features(poses: np.ndarray) -> np.ndarray:
    """Monomials of degree <= 3 of the planar pose ``(x, z, rot_y - 2)``, ``(K, 20)``."""
    x, z, r = (_powers(v) for v in (poses[:, 0], poses[:, 1], poses[:, 2] - 2.0))
    return x[:, _POWERS[0]] * z[:, _POWERS[1]] * r[:, _POWERS[2]]


def _powers(v: np.ndarray) -> np.ndarray:
    """``[1, v, v^2, v^3]`` ``(K, 4)``."""
    out = np.empty((len(v), 4))
    out[:, 0], out[:, 1] = 1.0, v
    np.multiply(v, v, out=out[:, 2])
    np.multiply(out[:, 2], v, out=out[:, 3])
    return out


@functools.cache
def ik_predictor(layout: PlanarThrowLayout = DEFAULT_LAYOUT):
    """A cubic polynomial from planar hand pose to joint angles, the IK's warm start.

    Fitted once per process (deterministically; 1.7 s on the loaded sandbox) on the knots of 40 random throws
    around the layout's minimum-jerk swing (weights +- 40 / 30, durations 0.55 to 1.5 s),
    each solved from the start configuration. It predicts the knots' IK within a few mm, so
    one or two vectorised DLS steps per knot converge: the knots no longer wait on each other
    as with a warm start from the previous knot."""
    from throwing_env.layout import minimum_jerk_demo

    dmp, ik, chain = CDMP(), ArmIK(), ArmChain()
    centre = layout.fit(dmp, *minimum_jerk_demo(layout, duration=1.0))
    half = np.full(layout.size, 40.0)
    half[layout.w_rot_y] = 30.0
    rng = np.random.default_rng(12345)
    frame, poses = _knot_frame(layout), []
    for _ in range(40):
        theta = centre + rng.uniform(-half, half)
        theta[layout.tau] = rng.uniform(0.55, 1.5)
        path = layout.integrate_path(dmp, theta, 0.002, theta[layout.tau] + SETTLE_TIME)
        poses.append(path[knot_indices(len(path))])
    poses = np.concatenate(poses)
    position, rotation = frame(poses)
    start = np.repeat(start_configuration(layout)[None], len(poses), axis=0)
    q, pe, oe = solve_many(ik, chain, position, rotation, start, max_iters=15, tol=1e-4)
    ok = (pe < 1e-4) & (oe < 1e-4)
    coef, *_ = np.linalg.lstsq(_features(poses[ok]), q[ok], rcond=None)
    return lambda p: _features(p) @ coef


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
        self.chain = ArmChain()
        self._knot_frame = _knot_frame(layout)
        self._predict = ik_predictor(layout)
        self.q_start = start_configuration(layout)
        self.dt = self.model.opt.timestep
        self._gravity = float(-self.model.opt.gravity[2])
        self._ctrl_low, self._ctrl_high = self.model.actuator_ctrlrange.T.copy()
        self.force_limit = self.model.jnt_actfrcrange[[self.model.joint(n).id for n in ARM_JOINTS], 1]
        # Rollouts run on the calling thread (threads: one simulator each, throwing_env.batch).
        self._rollout = rollout.Rollout(nthread=0)
        self._datas = [mujoco.MjData(self.model)]
        self._nq, self._nv = self.model.nq, self.model.nv
        self._nsens = self.model.nsensordata  # rows: state, then sensordata (cup first)
        # Row columns of the ball's position and linear velocity (a row starts with the time).
        self._ball_columns = (1 + self.ids.ball_qpos, 1 + self._nq + self.ids.ball_dof)
        self.initial_state = self._settled_state()
        # Columns of a row (state, then sensordata) that executed_limits reads, and their limits.
        self._limit_columns = np.concatenate(
            [1 + self._nq + self.ids.arm_dof, len(self.initial_state) + self.ids.torque_sensor]
        )
        self._limits = np.concatenate([VELOCITY_LIMITS, self.force_limit])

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
        error. A gap's other damping is not compensated."""
        ctrl = q_ref + ((self.gains.kv + MODELLED_JOINT_DAMPING) / self.gains.kp) * qd_ref
        np.maximum(ctrl, self._ctrl_low, out=ctrl)
        return np.minimum(ctrl, self._ctrl_high, out=ctrl)

    # ---------------------------------------------------------------- planning
    def plan(self, theta: np.ndarray, rng: np.random.Generator | None = None):
        """Joint references for ``theta``: ``(times, q_ref, qd_ref, ik_error, cartesian_traj)``
        or raises ``_Invalid``."""
        plan = self.plan_many(np.asarray(theta, dtype=float)[None], [rng])[0]
        if isinstance(plan, _Invalid):
            raise plan
        return plan

    def plan_many(self, thetas: np.ndarray, rngs) -> list:
        """:meth:`plan` for a batch: one plan tuple or ``_Invalid`` per throw.

        The IK of every knot of every throw runs as one vectorised solve (each knot iterates
        on its own until it converges), so a throw's plan does not depend on the batch."""
        layout, dt = self.layout, self.dt
        noisy = self.physics.execution_noise > 0
        paths, knots, poses = [], [], []
        for theta, rng in zip(thetas, rngs, strict=True):
            tau = float(theta[layout.tau])
            if rng is not None and noisy:
                tau *= 1.0 + self.physics.execution_noise * rng.standard_normal()
                theta = theta.copy()
                theta[layout.tau] = tau
            path = layout.integrate_path(self.dmp, theta, dt, tau + SETTLE_TIME)
            k = knot_indices(len(path))
            paths.append(path)
            knots.append(k)
            poses.append(path[k])
        counts = [len(k) for k in knots]
        poses = np.concatenate(poses)
        position, rotation = self._knot_frame(poses)
        q, pos_err, rot_err = solve_many(
            self.ik, self.chain, position, rotation, self._predict(poses), max_iters=25, tol=1e-4
        )
        out = []
        for i, (path, k) in enumerate(zip(paths, knots, strict=True)):
            lo, hi = sum(counts[:i]), sum(counts[: i + 1])
            pe, oe = pos_err[lo:hi], rot_err[lo:hi]
            times = np.arange(len(path)) * dt
            bad = np.flatnonzero((pe > IK_POSITION_TOL) | (oe > IK_ORIENTATION_TOL))
            if len(bad):
                j = bad[0]
                out.append(
                    _Invalid(
                        "ik_failure",
                        f"pose at t = {times[k[j]]:.3f} s unreachable "
                        f"(IK error {pe[j]:.3g} m, {oe[j]:.3g} rad)",
                    )
                )
                continue
            q_ref, qd_ref = clamped_spline(len(path), dt, q[lo:hi])
            rng = rngs[i]
            if rng is not None and noisy:
                bump = np.sin(np.pi * times / times[-1])[:, None]
                q_ref = q_ref + 0.1 * self.physics.execution_noise * rng.standard_normal(7) * bump
            out.append((times, q_ref, qd_ref, float(max(pe.max(), oe.max())), path))
        return out

    # -------------------------------------------------------------- execution
    def execute(
        self,
        theta: np.ndarray,
        target: np.ndarray,
        rng: np.random.Generator | None = None,
        record: bool = False,
    ) -> ThrowResult:
        """Throw ``theta`` (already validated and inside the bounds) at ``target``."""
        return self.execute_many(
            np.asarray(theta, dtype=float)[None], np.asarray(target)[None], [rng], record
        )[0]

    def execute_many(self, thetas, targets, rngs=None, record: bool = False) -> list[ThrowResult]:
        """Throws ``thetas`` ``(B, 76)`` at ``targets`` ``(B, 2)``, simulated together in
        ``mujoco.rollout`` calls on the calling thread. A throw's result does not depend on
        the others in the batch: :meth:`execute` is a batch of one."""
        return self.finish(self.prepare(thetas, targets, rngs), record)

    def prepare(self, thetas, targets, rngs=None) -> tuple:
        """The planning half of :meth:`execute_many` (Python, holds the GIL): plans, limit
        checks and controls. :meth:`finish` simulates them (mostly in MuJoCo, without the GIL)."""
        thetas = np.asarray(thetas, dtype=float)
        targets = np.asarray(targets, dtype=float).reshape(len(thetas), 2)
        rngs = [None] * len(thetas) if rngs is None else list(rngs)
        results: list[ThrowResult | None] = [None] * len(thetas)
        runs = []  # (index, ctrl, plan, velocity_ratio, start state, rng)
        for i, plan in enumerate(self.plan_many(thetas, rngs)):
            if isinstance(plan, _Invalid):
                results[i] = _invalid_result(plan.reason, plan.detail)
                continue
            times, q_ref, qd_ref, ik_error, path = plan
            velocity_ratio = float(np.max(np.abs(qd_ref) / VELOCITY_LIMITS))
            if velocity_ratio > 1.0:
                joint = int(np.argmax(np.max(np.abs(qd_ref) / VELOCITY_LIMITS, axis=0)))
                results[i] = _invalid_result(
                    "velocity_limit",
                    f"{ARM_JOINTS[joint]} needs {velocity_ratio:.2f} x its velocity limit",
                    velocity_ratio=velocity_ratio,
                    ik_error=ik_error,
                )
                continue
            ctrl = self.controls(q_ref, qd_ref)
            runs.append((i, ctrl, plan, velocity_ratio, self.start_state(rngs[i]), rngs[i]))
        return results, runs, targets

    def finish(self, prepared: tuple, record: bool = False) -> list[ThrowResult]:
        """Simulate and evaluate what :meth:`prepare` planned."""
        results, runs, targets = prepared
        for i, ctrl, plan, velocity_ratio, start, rng in runs:
            states, landing = self._simulate_one(ctrl, targets[i], start)
            times, q_ref, _, ik_error, path = plan
            results[i] = self._evaluate(
                states, q_ref, times, targets[i], landing, velocity_ratio, ik_error, path, record, rng
            )
        return results

    def _evaluate(self, states, q_ref, times, target, landing, velocity_ratio, ik_error, path, record, rng):
        """The one evaluation of rolled-out states, for single and batched throws alike."""
        # A sum is finite iff every entry is (at these magnitudes): one fast reduction.
        if not np.isfinite(states.sum()) or np.abs(states[:, 1 + self._nq : -self._nsens]).max() > 1e3:
            return _invalid_result(
                "unstable", "the simulation diverged", velocity_ratio=velocity_ratio, ik_error=ik_error
            )
        return self._result(states, q_ref, times, target, landing, ik_error, path, record, rng)

    def _simulate_one(self, ctrl: np.ndarray, target: np.ndarray, start: np.ndarray):
        """Roll out a throw's swing and then its held end pose until its ball comes down:
        ``(rows, landing)``, rows being the state after each step followed by the sensordata
        (cup position, then the arm joints' total torques), landing as :meth:`_find_landing`.

        The swing is one ``mujoco.rollout`` call; the flight then runs in calls sized by the
        ball's ballistic time to the target height (a few steps of overshoot instead of a
        fixed segment's). Each call continues from the last one's constraint-solver warm
        start, so the rows are bit-identical to one uninterrupted rollout whatever the calls'
        lengths: a throw's result depends on nothing but the throw."""
        nstate = len(self.initial_state)
        limit = len(ctrl) + int(np.ceil(MAX_FLIGHT_TIME / self.dt))
        rows = np.empty((limit, nstate + self._nsens))
        warmstart, start_row, end = None, 0, len(ctrl)
        while True:
            seg = np.empty((end - start_row, self.model.nu))
            swing = ctrl[start_row:end]
            seg[: len(swing)], seg[len(swing) :] = swing, ctrl[-1]
            warmstart = self.rollout_rows(start, seg, rows[start_row:end], warmstart)
            first = max(start_row - 1, 0)  # the last row before this call, if any
            found = self._find_landing(rows[first:end], target)
            if found is not None:
                return rows[:end], (found[0] + first, found[1])
            if end >= limit:
                return rows[:end], None
            start, start_row = rows[end - 1, :nstate], end
            end = min(limit, end + self._flight_steps(rows[end - 1], target))

    def _flight_steps(self, row: np.ndarray, target: np.ndarray) -> int:
        """Steps to roll next: to just past the ballistic crossing of the target height (or
        the floor) if the ball has left the cup, else ``SEGMENT``."""
        (i, j), c = self._ball_columns, len(row) - self._nsens
        x, y, z = row[i : i + 3].tolist()
        cx, cy, cz = row[c : c + 3].tolist()
        if (x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2 < RELEASE_DISTANCE**2:
            return SEGMENT
        vz = float(row[j + 2])
        height = float(target[1]) if z >= target[1] else self.physics.ball_radius + 1e-3
        t = (vz + math.sqrt(max(vz * vz + 2.0 * self._gravity * (z - height), 0.0))) / self._gravity
        return min(max(math.ceil(t / self.dt) + 2, 1), SEGMENT)

    def rollout_rows(
        self, state: np.ndarray, ctrl: np.ndarray, out: np.ndarray, warmstart: np.ndarray | None = None
    ) -> np.ndarray:
        """Roll out ``ctrl`` ``(T, nu)`` from ``state`` (``mjSTATE_FULLPHYSICS``) into ``out``
        ``(T, nstate + nsensordata)`` rows: the state after each step, then its sensordata.
        ``warmstart`` is the constraint solver's warm start that the previous call returned
        (``None``: a cold start); passing it on makes consecutive calls bit-identical to one
        long rollout. Returns the warm start after the last step. The one place physics runs."""
        n, nstate = len(ctrl), len(state)
        states = np.empty((1, n, nstate))
        sensors = np.empty((1, n, self._nsens))
        kwargs = {} if warmstart is None else {"initial_warmstart": warmstart[None]}
        self._rollout.rollout(
            [self.model],
            self._datas,
            state[None],
            ctrl[None],
            nstep=n,
            skip_checks=True,
            state=states,
            sensordata=sensors,
            **kwargs,
        )
        out[:, :nstate], out[:, nstate:] = states[0], sensors[0]
        return self._datas[0].qacc_warmstart.copy()

    def _ball(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ball position and linear velocity ``(T, 3)`` each, views into rows."""
        i, j = self._ball_columns
        return states[:, i : i + 3], states[:, j : j + 3]

    def _find_landing(self, states: np.ndarray, target: np.ndarray) -> tuple[int, float] | None:
        """Index and fraction of the first step where the ball comes down through the target
        height (or reaches the floor); ``None`` if it has not yet. Release is judged later, in
        :meth:`_result`: a ball that never left the cup cannot come down through the height."""
        height = target[1]
        floor = self.physics.ball_radius + 1e-3
        height_column = self._ball_columns[0] + 2
        if len(states) < 2 or states[1:, height_column].min() >= max(height, floor):  # the common case
            return None
        ball, vel = self._ball(states)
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
        """Limits measured on the executed motion (rows of :meth:`rollout_rows`, any length): peak joint
        velocity / URDF limit, peak total joint torque / URDF effort limit (<= 1: the clamp
        bounds it), the fraction of steps with some joint at the clamp, the longest total time
        one joint spent there, and the reason the throw is invalid (``""`` if none)."""
        # One gather of the arm's joint velocities and total torques, over their limits.
        ratio = np.abs(states[:, self._limit_columns]) / self._limits
        velocity, torque = ratio[:, :7], ratio[:, 7:]
        peak = ratio.max(axis=0)
        at_clamp = torque >= 1.0 - 1e-9
        clamped_steps = at_clamp.sum(axis=0)
        saturation_time = float(clamped_steps.max() * self.dt)
        out = {
            "velocity_limit_ratio": float(peak[:7].max()),
            "torque_limit_ratio": float(peak[7:].max()),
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
            j = int(np.argmax(clamped_steps))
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


def _knot_frame(layout: PlanarThrowLayout):
    """Maps planar poses ``(K, 3)`` to hand positions ``(K, 3)`` and rotations ``(K, 3, 3)``."""
    base = np.empty(9)
    mujoco.mju_quat2Mat(base, np.asarray(layout.base_quaternion, dtype=float))
    base = base.reshape(3, 3)

    def frame(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        rot = np.zeros((len(poses), 3, 3))
        rot[:, 0, 0], rot[:, 0, 2], rot[:, 1, 1], rot[:, 2, 0], rot[:, 2, 2] = c, s, 1.0, -s, c
        position = np.stack([poses[:, 0], np.full(len(poses), layout.plane_y), poses[:, 1]], axis=-1)
        return position, rot @ base

    return frame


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
