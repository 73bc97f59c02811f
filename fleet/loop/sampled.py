"""The plant side of a sampled-data loop: torques held between controller ticks.

Used by :func:`fleet.loop.simulation.simulate` when ``simulation.control_rate > 0``:
the plant state is integrated with the torques of the last tick (zero-order
hold) while :class:`~fleet.controller.controller.FleetController` integrates its own
observers. This is the same code path another simulator or a real arm uses.
"""

from __future__ import annotations

import math

import numpy as np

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

    def advance(self, y, dy, h):
        return self.system.advance(y, dy, h)

    def tick(self, t: float, y: np.ndarray) -> None:
        """Measure (q, q̇) (through the sensing chain), ask the controller for torques, hold them
        (those the drives apply: through the chain's torque delay)."""
        qs, vs, _ = self.system.split(y)
        if self.chain is not None:
            qs, vs = self.chain.measure(qs, vs)
        self.measured = ([np.array(q) for q in qs], [np.array(v) for v in vs])
        taus = self.controller(t, qs, vs)
        if self.chain is not None:
            taus = self.chain.actuate(taus)
        for i, tau in enumerate(taus):
            self.held[i, : len(tau)] = tau

    def rates(self, t: float, y: np.ndarray, record: bool = False):
        s, law, plant = self.system, self.system.law, self.plant
        s.load(y, delta=False)
        pts = law.points if s.joint_space else law.measure_points()
        d2 = law.pairs.find(pts)[1]
        d2min = float(d2.min()) if d2.size else math.inf
        dmin = math.sqrt(d2min) if d2min < s.R * s.R else math.inf
        np.copyto(plant.TAU, self.held)
        acc = plant.acceleration(t)
        nq, nv = s.nq_total, s.nv_total
        dy = self._dy
        dy[:nv] = y[nq : nq + nv]
        dy[nv : 2 * nv] = s.flatten(acc)
        if not record:
            return dy.copy(), dmin
        info = s.record(y, pts, self.held, plant.D, self.controller.applied_estimates(), acc)
        if self.measured is not None:
            info["measured"] = self.measured
        return dy.copy(), dmin, info
