"""Rigid placements of robot bases in the world frame."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..arrays import readonly
from ..errors import RobotError

#: Largest |R^T R - I| accepted for a base rotation; smaller errors are projected away.
ROTATION_TOLERANCE = 1e-6


def _floats(value, what: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise RobotError(f"{what} must be numbers, got {value!r}") from exc


def _nearest_rotation(r: np.ndarray) -> np.ndarray:
    """The rotation closest to ``r`` in the Frobenius norm (polar factor, by SVD)."""
    u, _, vt = np.linalg.svd(r)
    return u @ vt


@dataclass(frozen=True, eq=False)
class Placement:
    """World placement of a robot base: ``p_world = rotation @ p_base + position``.

    A rotation within :data:`ROTATION_TOLERANCE` of orthonormal is projected onto
    SO(3), so ``rotation.T @ rotation = I`` holds to machine precision. Two
    placements are equal when their arrays are exactly equal.

    Attributes:
        position: base origin in the world frame [m], shape (3,).
        rotation: rotation matrix world_R_base, shape (3, 3), orthonormal, det +1.
    """

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        p = _floats(self.position, "base position")
        r = _floats(self.rotation, "base rotation")
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise RobotError(f"base position must be 3 finite numbers [m], got {p.tolist()!r}")
        if r.shape != (3, 3):
            raise RobotError(f"base rotation must be a 3x3 matrix, got shape {r.shape}")
        if not np.all(np.isfinite(r)):
            raise RobotError(f"base rotation must be finite, got {r.tolist()!r}")
        err = np.abs(r.T @ r - np.eye(3)).max()
        det = np.linalg.det(r)
        if err > ROTATION_TOLERANCE or det < 0:
            raise RobotError(
                "base rotation is not a rotation matrix (needs R^T R = I and det R = +1; "
                f"|R^T R - I| = {err:.3g}, det = {det:.3g}); "
                "give 'rpy' angles [rad] or a unit 'quaternion' instead"
            )
        if err > 1e-12:
            r = _nearest_rotation(r)
        object.__setattr__(self, "position", readonly(p))
        object.__setattr__(self, "rotation", readonly(r))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Placement):
            return NotImplemented
        return bool(
            np.array_equal(self.position, other.position)
            and np.array_equal(self.rotation, other.rotation)
        )

    def __hash__(self) -> int:
        return hash((self.position.tobytes(), self.rotation.tobytes()))

    @classmethod
    def from_rpy(cls, position=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> Placement:
        """Placement from roll-pitch-yaw angles [rad] (URDF convention, R = Rz Ry Rx)."""
        rpy = _floats(rpy, "rpy")
        if rpy.shape != (3,) or not np.all(np.isfinite(rpy)):
            raise RobotError(f"rpy must be 3 finite angles [rad], got {rpy.tolist()!r}")
        return cls(_floats(position, "base position"), pin.rpy.rpyToMatrix(rpy))

    @classmethod
    def from_quaternion(cls, position=(0.0, 0.0, 0.0), quaternion=(0, 0, 0, 1)) -> Placement:
        """Placement from a unit quaternion given as (x, y, z, w)."""
        qv = _floats(quaternion, "quaternion")
        if (
            qv.shape != (4,)
            or not np.all(np.isfinite(qv))
            or abs(np.linalg.norm(qv) - 1.0) > ROTATION_TOLERANCE
        ):
            raise RobotError(
                "quaternion must be 4 finite numbers (x, y, z, w) of unit norm, "
                f"got {qv.tolist()!r}"
            )
        quat = pin.Quaternion(qv[3], qv[0], qv[1], qv[2])
        quat.normalize()
        return cls(_floats(position, "base position"), quat.toRotationMatrix())

    def to_se3(self) -> pin.SE3:
        """The placement as a Pinocchio ``SE3`` (a copy)."""
        return pin.SE3(np.array(self.rotation), np.array(self.position))

    def apply(self, p_base: np.ndarray) -> np.ndarray:
        """Map points from the base frame to the world frame, shape (..., 3)."""
        return np.asarray(p_base, dtype=float) @ self.rotation.T + self.position


IDENTITY = Placement()
