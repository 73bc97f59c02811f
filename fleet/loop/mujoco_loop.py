"""The sampled loop on MuJoCo: :class:`~fleet.plant.mujoco_plant.MuJoCoPlant` behind the integrator interface.

Used by :func:`fleet.loop.simulation.simulate` when ``simulation.engine = "mujoco"``. The loop
is the sampled one of :mod:`fleet.loop.sampled` (the controller ticks, its torques are held)
but MuJoCo integrates the plant: :meth:`MuJoCoSampledPlant.step` replaces the fixed-step
integrator and the state y (layout of :class:`~fleet.loop.system.FleetSystem`, δ part unused)
is read back from MuJoCo after every step. With ``simulation.control_rate = 0`` the controller
ticks at every MuJoCo step (1/dt).
"""

from __future__ import annotations

import math

import numpy as np

from ..plant.mujoco_plant import MuJoCoPlant
from .system import FleetSystem


class MuJoCoSampledPlant:
    """The fleet's plant on MuJoCo under held torques, with the interface of :class:`~fleet.loop.sampled.SampledPlant`.

    Args:
        system: the fleet (its agents' ``plant_robot``, ``disturbance``, ``friction``).
        controller: the :class:`~fleet.controller.controller.FleetController` that ticks.
        dt: MuJoCo's timestep [s]; integrator: ``"rk4"`` or ``"semi_implicit_euler"``.
    """

    def __init__(self, system: FleetSystem, controller, dt: float, integrator: str):
        self.system = system
        self.controller = controller
        self.nv_total = system.nv_total
        self.euclidean = system.euclidean
        agents = system.agents
        self.mj = MuJoCoPlant([a.plant_robot for a in agents], [a.disturbance for a in agents],
                              [a.friction for a in agents], dt, integrator)
        N, n = system.law.V.shape
        self.held = [np.zeros(a.nv) for a in agents]
        self._rows = np.zeros((3, N, n))  # τ, d, q̈ as (N, n) rows for FleetSystem.record
        self._dy = np.zeros(3 * system.nv_total)
        self._started = False

    def advance(self, y, dy, h):
        return self.system.advance(y, dy, h)

    def tick(self, t: float, y: np.ndarray) -> None:
        """Measure (q, q̇), ask the controller for torques, hold them (MuJoCo starts from y on the first tick)."""
        qs, vs, _ = self.system.split(y)
        if not self._started:
            self.mj.reset(qs, vs)
            self._started = True
        self.held = [np.array(tau, dtype=float) for tau in self.controller(t, qs, vs)]

    def rates(self, t: float, y: np.ndarray, record: bool = False):
        """ẏ = [q̇, q̈, 0] (q̈ from MuJoCo's forward dynamics only when recorded; else 0), the closest pair
        distance within R, and the record dict."""
        s, law = self.system, self.system.law
        s.load(y, delta=False)
        pts = law.points if s.joint_space else law.measure_points()
        d2 = law.pairs.find(pts)[1]
        d2min = float(d2.min()) if d2.size else math.inf
        dmin = math.sqrt(d2min) if d2min < s.R * s.R else math.inf
        nq, nv = s.nq_total, s.nv_total
        dy = self._dy
        dy[:nv] = y[nq : nq + nv]
        if not record:
            dy[nv:] = 0.0
            return dy.copy(), dmin
        acc = self.mj.acceleration(t, self.held)
        TAU, D, ACC = self._rows
        for i, (tau, d, a) in enumerate(zip(self.held, self.mj.D, acc, strict=True)):
            TAU[i, : len(tau)], D[i, : len(d)], ACC[i, : len(a)] = tau, d, a
        dy[nv : 2 * nv] = s.flatten(ACC)
        dy[2 * nv :] = 0.0
        return dy.copy(), dmin, s.record(y, pts, TAU, D, self.controller.law.DH, ACC)

    def step(self, _target, t: float, y: np.ndarray, h: float, _k1) -> np.ndarray:
        """MuJoCo's step from t to t + h (h = its timestep) with the held torques; the new y."""
        self.mj.step(t, self.held)
        qs, vs = self.mj.state()
        out = np.zeros_like(y)
        nq, nv = self.system.nq_total, self.nv_total
        out[:nq] = np.concatenate(qs)
        out[nq : nq + nv] = np.concatenate(vs)
        return out
