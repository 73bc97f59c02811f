"""The certified model constants of each agent's robot, computed once per process and kept on disk
(:mod:`fleet.io.bound_cache`): σ_min ≤ λ_min(M(q)) and γ_k ≥ (M(q)⁻¹)_kk for every q
(:mod:`fleet.mathematics.sigma_min`, :mod:`fleet.mathematics.model_bounds`)."""

from __future__ import annotations

import numpy as np

from ..mathematics.model_bounds import certified_inverse_diagonal, certified_sigma_min, sigma_min_covered
from .bound_cache import cached_bound, cached_sigma_min

_SIGMA_MIN_CACHE: dict = {}
SIGMA_MIN_BOXES = 20_000  # the search's budget per robot model (a UR5 needs 14 367: ~4.5 s)
INVERSE_DIAGONAL_BOXES = 20_000  # per joint at the first level of certified_inverse_diagonal (the last: 1.5x)


def fleet_sigma_min_certified(agents) -> float | None:
    """min_i of the certified σ_min,i (None if some agent's is not certified: models the search does not
    cover are looked at first, so a fleet with one of them pays for no search)."""
    if not all(sigma_min_covered(a.robot) for a in agents):
        return None
    vals = []
    for a in agents:
        v = agent_sigma_min_certified(a)
        if v is None:
            return None
        vals.append(v)
    return min(vals) if vals else None


def agent_inverse_diagonal_certified(agent, search: bool = True) -> list | None:
    """γ (nv,) ≥ sup_q (M(q)⁻¹)_kk of one agent's robot (None if not proved), cached per process and on disk;
    ``search=False``: its armature floor 1/a_k alone (:func:`certified_inverse_diagonal`, no search to cache)."""
    rb = agent.robot
    if not sigma_min_covered(rb):
        return None
    if not search:
        gamma = certified_inverse_diagonal(rb, INVERSE_DIAGONAL_BOXES, search=False)
        return None if gamma is None else [float(x) for x in gamma]
    key = ("inverse_diagonal", rb.name, str(rb.source.urdf), tuple(rb.locked_joints),
           tuple(np.asarray(rb.model.armature, dtype=float)))
    if key not in _SIGMA_MIN_CACHE:
        _SIGMA_MIN_CACHE[key] = cached_bound(rb.model, INVERSE_DIAGONAL_BOXES, "inverse_diagonal",
                                             lambda: certified_inverse_diagonal(rb, INVERSE_DIAGONAL_BOXES))
    return _SIGMA_MIN_CACHE[key]


def agent_sigma_min_certified(agent) -> float | None:
    """The certified σ_min of one agent's robot (None if not proved), cached per process and on disk."""
    rb = agent.robot
    if not sigma_min_covered(rb):
        return None
    key = (rb.name, str(rb.source.urdf), tuple(rb.locked_joints), tuple(np.asarray(rb.model.armature, dtype=float)))
    if key not in _SIGMA_MIN_CACHE:  # then on disk, per model and version of the search (bound_cache)
        _SIGMA_MIN_CACHE[key] = cached_sigma_min(
            rb.model, SIGMA_MIN_BOXES, lambda: certified_sigma_min(rb, max_evaluations=SIGMA_MIN_BOXES))
    return _SIGMA_MIN_CACHE[key]
