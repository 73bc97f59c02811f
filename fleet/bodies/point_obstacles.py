r"""The barrier (2) between the tracked points of agents without bodies and the cell's obstacles.

Point masses (and any robot without collision, visual or link geometry) have no body to
keep off an obstacle; their tracked frames (and extra avoidance frames) do it instead.
For a point p of agent i (world position of a frame, base placement included) and an
obstacle o, coal gives the signed distance d (the point as a sphere of radius 0) and the
witness on the obstacle :math:`p_o`; with :math:`n = (p - p_o)/\|p - p_o\|`
(the halfspace's normal for a halfspace),

.. math::  \frac{\partial (\kappa V)}{\partial q_i} = \kappa\, c(d^2)\, d\; n^T J_p(q_i),

:math:`J_p` the frame's world-aligned Jacobian (``Robot.frame_jacobian``). Agents with
bodies take part through their bodies (:mod:`fleet.bodies.obstacles`), not their points.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import coal
import numpy as np

from ..mathematics.avoidance import force_distance
from .obstacles import GJK_TOLERANCE, ObstacleInfo

_POINT = coal.Sphere(0.0)


class PointObstacleAvoidance:
    """Obstacle barriers on the avoidance points of the agents that have no bodies.

    Args:
        robots: one robot per agent; names: agent names.
        frames: per agent the frames whose world positions avoid the obstacles (empty: none).
        obstacles: the :class:`~fleet.bodies.obstacles.Obstacle` list.
    """

    def __init__(self, robots: Sequence, names: Sequence[str], frames: Sequence[Sequence[str]], obstacles):
        self.robots, self.names = tuple(robots), tuple(names)
        self.obstacles = tuple(obstacles)
        self.points = [(i, f) for i, fs in enumerate(frames) for f in fs]
        self._v = np.cumsum([0] + [rb.nv for rb in robots])
        self._req, self._res = coal.DistanceRequest(), coal.DistanceResult()
        self._req.enable_signed_distance = True
        self._req.gjk_tolerance = self._req.epa_tolerance = GJK_TOLERANCE

    def _pair(self, p: np.ndarray, o: int) -> tuple[float, np.ndarray]:
        ob, res = self.obstacles[o], self._res
        res.clear()
        d = float(coal.distance(_POINT, coal.Transform3s(np.eye(3), p), ob.shape, ob.transform, self._req, res))
        if ob.kind == "halfspace":
            return d, np.asarray(ob.H[:3, 2])
        diff = p - np.array(res.getNearestPoint2())
        norm = float(np.linalg.norm(diff))
        n = diff / norm if d > 0 and norm > 1e-12 else -np.array(res.normal)
        return d, n

    def forces(self, qs) -> tuple[np.ndarray, ObstacleInfo]:
        """κ Σ ∂V/∂q (Σ nv_i,) and an :class:`ObstacleInfo` (closest: (agent, ``point:<frame>``, obstacle))."""
        from .avoidance import _potential_and_coefficient

        tau = np.zeros(int(self._v[-1]))
        best, pair, pot, cand, act = math.inf, None, 0.0, 0, 0
        for i, f in self.points:
            rb, q = self.robots[i], qs[i]
            p = np.asarray(rb.frame_position(q, f), dtype=float)
            J = None
            for o, ob in enumerate(self.obstacles):
                cand += 1
                d, n = self._pair(p, o)
                if d < best:
                    best, pair = d, (i, f, o)
                if d >= ob.sensing_radius:
                    continue
                act += 1
                V, c = _potential_and_coefficient(np.array([d]), np.array([ob.sensing_radius]),
                                                  np.array([ob.avoidance_radius]))
                pot += ob.gain * float(V[0])
                J = np.asarray(rb.frame_jacobian(q, f)) if J is None else J
                dV = float(c[0]) * float(force_distance(np.array(d), ob.avoidance_radius))  # dV/dd, clamped inside r
                tau[self._v[i]:self._v[i + 1]] += ob.gain * dV * (n @ J)
        return tau, ObstacleInfo(best, pot, cand, act, pair, self._name)

    def _name(self, i: int, f: str, o: int) -> tuple[int, str, str]:
        return i, f"point:{f}", self.obstacles[o].name

    def distances(self, qs) -> np.ndarray:
        """Distances (P, O) [m] of every point to every obstacle (the check's path: frame positions and coal)."""
        out = np.empty((len(self.points), len(self.obstacles)))
        for k, (i, f) in enumerate(self.points):
            p = np.asarray(self.robots[i].frame_position(qs[i], f), dtype=float)
            for o in range(len(self.obstacles)):
                out[k, o] = self._pair(p, o)[0]
        return out
