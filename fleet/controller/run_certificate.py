r"""A certificate along the run for the sampled controller, checked tick by tick on the controller side.

At tick k the controller has a measurement, the exact state (x₀, ẋ₀) at t₀ = t_{max(0, k−D)} (D the
measurement delay; ideal sensing: D = 0, t₀ = t_k), the torques it sent (the one applied on each hold of
[t₀, t_{k+1}) is the one sent D_τ ticks earlier), d̂_k, g and ∇Φ(x₀)
(:attr:`fleet.controller.law.FleetLaw.potential_gradient`). From them
:func:`fleet.mathematics.hold_certificate.window_bound` bounds the window [t₀, t_{k+1}]:

- every pair's distance stays ≥ d_ij(t₀) − ρ^y_ij (the reach floor), and
- V_col(t_{k+1}) ≤ V_col(x₀, ẋ₀) + ΔV̄_k =: V_cert,k+1 (V_cert,0 = V_col at the reset measurement).

While every reach floor is > r no pair comes within r on any hold: avoidance is proved for the run up
to the first tick where a floor is ≤ r or a bound is not finite (``first_failure``). It needs: joint
space, constant M_i, no body or cell barriers (their curvature is not bounded here), a fixed target,
exact measurements (delayed by D ticks at most; no noise, quantisation or velocity estimate), the
torque applied as sent for ≤ h (a late tick is a failure), d_i's rate ≤ ω_i and jumps ≤ J_i at least
T_i apart, and ‖d_i(t_k) − d̂_i,k‖ ≤ e_i at the ticks: either the caller's bound e_tick (assumed), or,
without delays and with the nominal plant, bounded by the recursion of the controller's own discrete
observer update (:class:`~fleet.mathematics.hold_certificate.DiscreteObserverBound`: nothing assumed).
Nothing here knows the plant: on a real arm attach it with ``controller.certificate =
RunCertificate(...)`` before ``controller.reset``.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from ..errors import FleetError
from ..mathematics.avoidance import avoidance_potential
from ..mathematics.formation import formation_energy
from ..mathematics.hold_certificate import DiscreteObserverBound, HoldConstants, warm_up, window_bound
from ..mathematics.theory import distance_floor, gram_spectrum
from .spec import FleetSpec

TICK_SLACK = 1e-9  # [s] a tick counts as on time up to this clock round-off


class RunCertificate:
    """The tick-by-tick certificate of the module docstring for a fleet at control period ``period`` [s].

    Args:
        spec: the fleet (joint space, constant-M robots, no bodies: else a FleetError says why).
        period: h, the longest time a torque is held [s] (the control period).
        e_tick: per agent e_i [N]: the bound on the observer error ‖d_i(t_k) − d̂_i,k‖ at the ticks.
        omega: per agent ω_i [N/s]: sup‖ḋ_i‖ of the smooth part.
        jump, jump_interval: per agent the largest jump J_i of d_i [N] and the shortest time between
            two jumps T_i [s] (default: no jumps).
        delay_ticks, torque_delay_ticks: the measurement and torque delays D, D_τ [ticks]: the measurement
            at tick k is the state at tick max(0, k − D), the torque applied on hold j the one computed at
            tick max(0, j − D_τ) (:mod:`fleet.loop.sensing`'s chain).
        observer: a :class:`~fleet.mathematics.hold_certificate.DiscreteObserverBound` (no delays only): the
            observer error at the ticks is then bounded by its recursion, and ``e_tick`` is not used.

    Attributes:
        times, v_cert: the ticks t_k [s] and V_cert,k ≥ V_col(t_k) [J] (lists).
        e_ticks: per certified tick the bound e_i (N,) on ‖d_i(t_k) − d̂_i,k‖ it used [N] (list).
        floor: the smallest reach floor so far [m] (inf while no pair came within reach of R).
        first_failure: (tick index, t_k [s], reason) of the first tick whose hold is not certified, or None.
    """

    def __init__(self, spec: FleetSpec, period: float, e_tick, omega, jump=0.0, jump_interval=math.inf,
                 delay_ticks: int = 0, torque_delay_ticks: int = 0, observer: DiscreteObserverBound | None = None):
        why = unsupported(spec)
        if why:
            raise FleetError(f"RunCertificate: {why}")
        if not (math.isfinite(period) and period > 0):
            raise FleetError(f"RunCertificate: the period must be a finite number > 0 [s], got {period!r}")
        if not all(isinstance(d, int) and d >= 0 for d in (delay_ticks, torque_delay_ticks)):
            raise FleetError(f"RunCertificate: delays must be whole numbers of ticks >= 0, got "
                             f"{delay_ticks!r}, {torque_delay_ticks!r}")
        N, n = spec.N, spec.layout.n
        M_inv, sigma, self._M = np.zeros((N, n, n)), np.zeros(N), np.zeros((N, n, n))
        for i, a in enumerate(spec.agents):
            M = a.robot.mass_matrix(a.q0)
            self._M[i, : a.nv, : a.nv] = M
            M_inv[i, : a.nv, : a.nv] = np.linalg.inv(M)
            sigma[i] = float(np.linalg.eigvalsh(M)[0])
        self._edges, self._offsets = list(spec.graph.edges), spec.offsets
        self._allow = np.ones((N, N), dtype=bool) if spec.allowed is None else np.asarray(spec.allowed, dtype=bool)
        f = spec.formation
        self.constants = HoldConstants(
            M_inv=M_inv, sigma_min=sigma, e_tick=_per_agent(e_tick, N, "e_tick"), omega=_per_agent(omega, N, "omega"),
            k=float(spec.gains.k), lam_max=gram_spectrum(spec.graph.connection_gram())[1],
            kappa=float(f.avoidance_gain), R=float(f.sensing_radius), r=float(f.avoidance_radius))
        self.jump, self.jump_interval = _per_agent(jump, N, "jump"), np.broadcast_to(
            np.asarray(jump_interval, dtype=float), (N,)).copy()
        if not np.all(self.jump_interval > 0):
            raise FleetError(f"RunCertificate: jump_interval must be > 0 [s], got {jump_interval!r}")
        self.spec, self.period = spec, float(period)
        self.delay_ticks, self.torque_delay_ticks = delay_ticks, torque_delay_ticks
        if observer is not None and (delay_ticks or torque_delay_ticks):
            raise FleetError("RunCertificate: the discrete observer bound is for undelayed measurements and torques")
        self.observer = observer
        self.start_empty()
        warm_up(self.constants, self.period)  # compile (or load) the bound now, not at the first tick

    def start_empty(self) -> None:
        self.times: list[float] = []
        self.v_cert: list[float] = []
        self.floor = math.inf
        self.first_failure: tuple[int, float, str] | None = None
        self._next: float | None = None  # V_cert at the coming tick
        self._last: float | None = None
        self._sent: deque = deque(maxlen=self.delay_ticks + self.torque_delay_ticks + 1)  # τ − g of past ticks
        self._S = None if self.observer is None else self.observer.e0.copy()  # the recursion's S_k
        self.e_max = np.zeros(self.spec.N)  # the largest e_i used at a tick [N]
        self.e_ticks: list[np.ndarray] = []  # the e_i (N,) used at each tick [N]

    def start(self, q, v) -> None:
        """V_cert,0 = V_col at the reset measurement (lists of (nv_i,))."""
        self.start_empty()
        self._next = self._v_col(self._rows(q), self._rows(v))

    def tick(self, t: float, q, v, tau: np.ndarray, g: np.ndarray, d_hat: np.ndarray, grad: np.ndarray) -> None:
        """Certify the window that ends with the hold starting at t [s] (module docstring): q, v the
        measurement received now, τ (N, n) the torque just computed, g, d̂ and ∇Φ at the measurement."""
        if self._next is None:
            raise FleetError("RunCertificate.start(q, v) before the first tick")
        k = len(self.times)
        self.times.append(float(t))
        self.v_cert.append(self._next)
        self._sent.append(np.asarray(tau, dtype=float) - np.asarray(g, dtype=float))
        if self.first_failure is not None:
            return
        if self._last is not None and t - self._last > self.period + TICK_SLACK:
            return self._fail(k, t, f"the torque was held {t - self._last:.6g} s > the period {self.period:g} s")
        self._last = float(t)
        X, V = self._rows(q), self._rows(v)
        j0 = max(0, k - self.delay_ticks)  # the tick whose state was measured
        sent = list(self._sent)  # sent[-1] is tick k's
        Fs = np.array([sent[max(0, j - self.torque_delay_ticks) - k - 1] for j in range(j0, k + 1)])
        Fs += np.asarray(d_hat, dtype=float)[None]
        h, c = self.period, self.constants
        H = k - j0 + 1
        jumps = np.where(np.isfinite(self.jump_interval), self.jump * (1.0 + np.floor(H * h / self.jump_interval)),
                         self.jump)
        e_k = c.e_tick if self._S is None else self._S + self.observer.jump_part  # ≥ ‖d(t_k) − d̂_k‖
        np.maximum(self.e_max, e_k, out=self.e_max)
        self.e_ticks.append(np.array(e_k))
        e = e_k + c.omega * (k - j0) * h + jumps  # ‖d(t₀ + s) − d̂_k‖ ≤ e + ω s on the window
        hb = window_bound(c, h, X, V, Fs, np.asarray(grad, dtype=float), e_tick=e, allow=self._allow)
        if self._S is not None:
            self._S = self.observer.step(self._S, hb.dv_int)
        self.floor = min(self.floor, hb.floor)
        if not (math.isfinite(hb.dV) and hb.floor > c.r):
            return self._fail(k, t, f"reach floor {hb.floor:.6g} <= r = {c.r:g} for pair {hb.pair}"
                              if not hb.floor > c.r else "the energy bound is not finite")
        self._next = self._v_col(X, V, hb.potential) + hb.dV

    def safe_torque(self, t: float) -> None:
        """The supervisor sent its safe torque at t: that hold is not the law's, and is not certified."""
        if self.first_failure is None:
            self._fail(len(self.times), t, "the supervisor's safe torque (not the law) was held")

    def report(self) -> dict:
        """``theory.sampled.run_certificate`` (docs/guarantees.md)."""
        c, ff = self.constants, self.first_failure
        upto = self.v_cert[: ff[0] + 1] if ff else self.v_cert
        vmax = max(upto, default=self._next)
        return {
            "holds": ff is None and bool(self.times), "period_s": self.period, "ticks": len(self.times),
            "delay_ticks": self.delay_ticks, "torque_delay_ticks": self.torque_delay_ticks,
            "V_cert_max": vmax, "V_cert_final": self.v_cert[-1] if self.v_cert else None,
            "reach_floor": self.floor if math.isfinite(self.floor) else None,
            "energy_floor": distance_floor(vmax, c.R, c.r, c.kappa) if vmax is not None else None,
            "first_failure": None if ff is None else {"tick": ff[0], "t": ff[1], "reason": ff[2]},
            "observer_bound": "assumed: ||d_i(t_k) - d_hat_i,k|| <= e_tick_i" if self.observer is None else
            "discrete recursion of the controller's observer update (nothing assumed)",
            "e_tick": c.e_tick.tolist() if self.observer is None else None, "e_tick_max": self.e_max.tolist(),
            "omega": c.omega.tolist(), "jump": self.jump.tolist(),
        }

    # ------------------------------------------------------------------ internals
    def _fail(self, k: int, t: float, reason: str) -> None:
        self.first_failure = (k, float(t), reason)

    def _rows(self, rows) -> np.ndarray:
        """(N, n) from per-agent rows (nv_i,), zero-padded."""
        if self.spec.layout.uniform:
            return np.array(rows, dtype=float)
        out = np.zeros((self.spec.N, self.spec.layout.n))
        for i, r in enumerate(rows):
            out[i, : len(r)] = r
        return out

    def _v_col(self, X: np.ndarray, V: np.ndarray, pot: float | None = None) -> float:
        """V_col of (18) at (X, V) with the nominal, constant M_i [J] (``pot``: Σ V_ij at X, if known)."""
        s, f = self.spec, self.spec.formation
        kin = 0.5 * float(np.einsum("ia,iab,ib->", V, self._M, V))
        form = formation_energy(X, f.target, self._offsets, self._edges, s.gains.k)
        if pot is None:
            pot = avoidance_potential(X, f.sensing_radius, f.avoidance_radius, allowed=s.allowed)
        return kin + form + float(f.avoidance_gain) * pot


def unsupported(spec: FleetSpec) -> str:
    """Why the certificate does not cover this fleet ('' if it does)."""
    if not spec.joint_space:
        return "task space (the arms' kinematic curvature and M(q) are not bounded along a hold here)"
    if spec.bodies is not None:
        return "body or cell barriers (their curvature along a hold is not bounded here)"
    if spec.formation.path is not None:
        return "a moving target (the bound is for a fixed x*)"
    if not all(a.robot.constant_mass for a in spec.agents):
        return "M(q) not constant (point masses and prismatic chains only)"
    return ""


def _per_agent(x, N: int, what: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(x, dtype=float), (N,)).copy()
    if not np.all(np.isfinite(arr) & (arr >= 0)):
        raise FleetError(f"RunCertificate: {what} must be {N} finite numbers >= 0, got {x!r}")
    return arr
