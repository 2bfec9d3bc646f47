"""Inverse kinematics of TALOS's left arm with pinocchio.

The task is the full 6-D pose of the hand frame (``gripper_left_base_link``) in the
``base_link`` frame; the seven arm joints are redundant by one, and the null space pulls
them towards the middle of their ranges (as in the paper, section 3.1). The solver is damped
least squares, warm-started along a trajectory.
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dposv

from throwing_env.robot import ARM_JOINTS, talos_urdf_path

HAND_FRAME = "gripper_left_base_link"


@functools.cache
def arm_model() -> tuple[pin.Model, int]:
    """The 7-joint arm model (others locked at zero) and the hand frame id."""
    full = pin.buildModelFromUrdf(str(talos_urdf_path()))
    lock = [full.getJointId(n) for n in full.names[1:] if n not in ARM_JOINTS]
    arm = pin.buildReducedModel(full, lock, pin.neutral(full))
    names = list(arm.names[1:])
    if names != list(ARM_JOINTS):
        raise RuntimeError(f"unexpected arm joints {names}")
    return arm, arm.getFrameId(HAND_FRAME)


class ArmIK:
    """Damped least-squares IK with a null-space pull to mid-range."""

    def __init__(self, damping: float = 1e-6, null_gain: float = 0.2, tol: float = 1e-5) -> None:
        self.model, self.frame = arm_model()
        self.data = self.model.createData()
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.mid = 0.5 * (self.lower + self.upper)
        # Null-space pull per joint, normalised by its range: joints with a small range are
        # pulled as hard (in relative terms) as wide ones.
        span = self.upper - self.lower
        self.pull_scale = (span.min() / span) ** 2
        self.damping, self.null_gain, self.tol = damping, null_gain, tol
        self._diag = np.diag_indices(6)

    def forward(self, q: np.ndarray) -> pin.SE3:
        """Hand pose in the ``base_link`` frame."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame].copy()

    def step(
        self, q: np.ndarray, position: np.ndarray, rotation: np.ndarray
    ) -> tuple[np.ndarray, float, float]:
        """One damped least-squares step towards the pose; returns new q and the pre-step errors."""
        jac = pin.computeFrameJacobian(self.model, self.data, q, self.frame, pin.LOCAL_WORLD_ALIGNED)
        current = self.data.oMf[self.frame]
        err = np.empty(6)
        err[:3] = position - current.translation
        err[3:] = pin.log3(rotation @ current.rotation.T)
        gram = jac @ jac.T
        gram[self._diag] += self.damping
        pull = self.null_gain * self.pull_scale * (self.mid - q)
        # dq = J+ err + (I - J+ J) pull, with the damped pseudo-inverse J+ = J^T (J J^T + l I)^-1;
        # LAPACK's Cholesky solve directly: numpy.linalg.solve's overhead dominates at 6 x 6.
        _, x, _ = dposv(gram, err - jac @ pull)
        dq = pull + jac.T @ x
        q = np.clip(q + dq, self.lower, self.upper)
        return q, float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:]))

    def solve(
        self,
        position: np.ndarray,
        rotation: np.ndarray,
        q0: np.ndarray,
        max_iters: int = 50,
        min_iters: int = 1,
        tol: float | None = None,
    ) -> tuple[np.ndarray, float, float]:
        """Iterate :meth:`step` from ``q0`` until within ``tol`` (m and rad; default the
        solver's) after at least ``min_iters`` steps."""
        tol = self.tol if tol is None else tol
        q = q0
        for i in range(max_iters):
            q_next, pe, oe = self.step(q, position, rotation)
            if pe < tol and oe < tol and i >= min_iters:
                return q, pe, oe
            q = q_next
        pe, oe = self.pose_error(q, position, rotation)
        return q, pe, oe

    def pose_error(self, q: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> tuple[float, float]:
        pin.framesForwardKinematics(self.model, self.data, q)
        current = self.data.oMf[self.frame]
        return (
            float(np.linalg.norm(position - current.translation)),
            float(np.linalg.norm(pin.log3(rotation @ current.rotation.T))),
        )


class ArmChain:
    """The arm's kinematic chain in plain numpy, vectorised over any leading batch of
    configurations: forward kinematics and the hand Jacobian of many ``q`` at once.

    Built from pinocchio's reduced model (joint placements, axes, hand frame placement) and
    tested against it to 1e-12. Pinocchio evaluates one configuration per Python call; the
    planner needs a few hundred per throw, where the per-call overhead is the cost.
    """

    def __init__(self) -> None:
        model, frame = arm_model()
        axes = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}
        self.axis_index = []
        for i in range(1, model.njoints):
            kind = model.joints[i].shortname()
            if kind not in axes or model.parents[i] != i - 1:
                raise RuntimeError(f"unexpected arm joint {kind} (parent {model.parents[i]})")
            self.axis_index.append(axes[kind])
        rotations = [model.jointPlacements[i].rotation for i in range(1, model.njoints)]
        self.translations = np.array([model.jointPlacements[i].translation for i in range(1, model.njoints)])
        # Placement times the joint rotation R_a(q) = P + cos q (I - P) + sin q [a]x (Rodrigues,
        # P = a a^T) is affine in (cos q, sin q): three constant matrices per joint, so the seven
        # local transforms of a batch are three array operations.
        fixed, cos, sin = [], [], []
        for rot, a in zip(rotations, self.axis_index, strict=True):
            axis = np.eye(3)[a]
            proj = np.outer(axis, axis)
            skew = np.cross(np.eye(3), axis)  # [a]x: skew @ v = a x v
            fixed.append(rot @ proj)
            cos.append(rot @ (np.eye(3) - proj))
            sin.append(rot @ skew)
        self._fixed, self._cos, self._sin = np.array(fixed), np.array(cos), np.array(sin)
        placement = model.frames[frame].placement
        if model.frames[frame].parentJoint != model.njoints - 1:
            raise RuntimeError("the hand frame is not on the last arm joint")
        self.hand_rotation, self.hand_translation = placement.rotation.copy(), placement.translation.copy()
        self.lower = model.lowerPositionLimit.copy()
        self.upper = model.upperPositionLimit.copy()

    def forward(self, q: np.ndarray, jacobian: bool = False):
        """Hand position ``(..., 3)`` and rotation ``(..., 3, 3)`` in ``base_link``; with
        ``jacobian=True`` also the ``(..., 6, 7)`` Jacobian (LOCAL_WORLD_ALIGNED: linear rows
        first, then angular)."""
        q = np.asarray(q, dtype=float)
        shape = q.shape[:-1]
        local = self._fixed + np.cos(q)[..., None, None] * self._cos + np.sin(q)[..., None, None] * self._sin
        n = len(self.axis_index)
        origins = np.empty((*shape, 3, n))
        axes = np.empty((*shape, 3, n))
        rot = local[..., 0, :, :]
        pos = np.broadcast_to(self.translations[0], (*shape, 3))
        for j, a in enumerate(self.axis_index):
            if j:
                pos = pos + rot @ self.translations[j]
                rot = rot @ local[..., j, :, :]
            origins[..., j] = pos
            axes[..., j] = rot[..., a]
        hand_pos = pos + rot @ self.hand_translation
        hand_rot = rot @ self.hand_rotation
        if not jacobian:
            return hand_pos, hand_rot
        jac = np.concatenate([np.cross(axes, hand_pos[..., :, None] - origins, axis=-2), axes], axis=-2)
        return hand_pos, hand_rot, jac


