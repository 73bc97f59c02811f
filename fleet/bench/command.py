"""``fleet bench``: the simulation cases (:mod:`~fleet.bench.simulation`), the controller ticks
(:mod:`~fleet.bench.ticks`), body avoidance (:mod:`~fleet.bench.bodies`), the cell
(:mod:`~fleet.bench.cell`), a moving target (:mod:`~fleet.bench.tracking`) and the reach certificate's tick
(:mod:`~fleet.bench.reach`), printed and written as JSON."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import FleetError
from .bodies import BODY_CASES, run_body_cases
from .cell import run_cell_case
from .reach import REACH_CASES, run_reach_cases
from .simulation import HEADER, check_targets, format_row, load_cases, machine, repository, run_case, select
from .ticks import TICK_CASES, TICK_HEADER, check_tick_targets, format_tick_row, run_tick_case
from .tracking import TRACKING_CASES, run_tracking_cases

#: What ``fleet bench --quick`` runs without ``--case``: one case of each kind, a smoke test that
#: every part of the benchmark works (well under 30 s), not a measurement.
QUICK_CASES = ("paper_advanced/rk4", "ur5_4/sie", "pm_4/sie", "tick_ur5_fleet", "bodies", "reach_ur5_fleet")
REPORT = "runs/bench.json"  # the full benchmark's report
QUICK_REPORT = "runs/bench_quick.json"  # the smoke test's own, never the full one's


def bench_command(args) -> int:
    """``fleet bench [--quick] [--case NAME ...] [--json FILE]``: run, print a table, write JSON."""
    names = list(args.case) or (list(QUICK_CASES) if args.quick else [])
    ticks = [n for n in names if n in TICK_CASES] if names else list(TICK_CASES)
    body_cases = [n for n in names if n in BODY_CASES] if names else list(BODY_CASES)
    tracking = [n for n in names if n in TRACKING_CASES] if names else list(TRACKING_CASES)
    reach = [n for n in names if n in REACH_CASES] if names else list(REACH_CASES)
    cell = "cell" in names or not names
    sim_names = [n for n in names if n not in TICK_CASES and n not in BODY_CASES and n != "cell"
                 and n not in TRACKING_CASES and n not in REACH_CASES]
    runs = select(load_cases(), sim_names) if sim_names or not names else []
    out = Path(args.json if args.json is not None else QUICK_REPORT if args.quick else REPORT)
    if out.is_dir():
        raise FleetError(f"--json '{out}' is a directory; give a file name")
    print(HEADER)
    rows = []
    for case, integrator in runs:
        row = run_case(case, integrator, args.quick)
        rows.append(row)
        print(format_row(row), flush=True)
    targets = check_targets(rows, args.quick)
    tick_rows = []
    if ticks:
        print("controller ticks (FleetController, each tick timed; floor: aba + computeRNEADerivatives + frame "
              "Jacobian per agent; ratio = median / floor)")
        print(TICK_HEADER)
    for name in ticks:
        tick_rows.append(run_tick_case(name, repository, args.quick))
        print(format_tick_row(tick_rows[-1]), flush=True)
    if not args.quick:
        targets += check_tick_targets(tick_rows)
    body_rows = run_body_cases(body_cases, args.quick, targets)  # body avoidance (fleet.bench.bodies)
    if cell:  # the cell's barriers against [bodies] only (fleet.bench.cell)
        body_rows.update(run_cell_case(args.quick, targets))
    body_rows.update(run_tracking_cases(tracking, repository, args.quick, targets))  # fleet.bench.tracking
    body_rows.update(run_reach_cases(reach, repository, args.quick, targets))  # fleet.bench.reach
    for t in targets:
        print(f"{'met' if t['met'] else 'NOT MET':>7}  {t['target']} (measured {t['value']:.3g})")
    report = {"machine": machine(), "quick": bool(args.quick), "cases": rows, "controller_ticks": tick_rows,
              **body_rows, "targets": targets,
              "command": " ".join(["fleet", *sys.argv[1:]])}
    existed = out.exists()
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {out}" + (" (replacing the previous file)" if existed else ""))
    failed = [r for r in rows if r["status"] != "completed"]
    return 1 if failed else 0
