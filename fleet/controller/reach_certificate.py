r"""A tick-by-tick certificate for the sampled controller on arms: no pair of anything comes within its
avoidance radius during any hold (task or joint space, M(q), bodies, obstacles, own links, joint limits).

At tick k the controller's measurement is the exact state (q₀, q̇₀) at t₀ = t_{max(0, k−D)} (D the
measurement delay; ideal sensing: D = 0), and the torques held on the H = k − j₀ + 1 holds of the window
[t₀, t_{k+1}] are the ones it sent (shifted by the torque delay D_τ). For each agent
:func:`fleet.mathematics.reach_bound.joint_travel` bounds every joint's travel ∫|q̇_k| ≤ B_k over the
window from the model's certified constants (σ_min, ‖∂M/∂q_k‖, k_C, the gravity Jacobian) and the
disturbance's sup ‖d_i(t)‖ ≤ d̄_i, through the kinetic energy (Coriolis-free) — the observer's estimate
is not used, so nothing is assumed about it.
A point within ρ of a joint frame then moves at most ℓ·B
(:func:`fleet.mathematics.model_bounds.point_levers`), and every distance between two sets that move
at most δ_a and δ_b stays ≥ d(t₀) − δ_a − δ_b (the triangle inequality: no smoothness of the distance
is needed, so capsule pairs whose closest features switch are covered). With d(t₀) measured exactly by
an independent path (its own forward kinematics and distances, :mod:`fleet.controller.reach_kernels`), each class has a
*reach floor* per window:

- avoidance points (task space: the tracked and extra frames; joint space: x_i = q_i) of different agents;
- bodies of different robots (``[bodies]``), bodies and points against obstacles, own-link pairs
  (``[self_collision]``);
- bounded joints against their limits (the clearance of ``[joint_limits]``, else the limit itself).

A tick's arithmetic (every agent's travel bound, δ = ℓ B, every class's floors, minima and margins, the first
failing class and index, the joint-limit margins) is two compiled calls on buffers bound once
(:mod:`fleet.controller.reach_tick`); Python only reads M(q₀) and g(q₀) from Pinocchio and words a failure.
Its numpy form is the oracle ``tests/oracle.py::ReachCertificateOracle``.

While every floor is above its radius nothing touches anything on any hold: avoidance is *proved for the
run* up to ``first_failure``. It needs: the plant is the controller's model (no friction, no model error),
exact measurements (delayed by D ticks at most), the torque applied as sent (a hold that runs past the period
— a late tick — is checked again at the next tick with the length it really had, and fails only if that
longer window is not certified),
‖d_i(t)‖ ≤ d̄_i, and robots with one-dof revolute or prismatic joints of bounded travel. It bounds no
energy, so it gives no V_col bound (``V_cert_max`` null).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import FleetError
from ..mathematics.bound_call import bind, entry
from ..mathematics.model_bounds import point_levers
from ..mathematics.reach_bound import ArmConstants
from .reach_distances import ReachDistances
from .reach_tick import class_floors_bound, window_reach_bound
from .spec import FleetSpec

TICK_SLACK = 1e-9  # [s] a tick counts as on time up to this clock round-off


@dataclass(frozen=True)
class _Class:
    """One class of distances: its name, the radius its floor must stay above (per distance), and for each
    distance the two movers (rows of the fleet's lever table, −1: static)."""

    name: str
    r: np.ndarray
    a: np.ndarray
    b: np.ndarray


class ReachCertificate:
    """The certificate of the module docstring for a fleet at control period ``period`` [s].

    Args:
        spec: the fleet.
        period: h, the longest time a torque is held [s].
        constants: per agent the :class:`~fleet.mathematics.reach_bound.ArmConstants`.
        delay_ticks, torque_delay_ticks: D, D_τ [ticks] (:mod:`fleet.loop.sensing`'s chain).

    Attributes:
        times: the ticks t_k [s]. tick_floors: per certified tick the smallest floor of each class of
            :attr:`classes`, then the joint limits' (inf: none); travel: per certified tick B (Σ nv,).
        floors: per class the smallest reach floor so far [m or rad] (dict).
        margins: per class the smallest floor − radius so far.
        first_failure: (tick index, t_k [s], reason) of the first tick whose window is not certified, or None.
    """

    def __init__(self, spec: FleetSpec, period: float, constants, delay_ticks: int = 0, torque_delay_ticks: int = 0):
        why = unsupported(spec)
        if why:
            raise FleetError(f"ReachCertificate: {why}")
        if isinstance(period, bool) or not isinstance(period, int | float | np.integer | np.floating) or not (
                math.isfinite(period) and period > 0):
            raise FleetError(f"ReachCertificate: the period must be a finite number > 0 [s], got {period!r}")
        delays = (delay_ticks, torque_delay_ticks)
        if not all(isinstance(d, int | np.integer) and not isinstance(d, bool) and d >= 0 for d in delays):
            raise FleetError(f"ReachCertificate: delays must be whole numbers of ticks >= 0, got "
                             f"{delay_ticks!r}, {torque_delay_ticks!r}")
        if isinstance(constants, ArmConstants) or not hasattr(constants, "__len__") or len(constants) != spec.N:
            got = ("one ArmConstants, not a list" if isinstance(constants, ArmConstants) else
                   f"{len(constants)}" if hasattr(constants, "__len__") else type(constants).__name__)
            raise FleetError(f"ReachCertificate: {spec.N} agents need {spec.N} ArmConstants (one per agent, "
                             f"fleet.io.sampled.certified_arm_constants), got {got}")
        for i, (c, a) in enumerate(zip(constants, spec.agents, strict=True)):
            if not isinstance(c, ArmConstants):
                raise FleetError(f"ReachCertificate: constants[{i}] (agent {a.name!r}) must be ArmConstants, "
                                 f"got {type(c).__name__}")
            if c.gamma.shape != (a.nv,):
                raise FleetError(f"ReachCertificate: constants[{i}].gamma (agent {a.name!r}) has "
                                 f"{c.gamma.size} entries, its robot has nv = {a.nv} joints")
        self.spec, self.period = spec, float(period)
        self.constants: tuple[ArmConstants, ...] = tuple(constants)
        self.delay_ticks, self.torque_delay_ticks = int(delay_ticks), int(torque_delay_ticks)
        self._build_movers()
        self.start_empty()

    # ------------------------------------------------------------------ set-up
    def _build_movers(self) -> None:
        """The lever table: one row ℓ (Σ nv,) per mover (point, body), and the classes of distances."""
        spec = self.spec
        self._voff = np.cumsum([0] + [a.nv for a in spec.agents])
        rows: list[np.ndarray] = []

        def mover(agent: int, joint: int, rho: float) -> int:
            ell = np.zeros(self._voff[-1])
            lv = point_levers(spec.agents[agent].robot.model, joint, rho)
            ell[self._voff[agent]: self._voff[agent + 1]] = lv
            rows.append(ell)
            return len(rows) - 1

        self.classes: list[_Class] = []
        own = spec.layout.point_owner
        if spec.joint_space:
            self._point_rows = None
        else:
            pr = []
            for i, a in enumerate(spec.agents):
                model = a.robot.model
                for f in a.frame_ids:
                    fr = model.frames[f]
                    pr.append(mover(i, int(fr.parentJoint), float(np.linalg.norm(fr.placement.translation))))
            self._point_rows = np.array(pr, dtype=np.intp)
        P = len(own)
        allow = np.ones((spec.N, spec.N), dtype=bool) if spec.allowed is None else np.asarray(spec.allowed, bool)
        pi, pj = np.triu_indices(P, 1)
        keep = (own[pi] != own[pj]) & allow[own[pi], own[pj]]
        self._pi, self._pj = pi[keep], pj[keep]
        r = float(spec.formation.avoidance_radius)
        if spec.joint_space:  # x_i = q_i: the mover is the agent (its δ is ‖B_i‖₂, see tick)
            pa, pb = own[self._pi], own[self._pj]
        else:
            pa, pb = self._point_rows[self._pi], self._point_rows[self._pj]
        self.classes.append(_Class("points", np.full(len(self._pi), r), pa, pb))

        b = spec.bodies
        cell = b if b is not None and hasattr(b, "terms") else None
        bodies = cell.bodies if cell is not None else b
        self._bodies, self._obstacles, self._self, self._limits = None, None, None, None
        body_rows = np.zeros(0, dtype=np.intp)
        if bodies is not None:
            owner = bodies.pairs.owner
            body_rows = np.array([mover(int(owner[k]), int(bodies.joint[k]),
                                        float(np.linalg.norm(bodies.centre[k]) + bodies.radii[k]))
                                  for k in range(len(owner))], dtype=np.intp)
            if cell is None or cell.inter_robot:
                self._bodies = bodies
                pa, pb = bodies.pairs.I, bodies.pairs.J
                radius = bodies.pairs.r[pa, pb].astype(float)
                self.classes.append(_Class("bodies", radius, body_rows[pa], body_rows[pb]))
        if cell is not None and cell.obstacles is not None:
            oa = self._obstacles = cell.obstacles
            movers = list(body_rows[oa.moving])
            if oa.points is not None:
                for i, f in oa.points.points:
                    fr = spec.agents[i].robot.model.frames[spec.agents[i].robot.frame_id(f)]
                    movers.append(mover(i, int(fr.parentJoint), float(np.linalg.norm(fr.placement.translation))))
            n_obs = len(oa.obstacles)
            m = np.repeat(np.array(movers, dtype=np.intp), n_obs)
            self.classes.append(_Class("obstacles", np.tile(oa.r, len(movers)).astype(float), m,
                                       np.full(len(m), -1, dtype=np.intp)))
        if cell is not None and cell.self_collision is not None:
            sa = self._self = cell.self_collision
            # two bodies of one robot: the joints above both move them as one rigid whole, which keeps their
            # distance, so each one's reach counts only the joints it does not share with the other
            ra, rb = [], []
            for a_, b_ in zip(sa.I.tolist(), sa.J.tolist(), strict=True):
                shared = bodies.moved_by(a_) & bodies.moved_by(b_)
                for body, out in ((a_, ra), (b_, rb)):
                    rows.append(np.where(shared, 0.0, rows[body_rows[body]]))
                    out.append(len(rows) - 1)
            self.classes.append(_Class("self", np.full(len(sa.I), sa.r), np.array(ra, dtype=np.intp).reshape(-1),
                                       np.array(rb, dtype=np.intp).reshape(-1)))
        from ..bodies.joint_limits import bounded_joints

        self._lims = bounded_joints(spec.robots)
        self._pin = [(a.robot.model, a.robot.model.createData()) for a in spec.agents]  # the certificate's own data
        self._body_rows = body_rows
        clearance = cell.joint_limits.clearance if cell is not None and cell.joint_limits is not None else 0.0
        self._clearance = float(clearance)
        self._lever = np.array(rows).reshape(-1, self._voff[-1])
        # the distances at the measured q: its own forward kinematics and pair loops, one compiled call a tick
        self._reach = ReachDistances(spec, len(self._lever), self._pi, self._pj, bodies, body_rows,
                                     self._bodies is not None, self._obstacles, self._self)
        self._bind_tick()

    def _bind_tick(self) -> None:
        """The buffers of the two compiled per-tick calls (:mod:`fleet.controller.reach_tick`), bound once, and
        their entry points compiled (or loaded) now, not at the first tick."""
        spec, f64, i64, c = self.spec, np.float64, np.int64, np.ascontiguousarray
        N, n = spec.N, max(a.nv for a in spec.agents)
        nvs = np.array([a.nv for a in spec.agents], dtype=i64)
        self._M, self._V, self._G = np.zeros((N, n, n)), np.zeros((N, n)), np.zeros((N, n))
        self._TAU = np.zeros((self.delay_ticks + 1, N, n))  # the window's held torques
        self._views = [(self._M[i, :nv, :nv], self._V[i, :nv], self._G[i, :nv]) for i, nv in enumerate(nvs)]
        gamma = np.ones((N, n))
        for i, ci in enumerate(self.constants):
            gamma[i, : nvs[i]] = ci.gamma
        self._B, self._energy = np.zeros(self._voff[-1]), np.zeros(N + 1)
        reach = self._reach
        const = (c([ci.sigma for ci in self.constants], dtype=f64), gamma, c([ci.L_g for ci in self.constants],
                 dtype=f64), c([ci.d_sup for ci in self.constants], dtype=f64))
        args1 = (self._M, self._V, self._TAU, self._G, nvs, c(self._voff, dtype=i64), *const, c(self._lever),
                 np.zeros((self.delay_ticks + 1, n)), self._B, reach.delta, self._energy)
        self._bound1 = bind(*args1)
        self._entry1 = entry(window_reach_bound, self._bound1, 1, 0.0, np.zeros(self._voff[-1]))
        R = len(self._lever)

        def rows(x):
            return c(np.where(np.asarray(x) < 0, R, x), dtype=i64)

        C = len(self.classes)
        qoff = np.cumsum([0] + [a.nq for a in spec.agents])
        L = self._lims
        self._floors, self._margins = np.full(C + 1, np.inf), np.full(C + 1, np.inf)
        self._failed = np.zeros(2)
        args2 = (reach.buffers(), tuple(rows(k.a) for k in self.classes), tuple(rows(k.b) for k in self.classes),
                 tuple(c(k.r, dtype=f64) for k in self.classes), bool(spec.joint_space), c(self._voff, dtype=i64),
                 reach.delta, self._B, reach.q, c([qoff[b.agent] + b.q_index for b in L], dtype=i64).reshape(-1),
                 c([b.v_column for b in L], dtype=i64).reshape(-1), c([b.side for b in L], dtype=f64).reshape(-1),
                 c([b.limit for b in L], dtype=f64).reshape(-1), self._clearance, np.zeros(N), self._floors,
                 self._margins, self._failed)
        self._bound2 = bind(*args2)
        self._entry2 = entry(class_floors_bound, self._bound2, np.zeros(C + 1))
        self._names = [k.name for k in self.classes] + ["joint_limits"]

    def start_empty(self) -> None:
        self.times: list[float] = []
        self._floors.fill(math.inf)
        self._margins.fill(math.inf)
        self.first_failure: tuple[int, float, str] | None = None
        self._last: float | None = None
        self._started = False
        self._sent: deque = deque(maxlen=self.delay_ticks + self.torque_delay_ticks + 1)
        self.max_travel = 0.0  # the largest B_k over the run [rad or m]
        self.tick_floors: list[np.ndarray] = []  # per certified tick: each class's smallest floor, then the limits'
        self.travel: list[np.ndarray] = []  # per certified tick: B (Σ nv,), the joints' travel bound [rad or m]
        self.max_energy = 0.0  # the largest bound on ‖M^{1/2}q̇‖ over a window [√(kg m²) rad/s]
        self.late_holds = 0  # holds longer than the period, certified again with their real length
        self.longest_hold = 0.0  # the longest of them [s]
        self._pending = None  # the last tick's window, kept to check it again should its hold run late

    @property
    def floors(self) -> dict[str, float]:
        """Per class (then ``joint_limits``) the smallest reach floor so far [m or rad]."""
        return dict(zip(self._names, self._floors.tolist(), strict=True))

    @property
    def margins(self) -> dict[str, float]:
        """Per class (then ``joint_limits``) the smallest floor − radius so far [m or rad]."""
        return dict(zip(self._names, self._margins.tolist(), strict=True))

    def start(self, q, v) -> None:
        """Reset at the controller's reset measurement (lists of (nq_i,), (nv_i,))."""
        self.start_empty()
        self._started = True

    # ------------------------------------------------------------------ per tick
    def tick(self, t: float, q, v, tau: np.ndarray, g: np.ndarray, d_hat=None, grad=None) -> None:
        """Certify the window that ends with the hold starting at t [s]: q, v the measurement received now
        (lists per agent), τ (N, n) the torque just computed (``g``, ``d_hat``, ``grad``: the energy
        certificate's arguments, not used: g(q₀) is computed here from the model)."""
        if not self._started:
            raise FleetError("ReachCertificate.start(q, v) before the first tick")
        k = len(self.times)
        self.times.append(float(t))
        self._sent.append(np.asarray(tau, dtype=float).copy())
        if self.first_failure is not None:
            return
        if self._pending is not None and t - self._last > self.period + TICK_SLACK:
            # the last hold ran late: its window again, with the hold it really had (nothing else changes:
            # the buffers still hold its inputs and distances)
            pk, pj0, pH = self._pending
            self.late_holds += 1
            self.longest_hold = max(self.longest_hold, t - self._last)
            why = self._certify(pk, pH, t - self.times[pj0], None)
            if why:
                return self._fail(pk, self._last, f"the hold ran {t - self._last:.6g} s (period {self.period:g} s): "
                                  + why)
        self._last = float(t)
        j0 = max(0, k - self.delay_ticks)
        sent, Dt, n = self._sent, self.torque_delay_ticks, self._TAU.shape[2]
        for h, j in enumerate(range(j0, k + 1)):
            self._TAU[h] = sent[max(0, j - Dt) - k - 1][:, :n]
        for i, (model, data) in enumerate(self._pin):
            qi = np.asarray(q[i], dtype=float)
            M0, v0, g0 = self._views[i]
            g0[:] = pin.computeGeneralizedGravity(model, data, qi)  # the model's own g(q₀), compensated or not
            M0[:] = pin.crba(model, data, qi)
            v0[:] = v[i]
        T = (float(t) - self.times[j0]) + self.period  # the holds since the measured tick, the coming one of h
        self.tick_floors.append(np.full(len(self.classes) + 1, np.inf))
        self.travel.append(np.zeros(self._voff[-1]))
        why = self._certify(k, k - j0 + 1, T, q)
        if why:
            return self._fail(k, t, why)
        self._pending = (k, j0, k - j0 + 1)

    def _certify(self, k: int, holds: int, T: float, q) -> str:
        """Tick k's window of ``holds`` holds and length T [s] from the measurement in the buffers: '' when every
        floor clears its radius, else why. ``q``: the measured q (per agent) whose distances are measured now,
        or None to reuse the last ones (a late hold's recheck). Two compiled calls (:mod:`.reach_tick`)."""
        bad = self._entry1(self._bound1, holds, T, self.travel[k])
        e = self._energy
        done = self.spec.N if bad < 0 else bad
        if done:
            self.max_energy = max(self.max_energy, float(e[:done].max()))
        if bad >= 0:
            return (f"no bound on the travel of {self.spec.agents[bad].name}'s joints over the window "
                    "(L_g T^2 / sigma >= 1)")
        self.max_travel = max(self.max_travel, float(e[-1]))
        if q is not None:
            self._reach.measure(q)
        c = self._entry2(self._bound2, self.tick_floors[k])
        if c < 0:
            return ""
        w, f = int(self._failed[0]), float(self._failed[1])
        if c < len(self.classes):
            cl = self.classes[c]
            return f"{cl.name}: reach floor {f:.6g} <= {cl.r[w]:g} ({self._name(cl, w)})"
        b = self._lims[w]
        return (f"joint_limits: reach floor {f:.6g} <= {self._clearance:g} "
                f"({self.spec.agents[b.agent].name} {b.joint})")

    def safe_torque(self, t: float) -> None:
        """The supervisor sent its safe torque at t: that hold is not the law's, and is not certified."""
        if self.first_failure is None:
            self._fail(len(self.times), t, "the supervisor's safe torque (not the law) was held")

    def report(self) -> dict:
        """``theory.sampled.run_certificate`` (docs/guarantees.md, "The reach certificate")."""
        ff = self.first_failure

        def num(x):
            return x if math.isfinite(x) else None

        floors = {c: num(f) for c, f in self.floors.items() if c != "joint_limits" or self._lims}
        return {
            "kind": "reach", "holds": ff is None and bool(self.times), "period_s": self.period,
            "ticks": len(self.times), "delay_ticks": self.delay_ticks, "torque_delay_ticks": self.torque_delay_ticks,
            "V_cert_max": None, "V_cert_final": None,
            "reach_floor": floors.get("points"), "reach_floors": floors,
            "reach_margins": {c: num(m) for c, m in self.margins.items() if c in floors},
            "max_joint_travel": self.max_travel, "max_energy_bound": self.max_energy,
            "late_holds": self.late_holds, "longest_late_hold_s": self.longest_hold or None,
            "first_failure": None if ff is None else {"tick": ff[0], "t": ff[1], "reason": ff[2]},
            "observer_bound": "not used: the joints' travel is bounded from ||d_i(t)|| <= d_sup_i",
            "d_sup": [c.d_sup for c in self.constants],
        }

    # ------------------------------------------------------------------ internals
    def _fail(self, k: int, t: float, reason: str) -> None:
        self.first_failure = (k, float(t), reason)

    def _distances(self, q, delta: np.ndarray) -> list[np.ndarray]:
        """The distances of every class at the measured q, in the order of :attr:`classes` [m]
        (:class:`~fleet.controller.reach_distances.ReachDistances`: its own forward kinematics; points exactly;
        capsule and sphere bodies by their axes' closest points where a pair's bounding spheres leave it within
        reach of its sensing radius R (movers' reach ``delta``), elsewhere the spheres' gap, a lower bound that
        keeps the floor ≥ R; obstacles exactly; other shapes through coal)."""
        return self._reach(q, delta)

    def _name(self, c: _Class, w: int) -> str:
        if c.name == "points":
            own = self.spec.layout.point_owner
            return f"points {self._pi[w]} of {self.spec.agents[own[self._pi[w]]].name} and {self._pj[w]} of " \
                   f"{self.spec.agents[own[self._pj[w]]].name}"
        if c.name == "bodies":
            return self._bodies.pairs.describe(int(self._bodies.pairs.I[w]), int(self._bodies.pairs.J[w]))
        if c.name == "obstacles":
            row, o = divmod(w, len(self._obstacles.obstacles))
            agent, body, obs = self._obstacles.row_name(row, o)
            return f"{self.spec.agents[agent].name} {body} - {obs}"
        if c.name == "self":
            return self._self.describe(int(self._self.I[w]), int(self._self.J[w]))
        return f"pair {w}"


def unsupported(spec: FleetSpec) -> str:
    """Why the reach certificate does not cover this fleet ('' if it does)."""
    for a in spec.agents:
        if point_levers(a.robot.model, 0, 0.0) is None:
            return f"{a.name}: a joint with nv > 1 or a prismatic joint without finite limits"
        if spec.joint_space and a.nq != a.nv:
            return f"{a.name}: joint space with nq != nv (x_i = q_i is not a vector space)"
    if spec.joint_space and len({a.nq for a in spec.agents}) > 1:
        return "joint space with agents of different nq (their x_i = q_i are not comparable)"
    return ""
