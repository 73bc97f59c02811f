"""Checks after (or before) a run: body placements by an independent path, the closest pair over a trajectory.

:class:`GeometryPlacements` places a robot's bodies through Pinocchio's
``GeometryModel`` / ``updateGeometryPlacements`` on the robot's own model (base
placement applied last), independently of :class:`~fleet.bodies.kinematics.BodyKinematics`
which the controller path uses; :meth:`BodyAvoidance.distances` builds on it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .kinematics import BodyKinematics

if TYPE_CHECKING:
    from .avoidance import BodyAvoidance, Pair


class GeometryPlacements:
    """World placements of one robot's bodies through Pinocchio's GeometryModel (an independent path).

    Uses the robot's own model (base not built in) and applies the base placement last.
    """

    def __init__(self, kin: BodyKinematics):
        robot = kin.robot
        self._model = robot.model
        self._base = pin.SE3(np.array(robot.base.rotation), np.array(robot.base.position))
        self._gmodel = pin.GeometryModel()
        for b in kin.bodies.bodies:  # bodies on joint 0 carry the base placement: take it out again
            local = pin.SE3(b.local) if b.joint else self._base.inverse() * pin.SE3(b.local)
            self._gmodel.addGeometryObject(pin.GeometryObject(b.name, b.joint, local, b.shape))
        self._gdata, self._data = self._gmodel.createData(), self._model.createData()

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """World placements (B, 4, 4) at q (nq,)."""
        pin.updateGeometryPlacements(self._model, self._data, self._gmodel, self._gdata, q)
        return np.array([(self._base * M).homogeneous for M in self._gdata.oMg]).reshape(-1, 4, 4)


def min_body_distance(
    avoidance: BodyAvoidance, t: np.ndarray, qs: Sequence[np.ndarray]
) -> tuple[float, Pair | None, float]:
    """Smallest body distance over a recorded trajectory, by :meth:`BodyAvoidance.distances`.

    Args:
        avoidance: the fleet's body avoidance.
        t: sample times [s], shape (T,).
        qs: per agent its configurations, shape (T, nq_i) each (or one array
            (T, N, nq) when every agent has the same nq).

    Returns:
        (distance [m], pair (agent i, body, agent j, body), time [s]);
        ``(inf, None, nan)`` when there is no enabled pair.
    """
    t = np.asarray(t, dtype=float)
    per_agent = [np.asarray(qs)[:, i] for i in range(avoidance.N)] if isinstance(qs, np.ndarray) else list(qs)
    best: tuple[float, Pair | None, float] = (math.inf, None, math.nan)
    for k in range(len(t)):
        d, pair = avoidance.closest([q[k] for q in per_agent])
        if d < best[0]:
            best = (d, pair, float(t[k]))
    return best
