r"""The plant: the robots as they really are, at their bases, with the disturbances acting on them.

.. math::  M^{\mathrm{p}}_i(q_i)\ddot q_i + C^{\mathrm{p}}_i(q_i,\dot q_i)\dot q_i + g^{\mathrm{p}}_i(q_i)
           = \tau_i + d_i(t) - f_i(\dot q_i),
           \qquad f_i(\dot q) = F_{v,i}\,\dot q + F_{c,i}\tanh(\dot q / v_s)

The plant's robot (:class:`~fleet.robot.robot.Robot` with M^p, C^p, g^p) is the
controller's nominal one unless the scenario gives it a model error
(:mod:`fleet.robot.model_error`: another URDF, a payload, scaled link masses,
another armature); f is joint friction, viscous (F_v [N m s/rad]) and Coulomb
(F_c [N m], smoothed over v_s [rad/s] so the ODE stays Lipschitz). The
controller never reads any of this: it sees q, q̇ and its own torques.

The *lumped disturbance* that the controller's observers estimate is what its
nominal model leaves unexplained,

.. math::  d^{\mathrm{lumped}}_i = M_i(q_i)\ddot q_i + C_i(q_i, \dot q_i)\dot q_i + g_i(q_i) - \tau_i,

which equals d_i when the plant is the nominal model (:meth:`Plant.lumped`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..robot.robot import Robot
from . import aba
from .disturbance_bank import DisturbanceBank


@dataclass(frozen=True)
class Friction:
    """Joint friction of one robot: ``f(q̇) = viscous q̇ + coulomb tanh(q̇ / smoothing)``.

    Attributes:
        viscous: F_v per joint [N m s/rad or N s/m], shape (nv,), >= 0.
        coulomb: F_c per joint [N m or N], shape (nv,), >= 0.
        smoothing: v_s [rad/s], > 0: the Coulomb term reaches 76 % of F_c at |q̇| = v_s.
    """

    viscous: np.ndarray
    coulomb: np.ndarray
    smoothing: float = 1e-2

    @property
    def active(self) -> bool:
        return bool(np.any(self.viscous != 0.0) or np.any(self.coulomb != 0.0))

    def __call__(self, v: np.ndarray) -> np.ndarray:
        """f(q̇), shape of v."""
        return self.viscous * v + self.coulomb * np.tanh(v / self.smoothing)


class _ConstantMassBatch:
    r"""Forward dynamics of agents sharing a robot whose joints are all prismatic: one matrix product.

    No joint rotates, so M is constant, C = 0 and g is constant (every body only translates; the
    potential energy is linear in q; :attr:`fleet.robot.Robot.constant_mass`): then
    :math:`\ddot q = M^{-1}(\tau + d - f - g)` for every agent of the run at once,
    ``ACC = (TD − g) M⁻ᵀ`` in one compiled call (:mod:`fleet.plant.constant_mass`), with M⁻¹ and g
    computed once. ``tests/test_fastpath.py`` checks
    it against Pinocchio's ``aba`` (through the oracle of the closed loop).
    """

    def __init__(self, robot: Robot, TD: np.ndarray, ACC: np.ndarray):
        from .constant_mass import constant_mass_acceleration

        q0 = robot.neutral()
        self._minv_t = np.ascontiguousarray(np.linalg.inv(robot.mass_matrix(q0)).T)
        self._g = np.ascontiguousarray(robot.gravity(q0))
        self._TD, self._ACC = TD, ACC
        self._kernel = constant_mass_acceleration  # (fleet.plant.constant_mass)
        self._kernel(TD, self._g, self._minv_t, np.zeros_like(ACC))  # compile (or load from the cache) now

    def __call__(self) -> None:
        self._kernel(self._TD, self._g, self._minv_t, self._ACC)


class Plant:
    """The fleet's true dynamics on agent-stacked rows (N, n), padded as the fleet's
    :class:`~fleet.controller.layout.Layout` says; it owns its state.

    Args:
        spec: the :class:`~fleet.plant.spec.PlantSpec` (true robots, disturbances, friction, nominal robots).
        layout: the fleet's :class:`~fleet.controller.layout.Layout`.

    Buffers (the plant's own): the true state, loaded by :meth:`set_state`; ``TAU`` (N, n) the applied
    torques (:meth:`apply`); ``D`` (N, n) d(t), ``ACC`` (N, n) q̈ after :meth:`acceleration`.
    Read the state through ``qs`` (per-agent q views) and ``V`` (N, n).
    """

    def __init__(self, spec, layout):
        self.spec, self.layout = spec, layout
        self.robots = spec.robots
        self.nominal = spec.nominal
        N, n = layout.N, layout.n
        self.N, self.n = N, n
        self.nv = list(layout.nv)
        if layout.uniform:  # [q, q̇] in one buffer: a closed-loop state loads in one copy
            self._state = np.zeros(2 * N * n)
            self._qflat = self._state[: N * n]
            self.Q = self._qflat.reshape(N, n)
            self.V = self._state[N * n :].reshape(N, n)
        else:
            self._state = None
            self._qflat = np.zeros(layout.nq_total)
            self.Q = None
            self.V = np.zeros((N, n))
        self.qs = layout.split_q(self._qflat)
        self.vs = [self.V[i, :k] for i, k in enumerate(self.nv)]
        self.D, self.TD, self.ACC = (np.zeros((N, n)) for _ in range(3))
        self.TAU = np.zeros((N, n))
        self.friction = spec.friction
        self._friction = [(i, f) for i, f in enumerate(self.friction) if f is not None and f.active]
        self.bank = DisturbanceBank(list(spec.disturbances))
        self._flat_index = layout.flat_index
        self._padded = not layout.uniform and len(self._flat_index) != N * n
        # every entry a sine, rows not padded: d(t) in one compiled call into a buffer of the plant's own
        sn = None if self._padded else self.bank.sines()
        self._sines: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if sn is not None:
            from .sines import sines

            self._sine_kernel = sines
            freq, phase, amp = (np.ascontiguousarray(a, dtype=float) for a in sn)
            self._sines = (freq, phase, amp)
            self.D = np.zeros((N, n))
            sines(freq, phase, amp, 0.0, self.D.reshape(-1))  # compile (or load from the cache) now
        self._dbuf = np.zeros(N * n)
        self._d_time = np.nan
        self._aba = self._aba_jobs()

    def set_state(self, y: np.ndarray) -> None:
        """Load the true state from a closed-loop vector y = [q (Σ nq), q̇ (Σ nv), ...]."""
        lay = self.layout
        if self._state is not None:
            np.copyto(self._state, y[: 2 * lay.nq_total])
            return
        np.copyto(self._qflat, y[: lay.nq_total])
        v = y[lay.nq_total : lay.nq_total + lay.nv_total]
        for i, sl in enumerate(lay.v_slices):
            self.vs[i][...] = v[sl]

    def apply(self, tau: np.ndarray) -> None:
        """The torques (N, n) that act on the plant until the next call (the drives' input)."""
        np.copyto(self.TAU, tau)

    def driver(self, tau: np.ndarray):
        """A callable ``drive(t)`` = :meth:`apply` of ``tau`` (the caller's (N, n) buffer, read at every call)
        and then :meth:`acceleration` at t; returns ``ACC``. With every disturbance a sine and no friction,
        the copy, d(t) and τ + d are one compiled call (:func:`fleet.plant.sines.sine_drive`)."""
        flat = tau.reshape(-1) if tau.shape == self.TAU.shape and tau.flags.c_contiguous else None
        if self._sines is None or self._friction or flat is None or not np.shares_memory(flat, tau):
            def drive(t: float) -> np.ndarray:
                self.apply(tau)
                return self.acceleration(t)

            return drive
        from ..mathematics.bound_call import bind, entry
        from .sines import sine_drive_bound

        bound = bind(flat, self.TAU.reshape(-1), self.TD.reshape(-1), self.D.reshape(-1), *self._sines)
        call, jobs = entry(sine_drive_bound, bound, 0.0, True), tuple(self._aba)

        def drive_sines(t: float) -> np.ndarray:
            new = t != self._d_time
            call(bound, t, new)
            if new:
                self._d_time = t
            for job in jobs:
                job()
            return self.ACC

        return drive_sines

    def _aba_jobs(self) -> list:
        """Callables writing ACC_i = aba_i(q_i, q̇_i, TD_i); runs of agents sharing one model are batched."""
        out: list = []
        N, a0 = self.N, 0
        rbs = self.robots
        for i in range(1, N + 1):
            if i < N and self.Q is not None and rbs[i].shares_dynamics(rbs[a0]):
                continue
            model = rbs[a0].dynamics_model()
            if i - a0 >= 2 and rbs[a0].constant_mass and self.Q is not None:
                out.append(_ConstantMassBatch(rbs[a0], self.TD[a0:i], self.ACC[a0:i]))
            elif i - a0 >= 2 and aba.AbaBatch.works(model, i - a0):
                sl = slice(a0, i)
                out.append(aba.AbaBatch(model, self.Q[sl], self.V[sl], self.TD[sl], self.ACC[sl]))
            else:
                for j in range(a0, i):
                    k = self.nv[j]
                    out.append(rbs[j].forward_dynamics_job(self.qs[j], self.vs[j], self.TD[j, :k], self.ACC[j, :k]))
            a0 = i
        return out

    def disturbance(self, t: float) -> np.ndarray:
        """d(t) of every agent into ``D`` (N, n) (evaluated once per distinct t)."""
        if t != self._d_time:
            if self._sines is not None:
                freq, phase, amp = self._sines
                self._sine_kernel(freq, phase, amp, t, self.D.reshape(-1))
            elif self._padded:
                self._dbuf[self._flat_index] = self.bank(t)
                self.D = self._dbuf.reshape(self.N, self.n).copy()
            else:
                self.D = self.bank(t).reshape(self.N, self.n)  # a new array of the bank's
            self._d_time = t
        return self.D

    def acceleration(self, t: float) -> np.ndarray:
        """q̈ = M⁻¹(τ + d − f(q̇) − C q̇ − g) of the plant into ``ACC``, with τ from ``TAU``."""
        np.add(self.TAU, self.disturbance(t), out=self.TD)
        for i, f in self._friction:
            k = self.nv[i]
            self.TD[i, :k] -= f(self.vs[i])
        for job in self._aba:
            job()
        return self.ACC

    @property
    def has_model_error(self) -> bool:
        """Whether the plant differs from the nominal model somewhere (another robot, or friction)."""
        return any(p is not n for p, n in zip(self.robots, self.nominal, strict=True)) or bool(self._friction)

    def lumped(self, qs, vs, taus, accs) -> list[np.ndarray]:
        """Per agent the lumped disturbance M q̈ + C q̇ + g − τ of the *nominal* model (module docstring)."""
        out = []
        for i, rb in enumerate(self.nominal):
            out.append(rb.mass_matrix(qs[i]) @ accs[i] + rb.nonlinear_effects(qs[i], vs[i]) - taus[i])
        return out
