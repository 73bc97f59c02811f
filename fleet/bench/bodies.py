r"""Benchmark of body avoidance: the cost of one ``BodyAvoidance.generalized_forces`` call.

Cases (body radii R_body = 0.1 m, r_body = 0.02 m, capsules and convex hulls):

- ``ur5_fleet_initial``: the 3 UR5s of ``demos/ur5_fleet.toml`` at their q0 (no body
  pair within R_body: the broad phase alone);
- ``ur5_fleet_close``: the same arms with every tool at its formation goal
  (target + offset, found by damped least squares from q0), tools 0.17 m apart:
  wrists and tools within R_body of each other;
- ``ur5_circle_16``: 16 UR5s of :func:`fleet.bench.simulation.ur5_circle` at their q0 (bases
  0.44 m apart on a circle; the k-d tree broad phase).

Each is timed in a tight loop (best of several repeats, wall and CPU time) against
the sum over agents of one ``pin.aba`` at the same configurations, for the path the
stand-ins take (compiled for capsules, coal for convex hulls) and, for capsules, the
coal oracle too (``coal_us``).

:func:`bench_demo_bodies` is the issue's budget, case ``ur5_fleet_bodies`` of ``fleet bench``:
``demos/ur5_fleet.toml`` with its ``[bodies]`` table on and off, one evaluation of the
closed loop (``FleetSystem.rates``) timed in a tight loop at the initial state and at the
state of closest body approach of a run, and the CPU time per evaluation of a whole run
(the demo's duration, CPU time; ``--quick``: 0.05 s); ``ratio`` = on / off (issue 21's budget: 1.2,
per evaluation and per whole run).

Run: ``python -m fleet.bench.bodies [--quick]``; ``fleet bench`` runs both (rows under
``"bodies"`` and ``"ur5_fleet_bodies"`` of its JSON).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from ..bodies import BodyAvoidance
from ..io.build import base_placement as _base_placement
from ..io.scenario import load_scenario
from ..robot.robot import Robot
from .reference import CELL_OFF
from .simulation import repository, tight_loop, ur5_circle

R_BODY, R_MIN = 0.1, 0.02  # [m]


def _robots(sc) -> tuple[list[Robot], list[np.ndarray], list[str]]:
    robots, qs = [], []
    for i, a in enumerate(sc.cfg.agents):
        robots.append(Robot.load(a.robot, base=_base_placement(sc, f"agents[{i}].base", a.base)))
        qs.append(np.array(a.q0, dtype=float))
    return robots, qs, [a.name for a in sc.cfg.agents]


def goal_configuration(robot: Robot, q0: np.ndarray, frame: str, goal: np.ndarray, iters: int = 200) -> np.ndarray:
    """q with ``frame`` at ``goal`` (3,) [m] by damped least squares from q0 (position only)."""
    q = q0.copy()
    for _ in range(iters):
        e = goal - robot.frame_position(q, frame)
        if np.linalg.norm(e) < 1e-6:
            break
        J = robot.frame_jacobian(q, frame)
        q = robot.integrate(q, J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(3), e))
    return q


def _cases():
    demo = load_scenario(repository() / "demos" / "ur5_fleet.toml")
    robots, q0, names = _robots(demo)
    target = np.array(demo.cfg.formation.target)
    close = [goal_configuration(rb, q, a.frame, target + np.array(a.offset) - np.array(demo.cfg.agents[0].offset))
             for rb, q, a in zip(robots, q0, demo.cfg.agents, strict=True)]
    yield "ur5_fleet_initial", robots, q0, names
    yield "ur5_fleet_close", robots, close, names
    from ..io.scenario import validate

    raw = ur5_circle(16, duration=1.0, dt=0.001, record_dt=0.01, integrator="rk4")
    sc16 = validate(raw, "<bench_bodies: ur5_circle_16>")
    yield ("ur5_circle_16", *_robots(sc16))


def bench_bodies(quick: bool = False, shapes=("capsule", "convex")) -> list[dict]:
    """One row per case and shape: µs per ``generalized_forces`` call and per Σ aba.

    Returns:
        rows with ``case``, ``shape``, ``agents``, ``bodies``, ``candidates``,
        ``active``, ``min_distance``, ``forces_us`` / ``forces_cpu_us``,
        ``aba_us`` / ``aba_cpu_us`` (the sum of one aba per agent) and ``ratio``
        (forces / aba, CPU times).
    """
    n = 50 if quick else 500
    rows = []
    for case, robots, qs, names in _cases():
        zero = [np.zeros(rb.nv) for rb in robots]

        def aba(robots=robots, qs=qs, zero=zero):
            for rb, q, v in zip(robots, qs, zero, strict=True):
                rb.forward_dynamics(q, v, v)

        aba_wall, aba_cpu = tight_loop(aba, n)
        for shape in shapes:
            ba = BodyAvoidance(robots, names, sensing_radius=R_BODY, avoidance_radius=R_MIN, shape=shape)
            _, info = ba.generalized_forces(qs)
            wall, cpu = tight_loop(lambda ba=ba, qs=qs: ba.generalized_forces(qs), n)
            coal_wall = math.nan
            if ba.compiled is not None:
                coal_wall, _ = tight_loop(lambda ba=ba, qs=qs: ba.generalized_forces_coal(qs), max(n // 10, 5))
            rows.append({
                "case": case, "shape": shape, "path": "compiled" if ba.compiled is not None else "coal",
                "agents": len(robots), "bodies": len(ba.radii),
                "candidates": info.candidates, "active": info.active, "min_distance": info.min_distance,
                "forces_us": 1e6 * wall, "forces_cpu_us": 1e6 * cpu, "coal_us": 1e6 * coal_wall,
                "aba_us": 1e6 * aba_wall, "aba_cpu_us": 1e6 * aba_cpu, "ratio": cpu / aba_cpu,
            })
    return rows


def format_row(r: dict) -> str:
    coal_us = f"  (coal {r['coal_us']:.0f} us)" if math.isfinite(r.get("coal_us", math.nan)) else ""
    return (f"{r['case']:<18} {r['shape']:<8} N={r['agents']:<3} bodies={r['bodies']:<4} "
            f"cand={r['candidates']:<4} active={r['active']:<3} dmin={r['min_distance']:<8.4g} "
            f"forces {r['forces_cpu_us']:8.1f} us{coal_us}  sum aba {r['aba_cpu_us']:6.1f} us  "
            f"ratio {r['ratio']:5.1f}")


#: Issue 21's budget: the demo with body avoidance at most this many times its cost without, per evaluation
#: (at the state of closest body approach) and per whole run.
BODIES_RATIO_TARGET = 1.2


def bench_demo_bodies(quick: bool = False, demo: str = "ur5_fleet") -> dict:
    """``demos/<demo>.toml`` with body avoidance on and off: µs per closed-loop evaluation and the ratio.

    Returns:
        a row with, for ``on`` and ``off``: ``eval_initial_us`` (tight loop at y0),
        ``eval_close_us`` (at the recorded state of closest body approach of the run with
        bodies on), ``run_us_per_evaluation`` (a run's wall time / its evaluations), and
        ``ratio_*`` (on / off) of each; ``min_body_distance`` of the run, ``active`` body
        pairs at the close state.
    """
    from ..io.build import build_system
    from ..loop.simulation import simulate

    path = repository() / "demos" / f"{demo}.toml"
    duration = 0.05 if quick else 1.0  # the bodies come closest at t ≈ 0.6 s
    n = 200 if quick else 2000
    common = [f"simulation.duration={duration!r}", *CELL_OFF]  # the bodies alone: the cell tables off
    scs = {"on": load_scenario(path, common), "off": load_scenario(path, [*common, "bodies.enabled=false"])}
    whole = [] if not quick else common  # the whole run: the demo's own duration
    runs = {"on": load_scenario(path, whole), "off": load_scenario(path, [*whole, "bodies.enabled=false"])}
    if scs["on"].cfg.bodies is None:
        raise ValueError(f"{path} has no [bodies] table")
    run_on = simulate(scs["on"])
    entry = run_on.summary["min_body_distance"]
    k = int(np.nanargmin(run_on.arrays["min_body_distance"]))
    row: dict = {"case": f"{demo}_bodies", "demo": str(path.name), "sim_time_s": duration,
                 "min_body_distance": entry["value"], "closest": [entry["agents"], entry["bodies"]],
                 "closest_time_s": entry["time"]}
    whole_runs: dict = {}
    for _ in range(3):  # on and off alternately, the fastest of each: both see the machine's load alike
        for key in ("on", "off"):
            run = simulate(runs[key])
            if key not in whole_runs or run.cpu_time_s < whole_runs[key].cpu_time_s:
                whole_runs[key] = run
    for key, sc in scs.items():
        system, _ = build_system(sc)
        y0 = system.initial_state()
        qs = [run_on.agent_arrays["q"][i][k] for i in range(system.N)]
        vs = [run_on.agent_arrays["v"][i][k] for i in range(system.N)]
        y_close = np.concatenate([*qs, *vs, np.zeros(system.nv_total)])
        rates = system.prepare()
        _, cpu0 = tight_loop(lambda rates=rates, y=y0: rates(0.0, y), n)
        _, cpu1 = tight_loop(lambda rates=rates, y=y_close: rates(0.0, y), n)
        if key == "on":
            row["active_close"] = system.law.body_info.active if system.law.body_info else 0
        run = whole_runs[key]
        row[key] = {"eval_initial_us": 1e6 * cpu0, "eval_close_us": 1e6 * cpu1,
                    "run_us_per_evaluation": 1e6 * run.cpu_time_s / max(run.summary["evaluations"], 1),
                    "run_sim_time_s": run.summary["sim_time_s"], "run_cpu_time_s": run.cpu_time_s}
    add_ratios(row, "off")
    row["met"] = max(row["ratio_eval_close"], row["ratio_run_us_per_evaluation"]) <= BODIES_RATIO_TARGET
    return row


def add_ratios(row: dict, base: str) -> None:
    """``row["ratio_<m>"]`` = on / ``base`` for each measure m of a demo row (one evaluation at y0 and at the
    closest approach, the run's time per evaluation)."""
    for m in ("eval_initial_us", "eval_close_us", "run_us_per_evaluation"):
        row[f"ratio_{m.removesuffix('_us')}"] = row["on"][m] / row[base][m]


def format_demo_row(r: dict) -> str:
    on, off = r["on"], r["off"]
    return (f"{r['case']}: per evaluation, bodies on / off: at y0 {on['eval_initial_us']:.1f} / "
            f"{off['eval_initial_us']:.1f} us (x{r['ratio_eval_initial']:.2f}), at closest approach "
            f"({r['active_close']} active pairs) {on['eval_close_us']:.1f} / {off['eval_close_us']:.1f} us "
            f"(x{r['ratio_eval_close']:.2f}), in the {on['run_sim_time_s']:g} s run "
            f"{on['run_us_per_evaluation']:.1f} / "
            f"{off['run_us_per_evaluation']:.1f} us (x{r['ratio_run_us_per_evaluation']:.2f}; budget "
            f"x{BODIES_RATIO_TARGET:g}: {'met' if r['met'] else 'NOT MET'}); min body distance "
            f"{r['min_body_distance']:.4g} m")


#: ``fleet bench --case`` names of this module: the generalized_forces cases, the demo on / off.
BODY_CASES = ("bodies", "ur5_fleet_bodies")


def run_body_cases(names, quick: bool, targets: list) -> dict:
    """Run the named :data:`BODY_CASES` for ``fleet bench``, print them, append the budget to ``targets``.

    Returns:
        the JSON entries: ``"bodies"`` (rows of :func:`bench_bodies`), ``"ur5_fleet_bodies"``
        (the row of :func:`bench_demo_bodies`), for the cases run.
    """
    out: dict = {}
    if "bodies" in names:
        print("body avoidance: one generalized_forces call (R_body = 0.1 m, r_body = 0.02 m)")
        out["bodies"] = bench_bodies(quick)
        for r in out["bodies"]:
            print(format_row(r), flush=True)
    if "ur5_fleet_bodies" in names:
        row = out["ur5_fleet_bodies"] = bench_demo_bodies(quick)
        print(format_demo_row(row), flush=True)
        for what, key in (("per evaluation (closest approach)", "ratio_eval_close"),
                          ("per whole run (CPU)", "ratio_run_us_per_evaluation")):
            targets.append({"target": f"ur5_fleet with body avoidance <= {BODIES_RATIO_TARGET:g}x its cost "
                                      f"without, {what}", "value": row[key], "met": row[key] <= BODIES_RATIO_TARGET})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fleet.bench.bodies", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", help="also write the rows to this file")
    args = p.parse_args(argv)
    rows = bench_bodies(args.quick)
    for r in rows:
        print(format_row(r))
    demo = bench_demo_bodies(args.quick)
    print(format_demo_row(demo))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"bodies": rows, "ur5_fleet_bodies": demo}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
