r"""The controller's evaluation: control law (14) and the observers on agent-stacked arrays.

:class:`FleetLaw` is what a real controller computes. It sees only measured
joint positions q and velocities q̇, its observer states δ, the torques it
commanded, and its own *nominal* robot models; it never reads the plant or the
disturbance. One evaluation is

1. :meth:`FleetLaw.measure`: per agent the nominal Pinocchio quantities the law
   needs, each computed once and copied (``np.copyto``) from Pinocchio's
   documented ``Data`` attributes into persistent (N, n) buffers:
   M(q) and ∂(M q̇)/∂q (one ``computeRNEADerivatives`` of the zero-gravity model
   at zero velocity and acceleration q̇, advanced observer; ``crba`` for the simple
   one), C q̇ + g (``nonLinearEffects``, the observers), g (gravity compensation),
   and the world positions and world-aligned Jacobians of the avoidance points
   (task space, from the kinematics the RNEA-derivatives call already ran);
2. :meth:`FleetLaw.torques`: d̂ = δ + p and τ of (14) (:func:`fleet.controller.kernels.control`);
3. the observers: δ̇ in the same compiled call (``torques(rate=True)``, continuous time)
   or one control tick (:meth:`FleetLaw.tick_prepare` / :meth:`FleetLaw.tick_finish`,
   stable at any gain and rate).

Rows of robots with fewer joints than the largest (n) are zero-padded and stay 0.
Structure is used where it is proven: M is computed once for robots whose M is
constant (every joint prismatic, :meth:`fleet.robot.robot.Robot._constant_mass`; then
∂(M q̇)/∂q = 0 and C = 0), and g(q) is skipped where it vanishes identically
(:meth:`fleet.robot.robot.Robot._gravity_free`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse

from ..mathematics.avoidance import PairSearch
from ..mathematics.observers import AdvancedObserver, SimpleObserver
from . import kernels


class FleetLaw:
    """Control law (14) and the observers of a fleet, on the controller's nominal models.

    Args:
        agents: the fleet's agents (their ``robot`` is the controller's nominal model).
        laplacian: graph Laplacian, (N, N).
        gains: :class:`~fleet.mathematics.formation.ControlGains`.
        formation: :class:`~fleet.loop.system.FormationSpec`.
        allowed: (N, N) bool mask of the pairs that avoid each other, or None for all.
        bodies: body avoidance (:class:`fleet.bodies.BodyAvoidance`) or None: its generalised
            forces Σ κ ∂V(d_body)/∂q_i enter (14) like the point terms (the ``EXT`` rows).

    Buffers (inputs written by the caller before :meth:`measure`): ``qflat`` (Σ nq,),
    ``V`` and ``DL`` (N, n): q, q̇ and δ. Outputs: ``DH`` (d̂), ``TAU`` (τ), ``DR`` (δ̇), (N, n).
    """

    def __init__(self, agents: Sequence, laplacian: np.ndarray, gains, formation, allowed=None, owner=None,
                 point_index=None, bodies=None):
        self.agents = tuple(agents)
        N = self.N = len(self.agents)
        nvs = np.array([a.nv for a in self.agents])
        nqs = np.array([a.nq for a in self.agents])
        n = self.n = int(nvs.max())
        self.nv = nvs.astype(np.int64)
        self.uniform = bool(np.all(nvs == n) and np.all(nqs == nvs))
        self.joint_space = formation.space == "joint"
        qo = np.cumsum([0, *nqs])
        self.q_slices = [slice(int(qo[i]), int(qo[i + 1])) for i in range(N)]
        self.state: np.ndarray | None
        if self.uniform:  # one buffer [q, q̇, δ] laid out like the closed loop's state: one copy loads it
            self.state = np.zeros(3 * N * n)
            self.qflat = self.state[: N * n]
            self.Q = self.qflat.reshape(N, n)  # a view: q itself
            self.V, self.DL = self.state[N * n : 2 * N * n].reshape(N, n), self.state[2 * N * n :].reshape(N, n)
        else:
            self.state = None
            self.qflat = np.zeros(int(qo[-1]))
            self.Q = np.zeros((N, n))  # q for r(q) = q (nq = nv rows), zeros elsewhere
            self.V, self.DL = np.zeros((N, n)), np.zeros((N, n))
        self.qs = [self.qflat[sl] for sl in self.q_slices]
        self.vs = [self.V[i, : a.nv] for i, a in enumerate(self.agents)]
        self.OUT = np.zeros((4, N, n))
        self.DH, self.TAU, self.P = self.OUT[0], self.OUT[1], self.OUT[3]
        self.DR = np.zeros((N, n))
        # a control tick's observer update (kernels.observer_prepare / observer_finish)
        self.AM, self.BM = np.zeros((N, n, n)), np.zeros((N, n, n))
        self.RHS, self.POLD = np.zeros((N, n)), np.zeros((N, n))
        self.MK = np.zeros((N, 2 * n, n))  # [M; ∂(M q̇)/∂q]
        self.M, self.K = self.MK[:, :n], self.MK[:, n:]
        self.NLE, self.G = np.zeros((N, n)), np.zeros((N, n))
        self.EXT = np.zeros((N, n))  # body-avoidance generalised forces (when enabled)
        self.nlek = np.zeros(N, dtype=np.int64)  # 1: the kernel forms C q̇ + g from K and G (see _agent_job)
        self.owner = np.ascontiguousarray(owner, dtype=np.int64)
        self.point_index = np.asarray(point_index)
        P = len(self.owner)
        self.Pb = np.zeros((P, 3))
        self.J6 = np.zeros((P, 6, n))
        self.saturated = np.zeros(N, dtype=np.int64)
        self.bodies = bodies
        self.body_info = None  # the last evaluation's fleet.bodies.BodyInfo
        self._gains(gains, formation, laplacian)
        self._observers()
        self._jobs()
        self.points = self.Q if self.joint_space else self.Pb  # (P, m) avoidance points
        self._AV = np.zeros(self.points.shape)  # kernel work arrays: avoidance and formation forces
        self._FX = np.zeros((N, self.points.shape[1]))
        self.pairs = PairSearch(self.owner, float(formation.sensing_radius), allowed=allowed)
        self._warm_up()

    # ----------------------------------------------------------------- set-up
    def _gains(self, gains, formation, laplacian) -> None:
        N, n = self.N, self.n
        R, r = float(formation.sensing_radius), float(formation.avoidance_radius)
        kappa = float(formation.avoidance_gain)
        R2, r2 = R * R, r * r
        c4k = 4.0 * (R2 - r2) if kappa == 1.0 else kappa * (4.0 * (R2 - r2))
        self.par = np.array([R2, r2, r2 * (1.0 + 1e-9), c4k, -gains.b, gains.boundary_layer])
        offsets = np.array([a.offset for a in self.agents], dtype=float)
        target = np.asarray(formation.target, dtype=float)
        lap = laplacian + np.eye(N)[0][:, None] * np.eye(N)[0][None, :]
        lk = scipy.sparse.csr_array(gains.k * lap)  # k 𝓛' in CSR form, as kernels.control reads it
        self.lk = (np.ascontiguousarray(lk.indptr, dtype=np.int64), np.ascontiguousarray(lk.indices, dtype=np.int64),
                   np.ascontiguousarray(lk.data))
        C0 = gains.k * (laplacian @ offsets)
        self._C0_master = C0[0].copy()  # C0[0] without the target term k x* (set_target adds it)
        C0[0] += gains.k * target
        self.C0 = np.ascontiguousarray(C0, dtype=float)
        self._k = float(gains.k)
        self.target = target.copy()
        self._motion: tuple[np.ndarray, np.ndarray] | None = None  # (ẋ*, ẍ*) with the feedforward on
        self.tracked = np.ascontiguousarray(self.point_index[:-1], dtype=np.int64)
        self.lim = np.full((N, n), np.inf)
        for i, a in enumerate(self.agents):
            lim = np.array(a.robot.effort_limit, dtype=float)
            lim[(lim <= 0) | ~np.isfinite(lim)] = np.inf
            self.lim[i, : a.nv] = lim
        self.gravity = gains.gravity_compensation and not all(a.robot.gravity_free for a in self.agents)
        rho = np.array([float(a.robust_gain) for a in self.agents])
        self.flags = np.array([bool(np.any(rho != 0.0)), self.gravity, gains.torque_limits, not self.joint_space,
                               self.bodies is not None, False], dtype=np.int64)  # kernels.ROBUST .. kernels.RATE
        self.coef = np.zeros((3, N))  # s_i, ι_i, ρ_i
        self.coef[2] = rho
        self._ff = (float(gains.b), rho, float(gains.boundary_layer))

    def _observers(self) -> None:
        N, n = self.N, self.n
        codes = []
        self.L = np.zeros((N, n, n))
        for i, a in enumerate(self.agents):
            if isinstance(a.observer, SimpleObserver):
                codes.append(kernels.SIMPLE)
                self.coef[0, i] = a.observer.s
            elif isinstance(a.observer, AdvancedObserver):
                codes.append(kernels.ADVANCED)
                self.L[i, : a.nv, : a.nv] = a.observer.L
                self.coef[1, i] = 1.0 if a.observer.uses_identity_r else 0.0
            else:
                codes.append(kernels.NONE)
        self.kind = np.array(codes, dtype=np.int64)

    def _jobs(self) -> None:
        """Per agent one closure making the agent's nominal Pinocchio calls (see the module docstring)."""
        self._measure_jobs = [job for i, a in enumerate(self.agents) if (job := _agent_job(self, i, a)) is not None]
        self._point_jobs = [] if self.joint_space else [_points_job(self, i, a) for i, a in enumerate(self.agents)]

    def _warm_up(self) -> None:
        """Compile (or load from Numba's cache) the kernels now, with the argument types of the evaluations."""
        none = np.zeros(0, dtype=np.int64)
        self._control(none, none, np.zeros_like(self.saturated))
        kernels.observer_rate(self.V, self.MK, self.NLE, self.DH, self.TAU, self.kind, self.nv, self.coef, self.L,
                              np.zeros_like(self.DR))
        saved = self.OUT.copy(), self.DL.copy()
        self.tick_prepare(0.0)
        self.tick_finish()
        self.OUT[...], self.DL[...] = saved

    def _control(self, pi, pj, saturated) -> float:
        return kernels.control(
            self.V, self.Q, self.DL, self.MK, self.kind, self.coef, self.L, self.points, pi, pj, self.par, self.flags,
            self.tracked, *self.lk, self.C0, self.owner, self.J6, self.G, self.lim, saturated, self.EXT, self.OUT,
            self._AV, self._FX, self.NLE, self.nlek, self.nv, self.DR,
        )

    # ---------------------------------------------------------------- target
    def set_target(self, x, velocity=None, acceleration=None, feedforward: bool = True) -> None:
        """Move the master's target x* (m,) [m or rad]; with its velocity ẋ* and acceleration ẍ* (m,), the
        feedforward of :mod:`fleet.controller.target` enters τ from the next :meth:`measure` (unless
        ``feedforward`` is False, or both are None or zero). Observers and every other buffer keep their state."""
        m = self.target.shape[0]
        x = _target_vector(x, m, "x")
        xd = _target_vector(velocity, m, "velocity")
        xdd = _target_vector(acceleration, m, "acceleration")
        self.target[...] = x
        self.C0[0] = self._C0_master + self._k * x
        moving = feedforward and (np.any(xd != 0.0) or np.any(xdd != 0.0))
        self._motion = (xd, xdd) if moving else None

    def _feedforward(self) -> None:
        """EXT −= τ_ff of every agent at the loaded measurement (:func:`fleet.controller.target.fleet_feedforward`)."""
        from .target import fleet_feedforward

        xd, xdd = self._motion  # type: ignore[misc]
        b, rho, eps = self._ff
        frames = [None if self.joint_space else a.frame for a in self.agents]
        ffs = fleet_feedforward([a.robot for a in self.agents], frames, self.qs, self.vs, xd, xdd, b=b,
                                rho=rho.tolist(), eps=eps)
        if self.bodies is None:
            self.EXT[...] = 0.0
        for i, f in enumerate(ffs):
            self.EXT[i, : len(f)] -= f

    # ------------------------------------------------------------- evaluation
    def load(self, q: np.ndarray, V: np.ndarray | None = None, DL: np.ndarray | None = None) -> None:
        """Copy measured q (Σ nq,) and, if given, q̇ and δ rows (N, n) into the input buffers."""
        np.copyto(self.qflat, q)
        if not self.uniform:
            for i, a in enumerate(self.agents):
                if a.nq == a.nv:
                    self.Q[i, : a.nv] = self.qs[i]
        if V is not None:
            np.copyto(self.V, V)
        if DL is not None:
            np.copyto(self.DL, DL)

    def load_state(self, y: np.ndarray) -> None:
        """Load a closed-loop state y = [q, q̇, δ] in one copy (fleets with ``uniform`` rows only)."""
        if self.state is None:
            raise ValueError("load_state needs a fleet whose agents all have nq = nv = n (FleetLaw.uniform)")
        np.copyto(self.state, y)

    def measure(self) -> None:
        """The nominal Pinocchio quantities at the loaded (q, q̇): M, ∂(M q̇)/∂q, C q̇ + g, g, points
        (and the body-avoidance forces, when enabled)."""
        for job in self._measure_jobs:
            job()
        if self.bodies is not None:
            forces, self.body_info = self.bodies.generalized_forces(self.qs)
            for i, f in enumerate(forces):
                self.EXT[i, : len(f)] = f
        self.flags[kernels.EXTERNAL] = self.bodies is not None or self._motion is not None
        if self._motion is not None:
            self._feedforward()

    def measure_points(self) -> np.ndarray:
        """Only the avoidance points (P, m) at the loaded q (for a plant's distance bookkeeping)."""
        for job in self._point_jobs:
            job()
        return self.points

    def torques(self, count: bool = True, rate: bool = False) -> float:
        """d̂ and τ of (14) into ``DH``, ``TAU``; returns the closest distance of a pair within R (inf if none).

        Clipped torques are counted in ``saturated`` unless ``count`` is False. With ``rate``
        the observers' δ̇ (:func:`fleet.controller.kernels.observer_rate`) is computed into ``DR`` in the same
        compiled call.
        """
        pi, pj = self.pairs.pairs(self.points)
        self.flags[kernels.RATE] = rate
        return self._control(pi, pj, self.saturated if count else np.zeros_like(self.saturated))

    def tick_prepare(self, h: float) -> None:
        """First half of the observers' update over a control tick of h [s] (:func:`~.kernels.observer_prepare`):
        call with the tick's measurement, model terms and commanded ``TAU`` still loaded."""
        kernels.observer_prepare(self.V, self.MK, self.NLE, self.DH, self.P, self.TAU, self.kind, self.nv, self.coef,
                                 self.L, float(h), self.AM, self.RHS, self.BM, self.POLD)

    def tick_finish(self) -> None:
        """Second half (:func:`fleet.controller.kernels.observer_finish`): call after loading and :meth:`measure` of the
        next measurement; writes δ⁺ into ``DL``."""
        kernels.observer_finish(self.V, self.Q, self.MK, self.kind, self.nv, self.coef, self.L, self.AM, self.RHS,
                                self.BM, self.POLD, self.DL, self.DH, self.P)

    def delta_step(self, h: float) -> None:
        """Advance ``DL`` over a tick of h [s] with the loaded measurement and ``TAU`` held throughout (Δp = 0)."""
        self.tick_prepare(h)
        self.tick_finish()

    def p(self) -> np.ndarray:
        """p(q, q̇) of every observer at the loaded, measured state, (N, n) (after :meth:`torques`; a copy)."""
        return self.P.copy()


