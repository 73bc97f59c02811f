"""The plant side of a sampled-data loop: torques held between controller ticks.

Used by :func:`fleet.loop.simulation.simulate` when ``simulation.control_rate > 0``:
the plant integrates its own state with the torques of the last tick (zero-order
hold) while :class:`~fleet.controller.controller.FleetController` integrates its own
observers. At a tick the measurement step copies the plant's (q, q̇) to the controller
and its torques back to the plant, as on real arms. No second controller evaluation is
built: the closest distance of the true points is the loop's own bookkeeping (the nominal
kinematics at the plant's q, :class:`~fleet.mathematics.avoidance.PairSearch`).
"""

from __future__ import annotations

import math
from collections import ChainMap

import numpy as np

from ..mathematics.avoidance import PairSearch
from .system import FleetSystem


class SampledPlant:
    """The plant of a fleet under held torques; exposes the integrator interface of FleetSystem.

    The state y keeps the layout of :class:`FleetSystem` (its δ part is unused: the
    controller owns its observers) and δ̇ = 0.
    """

    def __init__(self, system: FleetSystem, controller, chain=None):
        self.system = system
        self.controller = controller
        self.chain = chain  # fleet.loop.sensing.SensingChain, or None: exact measurements, torques at once
        self.measured: tuple[list, list] | None = None  # what the controller got at the last tick
        self.nv_total = system.nv_total
        self.euclidean = system.euclidean
        self.plant = system.plant
        self.held = np.zeros_like(self.plant.TAU)
        self._dy = np.zeros(3 * system.nv_total)
        lay = system.layout
        self._joint = system.joint_space
        self._points = np.zeros((lay.P, system.m))  # joint space: x_i = q_i (P = N, m = n)
        self._jobs = [] if self._joint else [
            a.robot.points_job(self.plant.qs[i], [(f, self._points[p]) for f, p in
                                                   zip(a.frame_ids, range(lay.point_index[i], lay.point_index[i + 1]),
                                                       strict=True)])
            for i, a in enumerate(system.spec.agents)]
        self._pairs = PairSearch(np.ascontiguousarray(lay.point_owner, dtype=np.int64), system.R,
                                 allowed=system.allowed)

    def advance(self, y, dy, h):
        return self.system.advance(y, dy, h)

    def tick(self, t: float, y: np.ndarray) -> None:
        """The measurement step: the plant's (q, q̇) through the sensing chain to the controller, its
        torques through the chain's torque delay held on the plant."""
        qs, vs, _ = self.system.split(y)
        if self.chain is not None:
            qs, vs = self.chain.measure(qs, vs)
        self.measured = ([np.array(q) for q in qs], [np.array(v) for v in vs])
        taus = self.controller(t, qs, vs)
        if self.chain is not None:
            taus = self.chain.actuate(taus)
        for i, tau in enumerate(taus):
            self.held[i, : len(tau)] = tau

    def _true_points(self) -> np.ndarray:
        """The avoidance points (P, m) at the plant's q (nominal kinematics, as the controller computes them)."""
        if self._joint:
            np.copyto(self._points, self.plant.Q)
        for job in self._jobs:
            job()
        return self._points

    def rates(self, t: float, y: np.ndarray, record: bool = False):
        s, plant = self.system, self.plant
        plant.set_state(y)
        pts = self._true_points()
        d2 = self._pairs.find(pts)[1]
        d2min = float(d2.min()) if d2.size else math.inf
        dmin = math.sqrt(d2min) if d2min < s.R * s.R else math.inf
        plant.apply(self.held)
        acc = plant.acceleration(t)
        nq, nv = s.nq_total, s.nv_total
        dy = self._dy
        dy[:nv] = y[nq : nq + nv]
        dy[nv : 2 * nv] = s.flatten(acc)
        if not record:
            return dy.copy(), dmin
        info = s.record(y, pts, self.held, plant.D, self.controller.applied_estimates(), acc)
        if self.measured is None:
            return dy.copy(), dmin, info
        # the record is read-only and lazy: the measurement goes in front of it
        return dy.copy(), dmin, ChainMap({"measured": self.measured}, info)  # type: ignore[arg-type]
