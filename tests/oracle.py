r"""The closed loop agent by agent, as the paper writes it: the oracle of the fast evaluation.

:func:`rates` evaluates ẏ = [q̇, q̈, δ̇] of a :class:`fleet.loop.system.FleetSystem`
with the readable per-agent functions of :mod:`fleet.mathematics.formation` (formation
gradient, robust term), :mod:`fleet.mathematics.avoidance` (pair gradients) and
the observers' p and δ̇ (here: :func:`observer_p`, :func:`advanced_delta_rate`), the controller on each agent's nominal
``robot`` and the plant on its ``plant_robot``:

.. math::
    \tau_i = g_i - b\dot q_i - J_i^T[\alpha_i k(x_i - x^*) + k\sum_{j\in N_i}(\tilde x_i - \tilde x_j)
             + \sum_j \partial V_{ij}/\partial x_i] - \hat d_i - \rho_i\dot q_i/\max(\|\dot q_i\|, \varepsilon)

    M^p\ddot q = \tau + d - f(\dot q) - C^p\dot q - g^p \ \text{(plant)},\qquad
    \dot\delta \ \text{from the nominal } M, C\dot q + g, \partial(M\dot q)/\partial q \ \text{(controller)}.

Slow (many Pinocchio and numpy calls per agent) and independent of
:mod:`fleet.controller.law` and :mod:`fleet.controller.kernels`, which must agree with it.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from fleet.controller.reach_certificate import TICK_SLACK, ReachCertificate
from fleet.errors import FleetError
from fleet.mathematics import avoidance
from fleet.mathematics import hold_certificate as hc
from fleet.mathematics.observers import AdvancedObserver, SimpleObserver
from fleet.mathematics.reach_bound import joint_travel as reach_travel


def formation_gradient(
    X: np.ndarray, target: np.ndarray, offsets: np.ndarray, laplacian: np.ndarray, k: float
) -> np.ndarray:
    r"""Gradient of :math:`\tfrac12 k\|S\tilde X\|^2` (with the master's target), shape (N, m).

    Row i is :math:`\alpha_i k (x_i - x^*) + k\sum_{j\in N_i}(\tilde x_i - \tilde x_j)`,
    i.e. ``k (Lap @ (X - offsets))`` plus ``k (x_0 - x*)`` on the master's row.

    Args:
        X: tracked points, shape (N, m).
        target: master target x*, shape (m,).
        offsets: formation offsets c_i, shape (N, m).
        laplacian: graph Laplacian, shape (N, N).
        k: formation gain.
    """
    F = laplacian @ (X - offsets)
    F[0] += X[0] - target
    return k * F


def robust_term(v: np.ndarray, rho: float, eps: float) -> np.ndarray:
    r"""``ρ v / max(||v||, ε)``, and 0 when ``v = 0`` (shape of v)."""
    if rho == 0.0:
        return np.zeros_like(v)
    n = math.sqrt(float(v @ v))
    if n == 0.0:
        return np.zeros_like(v)
    return (rho / max(n, eps)) * v


def observer_p(obs, q, v, Mv=None):
    """p(q, q̇) of an observer: s q̇ (simple), L M q̇ + r(q) (advanced), 0 (none); ``Mv`` = M(q) q̇."""
    if isinstance(obs, SimpleObserver):
        return obs.s * v
    if isinstance(obs, AdvancedObserver):
        out = obs.L @ Mv
        return out + q if obs.uses_identity_r else out
    return np.zeros_like(v)


def advanced_delta_rate(obs, q, v, delta, tau, nle, Mv, dMv_dq):
    """δ̇ = −Lδ − (L ∂(Mq̇)/∂q + ∂r/∂q) q̇ + L(C q̇ + g − p − τ) of the advanced observer, shape (nv,)."""
    p = observer_p(obs, q, v, Mv)
    drift = obs.L @ (dMv_dq @ v)
    if obs.uses_identity_r:
        drift = drift + v
    return -obs.L @ delta - drift + obs.L @ (nle - p - tau)


def kinematics(system, qs):
    """Avoidance points (P, m) and their world-aligned linear Jacobians (None in joint space)."""
    return system.kinematics(qs)


def avoidance_gradients(system, points):
    """Σ_j κ ∂V_ij/∂x_i at every point (P, m), and the smallest close-pair distance."""
    pi, pj = avoidance.close_pairs(points, system.R, owner=system.point_owner, allowed=system.allowed)
    A = np.zeros_like(points)
    if len(pi) == 0:
        return A, math.inf
    diff = points[pi] - points[pj]
    d2 = np.einsum("ij,ij->i", diff, diff)
    dmin = math.sqrt(float(d2.min()))
    d2c = np.maximum(d2, system.r * system.r * (1.0 + 1e-9))  # clamped just outside r, as the law does
    f = (system.kappa * avoidance.pair_gradient_coefficient(d2c, system.R, system.r))[:, None] * diff
    np.add.at(A, pi, f)
    np.add.at(A, pj, -f)
    return A, dmin


def estimates(system, qs, vs, deltas):
    """Per agent d̂_i = δ_i + p_i(q_i, q̇_i) on the nominal model."""
    out = []
    for i, a in enumerate(system.agents):
        obs = a.observer
        Mv = a.robot.mass_matrix(qs[i]) @ vs[i] if isinstance(obs, AdvancedObserver) else None
        out.append(deltas[i] + observer_p(obs, qs[i], vs[i], Mv))
    return out


def torques(system, qs, vs, d_hats, points, jacs, saturated=None):
    """Control law (14) for every agent: list of τ_i, and the close-pair min distance."""
    X = system.tracked(points)
    F = formation_gradient(X, system.target, system.offsets, system.laplacian, system.gains.k)
    A, dmin = avoidance_gradients(system, points)
    taus = []
    for i, a in enumerate(system.agents):
        lo, hi = system.point_index[i], system.point_index[i + 1]
        if system.joint_space:
            force = F[i] + A[lo]
        else:
            force = jacs[lo].T @ F[i]
            for p in range(lo, hi):
                force = force + jacs[p].T @ A[p]
        tau = -system.b * vs[i] - force - d_hats[i] - robust_term(vs[i], a.robust_gain, system.eps)
        if system.gains.gravity_compensation:
            tau = tau + a.robot.gravity(qs[i])
        if system.gains.torque_limits:
            lim = np.array(a.robot.effort_limit, dtype=float)
            lim[(lim <= 0) | ~np.isfinite(lim)] = np.inf
            if np.any(np.abs(tau) > lim) and saturated is not None:
                saturated[i] += 1
            tau = np.clip(tau, -lim, lim)
        taus.append(tau)
    return taus, dmin


def delta_rate(a, q, v, delta, tau):
    """δ̇ of agent a's observer from its nominal model, shape (nv,)."""
    obs, rb = a.observer, a.robot
    if isinstance(obs, SimpleObserver):
        M = rb.mass_matrix(q)
        p = observer_p(obs, q, v)
        return -obs.s * np.linalg.solve(M, delta + p) + obs.s * np.linalg.solve(M, rb.nonlinear_effects(q, v) - tau)
    if isinstance(obs, AdvancedObserver):
        M = rb.mass_matrix(q)
        K = rb.mass_matrix_jacobian(q, v)
        return advanced_delta_rate(obs, q, v, delta, tau, rb.nonlinear_effects(q, v), M @ v, K)
    return np.zeros(a.nv)


def plant_acceleration(a, q, v, tau, d):
    """q̈ of agent a's plant under τ and d (friction included)."""
    f = a.friction(v) if a.friction is not None else 0.0
    return a.plant_robot.forward_dynamics(q, v, tau + d - f)


def rates(system, t: float, y: np.ndarray, record: bool = False):
    """ẏ of the closed loop agent by agent, the close-pair min distance and (if asked) a record dict."""
    qs, vs, deltas = system.split(y)
    points, jacs = kinematics(system, qs)
    d_hats = estimates(system, qs, vs, deltas)
    taus, dmin = torques(system, qs, vs, d_hats, points, jacs)
    acc, drate, ds = [], [], []
    for i, a in enumerate(system.agents):
        d = a.disturbance(t)
        ds.append(d)
        acc.append(plant_acceleration(a, qs[i], vs[i], taus[i], d))
        drate.append(delta_rate(a, qs[i], vs[i], deltas[i], taus[i]))
    dy = np.concatenate([y[system.nq_total : system.nq_total + system.nv_total], *acc, *drate])
    if not record:
        return dy, dmin
    return dy, dmin, {"points": points, "tau": taus, "d": ds, "d_hat": d_hats}


def desired_joint_motion(J, Jdot, xd, xdd, damping):
    r"""(q̇_d, q̈_d) = (J⁺ẋ*, J⁺ẍ* + J̇⁺ẋ*), J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹, J̇⁺ = J̇ᵀA − J⁺(J̇Jᵀ + JJ̇ᵀ)A (A = (JJᵀ + λ²I)⁻¹):
    the matrix form of fleet.controller.target's kernel."""
    A = np.linalg.inv(J @ J.T + damping * damping * np.eye(J.shape[0]))
    Jp = J.T @ A
    Jp_dot = Jdot.T @ A - Jp @ (Jdot @ J.T + J @ Jdot.T) @ A
    return Jp @ xd, Jp @ xdd + Jp_dot @ xd


def feedforward(robot, frame, q, v, xd, xdd, b, rho, eps, damping):
    """τ_ff = M q̈_d + C(q, q̇) q̇_d + b q̇_d + ρ(q̇/‖q̇‖ − s/‖s‖) of one agent, from the Robot's public methods."""
    if frame is None:
        qd, qdd = np.asarray(xd, float), np.asarray(xdd, float)
    else:
        qd, qdd = desired_joint_motion(robot.frame_jacobian(q, frame), robot.frame_jacobian_time_variation(q, v, frame),
                                       xd, xdd, damping)
    tau = robot.mass_matrix(q) @ qdd + robot.coriolis_matrix(q, v) @ qd + b * qd
    return tau + robust_term(v, rho, eps) - robust_term(v - qd, rho, eps)


# --- the holds of the sampled controller, readable: the oracle of fleet.mathematics.hold_certificate


def _norms(A: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("...j,...j->...", A, A))


def window_bound(c, h: float, X: np.ndarray, V: np.ndarray, Fs: np.ndarray, grad: np.ndarray, e_tick=None):
    """:func:`fleet.mathematics.hold_certificate.window_bound` in numpy (its oracle): the known motion
    (u_j, p_j) hold by hold, then the same terms over arrays."""
    Fs = np.asarray(Fs, dtype=float)
    H = len(Fs)
    A = np.einsum("iab,jib->jia", c.M_inv, Fs)  # (H, N, n)
    U = np.concatenate([V[None], V[None] + h * np.cumsum(A, axis=0)])  # u_0 .. u_H
    P = np.zeros_like(U)
    for j in range(H):
        P[j + 1] = P[j] + h * U[j] + 0.5 * h * h * A[j]
    G = Fs + grad[None]
    e, w, sig = (c.e_tick if e_tick is None else e_tick), c.omega, c.sigma_min
    s0, s1 = h * np.arange(H)[:, None], h * np.arange(1, H + 1)[:, None]  # (H, 1)
    mj = (e * (s1**2 - s0**2) / 2 + w * (s1**3 - s0**3) / 6) / sig  # (H, N): ∫ m_i on hold j
    T = H * h
    m_int = (e * T**2 / 2 + w * T**3 / 6) / sig
    un, an = _norms(U[:H]), _norms(A)
    work = h * np.sum(U[:H] * G) + 0.5 * h * h * np.sum(A * G) + np.sum(_norms(G) * mj)
    resid = np.sum((un + h * an) * (e * h + w * (s1**2 - s0**2) / 2) + mj * (e + w * s1))
    reach = np.max(_norms(P[:H]) + h * un + 0.5 * h * h * an, axis=0) + m_int
    dvi = m_int + np.sum(h * _norms(U[:H] - U[0][None]) + 0.5 * h * h * an, axis=0)
    breg = 0.5 * c.k * c.lam_max * float(reach @ reach)
    i, k = np.triu_indices(len(X), 1)
    dP, dU, dA = P[:H, i] - P[:H, k], U[:H, i] - U[:H, k], A[:, i] - A[:, k]
    far = np.max(_norms(dP) + h * _norms(dU) + 0.5 * h * h * _norms(dA), axis=0)
    rel = far + m_int[i] + m_int[k]
    floor = _norms(X[i] - X[k]) - rel
    near = floor < c.R
    total = float(work + resid + breg)
    pot = float(avoidance.avoidance_potential(X, c.R, c.r))
    if not np.any(near):
        return hc.HoldBound(total, reach, math.inf, None, dvi, pot)
    i, k, floor, rel = i[near], k[near], floor[near], rel[near]
    total += 0.5 * c.kappa * float(hc.pair_curvatures(floor, c.R, c.r)[1] @ rel**2)
    m = int(np.argmin(floor))
    return hc.HoldBound(total, reach, float(floor[m]), (int(i[m]), int(k[m])), dvi, pot)


class ReachDistances:
    r"""The reach certificate's distances at the measured q, readably: the oracle of
    :class:`fleet.controller.reach_distances.ReachDistances` (its compiled kernel).

    Points by Pinocchio's forward kinematics on data of its own (base applied); bodies by Pinocchio's
    geometry placements (:class:`fleet.bodies.checks.GeometryPlacements`) and coal's signed distance where a
    pair's bounding spheres leave it within reach of its sensing radius R, :math:`g - \delta_a - \delta_b < R`
    (g the spheres' gap, δ the bodies' reach), elsewhere g (a lower bound); obstacles by coal for every
    (body or point, obstacle); own-link pairs like the bodies. ``cert`` is a
    :class:`~fleet.controller.reach_certificate.ReachCertificate`; calling it with (q per agent, δ) gives the
    distances per class in the order of ``cert.classes``; after a call :attr:`skipped` holds, per class of
    pairs ("bodies", "self"), which pairs the bounding spheres left out of the narrow phase (bool (K,)).
    """

    def __init__(self, cert):
        import coal
        import pinocchio as pin

        from fleet.bodies.checks import GeometryPlacements
        from fleet.bodies.obstacles import GJK_TOLERANCE

        self.cert, self.pin, self.coal = cert, pin, coal
        spec = cert.spec
        self._pin = [(a.robot.model, a.robot.model.createData()) for a in spec.agents]
        self._fids = [a.frame_ids for a in spec.agents]
        self._base = [(np.asarray(a.robot.base.rotation, dtype=float), np.asarray(a.robot.base.position, dtype=float))
                      for a in spec.agents]
        b = spec.bodies
        cell = b if b is not None and hasattr(b, "terms") else None
        bodies = cell.bodies if cell is not None else b
        self._geometry = None
        if bodies is not None:
            self._geometry = [GeometryPlacements(kin) for kin in bodies.kinematics]
            self._shapes, self._body_rows = bodies.shapes, cert._body_rows
            local = np.concatenate([kin.local for kin in bodies.kinematics])  # shape frames in joint frames
            self._c_shape = np.einsum("bji,bj->bi", local[:, :3, :3], bodies.centre - local[:, :3, 3])
            self._rho = np.asarray(bodies.radii, dtype=float)
            self._req, self._res = coal.DistanceRequest(), coal.DistanceResult()
            self._req.enable_signed_distance = True
            # coal's default GJK tolerance (1e-6) leaves capsule pairs that GJK handles (short capsules, the
            # ee_link's) up to 4e-6 m off their closed form; the oracle is exact to rounding at 1e-10
            self._req.gjk_tolerance = self._req.epa_tolerance = GJK_TOLERANCE
            self._req_obs = coal.DistanceRequest()  # as ObstacleAvoidance.distances: boxes go through GJK
            self._req_obs.enable_signed_distance = True
            self._req_obs.gjk_tolerance = self._req_obs.epa_tolerance = GJK_TOLERANCE
            obs = cell.obstacles.obstacles if cell is not None and cell.obstacles is not None else ()
            self._obstacle_shapes = [(ob.shape, ob.transform) for ob in obs]

    def frame_positions(self, i: int, q: np.ndarray) -> np.ndarray:
        """World positions (K, 3) of agent i's avoidance frames at q (base applied)."""
        pin = self.pin
        model, data = self._pin[i]
        pin.forwardKinematics(model, data, q)
        out = np.array([pin.updateFramePlacement(model, data, f).translation for f in self._fids[i]])
        R, p = self._base[i]
        return out @ R.T + p

    def __call__(self, q, delta: np.ndarray) -> list[np.ndarray]:
        cert, coal = self.cert, self.coal
        spec, out = cert.spec, []
        qs = [np.asarray(qi, dtype=float) for qi in q]
        if spec.joint_space:
            X = np.array(qs)
        else:
            X = np.concatenate([self.frame_positions(i, qs[i]) for i in range(spec.N)])
        out.append(np.linalg.norm(X[cert._pi] - X[cert._pj], axis=1))
        if self._geometry is None:
            return out
        H = np.concatenate([g(qi) for g, qi in zip(self._geometry, qs, strict=True)])
        tf = [coal.Transform3s(h[:3, :3], h[:3, 3]) for h in H]
        cw = np.einsum("bij,bj->bi", H[:, :3, :3], self._c_shape) + H[:, :3, 3]
        shapes, req, res = self._shapes, self._req, self._res
        move = delta[self._body_rows]  # how far each body can move over the window [m]

        self.skipped: dict[str, np.ndarray] = {}

        def pairs(first, second, R, name):
            gap = np.linalg.norm(cw[first] - cw[second], axis=1) - self._rho[first] - self._rho[second]  # ≤ d
            d = gap.copy()
            self.skipped[name] = ~(gap - move[first] - move[second] < R)
            for k in np.flatnonzero(gap - move[first] - move[second] < R):
                a, b = int(first[k]), int(second[k])
                res.clear()
                d[k] = coal.distance(shapes[a], tf[a], shapes[b], tf[b], req, res)
            return d

        if cert._bodies is not None:
            p = cert._bodies.pairs
            out.append(pairs(p.I, p.J, p.R[p.I, p.J], "bodies"))
        if cert._obstacles is not None:
            oa = cert._obstacles
            d = np.empty((len(oa.moving), len(oa.obstacles)))
            for m, b in enumerate(oa.moving.tolist()):
                for o, (shape, place) in enumerate(self._obstacle_shapes):
                    res.clear()
                    d[m, o] = coal.distance(shapes[b], tf[b], shape, place, self._req_obs, res)
            if oa.points is not None and oa.points.points:
                d = np.vstack([d, oa.points.distances(qs)])
            out.append(d.ravel())
        if cert._self is not None:
            sa = cert._self
            out.append(pairs(sa.I, sa.J, np.full(len(sa.I), sa.R), "self"))
        return out


def joint_travel(c, M0, v0, F, T):
    """The joints' travel bound of :mod:`fleet.mathematics.reach_bound` in numpy: the oracle of its compiled
    :func:`~fleet.mathematics.reach_bound.travel_bound`. Returns (E*, B (nv,), Q)."""
    from fleet.mathematics.reach_bound import STRICT

    v0, F = np.asarray(v0, dtype=float), np.atleast_2d(np.asarray(F, dtype=float))
    nv = len(v0)
    E0 = math.sqrt(max(float(v0 @ M0 @ v0), 0.0))
    rs, sg = 1.0 / math.sqrt(c.sigma), np.sqrt(c.gamma)
    known = max(min(float(np.abs(f) @ sg), float(np.linalg.norm(f)) * rs) for f in F)
    c1 = known + c.d_sup * rs
    rho = c.L_g * T * T / c.sigma
    if not (rho < 1.0 and math.isfinite(E0) and math.isfinite(c1)):
        return math.inf, np.full(nv, math.inf), math.inf
    E = STRICT * (E0 + T * c1) / (1.0 - rho)
    return E, T * sg * E, T * E * rs


class ReachCertificateOracle(ReachCertificate):
    """The reach certificate's tick in numpy and Python, one agent and one class at a time: the oracle of
    :class:`fleet.controller.reach_certificate.ReachCertificate`'s two compiled calls
    (:mod:`fleet.controller.reach_tick`). Same constructor, same attributes and ``report()``; its floors and
    margins are plain dicts updated as it goes."""

    floors = None  # plain instance attributes here (the fast class's are properties of its arrays)
    margins = None

    def start_empty(self) -> None:
        super().start_empty()
        self.floors = {c.name: math.inf for c in self.classes}
        self.floors["joint_limits"] = math.inf
        self.margins = dict.fromkeys(self.floors, math.inf)

    def tick(self, t: float, q, v, tau: np.ndarray, g: np.ndarray, d_hat=None, grad=None) -> None:
        if not self._started:
            raise FleetError("ReachCertificate.start(q, v) before the first tick")
        k = len(self.times)
        self.times.append(float(t))
        self._sent.append(np.asarray(tau, dtype=float).copy())
        if self.first_failure is not None:
            return
        if self._pending is not None and t - self._last > self.period + TICK_SLACK:
            pk, pj0, inputs, dists, pq = self._pending
            self.late_holds += 1
            self.longest_hold = max(self.longest_hold, t - self._last)
            why = self._certify(pk, inputs, t - self.times[pj0], pq, dists)
            if why:
                return self._fail(pk, self._last, f"the hold ran {t - self._last:.6g} s (period {self.period:g} s): "
                                  + why)
        self._last = float(t)
        j0 = max(0, k - self.delay_ticks)
        sent = list(self._sent)
        Fs = [sent[max(0, j - self.torque_delay_ticks) - k - 1] for j in range(j0, k + 1)]
        inputs = []
        for i, a in enumerate(self.spec.agents):
            qi = np.asarray(q[i], dtype=float)
            model, data = self._pin[i]
            g0 = pin.computeGeneralizedGravity(model, data, qi)
            inputs.append((np.array(pin.crba(model, data, qi)), np.asarray(v[i], dtype=float).copy(),
                           np.array([f[i, : a.nv] - g0 for f in Fs])))
        T = (float(t) - self.times[j0]) + self.period
        self.tick_floors.append(np.full(len(self.classes) + 1, np.inf))
        self.travel.append(np.zeros(self._voff[-1]))
        qs = [np.asarray(qi, dtype=float).copy() for qi in q]
        dists: list = []
        why = self._certify(k, inputs, T, qs, dists)
        if why:
            return self._fail(k, t, why)
        self._pending = (k, j0, inputs, dists, qs)

    def _certify(self, k: int, inputs, T: float, q, dists: list) -> str:
        B = np.empty(self._voff[-1])
        for i, (a, (M0, v0, F)) in enumerate(zip(self.spec.agents, inputs, strict=True)):
            tr = reach_travel(self.constants[i], M0, v0, F, T)
            if not math.isfinite(tr.energy):
                return f"no bound on the travel of {a.name}'s joints over the window (L_g T^2 / sigma >= 1)"
            B[self._voff[i]: self._voff[i + 1]] = tr.B
            self.max_energy = max(self.max_energy, tr.energy)
        self.max_travel = max(self.max_travel, float(B.max(initial=0.0)))
        delta = np.append(self._lever @ B, 0.0)  # the last entry: a static partner (index −1)
        self.travel[k] = np.maximum(self.travel[k], B)
        row = self.tick_floors[k]
        if not dists:
            dists.extend(self._distances(q, delta))
        for ci, (c, d) in enumerate(zip(self.classes, dists, strict=True)):
            if not len(d):
                continue
            if c.name == "points" and self.spec.joint_space:  # ‖q_i(t) − q_i(t₀)‖ ≤ ‖B_i‖₂ (|Δq_k| ≤ B_k)
                dq = np.array([np.linalg.norm(B[self._voff[i]: self._voff[i + 1]]) for i in range(self.spec.N)])
                floor = d - dq[c.a] - dq[c.b]
            else:
                floor = d - delta[c.a] - delta[c.b]
            m = floor - c.r
            w = int(np.argmin(m))
            row[ci] = min(row[ci], float(floor.min()))
            self.floors[c.name] = min(self.floors[c.name], float(floor[w]))
            self.margins[c.name] = min(self.margins[c.name], float(m[w]))
            if not m[w] > 0.0:
                return f"{c.name}: reach floor {floor[w]:.6g} <= {c.r[w]:g} ({self._name(c, w)})"
        if self._lims:
            s = np.array([b.side * (float(q[b.agent][b.q_index]) - b.limit) - B[b.v_column] for b in self._lims])
            w = int(np.argmin(s))
            row[-1] = min(row[-1], float(s[w]))
            self.floors["joint_limits"] = min(self.floors["joint_limits"], float(s[w]))
            self.margins["joint_limits"] = min(self.margins["joint_limits"], float(s[w]) - self._clearance)
            if not s[w] > self._clearance:
                b = self._lims[w]
                return (f"joint_limits: reach floor {s[w]:.6g} <= {self._clearance:g} "
                        f"({self.spec.agents[b.agent].name} {b.joint})")
        return ""
