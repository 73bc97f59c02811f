r"""The fleet controller as a component: measured (q, q̇) in, torques out.

For another simulator or real arms. At every control tick::

    tau = controller(t, q_list, v_list)

The controller evaluates the control law (14) with its current disturbance
estimates, and between ticks integrates its observers itself, holding the
measured (q, q̇) and the torque it commanded (zero-order hold). Over a tick
the estimate obeys ``d/dt d̂ = -A d̂ + w + ṗ`` (A = s M⁻¹ for the simple
observer, A = L for the advanced one; ``w = δ̇ + A(δ + p)`` from the held
values), with ``ṗ`` taken as the measured ``(p(t+h) - p(t))/h``. This linear
ODE is integrated exactly,

.. math::  \hat d(t+h) = e^{-Ah}\hat d(t) + \int_0^h e^{-As}ds\,(w + \Delta p/h)

(via the exponential of the augmented matrix ``[[-A, u], [0, 0]] h``), so the
update is stable at any control rate; then ``δ(t+h) = d̂(t+h) - p(t+h)``.
Integrating ``δ`` alone with (q, q̇) held would miss the change of ``p``
during the tick and bias d̂ by about ``h |δ̇| / 2``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg

from .errors import FleetError
from .observers import AdvancedObserver, SimpleObserver
from .system import FleetSystem


class FleetController:
    """Discrete-time fleet controller with its own disturbance observers.

    Attributes:
        system: the fleet model (robots, gains, graph, observers).
        d_hat: current estimates d̂_i, list of (nv_i,) arrays (copies).
    """

    def __init__(self, system: FleetSystem):
        self.system = system
        self._delta: list[np.ndarray] | None = None
        self._last: tuple | None = None

    @classmethod
    def from_scenario(cls, scenario) -> FleetController:
        """Build from a :class:`~fleet.scenario.Scenario` or a path to a scenario file."""
        from .build import build_system
        from .scenario import Scenario, load_scenario

        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        return cls(build_system(sc)[0])

    # -------------------------------------------------------------- interface
    def reset(self, q: Sequence[np.ndarray], v: Sequence[np.ndarray], t: float = 0.0) -> None:
        """Start from measured q, q̇ with d̂ = each agent's ``d_hat0`` (default 0)."""
        qs, vs = self._check(q, v)
        ps, _ = self._p_terms(qs, vs)
        self._delta = [np.array(a.d_hat0) - ps[i] for i, a in enumerate(self.system.agents)]
        self._last = None
        self._meas = (qs, vs, ps)

    def __call__(self, t: float, q: Sequence[np.ndarray], v: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Torques for measured configurations q (list of (nq_i,)) and velocities v (list of (nv_i,))."""
        if self._delta is None:
            raise FleetError("call controller.reset(q, v) before the first tick")
        qs, vs = self._check(q, v)
        ps, terms = self._p_terms(qs, vs)
        if self._last is not None:
            t_prev, q_prev, v_prev, tau_prev, p_prev, terms_prev = self._last
            h = float(t) - t_prev
            if h < 0:
                raise FleetError(f"control ticks must not go back in time (t = {t} after {t_prev})")
            if h > 0:
                self._advance(h, q_prev, v_prev, tau_prev, p_prev, terms_prev, ps)
        taus = self._torques(qs, vs, ps)
        self._last = (float(t), qs, vs, [tau.copy() for tau in taus], ps, terms)
        self._meas = (qs, vs, ps)
        return [tau.copy() for tau in taus]

    def _deltas(self) -> list[np.ndarray]:
        """The observers' δ_i (after :meth:`reset`)."""
        if self._delta is None:
            raise FleetError("call controller.reset(q, v) first")
        return self._delta

    @property
    def d_hat(self) -> list[np.ndarray]:
        """Current disturbance estimates d̂_i = δ_i + p_i(q_i, q̇_i) at the last tick's measurement."""
        deltas, ps = self._deltas(), self._meas[2]
        return [delta + p for delta, p in zip(deltas, ps, strict=True)]

    def torques(self, qs, vs) -> list[np.ndarray]:
        """The control law at (q, q̇) with the current estimates (no observer update)."""
        return self._torques(qs, vs, self._p_terms(qs, vs)[0])

    # --------------------------------------------------------------- internals
    def _p_terms(self, qs, vs):
        """Per agent p_i(q, q̇) and, for the advanced observer, (M, ∂(Mq̇)/∂q, Mq̇) from the
        one RNEA-derivatives call that p needs (reused by the next tick's observer update)."""
        ps, terms = [], []
        for i, a in enumerate(self.system.agents):
            if isinstance(a.observer, AdvancedObserver):
                mt = a.robot._mass_terms(qs[i], vs[i])
                ps.append(a.observer.p(qs[i], vs[i], mt[2]))
                terms.append(mt)
            else:
                ps.append(a.observer.p(qs[i], vs[i], None))
                terms.append(None)
        return ps, terms

    def _torques(self, qs, vs, ps) -> list[np.ndarray]:
        sysm = self.system
        points, jacs = sysm.kinematics(qs)
        d_hats = [delta + p for delta, p in zip(self._deltas(), ps, strict=True)]
        taus, _ = sysm.torques(qs, vs, d_hats, points, jacs)
        return taus

    def _advance(self, h: float, qs, vs, taus, p0s, terms, p1s) -> None:
        """Integrate every observer over [t, t + h] with (q, q̇, τ) held.

        ``p0s``/``terms``: p and the mass terms at the held measurement (from its tick);
        ``p1s``: p at the measurement at t + h, whose change enters d̂ (module docstring).
        """
        deltas = self._deltas()
        for i, a in enumerate(self.system.agents):
            obs, rb = a.observer, a.robot
            q, v, tau = qs[i], vs[i], taus[i]
            if isinstance(obs, SimpleObserver):
                Minv = np.linalg.inv(rb.mass_matrix(q))
                A = obs.s * Minv
                u = obs.s * Minv @ (rb.nonlinear_effects(q, v) - tau - p0s[i])
            elif isinstance(obs, AdvancedObserver):
                M, K, Mv = terms[i]
                A = np.array(obs.L)
                u = obs.delta_rate(q, v, np.zeros(a.nv), tau, rb._nle(q, v), Mv, K)
            else:
                continue
            p0, p1 = p0s[i], p1s[i]
            w = u + A @ p0 + (p1 - p0) / h
            deltas[i] = _linear_flow(A, w, deltas[i] + p0, h) - p1

    def _check(self, q, v):
        sysm = self.system
        if len(q) != sysm.N or len(v) != sysm.N:
            raise FleetError(f"expected {sysm.N} configurations and velocities, got {len(q)} and {len(v)}")
        qs, vs = [], []
        for i, a in enumerate(sysm.agents):
            qi, vi = np.asarray(q[i], dtype=float), np.asarray(v[i], dtype=float)
            if qi.shape != (a.nq,) or vi.shape != (a.nv,):
                raise FleetError(
                    f"agent '{a.name}': q must have shape ({a.nq},) and v ({a.nv},), got {qi.shape} and {vi.shape}"
                )
            qs.append(qi)
            vs.append(vi)
        return qs, vs


def _linear_flow(A: np.ndarray, u: np.ndarray, x0: np.ndarray, h: float) -> np.ndarray:
    """Exact solution at time h of ẋ = -A x + u, x(0) = x0 (u constant)."""
    n = len(x0)
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = -A
    aug[:n, n] = u
    E = scipy.linalg.expm(aug * h)
    return E[:n, :n] @ x0 + E[:n, n]
