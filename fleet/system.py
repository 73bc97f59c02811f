r"""The closed-loop fleet: agents + graph + control law + observers, as one ODE.

State of the continuous-time closed loop, a flat vector
``y = [q_1..q_N (Σ nq), q̇_1..q̇_N (Σ nv), δ_1..δ_N (Σ nv)]``, and its rate in
tangent coordinates ``ẏ = [q̇ (Σ nv), q̈ (Σ nv), δ̇ (Σ nv)]`` (configurations are
advanced with Pinocchio's ``integrate`` for joints with nq ≠ nv).

Two evaluations of ẏ give the same result up to rounding:

- :meth:`FleetSystem.rates_reference` reads like the paper, agent by agent:
  :meth:`~FleetSystem.kinematics`, :meth:`~FleetSystem.estimates`,
  :meth:`~FleetSystem.torques` (the control law (14)) and
  :meth:`~FleetSystem.delta_rate`. Per agent and evaluation its Pinocchio calls
  are: one ``aba`` for the plant; the simple observer one more ``aba`` (since
  :math:`sM^{-1}(C\dot q + g - \tau - \delta - p) = -s\,\mathrm{aba}(q,\dot q,\tau+\delta+p)`);
  the advanced observer one ``computeRNEADerivatives`` of the zero-gravity
  model (M, ∂(Mq̇)/∂q and Mq̇ at once) and one ``nonLinearEffects``; task space
  one frame Jacobian per avoidance point; gravity compensation one
  ``computeGeneralizedGravity``.
- :meth:`FleetSystem.rates`, what the simulator uses, evaluates the same loop on
  agent-stacked arrays (:class:`fleet.stacked.StackedLoop`): fewer Pinocchio
  calls (each term computed once) and everything else vectorised over agents.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from . import avoidance, kernels
from .agents import Agent
from .control import (
    ControlGains,
    formation_energy,
    formation_error,
    formation_gradient,
    robust_term,
)
from .graph import CommunicationGraph
from .observers import AdvancedObserver, SimpleObserver
from .stacked import StackedLoop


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
    """

    space: str
    target: np.ndarray
    sensing_radius: float
    avoidance_radius: float
    avoid: str = "all"
    avoidance_gain: float = 1.0


