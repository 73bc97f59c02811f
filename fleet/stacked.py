r"""The closed loop on agent-stacked arrays: the simulator's fast evaluation of ẏ.

:class:`StackedLoop` computes what :meth:`FleetSystem.rates_reference
<fleet.system.FleetSystem.rates_reference>` computes agent by agent (the
control law (14), the observers, the plant), arranged for speed:

- every per-agent quantity is a row of an (N, n) array (n = the largest nv;
  rows of smaller robots are zero-padded), so what is not a Pinocchio call is
  a fixed number of numpy operations whatever the number of agents N; the
  evaluation itself is one closure over persistent buffers;
- the Pinocchio calls are per-agent closures (the fast paths of
  :mod:`fleet.robot`) reading persistent input buffers and writing copies into
  persistent outputs; agents that share one model (and nq = nv) get their ABA
  in one ``pin.abaInParallel`` call;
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
- close pairs come from one :class:`~fleet.avoidance.PairSearch` (brute force
  through an incidence matrix for a few points, a Verlet list over a k-d tree
  for many); d(t) is evaluated once per time (RK4 asks twice at t + h/2).

The results equal the per-agent evaluation up to rounding (sums associated
differently); ``tests/test_fastpath.py`` checks both, and the demos against
trajectories stored from the code before this module.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse

from .avoidance import PairSearch
from .disturbances import DisturbanceBank
from .observers import AdvancedObserver, SimpleObserver
from .robot import _AbaBatch

#: From this many agents the formation gradient uses a sparse Laplacian.
SPARSE_LAPLACIAN_MIN_AGENTS = 64

#: Up to this many agents some per-agent scalars are computed on Python floats.
SMALL_FLEET = 8

#: Evaluate the plant of gravity-compensated fleets on the zero-gravity model
#: (see :meth:`StackedLoop._jobs`); False computes g(q) in every evaluation.
CANCEL_GRAVITY = True

# Stacked products over the leading axis; numpy >= 2.2 has them as (faster) gufuncs.
if hasattr(np, "matvec"):
    _matvec = np.matvec
else:  # pragma: no cover - numpy < 2.2

    def _matvec(A, x, out=None):
        r = np.matmul(A, x[..., None])[..., 0]
        if out is None:
            return r
        out[...] = r
        return out


_vecmat = getattr(np, "vecmat", None) or (lambda x, A: np.matmul(x[..., None, :], A)[..., 0, :])
_vecdot = getattr(np, "vecdot", None) or (lambda a, b: np.einsum("...i,...i->...", a, b))


def _rows(index: np.ndarray, N: int):
    """``slice(None)`` when ``index`` is every row in order (views, no copies), else the index."""
    if len(index) == N:
        return slice(None)
    return index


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
        self.TAU = np.zeros((N, n))  # τ
        self.TD = np.zeros((N, n))  # τ + d: the plant's ABA input
        self.TS = np.zeros((N, n))  # τ + d̂: the simple observer's ABA input
        self.ACC2 = np.zeros((N, n))
        self.HELD = np.zeros((N, n))  # torques held by a sampled-data controller
        self.MK = np.zeros((N, 2 * n, n))  # [M; ∂(M q̇)/∂q] stacked: one product gives M q̇ and K q̇
        self.M, self.K = self.MK[:, :n], self.MK[:, n:]
        self.G = np.zeros((N, n))
        self.NLE = np.zeros((N, n))  # C q̇ + g, computed for advanced observers of robots with nq ≠ nv
        self.MV = np.zeros((N, n))  # and their M q̇ from RNEA
        self.Pb = np.zeros((P, 3))  # world positions of the avoidance points (task space)
        self.J6 = np.zeros((P, 6, n))  # and their world-aligned Jacobians (linear, angular)
        self.Jb = self.J6[:, :3]  # the linear parts

    def _observers(self, agents) -> None:
        N = self.N
        kinds = np.array([type(a.observer).__name__ for a in agents])
        self._simple = _rows(np.flatnonzero(kinds == "SimpleObserver"), N)
        self._adv = _rows(np.flatnonzero(kinds == "AdvancedObserver"), N)
        self._none = _rows(np.flatnonzero((kinds != "SimpleObserver") & (kinds != "AdvancedObserver")), N)
        n_simple, n_adv = int(np.sum(kinds == "SimpleObserver")), int(np.sum(kinds == "AdvancedObserver"))
        self.has = {"simple": n_simple > 0, "advanced": n_adv > 0, "none": n_simple + n_adv < N}
        self._kind = "simple" if n_simple == N else "advanced" if n_adv == N else "mixed"
        self._s = np.array([[a.observer.s if isinstance(a.observer, SimpleObserver) else 0.0] for a in agents])
        self._neg_s = -self._s
        adv = [i for i, a in enumerate(agents) if isinstance(a.observer, AdvancedObserver)]
        Ls = np.zeros((N, self.n, self.n))
        for i in adv:
            k = agents[i].nv
            Ls[i, :k, :k] = agents[i].observer.L
        self._L = Ls
        same = adv and all(agents[i].nv == self.n and np.array_equal(Ls[i], Ls[adv[0]]) for i in adv)
        self._LT = Ls[adv[0]].T.copy() if same else None  # one L for every advanced agent
        self._negLT = None if self._LT is None else -self._LT
        ident = np.array([isinstance(a.observer, AdvancedObserver) and a.observer.uses_identity_r for a in agents])
        self._ident = ident[:, None].astype(float)  # 1 where r(q) = q
        self._all_ident = bool(ident[adv].all()) if adv else False
        # Robots with nq ≠ nv whose (cos, sin) pairs are not normalised get slightly
        # different dynamics from different Pinocchio algorithms: their C q̇ + g and M q̇
        # are then Pinocchio's own, not the plant's ABA and M @ q̇ (rows within the advanced ones).
        own = [k for k, i in enumerate(adv) if agents[i].nq != agents[i].nv]
        self._nle_rows = (np.array(own), np.array([adv[k] for k in own])) if own else None

    def _control(self, s, agents) -> None:
        N = self.N
        self._neg_b = -s.b
        self._eps = s.eps
        self._rho = np.array([float(a.robust_gain) for a in agents])
        self._robust = bool(np.any(self._rho != 0.0))
        lap = s.laplacian + np.eye(N)[0][:, None] * np.eye(N)[0][None, :]
        Lk = s.gains.k * lap
        self._C0 = s.gains.k * (s.laplacian @ s.offsets)
        self._C0[0] += s.gains.k * s.target
        self._Lk = scipy.sparse.csr_array(Lk) if N >= SPARSE_LAPLACIAN_MIN_AGENTS else Lk
        self._tracked = s.point_index[:-1]
        P = len(s.point_owner)
        self._one_point = P == N
        counts = np.diff(s.point_index)
        self._per_agent = int(counts[0]) if np.all(counts == counts[0]) else None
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
                self._points_only.append(rb._points_job(qs[i], s.fids[i], frames[1]))
            job = rb._pre_job(
                qs[i], vs[i],
                mass=(self.K[i, :k, :k], self.M[i, :k, :k]) if advanced and not constant else None,
                frames=frames,
                gravity=self.G[i, :k] if needs_g[i] and not self._cancel else None,
                mv=self.MV[i, :k] if advanced and a.nq != a.nv and not constant else None,
                nle=self.NLE[i, :k] if advanced and a.nq != a.nv else None,
                nle_zero_gravity=self._cancel,
            )
            if (advanced and not constant) or frames is not None or (needs_g[i] and not self._cancel) or (
                advanced and a.nq != a.nv
            ):
                self._pre.append(job)
            if needs_g[i]:
                self._gravity_jobs.append(rb._gravity_job(qs[i], self.G[i, :k]))
            self._crba.append(rb._crba_job(qs[i], self.M[i, :k, :k]))
        self._K_zero = all(
            a.robot._constant_mass() for a in agents if isinstance(a.observer, AdvancedObserver)
        )  # K q̇ = 0 for every advanced observer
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
        jobs, N, a0 = [], self.N, 0
        for i in range(1, N + 1):
            if i < N and self.uniform and agents[i].robot._shares_dynamics(agents[a0].robot, zero_gravity):
                continue
            run = [j for j in range(a0, i) if which[j]]
            model = agents[a0].robot._dynamics_model(zero_gravity)
            if len(run) == i - a0 >= 2 and _AbaBatch.works(model, len(run)):
                sl = slice(a0, i)
                jobs.append(_AbaBatch(model, self.Q[sl], self.V[sl], T[sl], A[sl]))
            else:
                for j in run:
                    k = agents[j].nv
                    jobs.append(agents[j].robot._aba_job(qs[j], vs[j], T[j, :k], A[j, :k], zero_gravity=zero_gravity))
            a0 = i
        return jobs

    # ------------------------------------------------------------ evaluation
    def _build_rates(self):
        """:meth:`rates` as one closure over the buffers (the hot path: locals, no lookups)."""
        s = self.system
        add, multiply, subtract, divide, sqrt = np.add, np.multiply, np.subtract, np.divide, np.sqrt
        minimum, maximum, matmul, inf, msqrt = np.minimum, np.maximum, np.matmul, math.inf, math.sqrt
        min_reduce, sin = np.minimum.reduce, np.sin
        y_buf, gather = self._y, self._gather if not self.uniform else None
        pre, post, post2 = tuple(self._pre), tuple(self._post), tuple(self._post2)
        Q, V, DL, ACC, DR, TAU, TD, TS, ACC2 = (
            self.Q, self.V, self.DL, self.ACC, self.DR, self.TAU, self.TD, self.TS, self.ACC2
        )
        MK, M, G, NLE, MV, Jb, K_zero = self.MK, self.M, self.G, self.NLE, self.MV, self.Jb, self._K_zero
        pts = Q if s.joint_space else self.Pb
        task, one_point, tracked, per_agent = not s.joint_space, self._one_point, self._tracked, self._per_agent
        N, n = self.N, self.n
        Lk, C0 = self._Lk, self._C0
        find, scatter = self._pairs.find, self._pairs.scatter
        inc = self._pairs.incidence  # brute force: diff = D @ points, forces = Dᵀ @ f
        incT = None if inc is None else np.ascontiguousarray(inc.T)
        sines = self._bank.sines() if self.uniform else None
        last_d = [math.nan, None]  # (t, d(t)): RK4 evaluates twice at t + h/2
        R2, r2, r2c, c4k = self._R2, self._r2, self._r2c, self._c4k
        neg_b, eps, rho, robust = self._neg_b, self._eps, self._rho, self._robust
        gravity, limits, lim = self._gravity, self._limits, self._lim
        disturbance = self._disturbance
        kind, LT, negLT, L = self._kind, self._LT, self._negLT, self._L
        all_ident, ident, s_col, neg_s = self._all_ident, self._ident, self._s, self._neg_s
        nle_rows, none_rows = self._nle_rows, self._none if self.has["none"] else None
        MKV, Wb = np.zeros((N, 2 * n)), np.zeros((N, n))
        MKV_m, MKV_k = MKV[:, :n], MKV[:, n:]
        DHb = np.zeros((N, n))  # d̂ (its values are copied by info before the next evaluation)
        D2 = None if inc is None else np.zeros(inc.shape[0])
        has_pairs = None if inc is None else inc.shape[0] > 0  # brute force: a fixed number of pairs
        N2 = np.zeros(N)
        N2c, NRc = N2[:, None], np.zeros((N, 1))  # ||q̇_i||², then the damping coefficient, as columns
        rho_c = rho[:, None]
        # few agents: the damping coefficients on Python floats (same IEEE operations, less call overhead)
        small = N <= SMALL_FLEET
        rho_l, NRc0 = rho.tolist(), NRc[:, 0]
        few_pairs = inc is not None and inc.shape[0] <= SMALL_FLEET * (SMALL_FLEET - 1) // 2
        FQb = np.zeros((N, n)) if task and one_point and hasattr(np, "vecmat") else None
        DDb = np.zeros(N * n) if sines is not None else None
        DD2 = None if DDb is None else DDb.reshape(N, n)
        # every advanced agent with one constant M (all-prismatic robots of one model):
        # L M q̇ = q̇ (L M)ᵀ, and M q̈ = q̈ Mᵀ (q̈ itself when M = I)
        M0 = M[0].copy() if kind == "advanced" and K_zero and np.all(M == M[0]) and LT is not None else None
        LMT = None if M0 is None else (M0.T @ LT)
        M_eye = M0 is not None and np.array_equal(M0, np.eye(n))
        dy_buf, dy_v, y_v = self._dy, self._dy_v, self._y_v
        scatter_out = self._scatter_out if not self.uniform else None
        info = self._info

        def rates(t: float, y: np.ndarray, record: bool = False):
            y_buf[...] = y
            if gather is not None:
                gather()
            for job in pre:  # mass terms, frames (world), gravity
                job()
            X = pts if one_point else pts[tracked]
            # --- d̂ = δ + p(q, q̇)
            if kind == "advanced":
                if LMT is not None:
                    D_hat = V @ LMT
                else:
                    if K_zero:  # [M q̇; K q̇] into MKV
                        _matvec(M, V, out=MKV_m)
                    else:
                        _matvec(MK, V, out=MKV)
                    if nle_rows is not None:
                        MKV[nle_rows[1], :n] = MV[nle_rows[1]]
                    D_hat = matmul(MKV_m, LT, out=DHb) if LT is not None else _matvec(L, MKV_m)
                if all_ident:
                    D_hat += Q
                else:
                    D_hat += ident * Q
                D_hat += DL
            elif kind == "simple":
                D_hat = s_col * V
                D_hat += DL
            else:
                D_hat = self._estimates_mixed()
            # --- avoidance: Σ_j ∂V_ij/∂x_i per point, closest pair within R
            if inc is not None:
                diff = inc @ pts
                d2 = _vecdot(diff, diff, out=D2)
            else:
                diff, d2 = find(pts)
            A, dmin = None, inf
            if has_pairs or (has_pairs is None and d2.size):
                if few_pairs:  # min on floats; NaN if any is NaN, as np.minimum
                    d2l = d2.tolist()
                    d2min = min(d2l)
                    d2s = sum(d2l)
                    if d2s != d2s:
                        d2min = math.nan
                else:
                    d2min = float(min_reduce(d2))
                if d2min < R2:
                    dmin = msqrt(d2min)
                    if d2min <= r2c:  # as FleetSystem.avoidance_gradients: clamp just outside r
                        d2 = maximum(d2, r2c)  # so that the push stays repulsive
                    q3 = d2 - r2
                    c = d2 - R2
                    c *= c4k  # κ 4 (R² − r²)(d² − R²)/(d² − r²)³, clipped to 0 beyond R
                    d2 = q3 * q3
                    d2 *= q3
                    c /= d2
                    minimum(c, 0.0, out=c)
                    A = incT @ (c[:, None] * diff) if incT is not None else scatter(c[:, None] * diff)
            # --- generalised forces J_iᵀ[formation gradient + avoidance gradients]
            F = Lk @ X
            F -= C0
            if not task:
                if A is not None:
                    F += A
                Fq = F
            else:
                if one_point:
                    if A is not None:
                        F += A
                    f = F
                else:
                    f = A.copy() if A is not None else np.zeros_like(pts)
                    f[tracked] += F
                Fq = _vecmat(f, Jb) if FQb is None else _vecmat(f, Jb, out=FQb)
                if not one_point:
                    Fq = (Fq.reshape(N, per_agent, n).sum(axis=1) if per_agent is not None
                          else np.add.reduceat(Fq, tracked, axis=0))
            add(Fq, D_hat, out=Fq)  # J^T[...] + d̂ (Fq is a fresh array)
            # --- control law (14): τ = −(b + ρ/max(||q̇||, ε)) q̇ − (J^T[...] + d̂) (+ g)
            if robust and small:  # as below, agent by agent on floats
                _vecdot(V, V, out=N2)
                n2s = zip(rho_l, N2.tolist(), strict=True)
                if eps > 0.0:
                    NRc0[:] = [neg_b - (r / max(msqrt(x), eps) if x > 0.0 else 0.0) for r, x in n2s]
                else:
                    NRc0[:] = [neg_b - (r / msqrt(x) if x > 0.0 else 0.0) for r, x in n2s]
                multiply(V, NRc, TAU)
            elif robust and eps > 0.0:  # as below; rows with q̇ = 0 are 0 whatever the coefficient
                _vecdot(V, V, out=N2)
                sqrt(N2c, out=NRc)
                maximum(NRc, eps, out=NRc)
                divide(rho_c, NRc, out=NRc)
                subtract(neg_b, NRc, out=NRc)
                multiply(V, NRc, out=TAU)
            elif robust:  # the robust term ρ q̇/max(||q̇||, ε) is 0 where q̇ = 0
                n2 = _vecdot(V, V, out=N2)
                norm = sqrt(n2)
                if eps > 0.0:
                    maximum(norm, eps, out=norm)
                norm = divide(rho, norm, out=np.zeros(N), where=n2 > 0.0)
                subtract(neg_b, norm, out=norm)
                multiply(V, norm[:, None], out=TAU)
            else:
                multiply(V, neg_b, out=TAU)
            subtract(TAU, Fq, out=TAU)
            if gravity:
                add(TAU, G, out=TAU)
            if limits:
                over = (np.abs(TAU) > lim).any(axis=1)
                if over.any():
                    s.saturated += over
                    np.clip(TAU, -lim, lim, out=TAU)
            # --- the plant: q̈ = aba(q, q̇, τ + d)
            if t == last_d[0]:
                D = last_d[1]
            elif sines is not None:  # a sin(ω t + φ), as DisturbanceBank computes it
                multiply(sines[0], t, out=DDb)
                add(DDb, sines[1], out=DDb)
                sin(DDb, out=DDb)
                multiply(DDb, sines[2], out=DDb)
                D = DD2
                last_d[0], last_d[1] = t, D
            else:
                D = disturbance(t)
                last_d[0], last_d[1] = t, D
            add(TAU, D, out=TD)
            for job in post:
                job()
            # --- observers: δ̇
            if kind == "advanced":  # W = M q̈ − d (= τ − (C q̇ + g)) + d̂ + K q̇
                if M_eye:
                    W = subtract(ACC, D, out=Wb)
                else:
                    W = _matvec(M, ACC, out=Wb) if M0 is None else ACC @ M0.T
                    W -= D
                if nle_rows is not None:
                    k, i = nle_rows
                    W[k] = TAU[i] - NLE[i]
                W += D_hat
                if not K_zero:
                    W += MKV_k
                if negLT is not None:
                    matmul(W, negLT, out=DR)
                else:
                    subtract(0.0, _matvec(L, W), out=DR)
                if all_ident:
                    subtract(DR, V, out=DR)
                else:
                    subtract(DR, ident * V, out=DR)
            elif kind == "simple":
                add(TAU, D_hat, out=TS)
                for job in post2:
                    job()
                multiply(neg_s, ACC2, out=DR)
            else:
                self._observer_rates_mixed(D_hat, D)
            if none_rows is not None and kind != "mixed":
                DR[none_rows] = 0.0
            # --- ẏ = [q̇, q̈, δ̇]
            dy_v[...] = y_v
            if scatter_out is not None:
                scatter_out()
            dy = dy_buf.copy()
            if not record:
                return dy, dmin
            return dy, dmin, info(pts, D, D_hat, TAU)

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

    def _estimates_mixed(self) -> np.ndarray:
        """d̂ = δ + p(q, q̇) per agent, (N, n), for fleets with several kinds of observers."""
        D_hat = self.DL.copy()
        if self.has["simple"]:
            sr = self._simple
            D_hat[sr] += self._s[sr] * self.V[sr]
        if self.has["advanced"]:
            ar = self._adv
            Mv = _matvec(self.M[ar], self.V[ar])
            if self._nle_rows is not None:
                Mv[self._nle_rows[0]] = self.MV[self._nle_rows[1]]
            p = Mv @ self._LT if self._LT is not None else _matvec(self._L[ar], Mv)
            p += self._ident[ar] * self.Q[ar]
            D_hat[ar] += p
        return D_hat

    def _observer_rates_mixed(self, D_hat: np.ndarray, D: np.ndarray) -> None:
        """δ̇ per agent into self.DR, for fleets with several kinds of observers."""
        DR = self.DR
        if self.has["simple"]:
            sr = self._simple
            np.add(self.TAU, D_hat, out=self.TS)
            for job in self._post2:
                job()
            DR[sr] = self._neg_s[sr] * self.ACC2[sr]
        if self.has["advanced"]:
            ar = self._adv
            W = _matvec(self.M[ar], self.ACC[ar])
            W -= D[ar]
            if self._nle_rows is not None:
                k, i = self._nle_rows
                W[k] = self.TAU[i] - self.NLE[i]
            W += D_hat[ar]
            W += _matvec(self.K[ar], self.V[ar])
            rate = W @ self._negLT if self._negLT is not None else -_matvec(self._L[ar], W)
            rate -= self._ident[ar] * self.V[ar]
            DR[ar] = rate
        if self.has["none"]:
            DR[self._none] = 0.0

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
