"""What one evaluation of the body avoidance reports (shared by the coal and the compiled paths)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

Pair = tuple[int, str, int, str]  # (agent i, body name, agent j, body name)


@dataclass(frozen=True)
class BodyInfo:
    """What one evaluation of the body avoidance saw.

    Attributes:
        min_distance: smallest body distance [m] among the pairs the broad phase
            passed on; ``inf`` when none (then every enabled pair is at least its
            R_body apart).
        closest: that pair as (agent i, body name, agent j, body name), or ``None``.
        potential: :math:`\\sum \\kappa_{ab} V_{ab}` over the pairs (the body term of
            the Lyapunov function); ``inf`` if a pair is within its r_body.
        candidates: number of pairs passed to coal (the cost grows with it).
        active: number of pairs within their R_body (non-zero force).
    """

    min_distance: float
    closest: Pair | None
    potential: float
    candidates: int
    active: int


#: The info of an evaluation without any pair near enough to look at.
NO_PAIR = BodyInfo(float("inf"), None, 0.0, 0, 0)


class JointState(NamedTuple):
    """One kinematics pass over the fleet, shared by every barrier of an evaluation.

    Attributes:
        rotation: world rotations of the joints that carry bodies, (S + 1, 3, 3); the last row is
            the identity (the "joint" of bodies fixed to a base).
        origin: their world origins, (S + 1, 3).
        jacobian: every agent's world joint Jacobians side by side, (6, Σ nv_i): column k is the
            (v_O, ω) of velocity k's unit motion, v_O the velocity of the body point at the world origin.
    """

    rotation: np.ndarray
    origin: np.ndarray
    jacobian: np.ndarray
