r"""A moving master target x*(t) and the feedforward that lets the fleet track it.

The paper's law (14) regulates the master to a *fixed* target x*. Here x* may move:
:class:`TargetPath` interpolates waypoints ``[t, x...]`` (scipy's ``CubicSpline``, clamped to
zero end velocity, or piecewise-linear interpolation; after the last waypoint the target
holds), and :func:`feedforward` gives the torques its velocity ẋ* and acceleration ẍ* allow.

Feedforward (each agent i, its tracked point x_i, its goal x* + c_i − c_1 moving with ẍ*, ẋ*)
    The joint velocity that moves x_i with the goal, by the damped pseudo-inverse
    :math:`J_i^{+} = J_i^\top (J_i J_i^\top + \lambda^2 I)^{-1}` (J_i = I in joint space),

    .. math::

        \dot q_{d,i} &= J_i^{+} \dot x^*, \qquad
        \ddot q_{d,i} = \frac{d}{dt}\dot q_{d,i}
            = J_i^{+} \ddot x^* + \dot J_i^{+} \dot x^*, \\
        \dot J^{+} &= \dot J^\top A - J^{+} (\dot J J^\top + J \dot J^\top) A,
            \quad A = (J J^\top + \lambda^2 I)^{-1},

    (the exact time derivative of q̇_d along the motion, J̇ = J̇(q, q̇) from Pinocchio), and

    .. math::

        \tau_{\mathrm{ff},i} = M_i \ddot q_{d,i} + C_i(q_i, \dot q_i)\,\dot q_{d,i} + b\,\dot q_{d,i}
            + \rho_i\Bigl(\frac{\dot q_i}{\max(\lVert\dot q_i\rVert, \varepsilon)}
                          - \frac{s_i}{\max(\lVert s_i\rVert, \varepsilon)}\Bigr),
        \qquad s_i = \dot q_i - \dot q_{d,i},

    added to τ_i of (14). The sum is (14) with the damping and robust terms acting on the
    velocity error s_i instead of q̇_i, plus the inertial terms of the desired motion. Then

    .. math::

        M_i \dot s_i + C_i s_i = -b s_i - J_i^\top[\nabla_i\Phi(X - \mathbf 1 x^*) + \nabla_i V]
            - \rho_i \frac{s_i}{\lVert s_i\rVert} + e_i,

    and :math:`W = \sum_i \tfrac12 s_i^\top M_i s_i + \Phi(X - \mathbf 1 x^*) + \kappa V_{col}`
    (Φ the formation potential of (18) about the moving goal) obeys
    :math:`\dot W = -b\sum\lVert s_i\rVert^2 + \sum_i s_i^\top e_i - \rho_i\lVert s_i\rVert + r(t)`:
    Φ's edge terms and every V_ij depend on differences x_i − x_j only, so their ∂/∂t vanishes and
    ẋ_i − ẋ* = J_i s_i + (J_i J_i⁺ − I) ẋ*. The residual
    :math:`r = \sum_i \nabla_i(\Phi + \kappa V)^\top (J_i J_i^{+} - I)\dot x^*` is zero in joint
    space and for a full-row-rank J_i as λ → 0 (|r| ≤ ‖∇_i‖ λ²/(σ_min(J_i)² + λ²) ‖ẋ*‖). Body
    avoidance (:mod:`fleet.bodies`) adds :math:`\sum_i \partial V_b/\partial q_i\,\dot q_{d,i}` to r:
    the bodies' potential depends on whole links, which q̇_d does not translate with ẋ*. In joint
    space without disturbance the master alone obeys the PD+ tracking dynamics
    :math:`M\ddot{\tilde q} + (C + b)\dot{\tilde q} + k\tilde q = 0`, q̃ = q − x*: the error decays
    to 0 (``tests/test_target.py``); without the feedforward it lags by about b ẋ*/k.

    Followers get the same feedforward: their goal moves with the master's, so the formation is
    carried without lag. With ẋ* = ẍ* = 0 every term is 0 and (14) is unchanged.

What a moving target keeps (``summary.json["theory"]``, condition ``fixed_target``):
collision avoidance rests on W bounded, which needs ρ_i ≥ ‖e_i‖ as before, r = 0 (joint space,
or J_i of full row rank with λ → 0; no body avoidance), W(0) = V_col(0) and no jump of W: ẋ*
continuous and 0 at the start (a cubic path; a linear one's ẋ* jumps at every waypoint, and W by
½ Δsᵀ M Δs). The condition keeps the avoidance only in that case; the feedforward must stay bounded (it is, for
a bounded ẍ*, ẋ* away from singularities). The ultimate bounds of Theorems 1-2 are derived for a
fixed target and are *not* claimed for a moving one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from ..arrays import readonly
from ..errors import FleetError

#: λ [m] of the damped pseudo-inverse J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹ (task space).
PINV_DAMPING = 1e-3

INTERPOLATIONS = ("linear", "cubic")


@dataclass(frozen=True, eq=False)
class TargetPath:
    """A master target x*(t) through waypoints.

    Attributes:
        times: waypoint times [s], (K,), K ≥ 2, strictly increasing, ≥ 0.
        points: waypoints [m or rad], (K, m) (task space: world positions; joint space: q).
        interpolation: ``"linear"`` (constant velocity between waypoints, no acceleration) or
            ``"cubic"`` (scipy ``CubicSpline``, ``bc_type="clamped"``: zero velocity at both ends,
            continuous acceleration).

    Before the first waypoint and after the last one the target holds (ẋ* = ẍ* = 0).
    """

    times: np.ndarray
    points: np.ndarray
    interpolation: str = "linear"

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=float)
        x = np.asarray(self.points, dtype=float)
        if self.interpolation not in INTERPOLATIONS:
            raise FleetError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}, got {self.interpolation!r}")
        if t.ndim != 1 or len(t) < 2:
            raise FleetError(f"a path needs at least 2 waypoints, got {t.size}")
        if x.ndim != 2 or x.shape[0] != len(t) or x.shape[1] < 1:
            raise FleetError(f"points must have shape ({len(t)}, m), got {x.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
            raise FleetError("waypoints must be finite numbers")
        if t[0] < 0:
            raise FleetError(f"waypoint times must be >= 0, the first is {t[0]:g}")
        bad = np.flatnonzero(np.diff(t) <= 0)
        if bad.size:
            k = int(bad[0]) + 1
            raise FleetError(f"waypoint times must be strictly increasing: waypoint {k} has t = {t[k]:g} "
                             f"after t = {t[k - 1]:g}")
        object.__setattr__(self, "times", readonly(t))
        object.__setattr__(self, "points", readonly(x))
        if self.interpolation == "cubic":
            from scipy.interpolate import CubicSpline

            with np.errstate(all="ignore"):  # overflow is refused below
                spline = CubicSpline(t, x, axis=0, bc_type="clamped")
            finite = bool(np.all(np.isfinite(spline.c)))
            object.__setattr__(self, "_derivs", (spline, spline.derivative(1), spline.derivative(2)))
        else:
            with np.errstate(all="ignore"):
                slopes = np.diff(x, axis=0) / np.diff(t)[:, None]
            finite = bool(np.all(np.isfinite(slopes)))
            object.__setattr__(self, "_slopes", slopes)
        if not finite:
            raise FleetError("the path's velocity or acceleration is not finite: waypoints too close in time "
                             "for their distance (or too large); space them out")

    @property
    def dim(self) -> int:
        """m, the dimension of the target."""
        return int(self.points.shape[1])

    @property
    def end_time(self) -> float:
        """Time of the last waypoint [s]: the target holds from then on."""
        return float(self.times[-1])

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x*, ẋ*, ẍ*) at time t [s], each (m,) (fresh arrays)."""
        t = float(t)
        ts, xs = self.times, self.points
        zero = np.zeros(self.dim)
        if t <= ts[0]:
            return xs[0].copy(), zero, zero.copy()
        if t >= ts[-1]:
            return xs[-1].copy(), zero, zero.copy()
        if self.interpolation == "cubic":
            s, ds, dds = self._derivs  # type: ignore[attr-defined]
            return np.array(s(t)), np.array(ds(t)), np.array(dds(t))
        k = int(np.searchsorted(ts, t, side="right")) - 1
        slope = self._slopes[k]  # type: ignore[attr-defined]
        return xs[k] + slope * (t - ts[k]), slope.copy(), zero

    def sample(self, t: np.ndarray) -> np.ndarray:
        """x*(t) at several times, (T, m)."""
        return np.array([self(tk)[0] for tk in np.asarray(t, dtype=float)]).reshape(-1, self.dim)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _feedforward_kernel(J, Jdot, M, C, v, xd, xdd, b, rho, eps, lam2, joint, out):  # pragma: no cover - compiled
    r"""τ_ff into out (nv,) (module docstring): q̇_d, q̈_d from J (m, nv), J̇ (m, nv) (ignored when ``joint``:
    J = I), then M q̈_d + C q̇_d + b q̇_d and the robust term's change ρ(q̇/max(‖q̇‖, ε) − s/max(‖s‖, ε)).

    With G = JJᵀ + λ²I and y = G⁻¹ẋ*: q̇_d = Jᵀy, q̈_d = Jᵀ G⁻¹(ẍ* − J̇ q̇_d − J J̇ᵀ y) + J̇ᵀ y, the exact
    time derivative of J⁺ẋ* (J̇⁺ = J̇ᵀA − J⁺(J̇Jᵀ + JJ̇ᵀ)A, A = G⁻¹). ``tests/oracle.py`` has the readable form.
    Returns q̇_d (nv,)."""
    n = M.shape[0]
    if joint:
        qd, qdd = xd.copy(), xdd.copy()
    else:
        G = J @ J.T + lam2 * np.eye(J.shape[0])
        y = np.linalg.solve(G, xd)
        qd = J.T @ y
        jty = Jdot.T @ y
        qdd = J.T @ np.linalg.solve(G, xdd - Jdot @ qd - J @ jty) + jty
    tau = M @ qdd + C @ qd + b * qd
    if rho > 0.0:
        nv_, ns = 0.0, 0.0
        for a in range(n):
            nv_ += v[a] * v[a]
            ns += (v[a] - qd[a]) ** 2
        nv_, ns = math.sqrt(nv_), math.sqrt(ns)
        for a in range(n):
            if nv_ > 0.0:
                tau[a] += rho * v[a] / max(nv_, eps)
            if ns > 0.0:
                tau[a] -= rho * (v[a] - qd[a]) / max(ns, eps)
    out[:] = tau
    return qd


