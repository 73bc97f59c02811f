r"""The fleet controller as a component: measured (q, q̇) in, torques out.

For another simulator or real arms. At every control tick::

    tau = controller(t, q_list, v_list)

``q_list[i]`` is agent i's configuration in its robot's Pinocchio order
(``controller.joint_names[i]``; a URDF ``continuous`` joint takes two entries
(cos θ, sin θ): use :meth:`fleet.robot.robot.Robot.q_from_angles` to build it from
joint angles, and locked joints are not part of q — they stay at the values
given by :attr:`locked_joint_values`); ``v_list[i]`` its joint velocities
(nv_i,). The torques come back in the same order, shape (nv_i,) [N m or N].

The controller is built from a :class:`~fleet.controller.spec.FleetSpec` alone (nothing of the plant or
the simulator) and runs :class:`fleet.controller.law.FleetLaw` (the one implementation of (14)
and of the observers) plus the observer states δ. It knows only what a real
controller knows: the measurements, the torques it sent and its nominal
models. Between two ticks t_k < t_{k+1} its observers advance with the
measurement, model terms and torque of tick k held (zero-order hold) and the
change of p(q, q̇) measured at t_{k+1}, by a backward-Euler step of the estimate
(:func:`fleet.controller.kernels.observer_prepare` and :func:`~fleet.controller.kernels.observer_finish`),
which is stable at any observer gain and control rate. The discretisation
error is first order in the tick (``tests/test_controller.py`` checks a
fine-rate sampled run against the continuous one).

A :class:`~fleet.controller.supervisor.Supervisor` guards every tick: a bad measurement (not
finite, implausibly large, a jump the arm cannot make in one period) gets the safe torque
g(q_good) − b q̇_good for that tick and leaves the observers untouched, a non-finite torque or a
joint beyond its limits latches the safe torque until :meth:`FleetController.reset`; either is
said once (``controller.fault``, ``controller.status``, one warning on the ``fleet.controller``
logger). The controller never returns a non-finite torque. A time ``t`` that is not finite is
refused with a :class:`~fleet.errors.FleetError` (a clock is not a measurement: the caller's bug).

With ``filters[i] = f_c > 0`` (``observer.filter_hz``) agent i applies a first-order low-pass of
its estimate, d̂_f ← d̂_f + α (d̂ − d̂_f), α = 1 − exp(−2π f_c h), in place of d̂ in (14), so that
velocity noise, which the observers pass to d̂ through p(q, q̇), reaches the torques filtered
(docs/controller.md); the observer itself is unchanged.

The master's target moves between ticks with :meth:`FleetController.set_target` (x*, ẋ*, ẍ*), or
along the scenario's ``[formation.path]`` (:attr:`FleetController.path`, evaluated at every tick's
t); ẋ* and ẍ* add the feedforward of :mod:`fleet.controller.target` to every agent's torque.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import FleetError
from .law import FleetLaw
from .spec import FleetSpec
from .supervisor import JUMP_MARGIN, LIMIT_MARGIN, Fault, Supervisor


class FleetController:
    """Discrete-time fleet controller with its own disturbance observers.

    What is (not) guaranteed: the collision-avoidance and boundedness proofs
    (docs/guarantees.md) are for the continuous-time law. This controller holds τ over each
    control period (zero-order hold), and a hold on the stiff avoidance barrier can inject
    energy: **for arms, avoidance is NOT guaranteed**, only measured. For point-mass fleets
    (joint space, constant M, no bodies) two certificates exist: ``theory.sampled.max_period_s``,
    an a-priori period (655 µs for demos/sampled_fleet.toml, ~1e-10 s, useless, for the paper's
    fleets), and :attr:`certificate`, a
    :class:`~fleet.controller.run_certificate.RunCertificate` that bounds every coming hold from
    this tick's measurement and torque (reach floor > r, V_col bound) and so proves avoidance
    along the run at practical rates (the paper's fleets at 1 kHz), or says at which tick it could
    not. The a-priori period assumes the estimate keeps ‖d_i − d̂_i‖ ≤ ρ_i at the ticks; the run
    certificate proves a bound on it from this controller's discrete observer update (ideal
    sensing), and covers exact but delayed measurements and torques under that assumption.

    Args:
        spec: the fleet as the controller knows it (:class:`~fleet.controller.spec.FleetSpec`: nominal
            robots, graph, gains, formation, observers); nothing of the plant.
        filters: per agent ``observer.filter_hz`` [Hz] (0: apply d̂ itself); default none.
        max_velocity: the supervisor's velocity bound per agent (None: the URDF limits).
        jump_margin, limit_margin: the supervisor's Δ_jump and latch margin beyond the URDF limits [rad or m]
            (:class:`~fleet.controller.supervisor.Supervisor`; the scenario's ``[supervisor]`` table).

    Attributes:
        spec: the :class:`~fleet.controller.spec.FleetSpec` (``ctrl.spec.agents[i].robot`` is agent i's model).
        law: its :class:`~fleet.controller.law.FleetLaw` (read-only views of its outputs).
        supervisor: the :class:`~fleet.controller.supervisor.Supervisor`; ``faults`` its trips.
    """

    def __init__(self, spec: FleetSpec, filters: Sequence[float] | None = None, max_velocity=None,
                 jump_margin: float = JUMP_MARGIN, limit_margin: float = LIMIT_MARGIN):
        if not isinstance(spec, FleetSpec):
            raise FleetError(f"FleetController takes a FleetSpec (fleet.io.fleet_spec.build_fleet_spec), got "
                             f"{type(spec).__name__}")
        self.spec = spec
        self.law = FleetLaw(spec)
        #: the scenario's moving target (:class:`~fleet.controller.target.TargetPath`) or None; while set,
        #: every tick moves the target to path(t) (with the feedforward unless ``feedforward`` is False)
        self.path = spec.formation.path
        self.feedforward = spec.formation.feedforward
        self._t: float | None = None
        self._sent = False
        self._ready = False
        agents = spec.agents
        self.filters = np.array([float(f) for f in filters] if filters is not None else [0.0] * len(agents))
        if self.filters.shape != (len(agents),) or not np.all(np.isfinite(self.filters) & (self.filters >= 0)):
            raise FleetError(f"filters must be {len(agents)} numbers >= 0 [Hz], got {filters!r}")
        self._DF = np.zeros(self.law.d_hat.shape)  # the filtered estimates d̂_f (rows of filtered agents)
        self._filtered = np.flatnonzero(self.filters > 0)
        self.supervisor = Supervisor([a.name for a in agents], [a.robot for a in agents], spec.gains.b,
                                     max_velocity=max_velocity, jump_margin=jump_margin,
                                     limit_margin=limit_margin)
        self.supervisor.check_torques(self.law.tau)  # compile (or load) its check now, not at the first tick
        self._shapes = [(a.name, (a.nq,), (a.nv,)) for a in agents]
        self._lim = np.full(self._DF.shape, np.inf)  # effort limits (N, n), for the filtered torques
        for i, a in enumerate(agents):
            lim = np.array(a.robot.effort_limit, dtype=float)
            self._lim[i, : a.nv] = np.where((lim > 0) & np.isfinite(lim), lim, np.inf)
        self._impulse: np.ndarray | None = None  # ∫ τ_sent dt since the last good tick, after a bad one
        self._tick_t = 0.0  # time of the last tick, good or bad [s]
        self._safe: list[np.ndarray] | None = None  # the safe torques sent at the last tick, if any
        #: a :class:`~fleet.controller.run_certificate.RunCertificate` checking every tick's hold, or None
        self.certificate = None

    @classmethod
    def from_scenario(cls, scenario) -> FleetController:
        """Build from a :class:`~fleet.io.scenario.Scenario` or a path to a scenario file (its controller side only)."""
        from ..io.fleet_spec import build_fleet_spec
        from ..io.observer_filter import observer_filters
        from ..io.scenario import Scenario, load_scenario
        from ..io.supervisor_config import supervisor_options

        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        spec = build_fleet_spec(sc)[0]
        return cls(spec, filters=observer_filters(sc, simulated=False),
                   **supervisor_options(sc, spec.robots, simulated=False))

    # ------------------------------------------------------------ description
    @property
    def robots(self) -> tuple:
        """The nominal robots, one per agent (:class:`~fleet.robot.robot.Robot`)."""
        return self.spec.robots

    @property
    def joint_names(self) -> list[tuple[str, ...]]:
        """Per agent the names of its movable joints, in the order of q̇ and τ."""
        return [a.robot.joint_names for a in self.spec.agents]

    @property
    def locked_joint_values(self) -> list[dict[str, float]]:
        """Per agent the joints the model keeps fixed, and where (their neutral value) [rad or m]."""
        return [dict(a.robot.locked_joint_values) for a in self.spec.agents]

    @property
    def initial_state(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The scenario's (q0, v0) per agent (copies)."""
        agents = self.spec.agents
        return [np.array(a.q0) for a in agents], [np.array(a.v0) for a in agents]

    # -------------------------------------------------------------- interface
    def set_target(self, x, velocity=None, acceleration=None) -> None:
        """Move the master's target between ticks: x* (m,), and its velocity ẋ* and acceleration ẍ* (m,)
        for the feedforward (:mod:`fleet.controller.target`; None: zero).

        Takes effect at the next tick; the observers keep their state. It replaces the scenario's
        path (:attr:`path` becomes None): the caller commands the target from then on.
        """
        self.path = None
        self.law.set_target(x, velocity, acceleration, feedforward=self.feedforward)

    @property
    def target(self) -> np.ndarray:
        """The master's current target x* (m,) (a copy)."""
        return np.array(self.law.target)

    def reset(self, q: Sequence, v: Sequence, t: float = 0.0) -> None:
        """Start from measured q, q̇ at time t [s] with d̂ = each agent's ``d_hat0`` (default 0).

        Clears a latched fault. Raises :class:`~fleet.errors.FleetError` for a t, q or q̇ that is
        not a measurement (not finite, implausible; the supervisor's reasons).
        """
        t = _time(t)
        q, v = self._arrays(q, v)
        sup = self.supervisor
        sup.forget()
        bad = sup.screen(t, q, v)
        if bad is not None:
            raise FleetError(f"controller.reset: agent '{bad[0]}': {bad[1]}")
        law = self.law
        if self.path is not None:
            law.set_target(*self.path(t), feedforward=self.feedforward)
        law.load_agents(q, v)
        law.reset_estimates()  # d̂ at the reset measurement (no torque is sent)
        self._t, self._sent, self._ready = float(t), False, True
        self._DF[...] = law.d_hat
        sup.start(t, q, v)
        self._impulse, self._safe, self._tick_t = None, None, float(t)
        if self.certificate is not None:
            self.certificate.start(q, v)

    def __call__(self, t: float, q: Sequence, v: Sequence) -> list[np.ndarray]:
        """Torques for measured configurations q (list of (nq_i,)) and velocities v (list of (nv_i,)) at t [s].

        Always finite: a bad measurement or a fault returns the supervisor's safe torque (module docstring).
        """
        if not self._ready:
            raise FleetError("call controller.reset(q, v) before the first tick")
        t = _time(t)
        if t < self._tick_t:
            raise FleetError(f"control ticks must not go back in time (t = {t} after {self._tick_t})")
        q, v = self._arrays(q, v)
        sup = self.supervisor
        if self._safe is not None:  # the safe torques were held since the last tick
            self._hold(self._safe, t - self._tick_t)
        self._tick_t = t
        bad = sup.screen(t, q, v)
        if bad is not None:  # a glitch: safe torque at the last good measurement, the law untouched
            sup.trip(t, *bad, latch=False)
            return self._send_safe()
        if sup.latched is not None:
            sup.accept(t, q, v)
            return self._send_safe()
        law = self.law
        h = t - self._last_good()
        if self.path is not None:
            law.set_target(*self.path(t), feedforward=self.feedforward)
        step = h > 0 and self._sent
        if step:  # the observers over [t_k, t]: tick k's measurement, model terms and torque held, p measured
            if self._impulse is not None:  # bad ticks in between: the torque held on average
                self._set_held(self._impulse / h)
            law.tick_prepare(h)
        self._impulse = None
        law.load_agents(q, v)
        law.measure()
        if step:
            law.tick_finish()
        law.torques()
        if self._filtered.size:
            self._filter(h)
        self._t, self._sent = t, True
        fault = sup.check_torques(law.tau) or sup.check_state(q)
        sup.accept(t, q, v)
        if fault is not None:
            sup.trip(t, *fault, latch=True)
            return self._send_safe()
        self._safe = None
        if self.certificate is not None:  # the coming hold, from what this tick knows
            self.certificate.tick(t, q, v, law.tau, law.terms()["g"], self.applied_estimates(), law.potential_gradient)
        return law.tau_rows()

    @property
    def fault(self) -> Fault | None:
        """The latched fault, else the last trip of the supervisor (None if it never tripped)."""
        sup = self.supervisor
        return sup.latched or (sup.faults[-1] if sup.faults else None)

    @property
    def status(self) -> str:
        """``"ok"``, ``"holding"`` (the last tick's measurement was bad) or ``"latched"`` (until reset)."""
        return "latched" if self.supervisor.latched else "holding" if self._safe is not None else "ok"

    @property
    def faults(self) -> list[dict]:
        """Every trip of the supervisor (time, agent, reason, latched), once per episode."""
        return [f.as_dict() for f in self.supervisor.faults]

    def applied_estimates(self) -> np.ndarray:
        """(N, n) the estimates (14) applies: d̂, or d̂_f for agents with a filter (a view or a copy)."""
        if not self._filtered.size:
            return self.law.d_hat
        out = self.law.d_hat.copy()
        out[self._filtered] = self._DF[self._filtered]
        return out

    @property
    def d_hat(self) -> list[np.ndarray]:
        """Current disturbance estimates d̂_i = δ_i + p_i(q_i, q̇_i) at the last measurement."""
        if not self._ready:
            raise FleetError("call controller.reset(q, v) first")
        return self._rows(self.law.d_hat)

    @property
    def torque(self) -> list[np.ndarray]:
        """The torques sent at the last tick (copies; the safe ones after a trip)."""
        return [s.copy() for s in self._safe] if self._safe is not None else self._rows(self.law.tau)

    # --------------------------------------------------------------- internals
    def _send_safe(self) -> list[np.ndarray]:
        """The supervisor's safe torques, remembered as sent (the observers' held torque)."""
        self._safe = self.supervisor.safe_torques()
        if self.certificate is not None:
            self.certificate.safe_torque(self._tick_t)
        if self._impulse is None and self._sent:  # the law's torque was held from its tick until now
            self._hold(self._rows(self.law.tau), self._tick_t - self._last_good())
        return [s.copy() for s in self._safe]

    def _last_good(self) -> float:
        """Time of the last good tick (or of the reset) [s]."""
        return float(self._t) if self._t is not None else self._tick_t

    def _hold(self, taus, dt: float) -> None:
        """Add τ dt of torques (per agent) held for dt [s] to the impulse since the last good tick."""
        if self._impulse is None:
            self._impulse = np.zeros(self.law.tau.shape)
        for i, tau in enumerate(taus):
            self._impulse[i, : len(tau)] += tau * dt

    def _set_held(self, rows: np.ndarray) -> None:
        """The torque the observers take as held over the last interval (N, n)."""
        self.law.hold_torques(rows)

    def _filter(self, h: float) -> None:
        """d̂_f ← d̂_f + α (d̂ − d̂_f) of the filtered agents, and their τ with d̂_f in place of d̂.

        With ``control.torque_limits`` the law's τ, already clipped, is shifted and clipped again: where
        it saturated this is not exactly (14) with d̂_f clipped once (saturation voids the guarantees anyway).
        """
        law, idx = self.law, self._filtered
        alpha = 1.0 - np.exp(-2 * np.pi * self.filters[idx] * h)
        d_hat = law.d_hat
        self._DF[idx] += alpha[:, None] * (d_hat[idx] - self._DF[idx])
        tau = law.tau.copy()
        tau[idx] += d_hat[idx] - self._DF[idx]  # (14) is affine in d̂: swap d̂ for d̂_f
        if self.spec.gains.torque_limits:
            np.clip(tau, -self._lim, self._lim, out=tau)
        law.hold_torques(tau)  # what is sent, and what the observers take as held

    def _arrays(self, q, v) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """The measurements as lists of float arrays of checked shapes (the caller's arrays where they
        already are; never written: the supervisor normalises on its own copies)."""
        agents = self.spec.agents
        if len(q) != len(agents) or len(v) != len(agents):
            raise FleetError(f"expected {len(agents)} configurations and velocities, got {len(q)} and {len(v)}")
        qs, vs = list(q), list(v)
        f8, nd = _F8, np.ndarray
        for i, (name, sq, sv) in enumerate(self._shapes):
            qi, vi = qs[i], vs[i]
            if not (qi.__class__ is nd and vi.__class__ is nd and qi.shape == sq and vi.shape == sv
                    and qi.dtype is f8 and vi.dtype is f8):
                try:
                    qi, vi = np.asarray(qi, dtype=float), np.asarray(vi, dtype=float)
                except (TypeError, ValueError):
                    raise FleetError(f"agent '{name}': q and v must be arrays of numbers") from None
                if qi.shape != sq or vi.shape != sv:
                    raise FleetError(f"agent '{name}': q must have shape {sq} and v {sv}, "
                                     f"got {qi.shape} and {vi.shape}")
                qs[i], vs[i] = qi, vi
        return qs, vs

    def _rows(self, A: np.ndarray) -> list[np.ndarray]:
        """Per agent its (nv_i,) row of A (N, n), fresh copies (the caller owns the arrays)."""
        return self.spec.layout.rows(A)


_F8 = np.dtype(np.float64)  # the float64 dtype is a singleton: an identity test


def _time(t) -> float:
    """A tick's time [s] as a float; a time that is not a finite number is refused."""
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise FleetError(f"the controller's time must be a number [s], got {t!r}") from None
    if not math.isfinite(t):
        raise FleetError(f"the controller's time must be a finite number [s], got {t}")
    return t
