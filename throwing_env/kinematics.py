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