def _target_vector(x, m: int, what: str) -> np.ndarray:
    """A finite (m,) float array (zeros for None), or a FleetError naming ``what``."""
    from ..errors import FleetError

    arr = np.zeros(m) if x is None else np.array(x, dtype=float).reshape(-1)
    if arr.shape != (m,) or not np.all(np.isfinite(arr)):
        raise FleetError(f"set_target: {what} must be {m} finite numbers (the formation coordinates), got {x!r}")
    return arr


def _agent_job(law: FleetLaw, i: int, a):
    """The closure of agent i's nominal Pinocchio calls (:meth:`fleet.robot.Robot.terms_job`), or None.

    Which terms: M and ∂(M q̇)/∂q (advanced observer; M once for constant-M robots), M alone (simple
    observer), C q̇ + g (the simple observer's; the advanced observer's comes from K and g in the kernel,
    C q̇ = K q̇ − ½ Kᵀ q̇, and C = 0 for constant M), g (gravity compensation, and the advanced
    observer), the avoidance points (task space).
    """
    rb, k = a.robot, a.nv
    advanced = law.kind[i] == kernels.ADVANCED
    observed = law.kind[i] != kernels.NONE
    constant, gfree = rb.constant_mass, rb.gravity_free
    M_out, K_out = law.M[i, :k, :k], law.K[i, :k, :k]
    if observed and constant:
        M_out[...] = rb.mass_matrix(a.q0)  # constant M: once; then ∂(M q̇)/∂q = 0 and C = 0
    need_K = advanced and not constant
    need_M = observed and not constant and not advanced
    law.nlek[i] = advanced and not gfree or need_K
    need_nle = observed and not advanced and not (constant and gfree)
    need_g = (law.gravity or advanced) and not gfree
    frames = () if law.joint_space else tuple(
        (f, law.Pb[p], law.J6[p, :, :k])
        for f, p in zip(a.frame_ids, range(law.point_index[i], law.point_index[i + 1]), strict=True))
    if not (need_K or need_M or need_nle or need_g or frames):
        return None
    return rb.terms_job(
        law.qs[i], law.vs[i],
        mass=(M_out, K_out) if need_K else None,
        M=M_out if need_M else None,
        nle=law.NLE[i, :k] if need_nle else None,
        gravity=law.G[i, :k] if need_g else None,
        frames=frames,
    )


def _points_job(law: FleetLaw, i: int, a):
    """A closure writing the world positions of agent i's avoidance points into ``law.Pb``."""
    pts = [(f, law.Pb[p]) for f, p in zip(a.frame_ids, range(law.point_index[i], law.point_index[i + 1]), strict=True)]
    return a.robot.points_job(law.qs[i], pts)
