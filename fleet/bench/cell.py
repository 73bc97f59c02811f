r"""Benchmark of the cell's barriers: a demo with its table, self-collision and joint limits against
the same demo with only its ``[bodies]`` table (issue 19's budget: at most 1.3 times).

Case ``cell`` of ``fleet bench``: ``demos/mixed_fleet.toml`` (UR5, Panda, Kinova; the table,
95 self pairs, 16 bounded joints) with everything on, and with the cell tables off
(:data:`fleet.bench.reference.CELL_OFF`: only ``[bodies]``). One closed-loop evaluation
(``FleetSystem.rates``) is timed in a tight loop (CPU time, best of several repeats) at the
initial state and at the recorded state of the run's closest body–table approach, and the
wall time per evaluation of a run (1 s simulated; ``--quick``: 0.05 s); each run twice, the
faster kept. Both configurations are measured in the same process, one right after the
other. The budget is judged on the CPU time at the closest approach (``ratio_eval_close``):
the runs' wall time swings by ±30 % on the shared machine.

Run: ``python -m fleet.bench.cell [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from ..io.scenario import load_scenario
from .bodies import add_ratios
from .reference import CELL_OFF
from .simulation import repository, tight_loop

#: The issue's budget: the demo with its cell on at most this many times its cost with only ``[bodies]``.
CELL_RATIO_TARGET = 1.3


def bench_demo_cell(quick: bool = False, demo: str = "mixed_fleet") -> dict:
    """``demos/<demo>.toml`` with the cell on and with only ``[bodies]``: µs per evaluation and the ratios."""
    from ..io.build import build_system
    from ..loop.simulation import simulate

    path = repository() / "demos" / f"{demo}.toml"
    duration = 0.05 if quick else 1.0
    n = 200 if quick else 1000
    common = [f"simulation.duration={duration!r}"]
    scs = {"on": load_scenario(path, common), "bodies_only": load_scenario(path, [*common, *CELL_OFF])}
    run_on = simulate(scs["on"])
    k = int(np.nanargmin(run_on.arrays["min_obstacle_distance"]))
    row: dict = {"case": "cell", "demo": path.name, "sim_time_s": duration,
                 "min_obstacle_distance": run_on.summary["min_obstacle_distance"]["value"],
                 "min_self_distance": run_on.summary["min_self_distance"]["value"],
                 "min_joint_limit_margin": run_on.summary["min_joint_limit_margin"]["value"]}
    for key, sc in scs.items():
        system, _ = build_system(sc)
        y0 = system.initial_state()
        qs = [run_on.agent_arrays["q"][i][k] for i in range(system.N)]
        vs = [run_on.agent_arrays["v"][i][k] for i in range(system.N)]
        y_late = np.concatenate([*qs, *vs, np.zeros(system.nv_total)])
        rates = system.prepare()
        _, cpu0 = tight_loop(lambda rates=rates, y=y0: rates(0.0, y), n)
        _, cpu1 = tight_loop(lambda rates=rates, y=y_late: rates(0.0, y), n)
        runs = [simulate(sc), simulate(sc)]
        s = min(runs, key=lambda r: r.summary["wall_time_s"]).summary
        row[key] = {"eval_initial_us": 1e6 * cpu0, "eval_close_us": 1e6 * cpu1,
                    "run_us_per_evaluation": 1e6 * s["wall_time_s"] / max(s["evaluations"], 1)}
    add_ratios(row, "bodies_only")
    # the budget is judged on the CPU time of one evaluation (best of 9 tight loops) at the closest approach:
    # a run's wall time per evaluation swings by ±30 % on the shared machine (0.76 to 1.29 measured in a row)
    row["met"] = row["ratio_eval_close"] <= CELL_RATIO_TARGET
    return row


def format_cell_row(r: dict) -> str:
    on, off = r["on"], r["bodies_only"]
    return (f"{r['case']} ({r['demo']}): per evaluation, cell on / [bodies] only: at y0 {on['eval_initial_us']:.1f} / "
            f"{off['eval_initial_us']:.1f} us (x{r['ratio_eval_initial']:.2f}), at closest table approach "
            f"{on['eval_close_us']:.1f} / {off['eval_close_us']:.1f} us (x{r['ratio_eval_close']:.2f}), in a "
            f"{r['sim_time_s']:g} s run {on['run_us_per_evaluation']:.1f} / {off['run_us_per_evaluation']:.1f} us "
            f"(x{r['ratio_run_us_per_evaluation']:.2f}, wall: noisy); budget x{CELL_RATIO_TARGET:g} at the closest "
            f"approach: {'met' if r['met'] else 'NOT MET'}")


def run_cell_case(quick: bool, targets: list) -> dict:
    """Run case ``cell`` for ``fleet bench``, print it, append the budget to ``targets``; the JSON entry."""
    row = bench_demo_cell(quick)
    print(format_cell_row(row), flush=True)
    targets.append({"target": f"mixed_fleet with its cell <= {CELL_RATIO_TARGET:g}x its cost with only [bodies]",
                    "value": row["ratio_eval_close"], "met": row["met"]})
    return {"cell": row}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fleet.bench.cell", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", help="also write the row to this file")
    args = p.parse_args(argv)
    row = bench_demo_cell(args.quick)
    print(format_cell_row(row))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"cell": row}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
