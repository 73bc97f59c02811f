r"""Disturbance observers (paper Section II-C, with SPEC section 2's corrections).

Both observers estimate the input disturbance ``d`` of one agent,

.. math::  M(q)\ddot q + C(q,\dot q)\dot q + g(q) = \tau + d,

as :math:`\hat d = \delta + p(q, \dot q)` with an internal state ``δ`` of
shape (nv,) whose rate is given below. The controller (:class:`fleet.controller.law.FleetLaw`)
owns ``δ`` and evaluates p and δ̇ in its compiled kernels (:mod:`fleet.controller.kernels`;
their readable form is ``tests/oracle.py``); the observer objects here are the
parameters, validated, and the bounds the theory derives from them (η, c, c·ω).

Simple observer (assumes ḋ = 0), gain ``s > 0``:

.. math::
    p = s\dot q,\qquad
    \dot\delta = -L(\delta + p) + L(C\dot q + g - \tau),\quad L = s M^{-1}
    \;\Rightarrow\; \dot e = -s M^{-1} e,\quad
    \|e(t)\| \le \|e(0)\| e^{-s t/\bar\sigma}.

Advanced observer (no assumption on ḋ), constant ``L`` with eigenvalues of
positive real part, design function ``r(q)`` (paper: ``r(q) = q``):

.. math::
    p = L M(q)\dot q + r(q),\qquad
    \dot\delta = -L\delta - \Big(L\frac{\partial (M\dot q)}{\partial q}
                 + \frac{\partial r}{\partial q}\Big)\dot q + L(C\dot q + g - p - \tau)
    \;\Rightarrow\; \dot e = -L e + \dot d,\quad
    \limsup\|e\| \le c\,\sup\|\dot d\|,\quad c = \int_0^\infty\|e^{-Lt}\|dt.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..arrays import readonly
from ..errors import FleetError


def decay_integral(L: np.ndarray) -> float:
    r"""``c = ∫_0^∞ ||exp(-L t)||_2 dt`` for a matrix with eigenvalues of positive real part.

    Closed form ``1/λ_min(L)`` for symmetric positive-definite ``L``;
    otherwise adaptive quadrature of the spectral norm of ``expm(-L t)``.
    """
    L = np.asarray(L, dtype=float)
    eig = np.linalg.eigvals(L)
    if np.any(eig.real <= 0):
        raise FleetError(f"observer matrix L must have eigenvalues with positive real part, got {eig}")
    if np.allclose(L, L.T, atol=1e-12):
        return 1.0 / float(np.min(np.linalg.eigvalsh(L)))
    import scipy.integrate  # imported here: ~1 s, only for non-symmetric L
    import scipy.linalg

    slow = float(np.min(eig.real))

    def norm_at(t: float) -> float:
        return float(np.linalg.norm(scipy.linalg.expm(-L * t), 2))

    horizon = 60.0 / slow
    val, _ = scipy.integrate.quad(norm_at, 0.0, horizon, limit=400)
    return float(val)


@dataclass(frozen=True)
class NoObserver:
    """No estimate: ``d̂ = 0`` (for comparisons)."""

    kind: str = field(default="none", init=False)
    needs_mass_terms: bool = field(default=False, init=False)


@dataclass(frozen=True)
class SimpleObserver:
    """Simple disturbance observer with gain ``s`` [1/s · kg m²]; ``L = s M(q)^{-1}``.

    Attributes:
        s: observer gain, > 0. Lemma 1 (‖e‖ decays) needs only M ≻ 0: d/dt ‖e‖² = −2s eᵀM⁻¹e ≤ −2(s/σ̄)‖e‖²
            (the paper's 2sI − Ṁ ≻ 0 belongs to a Lyapunov function eᵀMe the argument does not use).
    """

    s: float
    kind: str = field(default="simple", init=False)
    needs_mass_terms: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.s) and self.s > 0):
            raise FleetError(f"simple observer gain s must be a positive number, got {self.s!r}")

    def error_rate_scale(self, sigma_max: float) -> float:
        """Guaranteed exponential decay rate ``s / σ̄`` [1/s] of ``||e||`` (σ̄ bounds ||M||)."""
        return self.s / sigma_max

    def eta(self, e0_bound: float, jump: float, jump_interval: float, sigma_max: float) -> float:
        r"""A bound η on ``||e(t)||`` for all t, for piecewise-constant disturbances.

        Between jumps ``||e||`` decays at least as ``exp(-s t/σ̄)``; a jump adds at most
        ``J``. With ``ρ = exp(-s T/σ̄)`` (T the shortest time between jumps) the error
        after the k-th jump obeys ``e_k ≤ ρ e_{k-1} + J``, hence
        ``||e|| ≤ max(E_0, J) / (1 - ρ)``; without jumps ``η = E_0``.
        """
        if jump <= 0 or not math.isfinite(jump_interval):
            return float(e0_bound)
        if not jump_interval > 0:
            raise FleetError(
                f"no finite bound eta exists: the disturbance jumps (by up to {jump:.4g}) can come "
                "arbitrarily close together (pulses of different periods or offsets); "
                "give eta as a number instead of 'auto'"
            )
        rho = math.exp(-self.s * jump_interval / sigma_max)
        if not rho < 1.0:  # s T / σ̄ underflows: the error does not visibly decay between jumps
            raise FleetError(
                f"no finite bound eta exists: the decay s T/sigma = {self.s:.4g} * "
                f"{jump_interval:.4g} / {sigma_max:.4g} between jumps is numerically zero "
                "(is ||M|| enormous?); "
                "raise s, or give eta as a number instead of 'auto'"
            )
        return float(max(e0_bound, jump) / (1.0 - rho))


@dataclass(frozen=True)
class AdvancedObserver:
    """Advanced disturbance observer with constant gain matrix ``L`` [1/s], shape (nv, nv).

    Attributes:
        L: gain matrix, eigenvalues with positive real part.
        r_design: ``"identity"`` for r(q) = q (the paper; needs nq == nv) or ``"zero"``.
    """

    L: np.ndarray
    r_design: str = "identity"
    kind: str = field(default="advanced", init=False)
    needs_mass_terms: bool = field(default=True, init=False)
    c: float = field(default=0.0, init=False)

    def __post_init__(self) -> None:
        L = np.atleast_2d(np.asarray(self.L, dtype=float))
        if L.shape[0] != L.shape[1] or not np.all(np.isfinite(L)):
            raise FleetError(f"advanced observer L must be a finite square matrix, got shape {L.shape}")
        if self.r_design not in ("identity", "zero"):
            raise FleetError(f"advanced observer r must be 'identity' or 'zero', got {self.r_design!r}")
        object.__setattr__(self, "L", readonly(L))
        object.__setattr__(self, "c", decay_integral(L))

    @property
    def uses_identity_r(self) -> bool:
        return self.r_design == "identity"

    def ultimate_bound(self, omega: float) -> float:
        """``c ω``: the ultimate bound on ||e|| when ||ḋ|| ≤ ω."""
        return self.c * omega


Observer = NoObserver | SimpleObserver | AdvancedObserver
