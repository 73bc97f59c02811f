"""The plant side of a sampled-data loop: torques held between controller ticks.

Used by :func:`fleet.simulation.simulate` when ``simulation.control_rate > 0``:
the plant state is integrated with the torques of the last tick (zero-order
hold) while :class:`~fleet.controller.FleetController` integrates its own
observers. This is the same code path another simulator or a real arm uses.
"""

from __future__ import annotations

import math

import numpy as np

from . import avoidance
from .system import FleetSystem


class SampledPlant:
    """Plant dynamics with held torques; exposes the integrator interface of FleetSystem."""

    def __init__(self, system: FleetSystem, controller):
        self.system = system
        self.controller = controller
        self.nv_total = system.nv_total
        self.taus = [np.zeros(a.nv) for a in system.agents]

    def advance(self, y, dy, h):
        return self.system.advance(y, dy, h)

    def tick(self, t: float, y: np.ndarray) -> None:
        """Measure (q, q̇), ask the controller for torques, hold them."""
        qs, vs, _ = self.system.split(y)
        self.taus = self.controller(t, [np.array(q) for q in qs], [np.array(v) for v in vs])

    def rates(self, t: float, y: np.ndarray, record: bool = False):
        s = self.system
        qs, vs, _ = s.split(y)
        acc = np.empty(s.nv_total)
        ds = []
        for i, a in enumerate(s.agents):
            d = a.disturbance(t)
            ds.append(d)
            acc[s.v_slices[i]] = a.robot._aba(qs[i], vs[i], self.taus[i] + d)
        dy = np.concatenate([y[s.nq_total : s.nq_total + s.nv_total], acc, np.zeros(s.nv_total)])
        points, _ = s.kinematics(qs)
        I, J = avoidance.close_pairs(points, s.R, owner=s.point_owner, allowed=s.allowed)
        dmin = math.inf
        if len(I):
            diff = points[I] - points[J]
            dmin = math.sqrt(float(np.einsum("ij,ij->i", diff, diff).min()))
        if not record:
            return dy, dmin
        info = {"points": points, "tau": [t_.copy() for t_ in self.taus], "d": ds, "d_hat": self.controller.d_hat}
        return dy, dmin, info
