r"""The closed loop on agent-stacked arrays: the simulator's fast evaluation of ẏ.

:class:`StackedLoop` computes what :meth:`FleetSystem.rates_reference
<fleet.system.FleetSystem.rates_reference>` computes agent by agent (the
control law (14), the observers, the plant), arranged for speed:

- every per-agent quantity is a row of an (N, n) array (n = the largest nv;
  rows of smaller robots are zero-padded); the evaluation is one closure over
  persistent buffers that makes the Pinocchio calls and, between them, calls
  two compiled kernels (:mod:`fleet.kernels`: d̂, avoidance, formation,
  control law and torques before the plant's ABA, δ̇ after it), so the cost
  that is not Pinocchio's is a few µs whatever the number of agents N;
- the Pinocchio calls are per-agent closures (:mod:`fleet.jobs`) reading
  persistent input buffers and writing copies into persistent outputs, except
  the advanced observer's RNEA-derivatives call, whose Data is read in place
  by one more kernel (:mod:`fleet.pinviews`); agents that share one model
  (and nq = nv) get their ABA in one ``pin.abaInParallel`` call;
- each dynamics term is computed once per evaluation. The advanced observer's
  RNEA-derivatives call gives M(q) and ∂(M q̇)/∂q, and the forward kinematics
  it runs (on a copy of the model with the base placement built in) gives the
  world positions and Jacobians of the avoidance points. Its C q̇ + g follows
  from the plant's own ABA: the plant obeys M q̈ + C q̇ + g = τ + d, so

  .. math::  \dot\delta = -L(\hat d + \tfrac{\partial (M\dot q)}{\partial q}\dot q
             + M\ddot q - d) - \tfrac{\partial r}{\partial q}\dot q,

  which is the observer law of :mod:`fleet.observers` with
  C q̇ + g − τ = d − M q̈ substituted. The simple observer needs one more ABA,
  :math:`\dot\delta = -s\,\mathrm{aba}(q, \dot q, \tau + \hat d)`;
- structure is used where it is proven: no gravity call for robots whose
  gravity vanishes (:meth:`fleet.robot.Robot._gravity_free`), no RNEA
  derivatives for robots whose M is constant (all joints prismatic,
  :meth:`fleet.robot.Robot._constant_mass`: M once, ∂(M q̇)/∂q = 0);
- with gravity compensation (and no torque limits) τ = τ' + g(q) cancels the
  plant's own g(q) exactly, so the plant and the observers run on the
  zero-gravity model with τ'; g(q) is computed only for the recorded torques
  (:data:`CANCEL_GRAVITY`);
- close pairs come from one :class:`~fleet.avoidance.PairSearch` (every pair
  for a few points, a Verlet list over a k-d tree for many); d(t) is
  evaluated once per time (RK4 asks twice at t + h/2), inside the kernel when
  every disturbance is a sine.

The results equal the per-agent evaluation up to rounding (sums associated
differently); ``tests/test_fastpath.py`` checks both, and the demos against
trajectories stored from the code before this module.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse

from . import jobs, kernels
from .avoidance import PairSearch
from .disturbance_bank import DisturbanceBank
from .observers import AdvancedObserver, SimpleObserver
from .pinviews import MassFrameViews

#: Evaluate the plant of gravity-compensated fleets on the zero-gravity model
#: (see :meth:`StackedLoop._jobs`); False computes g(q) in every evaluation.
CANCEL_GRAVITY = True

_vecdot = getattr(np, "vecdot", None) or (lambda a, b: np.einsum("...i,...i->...", a, b))


class StackedLoop:
    """Evaluates ``ẏ`` of a :class:`~fleet.system.FleetSystem` on stacked arrays.

    Args:
        system: the fleet (its agents, graph, gains and formation are read once).
    """

    def __init__(self, system):
        s = self.system = system
        agents = s.agents
        N = self.N = s.N
        nvs = np.array([a.nv for a in agents])
        nqs = np.array([a.nq for a in agents])
        n = self.n = int(nvs.max())
        self.uniform = bool(np.all(nvs == n) and np.all(nqs == nvs))
        nq_t, nv_t = s.nq_total, s.nv_total
        self.nq_t, self.nv_t = nq_t, nv_t
        ny = nq_t + 2 * nv_t
        self._ybuf = np.zeros(ny + 1)  # y, then one 0 that padded entries gather
        y = self._y = self._ybuf[:ny]
        self._dy = np.zeros(3 * nv_t)  # tangent rate [q̇, q̈, δ̇]
        self._y_v, self._dy_v = y[nq_t : nq_t + nv_t], self._dy[:nv_t]
        qs = [y[sl] for sl in s.q_slices]
        vs = [self._y_v[sl] for sl in s.v_slices]
        self._layout(nvs, nqs)
        self.mask = np.arange(n)[None, :] < nvs[:, None]  # (N, n) real (not padded) entries
        self._buffers(N, n, len(s.point_owner))
        self._observers(agents)
        self._control(s, agents)
        self._jobs(s, agents, qs, vs)
        self._pairs = PairSearch(s.point_owner, s.R, allowed=s.allowed)
        self._bank = DisturbanceBank([a.disturbance for a in agents])
        R2, r2 = s.R * s.R, s.r * s.r
        self._R2, self._r2, self._r2c = R2, r2, r2 * (1.0 + 1e-9)
        self._c4k = 4.0 * (R2 - r2) if s.kappa == 1.0 else s.kappa * (4.0 * (R2 - r2))
        self._d_time, self._d_last = math.nan, None
        self.rates_closure = self._build_rates()  # what rates() calls

    # ----------------------------------------------------------------- set-up
    def _layout(self, nvs, nqs) -> None:
        """Views (uniform fleets) or gather indices (padded rows) between y and (N, n) rows."""
        s, N, n, nq_t, nv_t = self.system, self.N, self.n, self.nq_t, self.nv_t
        y, dy = self._y, self._dy
        if self.uniform:
            self.Q = y[:nq_t].reshape(N, n)
            self.V = y[nq_t : nq_t + nv_t].reshape(N, n)
            self.DL = y[nq_t + nv_t :].reshape(N, n)
            self.ACC = dy[nv_t : 2 * nv_t].reshape(N, n)
            self.DR = dy[2 * nv_t :].reshape(N, n)
            return
        zero = nq_t + 2 * nv_t  # the 0 after y
        vi = np.full((N, n), zero)
        qi = np.full((N, n), zero)
        flat = []
        for i in range(N):
            k, st = int(nvs[i]), s.v_slices[i].start
            vi[i, :k] = nq_t + st + np.arange(k)
            if nqs[i] == nvs[i]:  # r(q) = q exists only for nq = nv
                qi[i, :k] = s.q_slices[i].start + np.arange(k)
            flat += [i * n + j for j in range(k)]
        self._qi, self._vi, self._di = qi, vi, np.where(vi == zero, zero, vi + nv_t)
        self._flat = np.array(flat, dtype=np.intp)  # (Σnv,) position in the (N, n) rows
        self._dpad = np.where(vi == zero, nv_t, vi - nq_t)  # into [d, 0]
        self._dext = np.zeros(nv_t + 1)
        self.Q, self.V, self.DL = np.zeros((N, n)), np.zeros((N, n)), np.zeros((N, n))
        self.ACC, self.DR = np.zeros((N, n)), np.zeros((N, n))

    def _buffers(self, N: int, n: int, P: int) -> None:
        self.OUT = np.zeros((5, N, n))  # what kernels.control writes: d̂, τ, τ + d, τ + d̂, work
        self.TAU = self.OUT[1]  # τ
        self.TD = self.OUT[2]  # τ + d: the plant's ABA input
        self.TS = self.OUT[3]  # τ + d̂: the simple observer's ABA input
        self.ACC2 = np.zeros((N, n))
        self.HELD = np.zeros((N, n))  # torques held by a sampled-data controller
        self.MK = np.zeros((N, 2 * n, n))  # [M; ∂(M q̇)/∂q] stacked: one product gives M q̇ and K q̇
        self.M, self.K = self.MK[:, :n], self.MK[:, n:]
        self.G = np.zeros((N, n))
        self.NLE = np.zeros((N, n))  # C q̇ + g, computed for advanced observers of robots with nq ≠ nv
        self.MV = np.zeros((N, n))  # and their M q̇ from RNEA
        self.Pb = np.zeros((P, 3))  # world positions of the avoidance points (task space)
        self.J6 = np.zeros((P, 6, n))  # and their world-aligned Jacobians (linear, angular)

    def _observers(self, agents) -> None:
        """What the kernels read of the observers (:mod:`fleet.kernels`): kinds, gains, (s, ι) per agent."""
        N, n = self.N, self.n
        simple = [isinstance(a.observer, SimpleObserver) for a in agents]
        adv = [isinstance(a.observer, AdvancedObserver) for a in agents]
        self._any_simple = any(simple)  # a second ABA (τ + d̂) is needed
        codes = [kernels.SIMPLE if si else kernels.ADVANCED if ai else kernels.NONE
                 for si, ai in zip(simple, adv, strict=True)]
        self._kind_code = np.array(codes, dtype=np.int64)
        self._L = np.zeros((N, n, n))
        self._coef = np.zeros((3, N))  # s_i, ι_i (1 where r(q) = q), ρ_i (set by _control)
        # Robots with nq ≠ nv whose (cos, sin) pairs are not normalised get slightly
        # different dynamics from different Pinocchio algorithms: their C q̇ + g and M q̇
        # are then Pinocchio's own, not the plant's ABA and M @ q̇.
        self._own = np.zeros(N, dtype=np.int64)
        for i, a in enumerate(agents):
            if simple[i]:
                self._coef[0, i] = a.observer.s
            elif adv[i]:
                self._L[i, : a.nv, : a.nv] = a.observer.L
                self._coef[1, i] = 1.0 if a.observer.uses_identity_r else 0.0
                self._own[i] = a.nq != a.nv

    def _control(self, s, agents) -> None:
        N = self.N
        self._neg_b = -s.b
        self._eps = s.eps
        self._rho = np.array([float(a.robust_gain) for a in agents])
        self._coef[2] = self._rho
        self._robust = bool(np.any(self._rho != 0.0))
        lap = s.laplacian + np.eye(N)[0][:, None] * np.eye(N)[0][None, :]
        Lk = s.gains.k * lap
        self._C0 = s.gains.k * (s.laplacian @ s.offsets)
        self._C0[0] += s.gains.k * s.target
        self._Lk = scipy.sparse.csr_array(Lk)  # k 𝓛' in CSR form, as kernels.control reads it
        self._tracked = s.point_index[:-1]
        lim = np.full((N, self.n), np.inf)
        for i in range(N):
            lim[i, : agents[i].nv] = s.limits[i]
        self._lim = lim
        self._limits = s.gains.torque_limits

    def _jobs(self, s, agents, qs, vs) -> None:
        """The per-agent Pinocchio closures, and ABA batches for runs of agents sharing a model.

        With gravity compensation (and no torque limits) the plant sees
        τ = τ' + g(q) with exactly the g of its own model, so the plant and the
        observers are evaluated on the zero-gravity model with τ' (same q̈ and δ̇
        up to rounding) and g(q) is computed only for the recorded torques.
        """
        compensate = s.gains.gravity_compensation
        self._cancel = compensate and not s.gains.torque_limits and CANCEL_GRAVITY
        needs_g = [compensate and not a.robot._gravity_free() for a in agents]
        self._gravity = any(needs_g) and not self._cancel  # add G in the torques
        self._pre, self._points_only, self._crba, self._gravity_jobs = [], [], [], []
        views, copying = MassFrameViews(self.MK, self.Pb, self.J6), []
        for i, a in enumerate(agents):
            rb, k = a.robot, a.nv
            lo, hi = s.point_index[i], s.point_index[i + 1]
            advanced = isinstance(a.observer, AdvancedObserver)
            constant = advanced and rb._constant_mass()
            if constant:  # M once, ∂(M q̇)/∂q = 0: no RNEA derivatives needed (see Robot._constant_mass)
                self.M[i, :k, :k] = rb.mass_matrix(a.q0)
            frames = None
            if not s.joint_space:
                frames = (s.fids[i], [self.Pb[p] for p in range(lo, hi)], [self.J6[p, :, :k] for p in range(lo, hi)])
                self._points_only.append(jobs.points_job(rb, qs[i], s.fids[i], frames[1]))
            job = jobs.pre_job(
                rb, qs[i], vs[i],
                mass=(self.K[i, :k, :k], self.M[i, :k, :k]) if advanced and not constant else None,
                frames=frames,
                gravity=self.G[i, :k] if needs_g[i] and not self._cancel else None,
                mv=self.MV[i, :k] if advanced and a.nq != a.nv and not constant else None,
                nle=self.NLE[i, :k] if advanced and a.nq != a.nv else None,
                nle_zero_gravity=self._cancel,
            )
            if advanced and not constant and a.nq == a.nv and not (needs_g[i] and not self._cancel):
                # one RNEA-derivatives call whose Data is read in place (fleet.pinviews), if that works
                points = [] if s.joint_space else list(zip(range(lo, hi), s.fids[i], strict=True))
                views.add(i, rb, qs[i], vs[i], points)
                copying.append(job)
            elif (advanced and not constant) or frames is not None or (needs_g[i] and not self._cancel) or (
                advanced and a.nq != a.nv
            ):
                self._pre.append(job)
            if needs_g[i]:
                self._gravity_jobs.append(jobs.gravity_job(rb, qs[i], self.G[i, :k]))
            self._crba.append(jobs.crba_job(rb, qs[i], self.M[i, :k, :k]))
        self._views = None  # the MassFrameViews, when its agents' Data is read in place
        if copying:
            views.build()
            if views.works():
                self._pre += views.jobs
                self._views = views
            else:  # pragma: no cover - bindings that return copies: copy after every call instead
                self._pre += copying
        simple = [isinstance(a.observer, SimpleObserver) for a in agents]
        self._post = self._aba_jobs(agents, qs, vs, self.TD, self.ACC, [True] * self.N, self._cancel)
        self._post2 = self._aba_jobs(agents, qs, vs, self.TS, self.ACC2, simple, self._cancel)
        self._held_post: list | None = None  # the sampled-data plant's, built on first use

    def _aba_jobs(self, agents, qs, vs, T, A, which, zero_gravity: bool) -> list:
        """Callables writing A_i = aba(q_i, q̇_i, T_i) for the agents in ``which``.

        Runs of consecutive agents that share one model are batched in one
        ``pin.abaInParallel`` call when the fleet is uniform (contiguous rows)
        and the batched call was checked to write through such views.
        """
        out, N, a0 = [], self.N, 0
        for i in range(1, N + 1):
            if i < N and self.uniform and agents[i].robot._shares_dynamics(agents[a0].robot, zero_gravity):
                continue
            run = [j for j in range(a0, i) if which[j]]
            model = agents[a0].robot._dynamics_model(zero_gravity)
            if len(run) == i - a0 >= 2 and jobs.AbaBatch.works(model, len(run)):
                sl = slice(a0, i)
                out.append(jobs.AbaBatch(model, self.Q[sl], self.V[sl], T[sl], A[sl]))
            else:
                for j in run:
                    k = agents[j].nv
                    rb = agents[j].robot
                    out.append(jobs.aba_job(rb, qs[j], vs[j], T[j, :k], A[j, :k], zero_gravity=zero_gravity))
            a0 = i
        return out

    # ------------------------------------------------------------ evaluation
    def _build_rates(self):
        """:meth:`rates` as one closure over the buffers: Pinocchio calls, and the kernels of :mod:`fleet.kernels`."""
        s = self.system
        y_buf, gather = self._y, self._gather if not self.uniform else None
        pre, post, post2 = tuple(self._pre), tuple(self._post), tuple(self._post2)
        views = self._views.gather if self._views is not None else None
        Q, V, DL, ACC, DR, OUT = self.Q, self.V, self.DL, self.ACC, self.DR, self.OUT
        DH, TAU, ACC2 = OUT[0], OUT[1], self.ACC2
        MK, MV, NLE, G, J6 = self.MK, self.MV, self.NLE, self.G, self.J6
        pts = Q if s.joint_space else self.Pb
        N, P = self.N, len(s.point_owner)
        m = pts.shape[1]
        AV, FX = np.zeros((P, m)), np.zeros((N, m))
        search = self._pairs
        fixed = search.method == "brute"
        # int64 copies once: the kernels are compiled for one array type
        pi_fixed, pj_fixed = (np.array(a, dtype=np.int64) for a in search.pairs(pts)) if fixed else (None, None)
        lk = self._Lk
        lk_ptr, lk_idx, lk_val = (np.ascontiguousarray(lk.indptr, dtype=np.int64),
                                  np.ascontiguousarray(lk.indices, dtype=np.int64), np.ascontiguousarray(lk.data))
        C0 = np.ascontiguousarray(self._C0, dtype=float)
        tracked = np.ascontiguousarray(self._tracked, dtype=np.int64)
        owner = np.ascontiguousarray(s.point_owner, dtype=np.int64)
        kind, own, coef, L = self._kind_code, self._own, self._coef, self._L
        par = np.array([self._R2, self._r2, self._r2c, self._c4k, self._neg_b, self._eps])
        lim, saturated = self._lim, s.saturated
        simple = self._any_simple
        control, observer = kernels.control, kernels.observer
        sines = self._bank.sines() if self.uniform else None
        SN = np.zeros((3, N, self.n)) if sines is None else np.stack([a.reshape(N, self.n) for a in sines])
        D_sines = np.zeros((N, self.n))  # d(t) written by kernels.control when every entry is a sine
        flags = np.array([self._robust, self._gravity, bool(self._limits), not s.joint_space, sines is not None],
                         dtype=np.int64)  # indexed by kernels.ROBUST .. kernels.SINES
        last_d = [math.nan, None]  # (t, d(t)): RK4 evaluates twice at t + h/2
        disturbance = self._disturbance
        dy_buf, dy_v, y_v = self._dy, self._dy_v, self._y_v
        scatter_out = self._scatter_out if not self.uniform else None
        info = self._info
        # compile (or load from Numba's cache) every kernel now, with the argument types of the
        # evaluations, so that the time is not counted as simulation: no pairs, a scratch counter
        none = np.zeros(0, dtype=np.int64)
        control(V, Q, DL, MK, MV, kind, own, coef, L, pts, none, none, par, flags, tracked, lk_ptr, lk_idx, lk_val,
                C0, owner, J6, G, lim, np.zeros_like(saturated), 0.0, SN, D_sines, OUT, AV, FX)
        observer(V, ACC, ACC2, MK, NLE, D_sines, DH, TAU, kind, own, coef, L, DR)
        if views is not None:
            views()
        kernels.warm_up_updates(self._ybuf[:-1].copy(), s.nv_total)

        def rates(t: float, y: np.ndarray, record: bool = False):
            y_buf[...] = y
            if gather is not None:
                gather()
            for job in pre:  # mass terms, frames (world), gravity
                job()
            if views is not None:
                views()
            pi, pj = (pi_fixed, pj_fixed) if fixed else search.pairs(pts)
            if sines is not None:
                D = D_sines
            elif t == last_d[0]:
                D = last_d[1]
            else:
                D = disturbance(t)
                last_d[0], last_d[1] = t, D
            dmin = control(V, Q, DL, MK, MV, kind, own, coef, L, pts, pi, pj, par, flags, tracked, lk_ptr, lk_idx,
                           lk_val, C0, owner, J6, G, lim, saturated, t, SN, D, OUT, AV, FX)
            for job in post:  # the plant: q̈ = aba(q, q̇, τ + d)
                job()
            if simple:  # aba(q, q̇, τ + d̂) of the simple observers
                for job in post2:
                    job()
            observer(V, ACC, ACC2, MK, NLE, D, DH, TAU, kind, own, coef, L, DR)
            # --- ẏ = [q̇, q̈, δ̇]
            dy_v[...] = y_v
            if scatter_out is not None:
                scatter_out()
            dy = dy_buf.copy()
            if not record:
                return dy, dmin
            return dy, dmin, info(pts, D, DH, TAU)

        return rates

    def _gather(self) -> None:
        """Padded rows (N, n) of q, q̇, δ from the flat y (fleets of different nv)."""
        b = self._ybuf
        np.take(b, self._qi, out=self.Q)
        np.take(b, self._vi, out=self.V)
        np.take(b, self._di, out=self.DL)

    def _scatter_out(self) -> None:
        """The flat q̈ and δ̇ parts of ẏ from their padded rows."""
        nv_t = self.nv_t
        self.ACC.take(self._flat, out=self._dy[nv_t : 2 * nv_t])
        self.DR.take(self._flat, out=self._dy[2 * nv_t :])

    def _load(self, y: np.ndarray) -> None:
        np.copyto(self._y, y)
        if not self.uniform:
            self._gather()

    def _disturbance(self, t: float) -> np.ndarray:
        """d(t) of every agent, (N, n) (the last evaluation's value is reused at equal t)."""
        if t == self._d_time:
            return self._d_last
        d = self._bank(t)
        if self.uniform:
            d = d.reshape(self.N, self.n)
        else:
            self._dext[: self.nv_t] = d
            d = self._dext.take(self._dpad)
        self._d_time, self._d_last = t, d
        return d

    def _output(self) -> np.ndarray:
        self._dy_v[...] = self._y_v
        if not self.uniform:
            self._scatter_out()
        return self._dy.copy()

    def _agent_rows(self, A: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """Per-agent copies of the real (unpadded) entries of rows (N, n), and them concatenated."""
        if self.uniform:
            A = A.copy()
            return list(A), A.reshape(-1)
        flat = A.take(self._flat)
        ends = np.cumsum([0] + [a.nv for a in self.system.agents])
        return [flat[a:b] for a, b in zip(ends[:-1], ends[1:], strict=True)], flat

    def _info(self, pts, D, D_hat, tau) -> dict:
        """The record dict of an evaluation (see FleetSystem.rates); ``_flat``: Σnv vectors."""
        if self._cancel and self._gravity_jobs:  # the torques commanded include g(q)
            for job in self._gravity_jobs:
                job()
            tau = tau + self.G
        e = D - D_hat
        (taus, tau_f), (ds, d_f), (d_hats, d_hat_f) = (self._agent_rows(a) for a in (tau, D, D_hat))
        return {
            "points": np.array(pts, dtype=float),
            "tau": taus,
            "d": ds,
            "d_hat": d_hats,
            "e_norm": np.sqrt(_vecdot(e, e)),  # padded entries are 0 in both
            "_flat": (tau_f, d_f, d_hat_f),
        }

    def rates(self, t: float, y: np.ndarray, record: bool = False):
        """``(ẏ, closest distance of a pair within R (inf if none)[, record dict])``."""
        return self.rates_closure(t, y, record)

    # ------------------------------------------------------- sampled-data plant
    def hold(self, taus) -> None:
        """Set the torques held by :meth:`held_rates` (list of (nv_i,) arrays)."""
        self.HELD[...] = 0.0
        for i, tau in enumerate(taus):
            self.HELD[i, : len(tau)] = tau

    def held_rates(self, t: float, y: np.ndarray):
        """``(ẏ with δ̇ = 0, closest distance, points, d)`` of the plant under the held torques."""
        self._load(y)
        if not self.system.joint_space:
            for job in self._points_only:
                job()
        pts = self.Q if self.system.joint_space else self.Pb
        diff, d2 = self._pairs.find(pts)
        d2min = float(d2.min()) if d2.size else math.inf
        dmin = math.sqrt(d2min) if d2min < self._R2 else math.inf
        D = self._disturbance(t)
        np.add(self.HELD, D, out=self.TD)
        if self._held_post is None:  # held torques include g: the plant with gravity
            s = self.system
            qs = [self._y[sl] for sl in s.q_slices]
            vs = [self._y_v[sl] for sl in s.v_slices]
            self._held_post = self._aba_jobs(s.agents, qs, vs, self.TD, self.ACC, [True] * self.N, False)
        for job in self._held_post:
            job()
        self.DR[...] = 0.0
        return self._output(), dmin, pts, D

    # ---------------------------------------------------------------- energy
    def kinetic_energy(self, y: np.ndarray) -> float:
        """½ Σ_i q̇_iᵀ M_i(q_i) q̇_i."""
        self._load(y)
        for job in self._crba:
            job()
        V = self.V
        MV = np.matmul(self.M, V[:, :, None])[:, :, 0]
        return 0.5 * float(np.einsum("ij,ij->", V, MV))
