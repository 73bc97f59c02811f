r"""Forward dynamics of robots with constant M, C = 0 and constant g, in one compiled call.

For every agent i of a run of agents sharing such a robot (every joint prismatic:
:attr:`fleet.robot.Robot.constant_mass`),

.. math::  \ddot q_i = M^{-1} (\tau_i + d_i - f_i - g), \qquad
           \texttt{ACC}[i] = (\texttt{TD}[i] - g)\, M^{-T},

with ``TD`` (k, n) the applied generalised forces, ``minv_t`` = M⁻ᵀ (n, n) and g (n,)
computed once (:class:`fleet.plant.plant.Plant`). A compiled loop: numpy's ``subtract``
and ``matmul`` on rows of two or three entries cost about 0.6 µs each, this call 0.3 µs.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, error_model="numpy")
def constant_mass_acceleration(TD: np.ndarray, g: np.ndarray, minv_t: np.ndarray,
                               ACC: np.ndarray) -> None:  # pragma: no cover
    """ACC = (TD − g) M⁻ᵀ for rows TD, ACC (k, n); g (n,), minv_t (n, n)."""
    k, n = TD.shape
    for i in range(k):
        for c in range(n):
            acc = 0.0
            for r in range(n):
                acc += (TD[i, r] - g[r]) * minv_t[r, c]
            ACC[i, c] = acc
