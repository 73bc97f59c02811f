"""The run summary (``summary.json``).

The ``theory`` block (the paper's bounds, corrected, and the named conditions they
rest on) comes from :func:`fleet.io.guarantees.theory_report`; docs/guarantees.md
explains every key. ``guarantees_hold`` is True when every condition the
collision-avoidance guarantee needs holds.
"""

from __future__ import annotations

import math

import numpy as np

from ..bodies.checks import body_summary
from ..loop.system import FleetSystem
from .guarantees import avoidance_holds, theory_report
from .sensing_report import sensing_report

#: absolute tolerance [N, N m] when comparing a measured observer error with its bound: the
#: integrator's round-off (an error of 5e-12 against a bound of 0 with omega = 0 is "within")
BOUND_TOLERANCE = 1e-9


def within_bound(error: float, bound: float) -> bool:
    """``error <= bound + BOUND_TOLERANCE``: the measured observer error is covered by its bound."""
    return bool(error <= bound + BOUND_TOLERANCE)


def make_summary(sc, system, extra, arrays, agent_arrays, **run) -> dict:
    """The summary dict of a run (keys of SPEC section 4 and more)."""
    t = arrays["t"]
    e = arrays["e_norm"]
    T = len(t)
    half = t >= (t[-1] / 2 if T else 0.0)
    sampled_min = float(np.min(arrays["min_distance"])) if T and system.N > 1 else math.inf
    min_dist = min(sampled_min, run["min_close"])
    infos = extra["observers"]
    agents = []
    for i, a in enumerate(system.agents):
        agents.append(
            {
                "name": a.name,
                "robot": a.robot.name,
                "urdf": str(a.robot.source.urdf),
                "nq": a.nq,
                "nv": a.nv,
                "frame": a.frame if not system.joint_space else None,
                "points": list(a.extra_frames),
                "base": {"position": a.robot.base.position.tolist(), "rotation": a.robot.base.rotation.tolist()},
                "locked_joints": list(a.robot.locked_joints),
                "effort_limit": a.robot.effort_limit.tolist(),
                "joint_names": list(a.robot.joint_names),
                "observer": infos[i],
            }
        )
    wall = run["wall_time"]
    sim_time = run["sim_time"]
    x = arrays["x"]
    spread = float(np.max(np.linalg.norm(x[-1] - x[-1][0], axis=1))) if T else math.nan
    # a run that diverged or was interrupted gets the closed forms only: its summary is written at once,
    # not after a branch-and-bound of seconds (6.6 s for control.k = 1e6) for a limit it never reached
    theory = theory_report(sc, system, infos, arrays, agent_arrays, min_distance=min_dist, status=run["status"],
                           search=run["status"] == "completed", run_certificate=extra.get("run_certificate"))
    bodies = extra.get("bodies")  # body avoidance (fleet.bodies): checked at every sample by all-pairs distances
    body_entry, bodies_clear = None, True
    if bodies is not None:
        body_entry, body_arrays, bodies_clear = body_summary(bodies, t, agent_arrays["q"])
        arrays.update(body_arrays)  # min_body_distance (T,), closest_bodies (T, 2, 3): trajectory.npz
    cell_entries, cell_clear = _cell_reports(system, extra.get("cell"), t, agent_arrays["q"], arrays)
    if extra.get("cell") is not None:  # the floors d_V of the cell's classes, from the same bound on V_col
        from ..bodies.cell_checks import cell_floors

        theory.update(cell_floors(extra["cell"], theory["V_col_bound"]))
    summary = {
        "scenario": sc.name,
        "source": sc.source,
        "status": run["status"],
        "error": run["error"],
        # a diverged run cannot be certified collision-free, whatever its last finite samples say
        "collision_free": bool(min_dist > system.r) and bodies_clear and cell_clear and run["status"] != "diverged",
        "min_distance": min_dist,
        "min_body_distance": body_entry,  # None without [bodies]; see fleet.bodies.checks.body_summary
        **cell_entries,  # min_obstacle_distance, min_self_distance, min_joint_limit_margin (fleet.bodies.cell_checks)
        "avoidance_radius": system.r,
        "sensing_radius": system.R,
        "observer_error_final": e[-1].tolist() if T else [],
        "observer_error_late_max": np.max(e[half], axis=0).tolist() if T else [],
        "observer_error_bound": [a.error_bound for a in system.agents],
        "observer_error_bound_tolerance": BOUND_TOLERANCE,
        "observer_error_within_bound": [
            (None if a.error_bound is None else within_bound(float(np.max(e[half, i])), a.error_bound))
            for i, a in enumerate(system.agents)
        ]
        if T
        else [],
        "formation_error_initial": float(arrays["formation_error"][0]) if T else math.nan,
        "formation_error_final": float(arrays["formation_error"][-1]) if T else math.nan,
        "final_spread": spread,
        "V_col_initial": float(arrays["V_col"][0]) if T else math.nan,
        "V_col_final": float(arrays["V_col"][-1]) if T else math.nan,
        "integrator": run["integrator"],
        "dt": run["dt"],
        "steps": run["steps"],
        "evaluations": run["evaluations"],
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "real_time_factor": sim_time / wall if wall > 0 else math.inf,
        "samples": T,
        "control_rate": sc.cfg.simulation.control_rate,
        "formation_space": sc.cfg.formation.space,
        "avoid": sc.cfg.formation.avoid,
        "edges": [list(e_) for e_ in system.edges],
        "target": system.target.tolist(),
        "engine": sc.cfg.simulation.engine,
        "tracking": tracking_summary(system, arrays),
        "length_unit": sc.cfg.length_unit,
        "gains": {"b": system.gains.b, "k": system.gains.k, "boundary_layer": system.gains.boundary_layer},
        "torque_limits": system.gains.torque_limits,
        "saturated_evaluations": system.saturated.tolist(),
        "guarantees_hold": avoidance_holds(theory),
        "joint_limit_violations": _joint_limit_violations(system, agent_arrays),
        "theory": theory,
        "agents": agents,
    }
    if "sensing" in extra:  # sampled runs: the chain, its latency, what it does to the observers; the trips
        summary["sensing"] = sensing_report(sc, system, *extra["sensing"])
        summary["supervisor"] = extra["supervisor"]
    if system.gains.torque_limits and int(system.saturated.sum()) > 0:
        summary["warning"] = (
            "torques saturated at the URDF effort limits: the collision-avoidance and "
            "boundedness guarantees of the paper do not hold for this run"
        )
    return summary


