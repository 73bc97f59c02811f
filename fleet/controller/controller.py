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

The master's target moves between ticks with :meth:`FleetController.set_target` (x*, ẋ*, ẍ*), or
along the scenario's ``[formation.path]`` (:attr:`FleetController.path`, evaluated at every tick's
t); ẋ* and ẍ* add the feedforward of :mod:`fleet.controller.target` to every agent's torque.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import FleetError
from .law import FleetLaw
from .spec import FleetSpec


class FleetController:
    """Discrete-time fleet controller with its own disturbance observers.

    What is (not) guaranteed: the collision-avoidance and boundedness proofs
    (docs/guarantees.md) are for the continuous-time law. This controller holds τ over each
    control period (zero-order hold), and a hold on the stiff avoidance barrier can inject
    energy: **for arms and the periods real arms use, avoidance is NOT guaranteed**, only
    measured. ``theory.sampled.max_period_s`` (``fleet check``) is the period below which a
    bound on that energy proves avoidance over the run, for point-mass fleets only (constant M;
    assuming the estimate keeps ‖e_i‖ ≤ ρ_i at the ticks): 175 µs for demos/sampled_fleet.toml,
    ~1e-10 s (useless) for the paper's fleets, none for arms (task space). Measurement delays
    are not covered at all.

    Args:
        spec: the fleet as the controller knows it (:class:`~fleet.controller.spec.FleetSpec`: nominal
            robots, graph, gains, formation, observers); nothing of the plant.

    Attributes:
        spec: the :class:`~fleet.controller.spec.FleetSpec` (``ctrl.spec.agents[i].robot`` is agent i's model).
        law: its :class:`~fleet.controller.law.FleetLaw` (read-only views of its outputs).
    """

    def __init__(self, spec: FleetSpec):
        if not isinstance(spec, FleetSpec):
            raise FleetError(f"FleetController takes a FleetSpec (fleet.io.fleet_spec.build_fleet_spec), got "
                             f"{type(spec).__name__}")
        self.spec = spec
        self.law = FleetLaw(spec)
        #: the scenario's moving target (:class:`~fleet.controller.target.TargetPath`) or None; while set,
        #: every tick moves the target to path(t) (with the feedforward unless ``feedforward`` is False)
        self.path = spec.formation.path
        self.feedforward = spec.formation.feedforward
        self._shapes = ([(a.nq,) for a in spec.agents], [(a.nv,) for a in spec.agents])
        self._t: float | None = None
        self._sent = False
        self._ready = False

    @classmethod
    def from_scenario(cls, scenario) -> FleetController:
        """Build from a :class:`~fleet.io.scenario.Scenario` or a path to a scenario file (its controller side only)."""
        from ..io.fleet_spec import build_fleet_spec
        from ..io.scenario import Scenario, load_scenario

        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        return cls(build_fleet_spec(sc)[0])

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
        """Start from measured q, q̇ at time t [s] with d̂ = each agent's ``d_hat0`` (default 0)."""
        if self.path is not None:
            self.law.set_target(*self.path(t), feedforward=self.feedforward)
        self._load(q, v)
        self.law.reset_estimates()  # d̂ at the reset measurement (no torque is sent)
        self._t, self._sent, self._ready = float(t), False, True

    def __call__(self, t: float, q: Sequence, v: Sequence) -> list[np.ndarray]:
        """Torques for measured configurations q (list of (nq_i,)) and velocities v (list of (nv_i,)) at t [s]."""
        if not self._ready:
            raise FleetError("call controller.reset(q, v) before the first tick")
        t = float(t)
        h = t - float(self._t if self._t is not None else t)
        if h < 0:
            raise FleetError(f"control ticks must not go back in time (t = {t} after {self._t})")
        law = self.law
        if self.path is not None:
            law.set_target(*self.path(t), feedforward=self.feedforward)
        step = h > 0 and self._sent
        if step:  # the observers over [t_k, t]: tick k's measurement, model terms and torque held, p measured
            law.tick_prepare(h)
        self._load(q, v)
        law.measure()
        if step:
            law.tick_finish()
        law.torques()
        self._t, self._sent = t, True
        return law.tau_rows()

    @property
    def d_hat(self) -> list[np.ndarray]:
        """Current disturbance estimates d̂_i = δ_i + p_i(q_i, q̇_i) at the last measurement."""
        if not self._ready:
            raise FleetError("call controller.reset(q, v) first")
        return self.spec.layout.rows(self.law.d_hat)

    @property
    def torque(self) -> list[np.ndarray]:
        """The torques of the last tick (copies)."""
        return self.spec.layout.rows(self.law.tau)

    # --------------------------------------------------------------- internals
    def _load(self, q, v) -> None:
        """Measured q, q̇ into the law's buffers, checking the shapes (any sequence of array-likes)."""
        agents = self.spec.agents
        if len(q) != len(agents) or len(v) != len(agents):
            raise FleetError(f"expected {len(agents)} configurations and velocities, got {len(q)} and {len(v)}")
        try:  # arrays of the right shapes (what a real-time loop passes) go straight in
            fast = [x.shape for x in q] == self._shapes[0] and [x.shape for x in v] == self._shapes[1]
        except AttributeError:  # lists and other sequences: converted and checked below
            fast = False
        if fast:
            try:
                self.law.load_agents(q, v)
                return
            except TypeError:  # not real numbers (numpy refuses the cast before copying): the checks below
                pass
        qs, vs = [], []
        for i, a in enumerate(agents):
            qi, vi = q[i], v[i]
            if getattr(qi, "shape", None) != (a.nq,) or getattr(vi, "shape", None) != (a.nv,):
                qi, vi = np.asarray(qi, dtype=float), np.asarray(vi, dtype=float)
                if qi.shape != (a.nq,) or vi.shape != (a.nv,):
                    raise FleetError(f"agent '{a.name}': q must have shape ({a.nq},) and v ({a.nv},), "
                                     f"got {qi.shape} and {vi.shape}")
            qs.append(qi)
            vs.append(vi)
        self.law.load_agents(qs, vs)
