"""Initial configurations inside the URDF joint limits.

A joint ``j`` with finite limits ``lower_j < upper_j`` must start with
``lower_j <= q0_j <= upper_j`` [rad or m]. Continuous joints (stored as
(cos θ, sin θ), nq = 2, nv = 1) have no limits, nor do joints whose URDF
limits are infinite, empty (``lower >= upper``, as ``double_pendulum``
declares) or wider than 1e6. The run counts the samples outside the limits
(``summary.json``: ``joint_limit_violations``); ``fleet check`` refuses a
start outside them, since no real arm can be there.
"""

from __future__ import annotations

import numpy as np

from ..robot.robot import Robot

TOL = 1e-9  # [rad or m] a start on the limit itself is inside


def limited_coordinates(robot: Robot) -> list[tuple[str, int, float, float]]:
    """(joint name, index in q, lower, upper) of every coordinate with finite, non-empty limits."""
    model = robot.model
    lo, hi = robot.lower_position_limit, robot.upper_position_limit
    out = []
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq != jm.nv:  # continuous: (cos θ, sin θ), no limits
            continue
        for k in range(jm.idx_q, jm.idx_q + jm.nq):
            if np.isfinite(lo[k]) and np.isfinite(hi[k]) and 0 < hi[k] - lo[k] <= 1e6:
                out.append((model.names[j], k, float(lo[k]), float(hi[k])))
    return out


def q0_outside_limits(robot: Robot, q0: np.ndarray) -> list[tuple[str, int, float, float, float]]:
    """(joint, index, value, lower, upper) of each coordinate of ``q0`` (nq,) outside its limits."""
    return [(name, k, float(q0[k]), lo, hi) for name, k, lo, hi in limited_coordinates(robot)
            if not lo - TOL <= q0[k] <= hi + TOL]


def check_q0_limits(sc, key: str, agent_name: str, robot: Robot, q0: np.ndarray, given: bool) -> None:
    """Refuse (ScenarioError on ``key``) a start ``q0`` (nq,) with a joint outside its URDF limits."""
    bad = q0_outside_limits(robot, q0)
    if not bad:
        return
    parts = [f"joint '{n}' (q0[{k}]) = {v:.6g} outside [{lo:.6g}, {hi:.6g}]" for n, k, v, lo, hi in bad]
    where = "" if given else " (q0 not given: the robot's neutral configuration)"
    raise sc.error(
        key,
        f"agent '{agent_name}' ({robot.name}) starts outside its URDF joint limits{where}: "
        f"{'; '.join(parts)} [rad or m]; give a q0 inside the limits",
    )
