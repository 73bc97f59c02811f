"""``[formation.path]`` of a scenario into a :class:`~fleet.controller.target.TargetPath`, problems named by key."""

from __future__ import annotations

import numpy as np

from ..controller.target import TargetPath
from ..errors import FleetError
from .scenario import Scenario


def target_path(sc: Scenario, m: int, space: str) -> TargetPath | None:
    """The scenario's moving target (None without ``[formation.path]``).

    Args:
        sc: the scenario. m: the dimension of the formation coordinates (3 in task space, nv in joint space).
        space: ``"task"`` or ``"joint"`` (for the message).

    Raises:
        ScenarioError: ``formation.target`` given as well, a waypoint of the wrong length, times not strictly
            increasing or negative.
    """
    cfg = sc.cfg.formation.path
    if cfg is None:
        return None
    if sc.cfg.formation.target is not None:
        raise sc.error("formation.target", "give either formation.target or [formation.path], not both "
                                           "(the path's first waypoint is where the target starts)")
    rows = cfg.waypoints
    for k, row in enumerate(rows):
        if len(row) != m + 1:
            what = "[t, x, y, z]" if space == "task" else f"[t, q1..q{m}]"
            raise sc.error(f"formation.path.waypoints[{k}]",
                           f"a waypoint is {what} ({m + 1} numbers in {space} space), got {row!r}")
    arr = np.array(rows, dtype=float)
    try:
        return TargetPath(arr[:, 0], arr[:, 1:], cfg.interpolation)
    except FleetError as exc:
        raise sc.error("formation.path.waypoints", str(exc)) from None
