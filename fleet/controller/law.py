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
from ..mathematics.bound_call import bind, entry
from ..mathematics.observers import AdvancedObserver, SimpleObserver
from . import kernels


class FleetLaw:
    """Control law (14) and the observers of a fleet, on the controller's nominal models.

    Args:
        spec: the fleet as the controller knows it (:class:`~fleet.controller.spec.FleetSpec`): its
            agents' nominal robots, graph, gains, formation, body avoidance (its generalised forces
            Σ κ ∂V(d_body)/∂q_i enter (14) like the point terms) and :class:`~fleet.controller.layout.Layout`.

    The buffers are the law's own. Inputs: :meth:`load` / :meth:`load_agents` / :meth:`load_state`
    (measured q, q̇, and δ), :meth:`set_delta`, :meth:`hold_torques`. Outputs, as read-only (N, n)
    row views (padded entries zero): :attr:`d_hat`, :attr:`tau`, :attr:`delta`, :attr:`delta_rate`,
    :attr:`p`, and :attr:`points` (P, m), :attr:`saturated` (N,), :attr:`body_info`, :meth:`terms`.
    """

    def __init__(self, spec):
        self.spec = spec
        self.layout = lay = spec.layout
        self.agents = spec.agents
        formation, gains = spec.formation, spec.gains
        N, n = self.N, self.n = lay.N, lay.n
        self.nv = np.array(lay.nv, dtype=np.int64)
        self.uniform = lay.uniform
        self._joint_space = spec.joint_space
        self._state: np.ndarray | None
        if self.uniform:  # one buffer [q, q̇, δ] laid out like the closed loop's state: one copy loads it
            self._state = np.zeros(3 * N * n)
            self._qflat = self._state[: N * n]
            self._Q = self._qflat.reshape(N, n)  # a view: q itself
            self._V, self._DL = self._state[N * n : 2 * N * n].reshape(N, n), self._state[2 * N * n :].reshape(N, n)
        else:
            self._state = None
            self._qflat = np.zeros(lay.nq_total)
            self._Q = np.zeros((N, n))  # q for r(q) = q (nq = nv rows), zeros elsewhere
            self._V, self._DL = np.zeros((N, n)), np.zeros((N, n))
        self._qs = lay.split_q(self._qflat)
        self._vs = [self._V[i, :k] for i, k in enumerate(lay.nv)]
        self._vflat = self._V.reshape(-1)  # a view (uniform rows: q̇ of every agent, in order)
        self._OUT = np.zeros((4, N, n))
        self._DH, self._TAU, self._P = self._OUT[0], self._OUT[1], self._OUT[3]
        self._DR = np.zeros((N, n))
        # a control tick's observer update (kernels.observer_prepare / observer_finish)
        self._AM, self._BM = np.zeros((N, n, n)), np.zeros((N, n, n))
        self._RHS, self._POLD = np.zeros((N, n)), np.zeros((N, n))
        self._MK = np.zeros((N, 2 * n, n))  # [M; ∂(M q̇)/∂q]
        self._M, self._K = self._MK[:, :n], self._MK[:, n:]
        self._NLE, self._G = np.zeros((N, n)), np.zeros((N, n))
        self._EXT = np.zeros((N, n))  # body-avoidance generalised forces (when enabled)
        self._nlek = np.zeros(N, dtype=np.int64)  # 1: the kernel forms C q̇ + g from K and G (see _agent_job)
        self._owner = np.ascontiguousarray(lay.point_owner, dtype=np.int64)
        self._point_index = lay.point_index
        self._Pb = np.zeros((lay.P, 3))
        self._J6 = np.zeros((lay.P, 6, n))
        self._saturated = np.zeros(N, dtype=np.int64)
        self.bodies = spec.bodies
        self._gains(gains, formation, spec.laplacian)
        self._observers()
        self._jobs()
        self._points = self._Q if self._joint_space else self._Pb  # (P, m) avoidance points
        self._AV = np.zeros(self._points.shape)  # kernel work arrays: avoidance and formation forces
        self._FX = np.zeros((N, self._points.shape[1]))
        self._pairs = PairSearch(self._owner, float(formation.sensing_radius), allowed=spec.allowed)
        self._warm_up()

    # --------------------------------------------------------- read-only views
    @property
    def d_hat(self) -> np.ndarray:
        """d̂ = δ + p at the last :meth:`torques`, (N, n) read-only view."""
        return _view(self._DH)

    @property
    def potential_gradient(self) -> np.ndarray:
        """∇Φ at the last :meth:`torques`: the formation and avoidance gradients as generalised forces
        (Jᵀ of them in task space, plus the body forces), (N, n) read-only view."""
        return _view(self._OUT[2])

    @property
    def tau(self) -> np.ndarray:
        """τ of (14) at the last :meth:`torques` (or as held by :meth:`hold_torques`), (N, n) read-only view."""
        return _view(self._TAU)

    @property
    def delta(self) -> np.ndarray:
        """The observer states δ, (N, n) read-only view."""
        return _view(self._DL)

    @property
    def delta_rate(self) -> np.ndarray:
        """δ̇ of the last ``torques(rate=True)``, (N, n) read-only view."""
        return _view(self._DR)

    @property
    def p(self) -> np.ndarray:
        """p(q, q̇) of every observer at the loaded, measured state (after :meth:`torques`), (N, n) read-only view."""
        return _view(self._P)

    @property
    def points(self) -> np.ndarray:
        """Avoidance points at the last :meth:`measure`, (P, m) read-only view."""
        return _view(self._points)

    @property
    def saturated(self) -> np.ndarray:
        """(N,) count of evaluations in which an agent's torque was clipped at its limits (read-only view)."""
        return _view(self._saturated)

    @property
    def body_info(self):
        """The last evaluation's :class:`fleet.bodies.BodyInfo` (None without body avoidance)."""
        if self._body_path is not None:
            return self._body_path.info()
        if self._cell_run is not None:
            return self._cell_run.info()
        return self._coal_info

    def terms(self) -> dict[str, np.ndarray]:
        """Read-only views of the nominal terms of the last :meth:`measure`: ``M``, ``K`` = ∂(M q̇)/∂q
        (N, n, n), ``nle`` = C q̇ + g, ``g`` (N, n), ``positions`` (P, 3), ``jacobians`` (P, 6, n)."""
        return {"M": _view(self._M), "K": _view(self._K), "nle": _view(self._NLE), "g": _view(self._G),
                "positions": _view(self._Pb), "jacobians": _view(self._J6)}

    @property
    def makes_pinocchio_calls(self) -> bool:
        """Whether :meth:`measure` calls Pinocchio at all (not for point masses whose terms are constant)."""
        return bool(self._measure_jobs)

    # ----------------------------------------------------------------- set-up
    def _gains(self, gains, formation, laplacian) -> None:
        N, n = self.N, self.n
        R, r = float(formation.sensing_radius), float(formation.avoidance_radius)
        offsets = self.spec.offsets
        target = np.asarray(formation.target, dtype=float)
        lap = laplacian + np.eye(N)[0][:, None] * np.eye(N)[0][None, :]
        lk = scipy.sparse.csr_array(gains.k * lap)  # k 𝓛' in CSR form, as kernels.control reads it
        self._lk = (np.ascontiguousarray(lk.indptr, dtype=np.int64), np.ascontiguousarray(lk.indices, dtype=np.int64),
                   np.ascontiguousarray(lk.data))
        C0 = gains.k * (laplacian @ offsets)
        self._C0_master = C0[0].copy()  # C0[0] without the target's term k x* (set_target adds it)
        C0[0] += gains.k * target
        self._C0 = np.ascontiguousarray(C0, dtype=float)
        self._k = float(gains.k)
        self._target = target.copy()
        self._motion: tuple[np.ndarray, np.ndarray] | None = None  # (ẋ*, ẍ*) with the feedforward on
        self._tracked = np.ascontiguousarray(self._point_index[:-1], dtype=np.int64)
        self._lim = np.full((N, n), np.inf)
        for i, a in enumerate(self.agents):
            lim = np.array(a.robot.effort_limit, dtype=float)
            lim[(lim <= 0) | ~np.isfinite(lim)] = np.inf
            self._lim[i, : a.nv] = lim
        self._gravity = gains.gravity_compensation and not all(a.robot.gravity_free for a in self.agents)
        rho = np.array([float(a.robust_gain) for a in self.agents])

        def params(rate: bool, external: bool) -> kernels.LawParameters:
            return kernels.LawParameters(
                sensing_radius2=R * R, avoidance_radius2=r * r, avoidance_gain=float(formation.avoidance_gain),
                damping=float(gains.b), boundary_layer=float(gains.boundary_layer), robust=bool(np.any(rho != 0.0)),
                gravity=bool(self._gravity), torque_limits=bool(gains.torque_limits),
                task_space=not self._joint_space, external=external, rate=rate)

        # without / with the observers' δ̇; EXT added with body avoidance, or while a moving target's
        # feedforward is in it (set_target)
        bodies = self.bodies is not None
        self._par = {(rate, ext): params(rate, bodies or ext) for rate in (False, True) for ext in (False, True)}
        self._coef = np.zeros((3, N))  # s_i, ι_i, ρ_i
        self._coef[2] = rho
        self._ff = (float(gains.b), rho.tolist(), float(gains.boundary_layer), [a.robot for a in self.agents],
                    [None if self._joint_space else a.frame for a in self.agents])  # the feedforward's settings

    def _observers(self) -> None:
        N, n = self.N, self.n
        codes = []
        self._L = np.zeros((N, n, n))
        for i, a in enumerate(self.agents):
            if isinstance(a.observer, SimpleObserver):
                codes.append(kernels.SIMPLE)
                self._coef[0, i] = a.observer.s
            elif isinstance(a.observer, AdvancedObserver):
                codes.append(kernels.ADVANCED)
                self._L[i, : a.nv, : a.nv] = a.observer.L
                self._coef[1, i] = 1.0 if a.observer.uses_identity_r else 0.0
            else:
                codes.append(kernels.NONE)
        self._kind = np.array(codes, dtype=np.int64)

    def _jobs(self) -> None:
        """The kinematics pass (:class:`~fleet.robot.world_kinematics.FleetKinematics`: M, ∂(M q̇)/∂q, g(q),
        the frames and the bodies' joints, one Pinocchio call per agent and one gather), the other nominal
        calls per agent (see the module docstring) and the body avoidance bound to the pass."""
        from ..robot.world_kinematics import FleetKinematics

        self._measure_jobs = [job for i, a in enumerate(self.agents) if (job := self._agent_job(i, a)) is not None]
        self._point_jobs = [] if self._joint_space else [self._points_job(i, a) for i, a in enumerate(self.agents)]
        mass = [self._kind[i] == kernels.ADVANCED and not a.robot.constant_mass for i, a in enumerate(self.agents)]
        bodies = None  # body avoidance alone with capsules: its compiled path reads the law's pass
        cell_bodies = None  # the cell's barriers on capsule bodies: they read the law's pass through a slot map
        if self.bodies is not None:
            from ..bodies.avoidance import BodyAvoidance
            from ..bodies.cell import CellBarriers

            if isinstance(self.bodies, BodyAvoidance) and self.bodies.compiled is not None:
                bodies = self.bodies
            elif (isinstance(self.bodies, CellBarriers) and self.bodies.bodies is not None
                  and self.bodies.bodies.compiled is not None):
                cell_bodies = self.bodies.bodies
        reads = bodies or cell_bodies
        joints = reads.joints() if reads is not None else None
        frames = None if self._joint_space else [a.frame_ids for a in self.agents]
        gravity = [self._needs_gravity(i, a) for i, a in enumerate(self.agents)]
        self.kinematics = FleetKinematics([a.robot for a in self.agents], self._qs, self._vs, joints=joints,
                                          mass=mass, frames=frames, gravity=gravity, MK=self._MK, points=self._Pb,
                                          point_jacobians=self._J6, G=self._G)
        self._kin_run = self.kinematics.run if any(self.kinematics.active) else None
        self._body_path = None
        self._body_rows = None
        if bodies is not None:  # the compiled body path reads the pass; its forces land in EXT's rows
            flat = self._EXT.reshape(-1) if self.uniform else None
            self._body_path = bodies.bind(self.kinematics, tau=flat)
            if flat is None:
                tau = self._body_path.tau
                self._body_rows = [(self._EXT[i, : a.nv], tau[lo : lo + a.nv])
                                   for i, (a, lo) in enumerate(zip(self.agents, bodies.v_offsets, strict=False))]
        self._coal_bodies = self.bodies if self.bodies is not None and bodies is None else None
        self._coal_info = None
        self._cell_state = None
        self._cell_run = None  # the cell's barriers bound to the pass (every class compiled)
        self._cell_rows: list = []  # padded rows: (EXT row, the bound forces' slice) per agent
        self._cell_barriers = self.bodies
        if cell_bodies is not None:  # the cell's joint state: the pass's rows in the bodies' slot order
            from ..bodies.info import JointState

            kin = self.kinematics
            remap = [kin.slot(i, j) for i, js in enumerate(cell_bodies.joints()) for j in js] + [kin.world_slot]
            self._cell_map = np.array(remap, dtype=np.intp)
            self._cell_state = JointState(kin.rotations[self._cell_map], kin.origins[self._cell_map], kin.jacobians)
            # one compiled call on the pass; its forces straight into EXT (uniform rows) or copied into its rows
            flat = self._EXT.reshape(-1) if self.uniform else np.zeros(int(self.nv.sum()))
            self._cell_run = self.bodies.bind_pass(kin.rotations, kin.origins, kin.jacobians, self._cell_map,
                                                   self._qflat, flat)
            if self._cell_run is not None and not self.uniform:
                ends = np.cumsum([0, *self.nv])
                self._cell_rows = [(self._EXT[i, : ends[i + 1] - ends[i]], flat[ends[i] : ends[i + 1]])
                                   for i in range(self.N)]

    def _warm_up(self) -> None:
        """Compile (or load from Numba's cache) the kernels now, with the argument types of the evaluations.

        The kernels' arguments that never change (the law's own buffers) are bound once here, in order.
        """
        self._args_control = (
            (self._V, self._Q, self._DL, self._MK, self._kind, self._coef, self._L, self._points),
            (self._tracked, *self._lk, self._C0, self._owner, self._J6, self._G, self._lim),
            (self._EXT, self._OUT, self._AV, self._FX, self._NLE, self._nlek, self.nv, self._DR))
        self._args_prepare = ((self._V, self._MK, self._NLE, self._DH, self._P, self._TAU, self._kind, self.nv,
                               self._coef, self._L), (self._AM, self._RHS, self._BM, self._POLD))
        self._args_finish = (self._V, self._Q, self._MK, self._kind, self.nv, self._coef, self._L, self._AM,
                             self._RHS, self._BM, self._POLD, self._DL, self._DH, self._P)
        self._prepare_bound = bind(*self._args_prepare)
        self._prepare_call = entry(kernels.observer_prepare_bound, self._prepare_bound, 0.0)
        self._finish_bound = bind(*self._args_finish)
        self._finish_call = entry(kernels.observer_finish_bound, self._finish_bound)
        self._which = {key: k for k, key in enumerate(self._par)}  # (rate, external) -> entry of the bound tuple
        self._bound = bind(*self._args_control, tuple(tuple(p) for p in self._par.values()))
        none = np.zeros(0, dtype=np.int64)
        self._control_call = entry(kernels.control_bound, self._bound, none, none, self._saturated, 0)
        self._control(none, none, np.zeros_like(self._saturated))
        # measure() and torques() as one compiled call: when nothing runs between the kinematics pass and
        # the law (no other nominal jobs, no barriers, constant pairs), see evaluate()
        self._fused = None
        if (self._kin_run is not None and not self._measure_jobs and self._body_path is None
                and self._cell_state is None and self._coal_bodies is None and self._pairs.method == "brute"):
            pi, pj = self._pairs.pairs(self._points)
            self._kin_jobs = self.kinematics.jobs
            self._fused = (entry(kernels.measured_control, self.kinematics.bound, self._bound, pi, pj,
                                 self._saturated, 0), pi, pj)
        self._fused_cell = None  # the same with the cell's barriers bound in between (uniform rows)
        if (self._kin_run is not None and not self._measure_jobs and self._cell_run is not None and self.uniform
                and self._pairs.method == "brute"):
            from .barrier_kernels import measured_cell_control

            pi, pj = self._pairs.pairs(self._points)
            self._kin_jobs = self.kinematics.jobs
            self._fused_cell = (entry(measured_cell_control, self.kinematics.bound, self._cell_run.bound, self._bound,
                                      pi, pj, self._saturated, 0), pi, pj)
        kernels.observer_rate(self._V, self._MK, self._NLE, self._DH, self._TAU, self._kind, self.nv, self._coef,
                              self._L, np.zeros_like(self._DR))
        saved = self._OUT.copy(), self._DL.copy()
        self.tick_prepare(0.0)
        self.tick_finish()
        self._OUT[...], self._DL[...] = saved

    def _control(self, pi, pj, saturated, rate: bool = False) -> float:
        # the bound (V, Q, DL, MK, kind, coef, L, points), (tracked, ..., lim), (EXT, ...) and parameters
        return self._control_call(self._bound, pi, pj, saturated, self._which[rate, self._motion is not None])

    # ---------------------------------------------------------------- target
    @property
    def target(self) -> np.ndarray:
        """The master's current target x*, (m,) read-only view."""
        return _view(self._target)

    def set_target(self, x, velocity=None, acceleration=None, feedforward: bool = True) -> None:
        """Move the master's target x* (m,) [m or rad]; with its velocity ẋ* and acceleration ẍ* (m,), the
        feedforward of :mod:`fleet.controller.target` enters τ from the next :meth:`measure` (unless
        ``feedforward`` is False, or both are None or zero). Observers and every other buffer keep their state."""
        m = self._target.shape[0]
        x = _target_vector(x, m, "x")
        xd = _target_vector(velocity, m, "velocity")
        xdd = _target_vector(acceleration, m, "acceleration")
        self._target[...] = x
        self._C0[0] = self._C0_master + self._k * x
        moving = feedforward and bool(np.any(xd != 0.0) or np.any(xdd != 0.0))
        self._motion = (xd, xdd) if moving else None

    def _feedforward(self) -> None:
        """EXT −= τ_ff of every agent at the loaded measurement (:func:`fleet.controller.target.fleet_feedforward`)."""
        from .target import fleet_feedforward

        xd, xdd = self._motion  # type: ignore[misc]
        b, rho, eps, robots, frames = self._ff
        ffs = fleet_feedforward(robots, frames, self._qs, self._vs, xd, xdd, b=b, rho=rho, eps=eps)
        if self.bodies is None:
            self._EXT[...] = 0.0
        for i, f in enumerate(ffs):
            self._EXT[i, : len(f)] -= f

    # ------------------------------------------------------------- evaluation
    def load(self, q: np.ndarray, V: np.ndarray | None = None, DL: np.ndarray | None = None) -> None:
        """Copy measured q (Σ nq,) and, if given, q̇ and δ rows (N, n) into the input buffers."""
        np.copyto(self._qflat, q)
        if not self.uniform:
            for i, a in enumerate(self.agents):
                if a.nq == a.nv:
                    self._Q[i, : a.nv] = self._qs[i]
        if V is not None:
            np.copyto(self._V, V)
        if DL is not None:
            np.copyto(self._DL, DL)

    def load_agents(self, q: Sequence[np.ndarray], v: Sequence[np.ndarray]) -> None:
        """Copy per-agent measured q_i (nq_i,) and q̇_i (nv_i,) into the input buffers (shapes checked by the caller)."""
        if self.uniform:  # the rows are the flat buffers: two copies
            np.concatenate(q, out=self._qflat)
            np.concatenate(v, out=self._vflat)
            return
        padded = not self.uniform
        for i, a in enumerate(self.agents):
            self._qs[i][...] = q[i]
            self._vs[i][...] = v[i]
            if padded and a.nq == a.nv:
                self._Q[i, : a.nv] = q[i]

    def tau_rows(self) -> list[np.ndarray]:
        """τ of the last :meth:`torques` per agent, (nv_i,) each, in one fresh copy (:meth:`Layout.rows`)."""
        return self.layout.rows(self._TAU)

    def set_delta(self, delta: np.ndarray) -> None:
        """Set the observer states δ (N, n) and d̂ = δ + p at the loaded measurement."""
        np.copyto(self._DL, delta)
        np.add(self._DL, self._P, out=self._DH)

    def hold_torques(self, tau: np.ndarray) -> None:
        """Set the commanded torques (N, n) that the observers' next tick holds (:meth:`tick_prepare`)."""
        np.copyto(self._TAU, tau)

    def reset_estimates(self) -> None:
        """δ such that d̂ = each agent's ``d_hat0`` at the loaded measurement; then d̂ and τ (nothing counted)."""
        self._DL[...] = 0.0
        self.measure()
        self.torques(count=False)
        p = self._P.copy()
        for i, a in enumerate(self.agents):
            self._DL[i, : a.nv] = a.d_hat0 - p[i, : a.nv]
        self.torques(count=False)

    def add_saturated(self, counts: np.ndarray) -> None:
        """Add clipped-evaluation counts (N,) of another evaluation of the same fleet."""
        self._saturated += counts

    def load_state(self, y: np.ndarray) -> None:
        """Load a closed-loop state y = [q, q̇, δ] in one copy (fleets with ``uniform`` rows only)."""
        if self._state is None:
            raise ValueError("load_state needs a fleet whose agents all have nq = nv = n (FleetLaw.uniform)")
        np.copyto(self._state, y)

    def measure(self) -> None:
        """The nominal Pinocchio quantities at the loaded (q, q̇): M, ∂(M q̇)/∂q, C q̇ + g, g, points
        (and the body-avoidance forces, when enabled)."""
        if self._kin_run is not None:
            self._kin_run()
        for job in self._measure_jobs:
            job()
        if self._body_path is not None:
            self._body_path.evaluate()
            if self._body_rows is not None:
                for dst, src in self._body_rows:
                    np.copyto(dst, src)
        elif self._cell_run is not None:
            self._cell_run()
            for dst, src in self._cell_rows:
                np.copyto(dst, src)
        elif self._cell_state is not None:
            st, kin = self._cell_state, self.kinematics
            np.take(kin.rotations, self._cell_map, axis=0, out=st.rotation)
            np.take(kin.origins, self._cell_map, axis=0, out=st.origin)
            forces, self._coal_info = self._cell_barriers.generalized_forces(self._qs, st)
            for i, f in enumerate(forces):
                self._EXT[i, : len(f)] = f
        elif self._coal_bodies is not None:
            forces, self._coal_info = self._coal_bodies.generalized_forces(self._qs)
            for i, f in enumerate(forces):
                self._EXT[i, : len(f)] = f
        if self._motion is not None:
            self._feedforward()

    def measure_points(self) -> np.ndarray:
        """Only the avoidance points (P, m) at the loaded q (for a plant's distance bookkeeping)."""
        for job in self._point_jobs:
            job()
        return self._points

    def torques(self, count: bool = True, rate: bool = False) -> float:
        """d̂ and τ of (14) into ``DH``, ``TAU``; returns the closest distance of a pair within R (inf if none).

        Clipped torques are counted in ``saturated`` unless ``count`` is False. With ``rate``
        the observers' δ̇ (:func:`fleet.controller.kernels.observer_rate`) is computed into ``DR`` in the same
        compiled call.
        """
        pi, pj = self._pairs.pairs(self._points)
        return self._control(pi, pj, self._saturated if count else np.zeros_like(self._saturated), bool(rate))

    def evaluate(self, count: bool = True, rate: bool = False) -> float:
        """:meth:`measure` and then :meth:`torques` (``count``, ``rate``); returns what :meth:`torques` returns.

        Where nothing runs between the kinematics pass and the law (no other nominal calls, no barriers,
        the brute-force pair list, no moving target's feedforward), the pass's copies and the law are one
        compiled call (:func:`fleet.controller.kernels.measured_control`); with the cell's barriers bound to
        the pass (uniform rows) the barriers run in the same call
        (:func:`fleet.controller.barrier_kernels.measured_cell_control`).
        """
        if self._fused_cell is not None and self._motion is None and self.kinematics.live:
            for job in self._kin_jobs:
                job()
            call, pi, pj = self._fused_cell
            dmin, act = call(self.kinematics.bound, self._cell_run.bound, self._bound, pi, pj,
                             self._saturated if count else np.zeros_like(self._saturated),
                             self._which[bool(rate), False])
            self._cell_run.ran(act)
            return dmin
        fused = self._fused
        if fused is None or self._motion is not None or not self.kinematics.live:
            self.measure()
            return self.torques(count, rate)
        for job in self._kin_jobs:
            job()
        call, pi, pj = fused
        return call(self.kinematics.bound, self._bound, pi, pj, self._saturated if count else
                    np.zeros_like(self._saturated), self._which[bool(rate), False])

    def tick_prepare(self, h: float) -> None:
        """First half of the observers' update over a control tick of h [s] (:func:`~.kernels.observer_prepare`):
        call with the tick's measurement, model terms and commanded ``TAU`` still loaded."""
        # the bound (V, MK, NLE, DH, P, TAU, kind, nv, coef, L), (AM, RHS, BM, POLD)
        self._prepare_call(self._prepare_bound, float(h))

    def tick_finish(self) -> None:
        """Second half (:func:`fleet.controller.kernels.observer_finish`): call after loading and :meth:`measure` of the
        next measurement; writes δ⁺ into ``DL``."""
        self._finish_call(self._finish_bound)  # the bound (V, Q, MK, kind, nv, coef, L, AM, RHS, BM, POLD, DL, DH, P)

    def delta_step(self, h: float) -> None:
        """Advance ``DL`` over a tick of h [s] with the loaded measurement and ``TAU`` held throughout (Δp = 0)."""
        self.tick_prepare(h)
        self.tick_finish()

    def _agent_job(self, i: int, a):
        """The closure of agent i's nominal Pinocchio calls (:meth:`fleet.robot.Robot.terms_job`), or None.

        Which terms: M alone (simple observer; M once for constant-M robots) and C q̇ + g (the simple
        observer's; the advanced observer's comes from K and g in the kernel, C q̇ = K q̇ − ½ Kᵀ q̇, and C = 0
        for constant M). M and ∂(M q̇)/∂q of the advanced observer, g (gravity compensation, and the advanced
        observer) and the avoidance points come from the kinematics pass (:meth:`_jobs`).
        """
        rb, k = a.robot, a.nv
        advanced = self._kind[i] == kernels.ADVANCED
        observed = self._kind[i] != kernels.NONE
        constant, gfree = rb.constant_mass, rb.gravity_free
        M_out = self._M[i, :k, :k]
        if observed and constant:
            M_out[...] = rb.mass_matrix(a.q0)  # constant M: once; then ∂(M q̇)/∂q = 0 and C = 0
        need_K = advanced and not constant
        need_M = observed and not constant and not advanced
        self._nlek[i] = advanced and not gfree or need_K
        need_nle = observed and not advanced and not (constant and gfree)
        if not (need_M or need_nle):
            return None
        return rb.terms_job(self._qs[i], self._vs[i], M=M_out if need_M else None,
                            nle=self._NLE[i, :k] if need_nle else None)

    def _needs_gravity(self, i: int, a) -> bool:
        """Whether agent i's g(q) is computed (gravity compensation, and the advanced observer's C q̇ + g)."""
        return bool((self._gravity or self._kind[i] == kernels.ADVANCED) and not a.robot.gravity_free)

    def _points_job(self, i: int, a):
        """A closure writing the world positions of agent i's avoidance points into ``self._Pb``."""
        span = range(self._point_index[i], self._point_index[i + 1])
        pts = [(f, self._Pb[p]) for f, p in zip(a.frame_ids, span, strict=True)]
        return a.robot.points_job(self._qs[i], pts)


def _target_vector(x, m: int, what: str) -> np.ndarray:
    """A finite (m,) float array (zeros for None), or a FleetError naming ``what``."""
    from ..errors import FleetError

    arr = np.zeros(m) if x is None else np.array(x, dtype=float).reshape(-1)
    if arr.shape != (m,) or not np.all(np.isfinite(arr)):
        raise FleetError(f"set_target: {what} must be {m} finite numbers (the formation coordinates), got {x!r}")
    return arr


def _view(a: np.ndarray) -> np.ndarray:
    """A read-only view of one of the law's buffers."""
    v = a.view()
    v.setflags(write=False)
    return v
