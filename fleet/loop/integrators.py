r"""Fixed-step integrators over a state with a manifold part.

A *system* provides ``rates(t, y) -> (ẏ, info)`` and ``advance(y, ẏ, h) = y ⊕ h ẏ``
(Pinocchio's integrate on configurations with nq ≠ nv). The state layout is
``y = [q, q̇, δ]`` with tangent rate ``ẏ = [q̇, q̈, δ̇]`` (see :mod:`fleet.loop.system`).

- ``rk4``: classical Runge-Kutta, 4 evaluations per step, local error O(h⁵).
- ``semi_implicit_euler``: q̇ₖ₊₁ = q̇ₖ + h q̈ₖ, qₖ₊₁ = qₖ ⊕ h q̇ₖ₊₁, δₖ₊₁ = δₖ + h δ̇ₖ;
  1 evaluation per step, symplectic for the mechanical part.
"""

from __future__ import annotations

import numpy as np

from ..controller.kernels import rk4_finish, sie_update

INTEGRATORS = ("rk4", "semi_implicit_euler", "scipy")
EVALS_PER_STEP = {"rk4": 4, "semi_implicit_euler": 1}


def rk4_step(system, t: float, y: np.ndarray, h: float, k1: np.ndarray) -> np.ndarray:
    """One RK4 step from (t, y) given ``k1 = ẏ(t, y)``."""
    rates, advance, half = getattr(system, "_rates", None) or system.rates, system.advance, 0.5 * h
    k2 = rates(t + half, advance(y, k1, half))[0]
    k3 = rates(t + half, advance(y, k2, half))[0]
    k4 = rates(t + h, advance(y, k3, h))[0]
    if getattr(system, "euclidean", False):  # the operations below and advance's, in one compiled call
        return rk4_finish(y, k1, k2, k3, k4, h)
    # (k1 + 2 (k2 + k3) + k4) / 6, in place
    k2 += k3
    k2 *= 2.0
    k2 += k1
    k2 += k4
    k2 /= 6.0
    return advance(y, k2, h)


def semi_implicit_euler_step(system, t: float, y: np.ndarray, h: float, k1: np.ndarray) -> np.ndarray:
    """One semi-implicit (symplectic) Euler step from (t, y) given ``k1 = ẏ(t, y)``."""
    nv = system.nv_total
    if getattr(system, "euclidean", False):  # y + h k1, then q + h q̇ + h² q̈ = q + h (q̇ + h q̈)
        return sie_update(y, k1, h, nv)
    dy = k1.copy()
    v = dy[:nv]  # the position moves with the *new* velocity: q̇ + h q̈
    np.multiply(k1[nv : 2 * nv], h, out=v)
    v += k1[:nv]
    return system.advance(y, dy, h)


STEPPERS = {"rk4": rk4_step, "semi_implicit_euler": semi_implicit_euler_step}