class FleetSystem:
    """Evaluates the closed loop of a fleet. See the module docstring for the state layout."""

    def __init__(
        self,
        agents: Sequence[Agent],
        graph: CommunicationGraph,
        gains: ControlGains,
        formation: FormationSpec,
    ):
        self.agents = tuple(agents)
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
        # for advance(): the q entries of agents with nq = nv (and their q̇ entries), and the others
        eu = [i for i, a in enumerate(self.agents) if a.nq == a.nv]
        self._eu_q = np.array([k for i in eu for k in range(self.q_slices[i].start, self.q_slices[i].stop)], dtype=int)
        self._eu_v = np.array([k for i in eu for k in range(self.v_slices[i].start, self.v_slices[i].stop)], dtype=int)
        self._manifold = [
            (a.robot._model, self.q_slices[i], self.v_slices[i]) for i, a in enumerate(self.agents) if a.nq != a.nv
        ]
        self.fids = [a.frame_ids if not self.joint_space else () for a in self.agents]
        owner = []
        for i in range(self.N):
            owner += [i] * (1 if self.joint_space else len(self.fids[i]))
        self.point_owner = np.array(owner, dtype=int)
        self.point_index = np.cumsum([0] + [int(np.sum(self.point_owner == i)) for i in range(self.N)])
        self.b = gains.b
        self.eps = gains.boundary_layer
        self.limits = [self._limit(a) for a in self.agents]
        self.saturated = np.zeros(self.N, dtype=np.int64)  # count of saturated evaluations
        self._stacked: StackedLoop | None = None  # built at the first call of rates()
        self._fast = None  # its evaluation closure

    @staticmethod
    def _limit(a: Agent) -> np.ndarray:
        lim = np.array(a.robot.effort_limit, dtype=float)
        lim[(lim <= 0) | ~np.isfinite(lim)] = np.inf
        return lim

    # ------------------------------------------------------------------ state
    def initial_state(self) -> np.ndarray:
        """``y(0)`` with δ(0) chosen so that d̂(0) equals each agent's ``d_hat0``."""
        q = np.concatenate([a.q0 for a in self.agents])
        v = np.concatenate([a.v0 for a in self.agents])
        y = np.concatenate([q, v, np.zeros(self.nv_total)])
        qs, vs = self.split(y)[:2]
        for i, a in enumerate(self.agents):
            p = self._p(a, qs[i], vs[i])
            y[self.nq_total + self.nv_total + self.v_slices[i].start :][: a.nv] = a.d_hat0 - p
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
            return kernels.axpy(y, dy, h)
        out = np.empty_like(y)
        out[self.nq_total :] = y[self.nq_total :] + h * dy[self.nv_total :]
        eq = self._eu_q
        out[eq] = y[eq] + h * dy[self._eu_v]
        integrate = pin.integrate
        for model, qs, vs in self._manifold:  # Pinocchio's q ⊕ v of the (cos, sin) joints
            out[qs] = integrate(model, y[qs], h * dy[vs])
        return out

    # ------------------------------------------------------------- kinematics
    def kinematics(self, qs):
        """Avoidance points (P, m) and per-point Jacobians (list of (m, nv), None in joint space)."""
        if self.joint_space:
            return np.array(qs, dtype=float), None
        pts, jacs = [], []
        for i, a in enumerate(self.agents):
            for f in self.fids[i]:
                p, J = a.robot._point_jacobian(qs[i], f)
                pts.append(p)
                jacs.append(J)
        return np.array(pts), jacs

    def tracked(self, points: np.ndarray) -> np.ndarray:
        """Tracked point of every agent, shape (N, m)."""
        return points[self.point_index[:-1]]

    def avoidance_gradients(self, points: np.ndarray):
        """Σ_j ∂V_ij/∂x_i at every point, shape (P, m), and the smallest close-pair distance."""
        pi, pj = avoidance.close_pairs(points, self.R, owner=self.point_owner, allowed=self.allowed)
        A = np.zeros_like(points)
        if len(pi) == 0:
            return A, math.inf
        diff = points[pi] - points[pj]
        d2 = np.einsum("ij,ij->i", diff, diff)
        dmin = math.sqrt(float(d2.min()))
        # Inside r the potential is infinite and (2)'s formula changes sign: clamp to
        # just outside r so the push stays repulsive (the run is flagged as a collision).
        d2c = np.maximum(d2, self.r * self.r * (1.0 + 1e-9))
        f = (self.kappa * avoidance.pair_gradient_coefficient(d2c, self.R, self.r))[:, None] * diff
        np.add.at(A, pi, f)
        np.add.at(A, pj, -f)
        return A, dmin

    # ------------------------------------------------------------------ terms
    def _p(self, a: Agent, q, v) -> np.ndarray:
        obs = a.observer
        if isinstance(obs, AdvancedObserver):
            _, _, Mv = a.robot._mass_terms(q, v)
            return obs.p(q, v, Mv)
        return obs.p(q, v, None)

    def estimates(self, qs, vs, deltas):
        """Per agent: (d̂_i, mass terms or None) with d̂ = δ + p(q, q̇)."""
        out = []
        for i, a in enumerate(self.agents):
            obs = a.observer
            if isinstance(obs, AdvancedObserver):
                M, K, Mv = a.robot._mass_terms(qs[i], vs[i])
                out.append((deltas[i] + obs.p(qs[i], vs[i], Mv), (M, K, Mv)))
            else:
                out.append((deltas[i] + obs.p(qs[i], vs[i], None), None))
        return out

    def torques(self, qs, vs, d_hats, points, jacs):
        """Control law (14) for every agent; returns (list of τ_i, avoidance-point min distance)."""
        X = self.tracked(points)
        F = formation_gradient(X, self.target, self.offsets, self.laplacian, self.gains.k)
        A, dmin = self.avoidance_gradients(points)
        taus = []
        for i, a in enumerate(self.agents):
            lo, hi = self.point_index[i], self.point_index[i + 1]
            if self.joint_space:
                force = F[i] + A[lo]
            else:
                force = jacs[lo].T @ F[i]
                for p in range(lo, hi):
                    force = force + jacs[p].T @ A[p]
            tau = -self.b * vs[i] - force - d_hats[i] - robust_term(vs[i], a.robust_gain, self.eps)
            if self.gains.gravity_compensation:
                tau = tau + a.robot.gravity(qs[i])
            if self.gains.torque_limits:
                lim = self.limits[i]
                if np.any(np.abs(tau) > lim):
                    self.saturated[i] += 1
                    tau = np.clip(tau, -lim, lim)
            taus.append(tau)
        return taus, dmin

    def delta_rate(self, a: Agent, q, v, delta, tau, mass_terms) -> np.ndarray:
        """δ̇ of agent a's observer, shape (nv,)."""
        obs = a.observer
        if isinstance(obs, SimpleObserver):
            return -obs.s * a.robot._aba(q, v, tau + delta + obs.s * v)
        if isinstance(obs, AdvancedObserver):
            M, K, Mv = mass_terms
            return obs.delta_rate(q, v, delta, tau, a.robot._nle(q, v), Mv, K)
        return np.zeros(a.nv)

    # -------------------------------------------------------- continuous loop
    @property
    def stacked(self) -> StackedLoop:
        """The vectorised evaluator behind :meth:`rates`, built on first use from the agents,
        graph, gains and formation (which a FleetSystem never changes afterwards)."""
        if self._stacked is None:
            self._stacked = StackedLoop(self)
            self._fast = self._stacked.rates_closure
        return self._stacked

    def rates(self, t: float, y: np.ndarray, record: bool = False):
        """``ẏ(t, y)`` of the continuous closed loop, the closest distance of a pair within R
        (``inf`` if none) and, if asked, a record dict with the points (P, m) and per-agent
        lists ``tau``, ``d``, ``d_hat`` (and ``e_norm`` (N,) = ||d_i − d̂_i||)."""
        fast = self._fast
        if fast is None:
            fast = self.stacked.rates_closure
        return fast(t, y, record)

    def rates_reference(self, t: float, y: np.ndarray, record: bool = False):
        """:meth:`rates` evaluated agent by agent with the methods above (slower; for checks)."""
        qs, vs, deltas = self.split(y)
        points, jacs = self.kinematics(qs)
        est = self.estimates(qs, vs, deltas)
        d_hats = [e[0] for e in est]
        taus, dmin = self.torques(qs, vs, d_hats, points, jacs)
        acc = np.empty(self.nv_total)
        drate = np.empty(self.nv_total)
        ds = []
        for i, a in enumerate(self.agents):
            d = a.disturbance(t)
            ds.append(d)
            sl = self.v_slices[i]
            acc[sl] = a.robot._aba(qs[i], vs[i], taus[i] + d)
            drate[sl] = self.delta_rate(a, qs[i], vs[i], deltas[i], taus[i], est[i][1])
        dy = np.concatenate([y[self.nq_total : self.nq_total + self.nv_total], acc, drate])
        if not record:
            return dy, dmin
        e_norm = np.array([float(np.linalg.norm(a - b)) for a, b in zip(ds, d_hats, strict=True)])
        return dy, dmin, {"points": points, "tau": taus, "d": ds, "d_hat": d_hats, "e_norm": e_norm}

    # -------------------------------------------------------------- diagnostics
    def lyapunov(self, y: np.ndarray) -> float:
        r"""V_col of (18): ½ Σ q̇ᵀMq̇ + ½ k ||S X̃||² (with target) + κ Σ_{pairs} V_ij."""
        qs, vs, _ = self.split(y)
        kin = self.stacked.kinetic_energy(y)
        points, _ = self.kinematics(qs)
        X = self.tracked(points)
        form = formation_energy(X, self.target, self.offsets, self.edges, self.gains.k)
        pot = avoidance.avoidance_potential(
            points, self.R, self.r, owner=self.point_owner, allowed=self.allowed
        )
        return kin + form + self.kappa * float(pot)

    def formation_error(self, points: np.ndarray) -> float:
        """||S X̃ − goal||: 0 when the master sits at x* and every edge keeps its offsets."""
        return formation_error(self.tracked(points), self.target, self.offsets, self.edges)

    def min_distance(self, points: np.ndarray) -> float:
        """Smallest distance between avoidance points of different agents."""
        d, _, _ = avoidance.min_pair_distance(points, owner=self.point_owner)
        return float(d)
