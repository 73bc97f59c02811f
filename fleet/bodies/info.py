"""What one evaluation of the body avoidance reports (shared by the coal and the compiled paths)."""

from __future__ import annotations

from dataclasses import dataclass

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
