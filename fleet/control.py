r"""The cooperative control law (paper eq. (14), generalised as in SPEC section 2): gains and the formation's energy.

The law itself is implemented once, in :func:`fleet.kernels.control` (called by
:class:`fleet.law.FleetLaw`); ``tests/oracle.py`` keeps its readable per-agent
form (formation gradient, robust term) as the oracle it is checked against.

For agent i with tracked point x_i (joint space: x_i = q_i, J_i = I; task
space: x_i = world position of a frame, ẋ_i = J_i q̇_i):

.. math::
    \tau_i = g_i(q_i) - b\dot q_i
      - J_i^T\Big[\alpha_i k (x_i - x^*) + k\sum_{j\in N_i}(\tilde x_i - \tilde x_j)
      + \sum_j \frac{\partial V_{ij}}{\partial x_i}\Big]
      - \hat d_i - \rho_i \frac{\dot q_i}{\max(\|\dot q_i\|, \varepsilon)}

with :math:`\tilde x_i = x_i - c_i` (formation offsets), α_i = 1 for the master
(agent 0 here, agent 1 in the paper) only, and the robust term 0 when q̇_i = 0
(ε = 0 reproduces the paper's discontinuous unit vector). Avoidance gradients
act on every avoidance point of an agent (its tracked point and optional extra
frames) through that point's Jacobian.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import FleetError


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


def formation_energy(X, target, offsets, edges, k: float) -> float:
    r""":math:`\tfrac12 k (\|x_0 - x^*\|^2 + \sum_{(i,j)\in E}\|\tilde x_i - \tilde x_j\|^2)`."""
    Xt = X - offsets
    e = float(np.sum((X[0] - target) ** 2))
    for i, j in edges:
        e += float(np.sum((Xt[i] - Xt[j]) ** 2))
    return 0.5 * k * e


def formation_error(X, target, offsets, edges) -> float:
    r"""``||S X̃ - E*||``: distance of the formation from its goal (master at x*, offsets kept)."""
    return math.sqrt(2.0 * formation_energy(X, target, offsets, edges, 1.0))
