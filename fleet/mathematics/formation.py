r"""The formation's energy and error: the terms of (18) that the control law (14) (below) descends.

The law itself is implemented once, in :func:`fleet.controller.kernels.control` (called by
:class:`fleet.controller.law.FleetLaw`); ``tests/oracle.py`` keeps its readable per-agent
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

import numpy as np


def formation_energy(X, target, offsets, edges, k: float) -> float:
    r""":math:`\tfrac12 k (\|x_0 - x^*\|^2 + \sum_{(i,j)\in E}\|\tilde x_i - \tilde x_j\|^2)`."""
    X = np.asarray(X, dtype=float)
    Xt = X - offsets
    e = float(np.sum((X[0] - target) ** 2))
    if len(edges):
        ij = np.asarray(edges, dtype=np.intp).reshape(-1, 2)
        e += float(np.sum((Xt[ij[:, 0]] - Xt[ij[:, 1]]) ** 2))
    return 0.5 * k * e


def formation_error(X, target, offsets, edges) -> float:
    r"""``||S X̃ - E*||``: distance of the formation from its goal (master at x*, offsets kept)."""
    return math.sqrt(2.0 * formation_energy(X, target, offsets, edges, 1.0))