def log3(rotation: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` of rotation matrices ``(..., 3, 3)`` (pinocchio's log3,
    vectorised; exact away from a half turn, where the planner's errors never are)."""
    r = rotation
    cos = np.clip(0.5 * (r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2] - 1.0), -1.0, 1.0)
    angle = np.arccos(cos)
    skew = np.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1
    )
    sin = np.sin(angle)
    small = sin < 1e-9
    factor = np.where(small, 0.5 + angle**2 / 12.0, angle / (2.0 * np.where(small, 1.0, sin)))
    return factor[..., None] * skew


def solve_many(
    ik: ArmIK,
    chain: ArmChain,
    position: np.ndarray,
    rotation: np.ndarray,
    q0: np.ndarray,
    max_iters: int = 25,
    tol: float = 1e-4,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:meth:`ArmIK.solve` (``min_iters=0``) for ``K`` poses at once, vectorised over them.

    Every pose iterates the same damped least-squares step with the same null-space pull
    until it is within ``tol`` (then it stops and keeps its ``q``) or ``max_iters`` steps;
    each row's arithmetic is independent of the others. Returns ``q`` ``(K, 7)`` and the
    position and orientation errors ``(K,)`` at it."""
    q = np.clip(np.asarray(q0, dtype=float), ik.lower, ik.upper)
    n = len(q)
    pe, oe = np.empty(n), np.empty(n)
    active = np.arange(n)
    eye = ik.damping * np.eye(6)
    for it in range(max_iters + 1):
        qa = q[active]
        p, r, jac = chain.forward(qa, jacobian=True)
        err = np.concatenate([position[active] - p, log3(rotation[active] @ np.swapaxes(r, -1, -2))], axis=-1)
        pe[active] = np.linalg.norm(err[:, :3], axis=-1)
        oe[active] = np.linalg.norm(err[:, 3:], axis=-1)
        todo = (pe[active] >= tol) | (oe[active] >= tol)
        if it == max_iters or not todo.any():
            break
        active, qa, err, jac = active[todo], qa[todo], err[todo], jac[todo]
        pull = ik.null_gain * ik.pull_scale * (ik.mid - qa)
        jt = np.swapaxes(jac, -1, -2)
        x = np.linalg.solve(jac @ jt + eye, (err - (jac @ pull[..., None])[..., 0])[..., None])
        q[active] = np.clip(qa + pull + (jt @ x)[..., 0], ik.lower, ik.upper)
    return q, pe, oe