def feedforward(robot, frame: str | None, q: np.ndarray, v: np.ndarray, xd: np.ndarray, xdd: np.ndarray, *,
                b: float, rho: float = 0.0, eps: float = 0.0, damping: float = PINV_DAMPING) -> np.ndarray:
    r"""τ_ff of one agent (module docstring), shape (nv,).

    Args:
        robot: the agent's *nominal* :class:`~fleet.robot.robot.Robot` (at its base).
        frame: its tracked frame (task space), or None (joint space: x = q, J = I).
        q, v: measured q (nq,) and q̇ (nv,).
        xd, xdd: the target's velocity ẋ* and acceleration ẍ*, (m,).
        b: the joint damping of (14). rho, eps: its robust gain ρ_i and boundary layer ε.
        damping: λ of the pseudo-inverse [m].
    """
    q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
    J, Jdot, M, C = robot.tracking_terms(q, v, None if frame is None else robot.frame_id(frame))
    joint = frame is None
    if joint:
        J = Jdot = _EMPTY
    out = np.empty(robot.nv)
    _feedforward_kernel(J, Jdot, M, C, v, np.asarray(xd, dtype=float), np.asarray(xdd, dtype=float), float(b),
                        float(rho), float(eps), float(damping) ** 2, joint, out)
    return out


_EMPTY = np.zeros((1, 1))


def fleet_feedforward(robots: Sequence, frames: Sequence, qs: Sequence, vs: Sequence, xd: np.ndarray,
                      xdd: np.ndarray, *, b: float, rho: Sequence[float], eps: float) -> list[np.ndarray]:
    """:func:`feedforward` of every agent (the followers' goals move with the master's), list of (nv_i,)."""
    return [feedforward(rb, f, q, v, xd, xdd, b=b, rho=float(r), eps=eps)
            for rb, f, q, v, r in zip(robots, frames, qs, vs, rho, strict=True)]
