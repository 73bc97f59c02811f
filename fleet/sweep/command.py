"""``fleet sweep``: parse the arguments, run the sweep, print a per-combination table."""

from __future__ import annotations

import sys

import numpy as np

from ..errors import FleetError
from .figures import combinations, wilson_interval
from .plan import SweepSpec
from .runner import SweepReport, run_sweep
from .table import CSV, LOG, PARQUET


def sweep_command(args) -> int:
    """Exit 0 when every run finished (completed or diverged), 1 when some failed or on Ctrl-C."""
    if args.workers is not None and not 1 <= args.workers <= max_workers():
        raise FleetError(f"--workers must be between 1 and {max_workers()} (4 per CPU, and ~"
                         f"{WORKER_BYTES / 1e6:.0f} MB of free memory each), got {args.workers}")
    spec = SweepSpec.create(
        args.scenario,
        vary=args.vary,
        seeds=args.seeds,
        overrides=args.overrides,
        randomize=not getattr(args, "no_randomize", False),
    )
    # The scenario with its --set items must build (robots, frames, graph): exit 2 before
    # any worker starts. A combination that does not build becomes a failed row.
    # (with_inputs builds it, and hashes the robot files (URDFs, meshes) the runs read: a resumed
    # sweep refuses changed ones)
    spec = spec.with_inputs()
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


WORKER_BYTES = 300e6  # [bytes] what one worker process (Python, numpy, Pinocchio, a run) needs, about


def max_workers() -> int:
    """The most local worker processes a sweep may start: 4 per CPU, and as many as the free memory holds."""
    import os

    from ..io.resources import available_memory

    by_memory = available_memory() / WORKER_BYTES
    return max(1, int(min(4 * (os.cpu_count() or 1), by_memory)))


def format_report(report: SweepReport, keys) -> str:
    """Per combination: runs, collision-free rate (95 % Wilson interval, over completed and
    diverged runs: a diverged run counts as not collision-free), smallest distance and worst
    observer-error ratio (over completed runs), diverged and failed counts."""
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
        # a diverged run is not certified collision-free: it counts, as a run that is not
        k, n = int(ok["collision_free"].astype(bool).sum()), len(ok) + int((rows["status"] == "diverged").sum())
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
    diverged_all = int((t["status"] == "diverged").sum())
    if diverged_all:
        lines.append(f"note          {diverged_all} diverged run(s) count as not collision-free "
                     "(the rate is over completed and diverged runs)")
    lines.append(
        f"saved         {report.out}/{CSV}, {PARQUET}, {LOG}"
        + (f", {report.figure.name}" if report.figure else "")
    )
    return "\n".join(lines)
