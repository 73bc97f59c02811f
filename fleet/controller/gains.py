"""The gains of the control law (14) (SPEC section 2), validated when built."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import FleetError


@dataclass(frozen=True)
class ControlGains:
    """Gains of the control law (14).

    Attributes:
        b: joint damping [N m s/rad], > 0.
        k: formation stiffness [N/m in task space], > 0.
        boundary_layer: ε of the robust term [rad/s]; 0 is the paper's unit vector.
        gravity_compensation: add g(q) to the torque (exact, from Pinocchio).
        torque_limits: saturate τ at the URDF effort limits (breaks the guarantees).
    """

    b: float
    k: float
    boundary_layer: float = 0.0
    gravity_compensation: bool = True
    torque_limits: bool = False

    def __post_init__(self) -> None:
        for name in ("b", "k"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise FleetError(f"control gain {name} must be a positive number, got {val!r}")
        if not (math.isfinite(self.boundary_layer) and self.boundary_layer >= 0):
            raise FleetError(f"boundary_layer must be >= 0, got {self.boundary_layer!r}")