def tracking_summary(system: FleetSystem, arrays: dict) -> dict | None:
    """The master's distance to its moving target ‖x_1(t) − x*(t)‖ over the recorded samples [m or rad]
    (mean, max, final), the path's interpolation and whether the feedforward was on; None for a fixed target."""
    path = system.path
    if path is None:
        return None
    x, target = np.asarray(arrays["x"]), np.asarray(arrays["target"])
    err = np.linalg.norm(x[:, 0] - target, axis=1) if len(x) else np.zeros(0)
    fin = err[np.isfinite(err)]
    return {
        "error_mean": float(fin.mean()) if fin.size else math.nan,
        "error_max": float(fin.max()) if fin.size else math.nan,
        "error_final": float(fin[-1]) if fin.size else math.nan,
        "interpolation": path.interpolation,
        "feedforward": system.feedforward,
        "path_end_time": path.end_time,
    }


def _cell_reports(system, cell, t, qs, arrays) -> tuple[dict, bool]:
    """The cell's entries (None where a class is off; the joint-limit margin always) and whether all stayed clear."""
    from ..bodies.cell_checks import joint_limit_summary, obstacle_summary, self_summary

    entries: dict = {"min_obstacle_distance": None, "min_self_distance": None, "obstacles": []}
    clear = True
    jl = cell.joint_limits if cell is not None else None
    if cell is not None and cell.obstacles is not None:
        entries["obstacles"] = [o.spec() for o in cell.obstacles.obstacles]  # drawn by the replay
        entries["min_obstacle_distance"], more, ok = obstacle_summary(cell.obstacles, t, qs)
        arrays.update(more)
        clear &= ok
    if cell is not None and cell.self_collision is not None:
        entries["min_self_distance"], more, ok = self_summary(cell.self_collision, t, qs)
        arrays.update(more)
        clear &= ok
    robots, names = [a.robot for a in system.agents], [a.name for a in system.agents]
    entry, more, ok = joint_limit_summary(robots, names, t, qs, jl.clearance if jl is not None else None,
                                          jl.margin if jl is not None else None)
    entries["min_joint_limit_margin"] = entry
    arrays.update(more)
    if jl is not None:  # without [joint_limits] the limits are reported (joint_limit_violations), not a class
        clear &= ok
    return entries, clear


def _joint_limit_violations(system: FleetSystem, agent_arrays: dict) -> list[int]:
    """Per agent: number of recorded samples with a bounded one-dof joint outside its URDF position limits
    (every robot: the bounded joints of nq ≠ nv robots count, their continuous joints have no limits)."""
    from ..bodies.joint_limits import bounded_joints

    out = []
    for i, a in enumerate(system.agents):
        q = np.asarray(agent_arrays["q"][i])
        lims = bounded_joints([a.robot])
        if len(q) == 0 or not lims:
            out.append(0)
            continue
        s = np.stack([b.side * (q[:, b.q_index] - b.limit) for b in lims], axis=1)
        out.append(int(np.any(s < -1e-9, axis=1).sum()))
    return out
