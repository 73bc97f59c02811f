"""``fleet bench`` case ``ur5_circle_tracking``: the master of ``demos/ur5_fleet.toml`` tracks a moving target.

The demo's three UR5s (task space, advanced observers against the 2 N·m sines, body avoidance on)
gather for :data:`GATHER` seconds at the demo's target; then the master's target runs once around
a horizontal circle of radius :data:`RADIUS` at :data:`SPEED` (a ``[formation.path]`` of cubic
waypoints every :data:`WAYPOINT_DT` s, clamped to rest at both ends: within 0.4 µm of the circle
after the first tenth of the turn, 0.07 mm in the first and last ones where it starts and stops),
starting from the demo's target. Measured: the mean (and max) of ‖x_1(t) − x*(t)‖ over the
circle's recorded samples, with the feedforward of :mod:`fleet.controller.target` and without it
(law (14) as it is). The target: mean ≤ :data:`TRACKING_TARGET` with the feedforward.
``--quick`` (a smoke test) gathers for :data:`QUICK_GATHER` s and runs a twentieth of the circle.
"""

from __future__ import annotations

import math

import numpy as np

from ..io.scenario import read_toml, validate
from ..loop.simulation import simulate

RADIUS = 0.1  # [m]
SPEED = 0.05  # [m/s]
GATHER = 4.0  # [s] at the demo's target before the circle starts
QUICK_GATHER, QUICK_TURNS = 0.5, 0.05  # --quick
WAYPOINT_DT = 0.2  # [s] between the circle's waypoints
TRACKING_TARGET = 0.01  # [m] mean tracking error with the feedforward

#: ``fleet bench --case`` names of this module.
TRACKING_CASES = ("ur5_circle_tracking",)


def circle_waypoints(start: np.ndarray, turns: float, gather: float = GATHER) -> list[list[float]]:
    """[t, x, y, z] rows: ``turns`` times around a horizontal circle through ``start`` [m] (its centre at
    start − (RADIUS, 0, 0)), at SPEED, from t = ``gather`` [s]."""
    period = 2.0 * math.pi * RADIUS / SPEED
    end = turns * period
    n = max(2, int(math.ceil(end / WAYPOINT_DT)) + 1)
    centre = np.asarray(start, dtype=float) - [RADIUS, 0.0, 0.0]
    rows = []
    for s in np.linspace(0.0, end, n):
        th = SPEED * s / RADIUS
        p = centre + RADIUS * np.array([math.cos(th), math.sin(th), 0.0])
        rows.append([gather + float(s), *map(float, p)])
    return rows


def tracking_run(repository, feedforward: bool, quick: bool) -> dict:
    """One run of the case; its tracking numbers [m] and the wall time [s]."""
    path = repository() / "demos" / "ur5_fleet.toml"
    raw = read_toml(path)
    form = raw["formation"]
    gather, turns = (QUICK_GATHER, QUICK_TURNS) if quick else (GATHER, 1.0)
    waypoints = circle_waypoints(np.array(form.pop("target")), turns, gather)
    form["path"] = {"waypoints": waypoints, "interpolation": "cubic", "feedforward": feedforward}
    raw["simulation"]["duration"] = waypoints[-1][0]
    res = simulate(validate(raw, f"{path} (bench: circle tracking)"))
    t, x, target = res.arrays["t"], res.arrays["x"], res.arrays["target"]
    on = t >= gather - 1e-9
    err = np.linalg.norm(x[on, 0] - target[on], axis=1)
    return {"feedforward": feedforward, "status": res.status, "mean_error_m": float(err.mean()),
            "max_error_m": float(err.max()), "final_error_m": float(err[-1]), "samples": int(err.size),
            "sim_time_s": res.summary["sim_time_s"], "wall_time_s": res.summary["wall_time_s"],
            "collision_free": res.summary["collision_free"]}


def run_tracking_cases(names, repository, quick: bool, targets: list) -> dict:
    """Run the named :data:`TRACKING_CASES`, print them, append the target to ``targets``; the JSON entries."""
    out: dict = {}
    if "ur5_circle_tracking" not in names:
        return out
    print(f"moving target: ur5_fleet's master on a circle of radius {RADIUS:g} m at {SPEED:g} m/s "
          f"(after {QUICK_GATHER if quick else GATHER:g} s at the demo's target{'; --quick: a smoke test' * quick})")
    rows = [tracking_run(repository, ff, quick) for ff in (True, False)]
    for r in rows:
        print(f"  feedforward {'on ' if r['feedforward'] else 'off'}: mean {1e3 * r['mean_error_m']:.2f} mm, "
              f"max {1e3 * r['max_error_m']:.2f} mm over {r['samples']} samples, collision_free "
              f"{r['collision_free']}, {r['wall_time_s']:.1f} s wall", flush=True)
    out["ur5_circle_tracking"] = rows
    if quick:  # a twentieth of the circle right after a short gathering: not the target's measurement
        return out
    targets.append({"target": f"ur5_fleet master tracks a circle (r = {RADIUS:g} m, {SPEED:g} m/s) within "
                              f"{TRACKING_TARGET:g} m mean error (feedforward on; off: "
                              f"{rows[1]['mean_error_m']:.3g} m)",
                    "value": rows[0]["mean_error_m"], "met": rows[0]["mean_error_m"] <= TRACKING_TARGET})
    return out
