"""Rigid placements of robot bases in the world frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from .errors import RobotError


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Placement:
    """World placement of a robot base: ``p_world = rotation @ p_base + position``.

    Attributes:
        position: base origin in the world frame [m], shape (3,).
        rotation: rotation matrix world_R_base, shape (3, 3), orthonormal, det +1.
    """

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        p = np.asarray(self.position, dtype=float)
        r = np.asarray(self.rotation, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise RobotError(f"base position must be 3 finite numbers [m], got {self.position!r}")
        if r.shape != (3, 3) or not np.all(np.isfinite(r)):
            raise RobotError(f"base rotation must be a 3x3 matrix, got shape {r.shape}")
        err = np.abs(r.T @ r - np.eye(3)).max()
        if err > 1e-6 or np.linalg.det(r) < 0:
            raise RobotError(
                "base rotation is not a rotation matrix (needs R^T R = I and det R = +1; "
                f"|R^T R - I| = {err:.3g}, det = {np.linalg.det(r):.3g}); "
                "give 'rpy' angles [rad] or a unit 'quaternion' instead"
            )
        object.__setattr__(self, "position", _readonly(p))
        object.__setattr__(self, "rotation", _readonly(r))

    @classmethod
    def from_rpy(cls, position=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> Placement:
        """Placement from roll-pitch-yaw angles [rad] (URDF convention, R = Rz Ry Rx)."""
        rpy = np.asarray(rpy, dtype=float)
        if rpy.shape != (3,):
            raise RobotError(f"rpy must be 3 angles [rad], got {rpy.tolist()!r}")
        return cls(np.asarray(position, dtype=float), pin.rpy.rpyToMatrix(rpy))

    @classmethod
    def from_quaternion(cls, position=(0.0, 0.0, 0.0), quaternion=(0, 0, 0, 1)) -> Placement:
        """Placement from a unit quaternion given as (x, y, z, w)."""
        qv = np.asarray(quaternion, dtype=float)
        if qv.shape != (4,) or abs(np.linalg.norm(qv) - 1.0) > 1e-6:
            raise RobotError(
                f"quaternion must be 4 numbers (x, y, z, w) of unit norm, got {qv.tolist()!r}"
            )
        quat = pin.Quaternion(qv[3], qv[0], qv[1], qv[2])
        return cls(np.asarray(position, dtype=float), quat.toRotationMatrix())

    def to_se3(self) -> pin.SE3:
        """The placement as a Pinocchio ``SE3`` (a copy)."""
        return pin.SE3(np.array(self.rotation), np.array(self.position))

    def apply(self, p_base: np.ndarray) -> np.ndarray:
        """Map points from the base frame to the world frame, shape (..., 3)."""
        return p_base @ self.rotation.T + self.position


IDENTITY = Placement()
