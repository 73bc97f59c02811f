"""What a Dask worker does for one run: draw the initial state, simulate, make a row.

:func:`run_one` never raises for a run that goes wrong: invalid combinations,
robots that fail to load and runs that raise become a row with status
``failed`` and the error, so the sweep goes on. (A worker process that dies is
handled on the client, see :mod:`fleet.sweep.runner`.)
"""

from __future__ import annotations

import copy
import datetime as _dt
import math
import os
import socket
import time
import traceback
from typing import Any

from ..errors import FleetError
from .plan import RunJob

FINISHED = ("completed", "diverged")  # a rerun skips these; failed/interrupted runs are retried


def toml_array(q) -> str:
    """A TOML array with every float written exactly (``repr`` round-trips)."""
    return "[" + ", ".join(repr(float(x)) for x in q) + "]"


def run_one(job: RunJob) -> dict[str, Any]:
    """Run one job; returns ``{"row": table row, "summary": full summary or None}``."""
    from ..io.build import build_system
    from ..io.scenario import apply_override, validate
    from ..loop.simulation import simulate
    from .initial import random_initial_configurations

    t0 = time.perf_counter()
    row = base_row(job)
    summary = None
    try:
        raw = copy.deepcopy(job.raw)
        for item in job.overrides:
            apply_override(raw, item, job.source)
        sc = validate(raw, job.source)
        extra: list[str] = []
        if job.randomize:
            system, _ = build_system(sc)
            qs = random_initial_configurations(system, job.seed)
            extra = [f"agents[{i}].q0={toml_array(q)}" for i, q in enumerate(qs)]
            for item in extra:
                apply_override(raw, item, job.source)
            row["q0"] = [[float(x) for x in q] for q in qs]
            sc = validate(raw, job.source)
        row["overrides"] = [*job.base_overrides, *job.overrides, *extra]
        result = simulate(sc)
        summary = result.summary
        row.update(summary_columns(summary))
    except Exception as exc:  # recorded in the row: one bad run must not stop the sweep
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
        if not isinstance(exc, FleetError):
            row["traceback"] = traceback.format_exc(limit=20)
    row["run_time_s"] = time.perf_counter() - t0
    row["finished_at"] = now_iso()
    return {"row": row, "summary": summary}


def base_row(job: RunJob) -> dict[str, Any]:
    """The columns every row has, filled before the run (failed rows keep these)."""
    return {
        "run_key": job.key,
        "params": dict(job.params),
        "seed": job.seed,
        "status": "failed",
        "error": None,
        "overrides": [*job.base_overrides, *job.overrides],
        "q0": None,
        "worker": _worker_name(),
        "finished_at": None,
    }


def summary_columns(s: dict) -> dict[str, Any]:
    """The table columns taken from a run's summary (per-agent lists stay lists)."""
    late, bound = s.get("observer_error_late_max") or [], s.get("observer_error_bound") or []
    ratios = [
        e / b
        for e, b in zip(late, bound, strict=False)
        if b is not None and b > 0 and e is not None
    ]
    return {
        "status": s["status"],
        "error": s.get("error"),
        "collision_free": bool(s["collision_free"]),
        "min_distance": _num(s["min_distance"]),
        "avoidance_radius": s["avoidance_radius"],
        "sensing_radius": s["sensing_radius"],
        "observer_error_final": [_num(x) for x in s.get("observer_error_final", [])],
        "observer_error_late_max": [_num(x) for x in late],
        "observer_error_bound": [None if b is None else _num(b) for b in bound],
        "observer_error_ratio": max(ratios) if ratios else None,
        "observer_within_bound": (max(ratios) <= 1.0) if ratios else None,
        "formation_error_final": _num(s["formation_error_final"]),
        "sim_time_s": s["sim_time_s"],
        "steps": s["steps"],
        "wall_time_s": s["wall_time_s"],
    }


def now_iso() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _num(x) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else float(x)


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"
