"""The plant side of a sampled-data loop: torques held between controller ticks.

Used by :func:`fleet.simulation.simulate` when ``simulation.control_rate > 0``:
the plant state is integrated with the torques of the last tick (zero-order
hold) while :class:`~fleet.controller.FleetController` integrates its own
observers. This is the same code path another simulator or a real arm uses.
"""

from __future__ import annotations

import numpy as np

from .system import FleetSystem


class SampledPlant:
    """Plant dynamics with held torques; exposes the integrator interface of FleetSystem.

    The plant is evaluated by the system's stacked evaluator
    (:meth:`fleet.stacked.StackedLoop.held_rates`): one ABA per agent (batched
    for agents sharing a model), the avoidance points without Jacobians, the
    disturbances of all agents in one call.
    """

    def __init__(self, system: FleetSystem, controller):
        self.system = system
        self.controller = controller
        self.nv_total = system.nv_total
        self.euclidean = system.euclidean
        self.taus = [np.zeros(a.nv) for a in system.agents]
        self._stacked = system.stacked
        self._stacked.hold(self.taus)

    def advance(self, y, dy, h):
        return self.system.advance(y, dy, h)

    def tick(self, t: float, y: np.ndarray) -> None:
        """Measure (q, q̇), ask the controller for torques, hold them."""
        qs, vs, _ = self.system.split(y)
        self.taus = self.controller(t, [np.array(q) for q in qs], [np.array(v) for v in vs])
        self._stacked.hold(self.taus)

    def rates(self, t: float, y: np.ndarray, record: bool = False):
        dy, dmin, points, D = self._stacked.held_rates(t, y)
        if not record:
            return dy, dmin
        info = {
            "points": np.array(points, dtype=float),
            "tau": [t_.copy() for t_ in self.taus],
            "d": self._stacked._agent_rows(D)[0],
            "d_hat": self.controller.d_hat,
        }
        return dy, dmin, info
