r"""The closed loop of a fleet: the plant and the controller, as one ODE.

State of the continuous-time closed loop, a flat vector
``y = [q_1..q_N (Σ nq), q̇_1..q̇_N (Σ nv), δ_1..δ_N (Σ nv)]``, and its rate in
tangent coordinates ``ẏ = [q̇ (Σ nv), q̈ (Σ nv), δ̇ (Σ nv)]`` (configurations are
advanced with Pinocchio's ``integrate`` for joints with nq ≠ nv).

One evaluation of ẏ (:meth:`FleetSystem.rates`) is the controller and the plant
apart, as on a real fleet:

1. the controller (:class:`fleet.controller.law.FleetLaw`) measures (q, q̇), evaluates its
   nominal models and computes d̂ = δ + p and the torques τ of (14);
2. the plant (:class:`fleet.plant.plant.Plant`) applies τ: q̈ from its *true* dynamics,
   the disturbances and any model error;
3. the controller's observers give δ̇ from the measured (q, q̇), the torques it
   commanded and its nominal model (never from q̈ or d).

The sampled-data loop (:mod:`fleet.loop.sampled`) uses the same plant with the
torques held between the ticks of a :class:`~fleet.controller.controller.FleetController`.
``tests/oracle.py`` evaluates the same closed loop agent by agent, as the paper
writes it, and is the oracle of this fast evaluation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ..controller.gains import ControlGains
from ..mathematics import avoidance
from ..mathematics.formation import formation_energy, formation_error
from ..mathematics.graph import CommunicationGraph
from ..plant.plant import Plant
from .agents import Agent

if TYPE_CHECKING:
    from ..controller.target import TargetPath

_KERNELS: list = []


def _kernels():
    """fleet.controller.kernels (Numba), imported on first use (then a list lookup: advance() is hot)."""
    if not _KERNELS:
        from ..controller import kernels

        _KERNELS.append(kernels)
    return _KERNELS[0]


@dataclass(frozen=True)
class FormationSpec:
    """Where the formation lives and how agents avoid each other.

    Attributes:
        space: ``"joint"`` (x_i = q_i) or ``"task"`` (x_i = world frame position).
        target: master target x*, shape (m,).
        sensing_radius: R [m], > r.
        avoidance_radius: r [m], > 0.
        avoid: ``"all"`` pairs (default; what (18) needs) or ``"neighbors"`` ((14) literally).
        avoidance_gain: κ > 0 multiplying every V_ij (1 in the paper). Scaling the
            potential keeps (18)-(19) intact and lets task-space fleets in metres
            balance repulsion against the formation stiffness.
        path: the master's moving target (:class:`fleet.controller.target.TargetPath`: x*(t), ẋ*, ẍ*), or
            None for the fixed ``target`` (then ``target`` is the path's start).
        feedforward: with a path, add the feedforward of the target's motion (fleet/controller/target.py).
    """

    space: str
    target: np.ndarray
    sensing_radius: float
    avoidance_radius: float
    avoid: str = "all"
    avoidance_gain: float = 1.0
    path: TargetPath | None = None
    feedforward: bool = True


class FleetSystem:
    """The closed loop of a fleet. See the module docstring for the state layout.

    Attributes:
        agents: the agents; ``agent.robot`` is the controller's nominal model,
            ``agent.plant_robot`` the true one (the same object without model error).
        law: the controller's evaluation (:class:`~fleet.controller.law.FleetLaw`).
        plant: the true dynamics (:class:`~fleet.plant.plant.Plant`).
    """

    def __init__(
        self,
        agents: Sequence[Agent],
        graph: CommunicationGraph,
        gains: ControlGains,
        formation: FormationSpec,
        bodies=None,
    ):
        self.agents = tuple(agents)
        self.path = formation.path  # a TargetPath (fleet.controller.target) or None: the master's target moves
        self.feedforward = bool(formation.feedforward)  # with a path: the target's feedforward
        self.bodies = bodies  # fleet.bodies.BodyAvoidance or None
        self.graph = graph
        self.gains = gains
        self.formation = formation
        self.N = len(self.agents)
        self.R = float(formation.sensing_radius)
        self.r = float(formation.avoidance_radius)
        self.kappa = float(formation.avoidance_gain)
        self.joint_space = formation.space == "joint"
        self.target = np.array(formation.target, dtype=float)
        self.m = self.target.shape[0]
        self.offsets = np.array([a.offset for a in self.agents], dtype=float)
        self.laplacian = graph.laplacian()
        self.edges = list(graph.edges)
        self.allowed = graph.pair_mask() if formation.avoid == "neighbors" else None
        nq = [a.nq for a in self.agents]
        nv = [a.nv for a in self.agents]
        self.nq_total, self.nv_total = sum(nq), sum(nv)
        qo, vo = np.cumsum([0, *nq]), np.cumsum([0, *nv])
        self.q_slices = [slice(int(qo[i]), int(qo[i + 1])) for i in range(self.N)]
        self.v_slices = [slice(int(vo[i]), int(vo[i + 1])) for i in range(self.N)]
        self.euclidean = all(a.nq == a.nv for a in self.agents)
        eu = [i for i, a in enumerate(self.agents) if a.nq == a.nv]
        self._eu_q = np.array([k for i in eu for k in range(self.q_slices[i].start, self.q_slices[i].stop)], dtype=int)
        self._eu_v = np.array([k for i in eu for k in range(self.v_slices[i].start, self.v_slices[i].stop)], dtype=int)
        self._manifold = [
            (a.robot.model, self.q_slices[i], self.v_slices[i]) for i, a in enumerate(self.agents) if a.nq != a.nv
        ]
        self.fids = [a.frame_ids if not self.joint_space else () for a in self.agents]
        owner = []
        for i in range(self.N):
            owner += [i] * (1 if self.joint_space else len(self.fids[i]))
        self.point_owner = np.array(owner, dtype=int)
        self.point_index = np.cumsum([0] + [int(np.sum(self.point_owner == i)) for i in range(self.N)])
        self.b = gains.b
        self.eps = gains.boundary_layer
        self._law = None  # fleet.controller.law.FleetLaw, built on first use
        self._plant: Plant | None = None
        self._rates = None

    # ------------------------------------------------------------ components
    def make_law(self):
        """A new controller evaluation of this fleet (its own buffers): a :class:`~fleet.controller.law.FleetLaw`."""
        from ..controller.law import FleetLaw  # Numba kernels: imported when a fleet is evaluated, not built

        return FleetLaw(self.agents, self.laplacian, self.gains, self.formation, allowed=self.allowed,
                        owner=self.point_owner, point_index=self.point_index, bodies=self.bodies)

    @property
    def law(self):
        """The controller evaluation of the continuous loop, built on first use."""
        if self._law is None:
            self._law = self.make_law()
        return self._law

    @property
    def plant(self) -> Plant:
        """The true dynamics, on the same (q, q̇) buffers as :attr:`law` (the continuous loop measures exactly)."""
        if self._plant is None:
            law = self.law
            self._plant = Plant(
                [a.plant_robot for a in self.agents], [a.disturbance for a in self.agents],
                [a.friction for a in self.agents], law.qs, law.V, law.Q if law.uniform else None,
                tau=law.TAU,  # the plant applies exactly the torque the controller commands
                nominal=[a.robot for a in self.agents],
            )
            self._build_layout()
        return self._plant

    @property
    def saturated(self) -> np.ndarray:
        """(N,) count of evaluations in which an agent's torque was clipped at its limits."""
        return self.law.saturated

    @property
    def has_model_error(self) -> bool:
        return self.plant.has_model_error

    def _build_layout(self) -> None:
        """Index arrays between the flat y and the (N, n) rows of the law and plant."""
        law = self.law
        N, n, nq_t, nv_t = self.N, law.n, self.nq_total, self.nv_total
        flat = np.concatenate([i * n + np.arange(a.nv) for i, a in enumerate(self.agents)])
        self._flat = flat  # (Σ nv,): position of each flat entry in the (N, n) rows
        rows = np.full(N * n, nq_t + 2 * nv_t, dtype=np.intp)  # padded entries gather a 0 after y
        rows[flat] = nq_t + np.arange(nv_t)
        self._rows_v = rows.reshape(N, n)
        self._rows_d = np.where(self._rows_v == nq_t + 2 * nv_t, nq_t + 2 * nv_t, self._rows_v + nv_t)
        self._yext = np.zeros(nq_t + 2 * nv_t + 1)

    # ------------------------------------------------------------------ state
    def initial_state(self) -> np.ndarray:
        """``y(0)`` with δ(0) chosen so that d̂(0) equals each agent's ``d_hat0``."""
        q = np.concatenate([a.q0 for a in self.agents])
        v = np.concatenate([a.v0 for a in self.agents])
        y = np.concatenate([q, v, np.zeros(self.nv_total)])
        law = self.law
        _ = self.plant
        self.load(y)
        law.measure()
        law.torques(count=False)
        p = law.p()
        for i, a in enumerate(self.agents):
            y[self.nq_total + self.nv_total + self.v_slices[i].start :][: a.nv] = a.d_hat0 - p[i, : a.nv]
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
        """Measured (q, q̇) and the observer states δ of y into the law's (and plant's) buffers."""
        law = self.law
        nq_t, nv_t = self.nq_total, self.nv_total
        if law.uniform:
            if delta:
                law.load_state(y)
            else:
                law.load(y[:nq_t], y[nq_t : nq_t + nv_t].reshape(law.V.shape))
            return
        ext = self._yext
        ext[:-1] = y
        law.load(y[:nq_t], ext.take(self._rows_v), ext.take(self._rows_d) if delta else None)

    def flatten(self, rows: np.ndarray) -> np.ndarray:
        """The (Σ nv,) flat vector of (N, n) rows (a copy)."""
        return rows.reshape(-1)[self._flat] if not self.law.uniform else rows.reshape(-1).copy()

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

    def _build_rates(self):
        """:meth:`rates` as one closure over the buffers."""
        law, plant = self.law, self.plant
        nq_t, nv_t = self.nq_total, self.nv_total
        dy_buf = np.zeros(3 * nv_t)
        load, measure, torques = self.load, law.measure, law.torques
        accel, TAU = plant.acceleration, law.TAU
        copyto, concatenate = np.copyto, np.concatenate
        uniform, flat = law.uniform, self._flat
        ACC, DR = plant.ACC, law.DR
        _kernels().warm_up_updates(np.zeros(nq_t + 2 * nv_t), nv_t)
        path, ff = self.path, self.feedforward

        def rates(t: float, y: np.ndarray, record: bool = False):
            if path is not None:
                law.set_target(*path(t), feedforward=ff)
            load(y)
            measure()
            dmin = torques(True, True)  # τ and δ̇: the controller (τ lands in the plant's TAU)
            accel(t)  # q̈: the plant
            if uniform:
                dy = concatenate((y[nq_t : nq_t + nv_t], ACC.reshape(-1), DR.reshape(-1)))
            else:
                dy = dy_buf.copy()
                copyto(dy[:nv_t], y[nq_t : nq_t + nv_t])
                ACC.reshape(-1).take(flat, out=dy[nv_t : 2 * nv_t])
                DR.reshape(-1).take(flat, out=dy[2 * nv_t :])
            if not record:
                return dy, dmin
            return dy, dmin, self.record(y, law.points, TAU, plant.D, law.DH, ACC)

        return rates

    def record(self, y, points, TAU, D, DH, ACC) -> dict:
        """The record dict of an evaluation (see :meth:`rates`); ``_flat``: Σnv vectors of τ, d, d̂."""
        tau_f, d_f, dh_f = self.flatten(TAU), self.flatten(D), self.flatten(DH)
        ends = [sl.stop for sl in self.v_slices][:-1]
        if self.plant.has_model_error:
            qs, vs, _ = self.split(y)
            taus, accs = np.split(tau_f, ends), np.split(self.flatten(ACC), ends)
            lumped_f = np.concatenate(self.plant.lumped(qs, vs, taus, accs))
        else:
            lumped_f = d_f
        e = lumped_f - dh_f
        e_norm = np.sqrt(np.add.reduceat(e * e, np.array([0, *ends], dtype=np.intp)))
        return {
            "points": np.array(points, dtype=float),
            "tau": np.split(tau_f, ends),
            "d": np.split(d_f, ends),
            "d_lumped": np.split(lumped_f, ends),
            "d_hat": np.split(dh_f, ends),
            "e_norm": e_norm,
            "_flat": (tau_f, d_f, dh_f, lumped_f),
        }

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
