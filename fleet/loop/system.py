r"""The closed loop of a fleet: the plant and the controller, as one ODE.

State of the continuous-time closed loop, a flat vector
``y = [q_1..q_N (Σ nq), q̇_1..q̇_N (Σ nv), δ_1..δ_N (Σ nv)]``, and its rate in
tangent coordinates ``ẏ = [q̇ (Σ nv), q̈ (Σ nv), δ̇ (Σ nv)]`` (configurations are
advanced with Pinocchio's ``integrate`` for joints with nq ≠ nv).

The loop is built from the two descriptions of a scenario, the controller's
:class:`~fleet.controller.spec.FleetSpec` and the plant's :class:`~fleet.plant.spec.PlantSpec`,
sharing one :class:`~fleet.controller.layout.Layout`. One evaluation of ẏ
(:meth:`FleetSystem.rates`) is the controller and the plant apart, as on a real fleet,
each on its own state:

0. the measurement step: the plant's state is y, and its (q, q̇) (with the observer
   states δ of y) are copied into the controller's input;
1. the controller (:class:`fleet.controller.law.FleetLaw`) evaluates its nominal models at
   the measurement and computes d̂ = δ + p and the torques τ of (14);
2. τ is copied into the plant's input, and the plant (:class:`fleet.plant.plant.Plant`)
   gives q̈ from its *true* dynamics, the disturbances and any model error;
3. the controller's observers give δ̇ from the measured (q, q̇), the torques it
   commanded and its nominal model (never from q̈ or d).

The sampled-data loop (:mod:`fleet.loop.sampled`) uses the same plant with the
torques held between the ticks of a :class:`~fleet.controller.controller.FleetController`.
``tests/oracle.py`` evaluates the same closed loop agent by agent, as the paper
writes it, and is the oracle of this fast evaluation.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping

import numpy as np
import pinocchio as pin

from ..controller.spec import FleetSpec
from ..mathematics import avoidance
from ..mathematics.formation import formation_energy, formation_error
from ..plant.plant import Plant
from ..plant.spec import PlantSpec
from .agents import Agent

_KERNELS: list = []


def _kernels():
    """fleet.controller.kernels (Numba), imported on first use (then a list lookup: advance() is hot)."""
    if not _KERNELS:
        from ..controller import kernels

        _KERNELS.append(kernels)
    return _KERNELS[0]


class FleetSystem:
    """The closed loop of a fleet: the controller and the plant joined by a measurement step.

    Args:
        spec: the fleet as the controller knows it (:class:`~fleet.controller.spec.FleetSpec`).
        plant_spec: the plant (:class:`~fleet.plant.spec.PlantSpec`).

    Attributes:
        spec, plant_spec, layout: the two descriptions and the fleet's one :class:`~fleet.controller.layout.Layout`.
        agents: per agent its :class:`~fleet.loop.agents.Agent` (the controller's view and the plant's, for
            the simulator's bookkeeping): ``agent.robot`` is the nominal model, ``agent.plant_robot`` the true one.
        law: the controller's evaluation (:class:`~fleet.controller.law.FleetLaw`), built on first use or
            given by :meth:`close_through`.
        plant: the true dynamics (:class:`~fleet.plant.plant.Plant`), with its own state.
    """

    def __init__(self, spec: FleetSpec, plant_spec: PlantSpec):
        self.spec, self.plant_spec = spec, plant_spec
        lay = self.layout = spec.layout
        self.agents = tuple(
            Agent.of(a, d, p if p is not a.robot else None, f)
            for a, d, p, f in zip(spec.agents, plant_spec.disturbances, plant_spec.robots, plant_spec.friction,
                                  strict=True))
        formation = spec.formation
        self.bodies = spec.bodies  # fleet.bodies.BodyAvoidance or None
        self.graph = spec.graph
        self.gains = spec.gains
        self.formation = formation
        self.path = formation.path  # a TargetPath (fleet.controller.target) or None: the master's target moves
        self.feedforward = bool(formation.feedforward)  # with a path: the target's feedforward
        self.N = lay.N
        self.R = float(formation.sensing_radius)
        self.r = float(formation.avoidance_radius)
        self.kappa = float(formation.avoidance_gain)
        self.joint_space = spec.joint_space
        self.target = np.array(formation.target, dtype=float)
        self.m = self.target.shape[0]
        self.offsets = spec.offsets
        self.laplacian = spec.laplacian
        self.edges = list(spec.graph.edges)
        self.allowed = spec.allowed
        self.nq_total, self.nv_total = lay.nq_total, lay.nv_total
        self.q_slices, self.v_slices = lay.q_slices, lay.v_slices
        self.euclidean = lay.euclidean
        eu = [i for i, a in enumerate(self.agents) if a.nq == a.nv]
        self._eu_q = np.array([k for i in eu for k in range(self.q_slices[i].start, self.q_slices[i].stop)], dtype=int)
        self._eu_v = np.array([k for i in eu for k in range(self.v_slices[i].start, self.v_slices[i].stop)], dtype=int)
        self._manifold = [
            (a.robot.model, self.q_slices[i], self.v_slices[i]) for i, a in enumerate(self.agents) if a.nq != a.nv
        ]
        self.fids = [a.frame_ids if not self.joint_space else () for a in self.agents]
        self.point_owner = lay.point_owner
        self.point_index = lay.point_index
        self.b = spec.gains.b
        self.eps = spec.gains.boundary_layer
        self._law = None  # fleet.controller.law.FleetLaw, built on first use
        self._ends: list[int] | None = None  # record(): the agents' ends in the flat vectors (set on first use)
        self._plant: Plant | None = None
        self._rates = None
        self._sie_step = None
        N, n, nq_t, nv_t = lay.N, lay.n, lay.nq_total, lay.nv_total
        rows = np.full(N * n, nq_t + 2 * nv_t, dtype=np.intp)  # padded entries gather a 0 after y
        rows[lay.flat_index] = nq_t + np.arange(nv_t)
        self._rows_v = rows.reshape(N, n)  # y index of each (N, n) row entry of q̇ (δ: + Σ nv)
        self._rows_d = np.where(self._rows_v == nq_t + 2 * nv_t, nq_t + 2 * nv_t, self._rows_v + nv_t)
        self._yext = np.zeros(nq_t + 2 * nv_t + 1)

    # ------------------------------------------------------------ components
    @property
    def law(self):
        """The controller evaluation the loop closes through (:class:`~fleet.controller.law.FleetLaw`)."""
        if self._law is None:
            from ..controller.law import FleetLaw  # Numba kernels: imported when a fleet is evaluated, not built

            self._law = FleetLaw(self.spec)
        return self._law

    def close_through(self, law) -> None:
        """Close the loop through this law (a FleetController's), instead of building a second one."""
        if self._law is not None and self._law is not law:
            raise RuntimeError("the loop already closes through another FleetLaw")
        self._law = law

    @property
    def plant(self) -> Plant:
        """The true dynamics, on their own state (built on first use)."""
        if self._plant is None:
            self._plant = Plant(self.plant_spec, self.layout)
        return self._plant

    @property
    def saturated(self) -> np.ndarray:
        """(N,) count of evaluations in which an agent's torque was clipped at its limits."""
        return self.law.saturated

    @property
    def has_model_error(self) -> bool:
        return self.plant.has_model_error

    # ------------------------------------------------------------------ state
    def initial_state(self) -> np.ndarray:
        """``y(0)`` with δ(0) chosen so that d̂(0) equals each agent's ``d_hat0``."""
        q = np.concatenate([a.q0 for a in self.agents])
        v = np.concatenate([a.v0 for a in self.agents])
        y = np.concatenate([q, v, np.zeros(self.nv_total)])
        law = self.law
        self.load(y)
        law.reset_estimates()
        delta = self.layout.flatten(law.delta)
        y[self.nq_total + self.nv_total :] = delta
        return y

    def split(self, y: np.ndarray):
        """Per-agent views ``(qs, vs, deltas)`` of a state vector."""
        q = y[: self.nq_total]
        v = y[self.nq_total : self.nq_total + self.nv_total]
        dl = y[self.nq_total + self.nv_total :]
        return (
            [q[s] for s in self.q_slices],
            [v[s] for s in self.v_slices],
            [dl[s] for s in self.v_slices],
        )

    def advance(self, y: np.ndarray, dy: np.ndarray, h: float) -> np.ndarray:
        """``y ⊕ h dy``: configurations through Pinocchio's integrate where nq ≠ nv."""
        if self.euclidean:  # dy * h + y, in one compiled call
            return _kernels().axpy(y, dy, h)
        out = np.empty_like(y)
        out[self.nq_total :] = y[self.nq_total :] + h * dy[self.nv_total :]
        eq = self._eu_q
        out[eq] = y[eq] + h * dy[self._eu_v]
        integrate = pin.integrate
        for model, qs, vs in self._manifold:  # Pinocchio's q ⊕ v of the (cos, sin) joints
            out[qs] = integrate(model, y[qs], h * dy[vs])
        return out

    def load(self, y: np.ndarray, delta: bool = True) -> None:
        """The measurement step: (q, q̇) of y into the controller's input (and δ of y into its observers)."""
        law = self.law
        nq_t, nv_t = self.nq_total, self.nv_total
        if law.uniform:
            if delta:
                law.load_state(y)
            else:
                law.load(y[:nq_t], y[nq_t : nq_t + nv_t].reshape(self.layout.N, self.layout.n))
            return
        ext = self._yext
        ext[:-1] = y
        law.load(y[:nq_t], ext.take(self._rows_v), ext.take(self._rows_d) if delta else None)

    def flatten(self, rows: np.ndarray) -> np.ndarray:
        """The (Σ nv,) flat vector of (N, n) rows (a copy)."""
        return self.layout.flatten(rows)

    # -------------------------------------------------------- continuous loop
    def rates(self, t: float, y: np.ndarray, record: bool = False):
        """``ẏ(t, y)`` of the continuous closed loop, the closest distance of a pair within R
        (``inf`` if none) and, if asked, a record dict with the points (P, m) and per-agent
        lists ``tau``, ``d`` (external), ``d_lumped`` (what the observers estimate),
        ``d_hat`` (and ``e_norm`` (N,) = ||d_lumped_i − d̂_i||)."""
        return self.prepare()(t, y, record)

    def prepare(self):
        """Build (once) and return the evaluation closure behind :meth:`rates` (compiles its kernels)."""
        if self._rates is None:
            self._rates = self._build_rates()
        return self._rates

    def sie_stepper(self):
        """One semi-implicit Euler step of the continuous closed loop with ẏ never assembled, or ``None``
        (rows not uniform, or configurations with nq ≠ nv: step :meth:`rates` instead).

        ``step(t, y, h, record=False) -> (y_next, dmin[, record])``: the evaluation of :meth:`rates` at
        (t, y), then ``y_next`` = :func:`fleet.loop.integrators.semi_implicit_euler_step` of its ẏ, bit for
        bit (:func:`fleet.controller.kernels.sie_next`), or ``None`` if ẏ has a NaN or ±inf entry (call
        :meth:`rates` for it)."""
        self.prepare()
        return self._sie_step

    def _build_rates(self):
        """:meth:`rates` as one closure over the buffers (and :meth:`sie_stepper`'s)."""
        law, plant = self.law, self.plant
        nq_t, nv_t = self.nq_total, self.nv_total
        dy_buf = np.zeros(3 * nv_t)
        load = law.load_state if law.uniform else self.load  # uniform rows: what self.load(y) calls, directly
        evaluate = law.evaluate
        set_state = plant.set_state
        TAU, DR, DH, points = law.tau, law.delta_rate, law.d_hat, law.points
        drive = plant.driver(TAU)  # the controller's τ -> the plant's input, and q̈
        copyto, concatenate = np.copyto, np.concatenate
        uniform, flat = self.layout.uniform, self.layout.flat_index
        ACC = plant.ACC
        acc_flat, dr_flat = ACC.reshape(-1), DR.reshape(-1)  # views, once
        _kernels().warm_up_updates(np.zeros(nq_t + 2 * nv_t), nv_t)
        if nq_t == nv_t:  # and the fused step with these very buffers (δ̇ is a read-only view: its own type)
            _kernels().sie_next(np.zeros(3 * nv_t), acc_flat, dr_flat, 0.0, nv_t)
        path, ff = self.path, self.feedforward

        def rates(t: float, y: np.ndarray, record: bool = False):
            if path is not None:  # the master's target at t (and the feedforward of its motion)
                law.set_target(*path(t), feedforward=ff)
            load(y)  # the measurement: the plant's (q, q̇) -> the controller's input (and δ)
            set_state(y)  # the plant's own state
            dmin = evaluate(True, True)  # the nominal terms, τ and δ̇: the controller
            drive(t)  # the controller's τ -> the plant's input; q̈: the plant
            if uniform:
                dy = concatenate((y[nq_t : nq_t + nv_t], acc_flat, dr_flat))
            else:
                dy = dy_buf.copy()
                copyto(dy[:nv_t], y[nq_t : nq_t + nv_t])
                ACC.reshape(-1).take(flat, out=dy[nv_t : 2 * nv_t])
                DR.reshape(-1).take(flat, out=dy[2 * nv_t :])
            if not record:
                return dy, dmin
            return dy, dmin, self.record(y, points, TAU, plant.D, DH, ACC)

        sie_next = _kernels().sie_next

        def sie_step(t: float, y: np.ndarray, h: float, record: bool = False):
            if path is not None:  # the evaluation exactly as in rates (uniform rows) ...
                law.set_target(*path(t), feedforward=ff)
            load(y)
            set_state(y)
            dmin = evaluate(True, True)
            drive(t)
            y_next = sie_next(y, acc_flat, dr_flat, h, nv_t)  # ... and the step from ẏ = [q̇, q̈, δ̇] of its buffers
            if not record:
                return y_next, dmin
            return y_next, dmin, self.record(y, points, TAU, plant.D, DH, ACC)

        self._sie_step = sie_step if uniform and self.euclidean else None
        return rates

    def record(self, y, points, TAU, D, DH, ACC) -> EvaluationRecord:
        """The record of an evaluation (see :meth:`rates`); ``_flat``: Σnv vectors of τ, d, d̂, d_lumped."""
        tau_f, d_f, dh_f = self.flatten(TAU), self.flatten(D), self.flatten(DH)
        if self._ends is None:  # once: the agents' ends in the flat vectors, and whether the plant differs
            self._ends = [sl.stop for sl in self.v_slices][:-1]
            self._ends_index = np.array([0, *self._ends], dtype=np.intp)
            self._model_error = self.plant.has_model_error
        ends = self._ends
        if self._model_error:
            qs, vs, _ = self.split(y)
            taus, accs = np.split(tau_f, ends), np.split(self.flatten(ACC), ends)
            lumped_f = np.concatenate(self.plant.lumped(qs, vs, taus, accs))
        else:
            lumped_f = d_f
        e = lumped_f - dh_f
        e_norm = np.sqrt(np.add.reduceat(e * e, self._ends_index))
        return EvaluationRecord(np.array(points, dtype=float), (tau_f, d_f, dh_f, lumped_f), e_norm, ends)

    # ------------------------------------------------------------- kinematics
    def kinematics(self, qs):
        """Avoidance points (P, m) and per-point world-aligned linear Jacobians (list of (m, nv);
        None in joint space), agent by agent (for checks and set-up, not the simulator's path)."""
        if self.joint_space:
            return np.array(qs, dtype=float), None
        pts, jacs = [], []
        for i, a in enumerate(self.agents):
            for f in self.fids[i]:
                p, J = a.robot.point_jacobian(qs[i], f)
                pts.append(p)
                jacs.append(J)
        return np.array(pts), jacs

    def tracked(self, points: np.ndarray) -> np.ndarray:
        """Tracked point of every agent, shape (N, m)."""
        return points[self.point_index[:-1]]

    # -------------------------------------------------------------- diagnostics
    def kinetic_energy(self, y: np.ndarray) -> float:
        """½ Σ_i q̇_iᵀ M_i(q_i) q̇_i of the plant (the true inertia)."""
        qs, vs, _ = self.split(y)
        e = 0.0
        for a, q, v in zip(self.agents, qs, vs, strict=True):
            e += 0.5 * float(v @ (a.plant_robot.mass_matrix(q) @ v))
        return e

    def target_at(self, t: float) -> np.ndarray:
        """The master's target x*(t) (m,): the path's, or the fixed one."""
        return self.path(t)[0] if self.path is not None else self.target.copy()

    def lyapunov(self, y: np.ndarray, target: np.ndarray | None = None) -> float:
        r"""V_col of (18): ½ Σ q̇ᵀMq̇ + ½ k ||S X̃||² (with target) + κ Σ_{pairs} V_ij (+ the body pairs' κ_b V).

        ``target``: x* to measure the formation term against (default: the fixed target)."""
        qs, _, _ = self.split(y)
        kin = self.kinetic_energy(y)
        points, _ = self.kinematics(qs)
        X = self.tracked(points)
        goal = self.target if target is None else target
        form = formation_energy(X, goal, self.offsets, self.edges, self.gains.k)
        pot = avoidance.avoidance_potential(
            points, self.R, self.r, owner=self.point_owner, allowed=self.allowed
        )
        body = self.bodies.potential(qs) if self.bodies is not None else 0.0  # Σ κ_b V(d_body)
        return kin + form + self.kappa * float(pot) + body

    def formation_error(self, points: np.ndarray, target: np.ndarray | None = None) -> float:
        """||S X̃ − goal||: 0 when the master sits at x* (default: the fixed target) and every edge keeps its
        offsets."""
        goal = self.target if target is None else target
        return formation_error(self.tracked(points), goal, self.offsets, self.edges)

    def min_distance(self, points: np.ndarray) -> float:
        """Smallest distance between avoidance points of different agents."""
        d, _, _ = avoidance.min_pair_distance(points, owner=self.point_owner)
        return float(d)


class EvaluationRecord(Mapping):
    """What :meth:`FleetSystem.rates` records of one evaluation, as a read-only mapping.

    Keys: ``points`` (P, m); ``tau``, ``d``, ``d_lumped``, ``d_hat``: per-agent lists of (nv_i,) arrays;
    ``e_norm`` (N,) = ||d_lumped_i − d̂_i||; ``_flat``: (τ, d, d̂, d_lumped) as (Σ nv,) vectors. The
    per-agent lists are split from the flat vectors when first read (the recorder stores the flat ones:
    splitting 4 × 1024 agents at every sample cost more than the rest of a point-mass run).
    """

    _LISTS = {"tau": 0, "d": 1, "d_hat": 2, "d_lumped": 3}

    def __init__(self, points: np.ndarray, flat: tuple, e_norm: np.ndarray, ends: list[int]):
        self._items: dict = {"points": points, "e_norm": e_norm, "_flat": flat}
        self._ends = ends

    def __getitem__(self, key: str):
        if key not in self._items and key in self._LISTS:
            self._items[key] = np.split(self._items["_flat"][self._LISTS[key]], self._ends)
        return self._items[key]

    def __iter__(self) -> Iterator[str]:
        return iter(("points", "tau", "d", "d_lumped", "d_hat", "e_norm", "_flat"))

    def __len__(self) -> int:
        return 7
