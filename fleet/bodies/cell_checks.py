"""The cell's reports over a recorded run: each class checked at every sample by an independent path.

- :func:`obstacle_summary`: every moving body against every obstacle
  (:meth:`ObstacleAvoidance.distances`: Pinocchio's geometry placements and one coal
  call per pair, not the controller's kinematics or broad phase);
- :func:`self_summary`: every self-collision pair (:meth:`SelfAvoidance.distances`, the same path);
- :func:`joint_limit_summary`: every finite limit of every one-dof joint of every robot
  (nq ≠ nv robots included) from the recorded q and the robots' URDF limits.

Each returns the ``summary.json`` entry, arrays for ``trajectory.npz`` and whether the
class stayed clear (every sample's margin d − r > 0).
"""

from __future__ import annotations

import math

import numpy as np

from .joint_limits import bounded_joints


def _samples(qs) -> tuple[int, list]:
    per_agent = list(qs)
    return (len(per_agent[0]) if per_agent else 0), per_agent


def _series(fn, qs, r):
    """Per sample: min distance (T,), argmin (T,) and min margin d − r (T,) of ``fn(q_k)`` (K,)."""
    T, per_agent = _samples(qs)
    d, arg, margin = np.full(T, np.inf), np.full(T, -1, dtype=np.intp), np.full(T, np.inf)
    for k in range(T):
        qk = [q[k] for q in per_agent]
        if not all(np.all(np.isfinite(q)) for q in qk):
            d[k] = margin[k] = np.nan
            continue
        dk = np.asarray(fn(qk)).ravel()
        if dk.size == 0:
            continue
        m = int(np.argmin(dk))
        d[k], arg[k] = dk[m], m
        margin[k] = float(np.min(dk - r))
    return d, arg, margin


def _best(t, d):
    finite = np.isfinite(d)
    if not finite.any():
        return None
    return int(np.argmin(np.where(finite, d, np.inf)))


def obstacle_summary(oa, t, qs) -> tuple[dict, dict, bool]:
    """``min_obstacle_distance``: value [m], agent, body, obstacle, time [s], avoidance_radius, sensing_radius,
    samples; array ``min_obstacle_distance`` (T,)."""
    n_obs = len(oa.obstacles)
    rows = len(oa.moving) + (len(oa.points.points) if oa.points is not None else 0)
    r = np.tile(oa.r, rows)
    d, arg, margin = _series(oa.distances, qs, r)
    entry: dict = {"value": math.inf, "agent": None, "body": None, "obstacle": None, "time": math.nan,
                   "avoidance_radius": None, "sensing_radius": None, "samples": int(np.isfinite(d).sum())}
    k = _best(t, d)
    if k is not None:
        m, o = divmod(int(arg[k]), n_obs)
        agent, body, obs = oa.row_name(m, o)
        entry.update(value=float(d[k]), agent=oa.bodies.names[agent], body=body, obstacle=obs, time=float(t[k]),
                     avoidance_radius=float(oa.r[o]), sensing_radius=float(oa.R[o]))
    clear = bool(np.all(margin[np.isfinite(margin)] > 0.0))
    return entry, {"min_obstacle_distance": d}, clear


def self_summary(sa, t, qs) -> tuple[dict, dict, bool]:
    """``min_self_distance``: value [m], agent, bodies, time, avoidance_radius, sensing_radius, samples,
    pairs (checked), left_out (pairs in contact at t = 0); array ``min_self_distance`` (T,)."""
    d, arg, margin = _series(sa.distances, qs, sa.r)
    entry: dict = {"value": math.inf, "agent": None, "bodies": None, "time": math.nan,
                   "avoidance_radius": sa.r, "sensing_radius": sa.R, "samples": int(np.isfinite(d).sum()),
                   "pairs": int(len(sa.I)), "left_out": [[sa.bodies.names[i], a, b] for i, a, b in sa.left_out]}
    k = _best(t, d)
    if k is not None:
        i, a, b = sa.pair_name(sa.I[arg[k]], sa.J[arg[k]])
        entry.update(value=float(d[k]), agent=sa.bodies.names[i], bodies=[a, b], time=float(t[k]))
    clear = bool(np.all(margin[np.isfinite(margin)] > 0.0))
    return entry, {"min_self_distance": d}, clear


def joint_limit_summary(robots, names, t, qs, clearance: float | None, margin: float | None = None):
    """``min_joint_limit_margin``: the smallest distance of a bounded joint to a limit over the run.

    value [rad or m], agent, joint, limit (``"lower"`` | ``"upper"``), time [s], clearance (None without
    ``[joint_limits]``), margin, samples; array ``min_joint_limit_margin`` (T,). Clear: every sample's
    margin exceeds the clearance (with ``[joint_limits]``) or 0 (without: inside the limits).
    """
    lims = bounded_joints(robots)
    T, per_agent = _samples(qs)
    d = np.full(T, np.inf)
    arg = np.full(T, -1, dtype=np.intp)
    if lims and T:
        S = np.stack([b.side * (np.asarray(per_agent[b.agent])[:, b.q_index] - b.limit) for b in lims], axis=1)
        bad = ~np.all(np.isfinite(S), axis=1)
        arg = np.argmin(np.where(np.isfinite(S), S, np.inf), axis=1)
        d = S[np.arange(T), arg]
        d[bad] = np.nan
    entry: dict = {"value": math.inf, "agent": None, "joint": None, "limit": None, "time": math.nan,
                   "clearance": clearance, "margin": margin, "samples": int(np.isfinite(d).sum()),
                   "bounded_joints": len(lims) // 2}
    k = _best(t, d)
    if k is not None:
        b = lims[int(arg[k])]
        entry.update(value=float(d[k]), agent=names[b.agent], joint=b.joint,
                     limit="lower" if b.side > 0 else "upper", time=float(t[k]))
    floor = clearance if clearance is not None else 0.0
    clear = bool(np.all(d[np.isfinite(d)] > floor))
    return entry, {"min_joint_limit_margin": d}, clear


def cell_floors(cell, v_bound: float) -> dict:
    r"""The floors of the cell's classes for the ``theory`` block: ``obstacle_floor`` [m], ``self_floor`` [m],
    ``joint_limit_floor`` [rad or m] (None for a class that is off).

    Every term of V_col is ≥ 0 and V_col ≤ V̄ (``V_col_bound``), so one pair's κ V(d) ≤ V̄: its distance
    never drops below :math:`d_V = \sqrt{(R^2 + u r^2)/(1 + u)}`, :math:`u = \sqrt{\bar V/\kappa}`
    (:func:`fleet.mathematics.theory.distance_floor`), the same bound as for the points. For obstacles
    with their own R, r, κ the smallest over the obstacles; for joint limits R = clearance + margin and
    r = clearance.
    """
    from ..mathematics.theory import distance_floor

    out: dict = {"obstacle_floor": None, "self_floor": None, "joint_limit_floor": None}
    if cell is None or not math.isfinite(v_bound):
        return out
    if cell.obstacles is not None:
        oa = cell.obstacles
        out["obstacle_floor"] = min(distance_floor(v_bound, float(R), float(r), float(g))
                                    for R, r, g in zip(oa.R, oa.r, oa.gain, strict=True))
    if cell.self_collision is not None:
        sa = cell.self_collision
        out["self_floor"] = distance_floor(v_bound, sa.R, sa.r, sa.gain)
    if cell.joint_limits is not None:
        jl = cell.joint_limits
        out["joint_limit_floor"] = distance_floor(v_bound, jl.R, jl.r, jl.gain)
    return out
