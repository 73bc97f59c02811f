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


def _per_agent(avoidance: BodyAvoidance, qs) -> list[np.ndarray]:
    return [np.asarray(qs)[:, i] for i in range(avoidance.N)] if isinstance(qs, np.ndarray) else list(qs)


def body_distance_series(avoidance: BodyAvoidance, qs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per recorded sample, the closest enabled body pair by :meth:`BodyAvoidance.distances`.

    Args:
        avoidance: the fleet's body avoidance.
        qs: per agent its configurations, shape (T, nq_i) each (or one array (T, N, nq)).

    Returns:
        (d (T,) [m] the smallest pair distance, margin (T,) [m] the smallest d_ab − r_ab,
        pair (T, 2) global body indices of the closest pair). Samples with non-finite q, and
        fleets without an enabled pair, give NaN / +inf and pair (-1, -1).
    """
    per_agent = _per_agent(avoidance, qs)
    T = len(per_agent[0]) if per_agent else 0
    d, margin, pair = np.full(T, np.inf), np.full(T, np.inf), np.full((T, 2), -1, dtype=np.intp)
    r = avoidance.pairs.r
    for k in range(T):
        qk = [q[k] for q in per_agent]
        if not all(np.all(np.isfinite(q)) for q in qk):
            d[k] = margin[k] = np.nan
            continue
        res = avoidance.distances(qk)
        if len(res.distance) == 0:
            continue
        m = int(np.argmin(res.distance))
        d[k], pair[k] = res.distance[m], (res.first[m], res.second[m])
        margin[k] = float(np.min(res.distance - r[res.first, res.second]))
    return d, margin, pair


def closest_witnesses(avoidance: BodyAvoidance, qs, pair: np.ndarray) -> np.ndarray:
    """Witness points (T, 2, 3) [m] of the closest pair of each sample (``pair`` (T, 2) of
    :func:`body_distance_series`); NaN where there is none. For the replay's highlight."""
    per_agent = _per_agent(avoidance, qs)
    out = np.full((len(pair), 2, 3), np.nan)
    for k, (a, b) in enumerate(np.asarray(pair).tolist()):
        if a >= 0:
            out[k] = avoidance.pair_witness([q[k] for q in per_agent], a, b)
    return out


def body_summary(avoidance: BodyAvoidance, t: np.ndarray, qs) -> tuple[dict, dict, bool]:
    """``summary.json``'s ``min_body_distance`` entry, the recorded arrays, and whether no enabled
    pair came within its r_body at any finite sample.

    The arrays: ``min_body_distance`` (T,) [m], the per-sample minimum, and ``closest_bodies``
    (T, 2, 3) [m], the witness points of that sample's closest pair (:func:`closest_witnesses`).

    The entry: ``value`` [m], ``agents`` and ``bodies`` of the closest pair (names), ``time`` [s],
    ``avoidance_radius`` and ``sensing_radius`` (r_body, R_body of that pair [m]), ``samples`` checked.
    """
    t = np.asarray(t, dtype=float)
    d, margin, pair = body_distance_series(avoidance, qs)
    finite = np.isfinite(d)
    entry: dict = {"value": math.inf, "agents": None, "bodies": None, "time": math.nan,
                   "avoidance_radius": None, "sensing_radius": None, "samples": int(finite.sum())}
    if finite.any():
        k = int(np.nanargmin(np.where(finite, d, np.inf)))
        a, b = (int(x) for x in pair[k])
        (ia, na), (ib, nb) = avoidance.pairs.name(a), avoidance.pairs.name(b)
        entry.update(value=float(d[k]), agents=[avoidance.names[ia], avoidance.names[ib]], bodies=[na, nb],
                     time=float(t[k]), avoidance_radius=float(avoidance.pairs.r[a, b]),
                     sensing_radius=float(avoidance.pairs.R[a, b]))
    clear = bool(np.all(margin[np.isfinite(margin)] > 0.0)) if len(margin) else True
    arrays = {"min_body_distance": d, "closest_bodies": closest_witnesses(avoidance, qs, pair)}
    return entry, arrays, clear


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
    per_agent = _per_agent(avoidance, qs)
    best: tuple[float, Pair | None, float] = (math.inf, None, math.nan)
    for k in range(len(t)):
        d, pair = avoidance.closest([q[k] for q in per_agent])
        if d < best[0]:
            best = (d, pair, float(t[k]))
    return best
