r"""The avoidance function of eq. (2) and its force coefficient: the one implementation (Numba).

For a pair at squared distance :math:`d^2` [m²], sensing radius R and avoidance radius r [m],

.. math::  V(d^2) = \Big(\frac{d^2 - R^2}{d^2 - r^2}\Big)^2, \qquad
           c(d^2) = \frac{4 (R^2 - r^2)(d^2 - R^2)}{(d^2 - r^2)^3} \quad (r < d < R),

with :math:`\partial V_{ij}/\partial x_i = c\,(x_i - x_j)`, V = c = 0 for d ≥ R.

**Inside the avoidance radius (d ≤ r)** the barrier is infinite: :func:`potential` returns
``+inf``. The force coefficient is **clamped** to its value at
:math:`d^2_c = r^2 (1 + \epsilon)`, ε = :data:`CLAMP` = 1e-9 (d just above r), for every
:math:`d^2 < d^2_c`: finite, negative, so the push stays repulsive (points apart) and the
controller never outputs NaN. Its size, :math:`\approx -4 (R^2 - r^2)^2/(\epsilon^3 r^6)`,
saturates any torque limit. A force that needs a distance along the pair's direction (bodies:
κ c d n) uses :func:`force_distance`, d clamped the same way.

The functions are compiled with ``numba.njit`` and called by the point kernel
(:func:`fleet.controller.kernels.control`), the body kernel
(:func:`fleet.bodies.capsule_kernel.capsule_forces`) and, element-wise through
:func:`coefficients` / :func:`potentials`, by the array functions of
:mod:`fleet.mathematics.avoidance` (the oracle's path): every caller gets the same numbers.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Relative clamp of d² above r² for the force coefficient inside (and at) the avoidance radius.
CLAMP = 1e-9

_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)


@_jit
def coefficient(d2: float, R2: float, r2: float) -> float:  # pragma: no cover - compiled
    """c(d²) [1/m²] (module docstring): 0 for d² ≥ R², clamped at d² = r²(1 + :data:`CLAMP`) below."""
    if d2 >= R2:
        return 0.0
    d2c = max(d2, r2 * (1.0 + CLAMP))
    q = d2c - r2
    return 4.0 * (R2 - r2) * (d2c - R2) / (q * q * q)


@_jit
def potential(d2: float, R2: float, r2: float) -> float:  # pragma: no cover - compiled
    """V(d²) of eq. (2): 0 for d² ≥ R², +inf for d² ≤ r²."""
    if d2 >= R2:
        return 0.0
    if d2 <= r2:
        return math.inf
    f = (d2 - R2) / (d2 - r2)
    return f * f


@_jit
def force_distance(d: float, r: float) -> float:  # pragma: no cover - compiled
    """d [m] where d > r√(1 + CLAMP), else r√(1 + CLAMP): the distance :func:`coefficient` is evaluated at."""
    dc = r * math.sqrt(1.0 + CLAMP)
    return d if d > dc else dc


@_jit
def _coefficients(d2, R2, r2, out):  # pragma: no cover - compiled
    for k in range(d2.shape[0]):
        out[k] = coefficient(d2[k], R2, r2)


@_jit
def _potentials(d2, R2, r2, out):  # pragma: no cover - compiled
    for k in range(d2.shape[0]):
        out[k] = potential(d2[k], R2, r2)


def coefficients(d2: np.ndarray, R2: float, r2: float) -> np.ndarray:
    """:func:`coefficient` of every entry of d² (any shape) [1/m²]."""
    d2 = np.asarray(d2, dtype=float)
    out = np.empty(d2.size)
    _coefficients(np.ascontiguousarray(d2).reshape(-1), float(R2), float(r2), out)
    return out.reshape(d2.shape)


def potentials(d2: np.ndarray, R2: float, r2: float) -> np.ndarray:
    """:func:`potential` of every entry of d² (any shape)."""
    d2 = np.asarray(d2, dtype=float)
    out = np.empty(d2.size)
    _potentials(np.ascontiguousarray(d2).reshape(-1), float(R2), float(r2), out)
    return out.reshape(d2.shape)
