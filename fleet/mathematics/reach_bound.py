r"""How far an arm's joints can travel during a window of held torques, from the model's certified constants.

For the sampled controller on arms (M(q) varies, task space, body and cell barriers): over a window of
length T [s] from an exact state (q₀, q̇₀), with the torques τ_j held on its holds known, the plant
obeys M(q)q̈ + C(q, q̇)q̇ + g(q) = τ_j + d(t) (the nominal model: no friction, no model error). Its
kinetic energy K = ½q̇ᵀM(q)q̇ changes by the power of the forces alone (the Coriolis and centrifugal
forces do no work: Ṁ − 2C is skew), K̇ = q̇ᵀf with f = τ_j − g(q) + d, so E = √(2K) = ‖M^{1/2}q̇‖ obeys

.. math:: \dot E \le \|M^{-1/2} f\| \le \min\Big(\sum_k |F_{j,k}|\sqrt{\gamma_k},\ \frac{\|F_j\|}{\sqrt{\sigma}}\Big)
          + \frac{L_g Q(s) + \bar d}{\sqrt{\sigma}},

with F_j = τ_j − g(q₀) known, ‖g(q) − g(q₀)‖ ≤ L_g Q(s), Q(s) = ∫₀ˢ‖q̇‖, ‖d‖ ≤ d̄, and the certified
constants true for every q: σ ≤ λ_min(M(q)) and γ_k ≥ (M(q)⁻¹)_kk
(:func:`~fleet.mathematics.model_bounds.certified_inverse_diagonal`; ‖M^{-1/2}e_k‖ = √((M⁻¹)_kk)). Every
joint's speed follows from E: |q̇_k| = |e_kᵀM^{-1/2}·M^{1/2}q̇| ≤ √γ_k E, and ‖q̇‖ ≤ E/√σ, so Q(s) ≤ sE/√σ.
With c₁ = max_j(min(…) + d̄/√σ) and ρ = L_gT²/σ < 1, E stays below

.. math:: E^* = \frac{E_0 + T c_1}{1 - \rho}

on the whole window (the first time it reached E* would give E ≤ E₀ + Tc₁ + ρE* < E*), and every joint
travels at most ∫₀ᵀ|q̇_k| ≤ B_k = T√γ_k E* (:func:`joint_travel`); a point within ρ of a joint frame moves
at most ℓ·B (:func:`~fleet.mathematics.model_bounds.point_levers`). The Coriolis terms and the
variation of M(q) along the window never enter.

:func:`travel_bound` is the compiled form (the reach certificate calls it for every agent from one compiled
tick, :func:`fleet.controller.reach_tick.window_reach`); the numpy one it replaced is the oracle
``tests/oracle.py::joint_travel``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from ..errors import FleetError
from .bound_call import entry

STRICT = 1.0 + 1e-12  # E* is taken a hair above the closed form, so that the continuation argument is strict
_ENTRY = None  # travel_bound's compiled entry point (fleet.mathematics.bound_call.entry), made at the first call


@dataclass(frozen=True)
class ArmConstants:
    """One agent's constants for :func:`joint_travel`, true for every q.

    Attributes:
        sigma: σ ≤ λ_min(M(q)) [kg m²] (> 0).
        gamma: γ_k ≥ (M(q)⁻¹)_kk, (nv,) [1/(kg m²)].
        L_g: ‖∂g/∂q‖₂ ≤ L_g [N m/rad] (≥ 0).
        d_sup: ‖d(t)‖ ≤ d̄ for all t [N m] (≥ 0).

    Raises:
        FleetError: a σ that is not a finite number > 0, a γ that is not a non-empty vector of finite
            numbers > 0, an L_g or d̄ that is not a finite number ≥ 0 (γ is stored as a read-only copy).
    """

    sigma: float
    gamma: np.ndarray
    L_g: float
    d_sup: float

    def __post_init__(self):
        for name, low in (("sigma", None), ("L_g", 0.0), ("d_sup", 0.0)):
            v = getattr(self, name)
            ok = isinstance(v, int | float | np.floating | np.integer) and not isinstance(v, bool) and \
                math.isfinite(v) and (v > 0 if low is None else v >= low)
            if not ok:
                raise FleetError(f"ArmConstants: {name} must be a finite number {'> 0' if low is None else '>= 0'}"
                                 f" [{_UNITS[name]}], got {v!r}")
            object.__setattr__(self, name, float(v))
        try:
            g = np.array(self.gamma, dtype=float)
        except (TypeError, ValueError):
            g = None
        if g is None or g.ndim != 1 or not g.size or not np.all(np.isfinite(g)) or not np.all(g > 0):
            raise FleetError("ArmConstants: gamma must be a vector (nv,) of finite numbers > 0 bounding "
                             f"sup_q (M(q)^-1)_kk [1/(kg m^2)], got {self.gamma!r}")
        g.setflags(write=False)
        object.__setattr__(self, "gamma", g)


_UNITS = {"sigma": "kg m^2, a lower bound on lambda_min(M(q))", "L_g": "N m/rad", "d_sup": "N m"}


@dataclass(frozen=True)
class Travel:
    """A window's bound: E = ‖M^{1/2}q̇‖ ≤ ``energy`` [√(kg m²) rad/s], ∫|q̇_k| ≤ ``B`` (nv,) [rad],
    ∫‖q̇‖ ≤ ``Q`` [rad]; ``energy`` inf (and ``B`` inf) when no bound exists (ρ ≥ 1)."""

    energy: float
    B: np.ndarray
    Q: float


def joint_travel(c: ArmConstants, M0: np.ndarray, v0: np.ndarray, F: np.ndarray, T: float) -> Travel:
    """The bound of the module docstring for a window of T [s] from q̇₀ = ``v0`` (nv,) [rad/s] with
    M₀ = M(q₀) (nv, nv) and the known forces F_j = τ_j − g(q₀) of its holds, (H, nv) [N m] (one compiled
    call, :func:`travel_bound`)."""
    global _ENTRY
    v0 = np.ascontiguousarray(v0, dtype=float)
    args = (np.ascontiguousarray(M0, dtype=float), v0, np.ascontiguousarray(np.atleast_2d(np.asarray(F, dtype=float))),
            float(T), float(c.sigma), np.ascontiguousarray(c.gamma, dtype=float), float(c.L_g), float(c.d_sup),
            np.empty(len(v0)))
    if _ENTRY is None:  # the compiled entry point for these (always the same) types: no typing per call
        _ENTRY = entry(travel_bound, *args)
    E, Q = _ENTRY(*args)
    return Travel(E, args[-1], Q)


@numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)
def travel_bound(M0, v0, F, T, sigma, gamma, L_g, d_sup, B):  # pragma: no cover - compiled
    """(E*, Q bound) of the module docstring, B (nv,) written; (inf, inf) and B = inf when no bound exists.

    M0 (nv, nv), v0 (nv,), F (H, nv) as :func:`joint_travel`'s; T [s]; σ, γ (nv,), L_g, d̄ the constants."""
    nv = v0.shape[0]
    e2 = 0.0
    for a in range(nv):
        row = 0.0
        for b in range(nv):
            row += M0[a, b] * v0[b]
        e2 += v0[a] * row
    E0 = math.sqrt(max(e2, 0.0))
    rs = 1.0 / math.sqrt(sigma)
    known = -math.inf  # max over the holds of min(Σ|F_jk|√γ_k, ‖F_j‖/√σ)
    for j in range(F.shape[0]):
        s1, s2 = 0.0, 0.0
        for k in range(nv):
            s1 += abs(F[j, k]) * math.sqrt(gamma[k])
            s2 += F[j, k] * F[j, k]
        known = max(known, min(s1, math.sqrt(s2) * rs))
    c1 = known + d_sup * rs
    rho = L_g * T * T / sigma
    if not (rho < 1.0 and math.isfinite(E0) and math.isfinite(c1)):
        for k in range(nv):
            B[k] = math.inf
        return math.inf, math.inf
    E = STRICT * (E0 + T * c1) / (1.0 - rho)
    for k in range(nv):
        B[k] = T * math.sqrt(gamma[k]) * E
    return E, T * E * rs
