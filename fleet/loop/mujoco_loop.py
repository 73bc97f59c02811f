"""The sampled loop on MuJoCo: :class:`~fleet.plant.mujoco_plant.MuJoCoPlant` behind the integrator interface.

Used by :func:`fleet.loop.simulation.simulate` when ``simulation.engine = "mujoco"``. The loop
is the sampled one of :mod:`fleet.loop.sampled` (the controller ticks through the measurement
step, its torques are held) but MuJoCo integrates the plant: :meth:`MuJoCoSampledPlant.step`
replaces the fixed-step integrator and the state y (layout of :class:`~fleet.loop.system.FleetSystem`,
δ part unused) is read back from MuJoCo after every step. With ``simulation.control_rate = 0`` the
controller ticks at every MuJoCo step (1/dt).
"""

from __future__ import annotations

import math
from collections import ChainMap

import numpy as np

from ..plant.mujoco_plant import MuJoCoPlant
from .sampled import SampledPlant
from .system import FleetSystem


class MuJoCoSampledPlant(SampledPlant):
    """The fleet's plant on MuJoCo under held torques, with the interface of :class:`~fleet.loop.sampled.SampledPlant`.

    Args:
        system: the fleet (its :class:`~fleet.plant.spec.PlantSpec` and layout).
        controller: the :class:`~fleet.controller.controller.FleetController` that ticks.
        dt: MuJoCo's timestep [s]; integrator: ``"rk4"`` or ``"semi_implicit_euler"``.
        chain: the measurement chain (:class:`~fleet.loop.sensing.SensingChain`), or None: exact
            measurements, torques at once. It reads MuJoCo's state as it reads the Pinocchio plant's.

    The distances of the true points are the sampled loop's bookkeeping (nominal kinematics at the
    plant's q, as in :class:`~fleet.loop.sampled.SampledPlant`).
    """

    def __init__(self, system: FleetSystem, controller, dt: float, integrator: str, chain=None):
        super().__init__(system, controller, chain)
        self.mj = MuJoCoPlant(system.plant_spec, system.layout, dt, integrator)
        self._rows = np.zeros((2, *self.held.shape))  # d and q̈ as (N, n) rows for FleetSystem.record
        self._started = False

    def tick(self, t: float, y: np.ndarray) -> None:
        """The measurement step; MuJoCo starts from y at the first tick."""
        if not self._started:
            qs, vs, _ = self.system.split(y)
            self.mj.reset(qs, vs)
            self._started = True
        super().tick(t, y)

    def rates(self, t: float, y: np.ndarray, record: bool = False):
        """ẏ = [q̇, q̈, 0] (q̈ from MuJoCo's forward dynamics only when recorded; else 0), the closest pair
        distance within R, and the record dict."""
        s = self.system
        self.plant.set_state(y)  # the true points' bookkeeping reads the plant's q
        pts = self._true_points()
        d2 = self._pairs.find(pts)[1]
        d2min = float(d2.min()) if d2.size else math.inf
        dmin = math.sqrt(d2min) if d2min < s.R * s.R else math.inf
        nq, nv = s.nq_total, s.nv_total
        dy = self._dy
        dy[:nv] = y[nq : nq + nv]
        dy[nv:] = 0.0
        if not record:
            return dy.copy(), dmin
        acc = self.mj.acceleration(t, s.layout.rows(self.held))
        D, ACC = self._rows
        for i, (d, a) in enumerate(zip(self.mj.D, acc, strict=True)):
            D[i, : len(d)], ACC[i, : len(a)] = d, a
        dy[nv : 2 * nv] = s.flatten(ACC)
        info = s.record(y, pts, self.held, D, self.controller.applied_estimates(), ACC)
        if self.measured is None:
            return dy.copy(), dmin, info
        return dy.copy(), dmin, ChainMap({"measured": self.measured}, info)  # type: ignore[arg-type]

    def step(self, _target, t: float, y: np.ndarray, h: float, _k1) -> np.ndarray:
        """MuJoCo's step from t to t + h (h = its timestep) with the held torques; the new y."""
        self.mj.step(t, self.system.layout.rows(self.held))
        qs, vs = self.mj.state()
        out = np.zeros_like(y)
        nq, nv = self.system.nq_total, self.nv_total
        out[:nq] = np.concatenate(qs)
        out[nq : nq + nv] = np.concatenate(vs)
        return out
