"""``fleet sweep``: parse the arguments, run the sweep, print a per-combination table."""

from __future__ import annotations

import sys

import numpy as np

from ..errors import FleetError
from ..io.build import build_system
from ..io.scenario import validate
from .figures import combinations, wilson_interval
from .plan import SweepSpec
from .runner import SweepReport, run_sweep
from .table import CSV, LOG, PARQUET


def sweep_command(args) -> int:
    """Exit 0 when every run finished (completed or diverged), 1 when some failed or on Ctrl-C."""
    if args.workers is not None and args.workers < 1:
        raise FleetError(f"--workers must be at least 1, got {args.workers}")
    spec = SweepSpec.create(
        args.scenario,
        vary=args.vary,
        seeds=args.seeds,
        overrides=args.overrides,
        randomize=not getattr(args, "no_randomize", False),
    )
    # The scenario with its --set items must build (robots, frames, graph): exit 2 before
    # any worker starts. A combination that does not build becomes a failed row.
    build_system(validate(spec.raw, spec.scenario))
    report = run_sweep(
        spec,
        args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        force=getattr(args, "force", False),
        progress=not args.quiet and sys.stderr.isatty(),
    )
    if not args.quiet:
        print(format_report(report, spec.keys))
    if report.interrupted:
        print(
            f"fleet: interrupted; finished rows are saved in {report.out}/{LOG}; "
            "rerun the same command to do the rest",
            file=sys.stderr,
        )
        return 1
    if report.failed:
        print(
            f"fleet: error: {report.failed} run(s) failed (see the 'error' column of "
            f"{report.out}/{CSV}); rerun the same command to retry them",
            file=sys.stderr,
        )
        return 1
    return 0


def format_report(report: SweepReport, keys) -> str:
    """Per combination: runs, collision-free rate (95 % Wilson interval), smallest distance
    and worst observer-error ratio (over completed runs), diverged and failed counts."""
    t = report.table
    done = sum(report.counts.values())
    lines = [
        f"sweep         {report.planned} runs planned: {report.skipped} already in {report.out}, "
        f"{done} run now" + (" (interrupted)" if report.interrupted else ""),
    ]
    if t is None or len(t) == 0:
        return "\n".join(lines)
    labels, groups = combinations(t, keys)
    w = max(12, *(len(lab.replace("\n", ", ")) for lab in labels))
    lines.append(
        f"{'parameters':<{w}}  {'runs':>5}  {'collision-free [95% CI]':>22}  {'min dist':>9}  "
        f"{'err/bound':>9}  {'diverged':>8}  {'failed':>6}"
    )
    for lab, g in zip(labels, groups, strict=True):
        rows = t.iloc[g]
        ok = rows[rows["status"] == "completed"]
        k, n = int(ok["collision_free"].astype(bool).sum()), len(ok)
        lo, hi = wilson_interval(k, n)
        rate = f"{k}/{n} [{100 * lo:.0f}-{100 * hi:.0f}%]" if n else "-"
        dist = ok["min_distance"].to_numpy(dtype=float)
        dmin = f"{np.nanmin(dist):.4g}" if np.isfinite(dist).any() else "-"
        ratio = ok["observer_error_ratio"].to_numpy(dtype=float)
        worst = f"{np.nanmax(ratio):.3g}" if np.isfinite(ratio).any() else "-"
        diverged = int((rows["status"] == "diverged").sum())
        failed = int((~rows["status"].isin(["completed", "diverged"])).sum())
        name = lab.replace("\n", ", ")
        lines.append(
            f"{name:<{w}}  {len(rows):>5}  {rate:>22}  {dmin:>9}  {worst:>9}  "
            f"{diverged:>8}  {failed:>6}"
        )
    lines.append(
        f"saved         {report.out}/{CSV}, {PARQUET}, {LOG}"
        + (f", {report.figure.name}" if report.figure else "")
    )
    return "\n".join(lines)
