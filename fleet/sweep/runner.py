"""Running a sweep on Dask: submit every unfinished run, write rows as they arrive.

Fault handling:

- a run that raises is a ``failed`` row made on the worker (:func:`~fleet.sweep.worker.run_one`);
- a worker that dies: Dask reschedules its run on another worker (up to
  ``distributed.scheduler.allowed-failures`` times, default 3), after which the
  future raises ``KilledWorker`` and the run becomes a ``failed`` row;
- Ctrl-C or SIGTERM: the rows already written stay in the log (each one is
  flushed), the tables and the figure are written from them, and the rest is
  cancelled;
- the scheduler lost (killed, network down): the sweep stops at once with
  :class:`~fleet.errors.ClusterError` (exit 1, one message); the runs not
  finished get no row (they did not fail, they were not run), so a rerun once
  the scheduler is back does exactly those;
- a second sweep into the same directory while one runs is refused
  (:mod:`fleet.io.dirlock`).

Every run yields exactly one row per invocation (one future per run, keyed by
the run key). Failed runs are retried by the next invocation into the same
directory; completed and diverged ones are skipped.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ClusterError, FleetError
from ..io.dirlock import locked_dir
from .plan import RunJob, SweepSpec
from .table import SweepDir
from .worker import FINISHED, base_row, now_iso, run_one

if TYPE_CHECKING:
    import pandas as pd

CONNECT_TIMEOUT = 30.0  # [s] to reach a scheduler and see its first worker


@dataclass
class SweepReport:
    """What one invocation did. ``table`` is the whole directory's results table."""

    out: Path
    planned: int
    skipped: int
    counts: dict[str, int] = field(default_factory=dict)
    interrupted: bool = False
    table: pd.DataFrame | None = None
    figure: Path | None = None

    @property
    def failed(self) -> int:
        return self.counts.get("failed", 0) + self.counts.get("interrupted", 0)


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None) -> Iterator:
    """A ``distributed.Client``: on ``scheduler`` if given, else on a local cluster.

    The local cluster has ``workers`` single-threaded worker processes (default:
    one per CPU), binds to 127.0.0.1 and has no dashboard. Its workers ignore
    Ctrl-C, which the client process handles.

    Raises:
        FleetError: the scheduler cannot be reached or has no workers.
    """
    from distributed import Client

    if scheduler:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            raise FleetError(
                f"--scheduler: cannot connect to the Dask scheduler at '{scheduler}': {exc}"
            ) from None
        try:
            client.wait_for_workers(1, timeout=CONNECT_TIMEOUT)
        except TimeoutError:
            client.close()
            raise FleetError(
                f"--scheduler '{scheduler}' has no workers (waited {CONNECT_TIMEOUT:g} s)"
            ) from None
        with _quiet_client_log(), client:
            yield client
        return
    if workers is not None and workers < 1:
        raise FleetError(f"--workers must be at least 1, got {workers}")
    with _sigint_ignored():  # the worker processes inherit SIG_IGN for SIGINT
        cluster = local_cluster(workers or os.cpu_count() or 1)
    with cluster, Client(cluster) as client:
        yield client


def local_cluster(workers: int):
    """A ``distributed.LocalCluster`` of single-threaded worker processes on 127.0.0.1.

    No dashboard; the scheduler's HTTP endpoint (health, metrics) takes a free
    port on 127.0.0.1, so several clusters can run side by side.
    """
    from distributed import LocalCluster

    return LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
        silence_logs=logging.ERROR,
    )


@contextlib.contextmanager
def _quiet_client_log():
    """Silence ``distributed.client``'s own tracebacks when the scheduler goes away:
    :func:`run_sweep` reports that loss itself, in one line."""
    log = logging.getLogger("distributed.client")
    old = log.level
    log.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        log.setLevel(old)


@contextlib.contextmanager
def _sigint_ignored():
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def run_sweep(
    spec: SweepSpec,
    out,
    *,
    client=None,
    workers: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    progress: bool = False,
    on_row: Callable[[dict], None] | None = None,
) -> SweepReport:
    """Run every unfinished run of ``spec`` into the directory ``out``.

    Args:
        spec: the sweep.
        out: output directory (see :mod:`fleet.sweep.table` for its layout).
        client: a ``distributed.Client`` to use; default :func:`dask_client`
            with ``workers``/``scheduler`` (started only if a run is left to do).
        force: delete the sweep found in ``out`` (its files only) and start over.
        progress: a tqdm bar over runs on stderr.
        on_row: called in the client with every row as it is written.

    Returns:
        The report; ``report.table`` holds every run in ``out``.

    Raises:
        RunDirectoryError: ``out`` holds something else (see :meth:`SweepDir.open`).
        FleetError: the scheduler cannot be reached.
        ClusterError: the scheduler was lost mid-sweep (the tables are written first).
    """
    if not spec.inputs:  # (sweep_command has done it already)
        spec = spec.with_inputs()
    with locked_dir(out):  # one sweep at a time in a directory
        return _run_locked(spec, out, client, workers, scheduler, force, progress, on_row)


def _run_locked(spec, out, client, workers, scheduler, force, progress, on_row) -> SweepReport:
    d = SweepDir.open(out, spec.definition(), force=force)
    jobs = spec.jobs()
    done = {k for k, r in d.latest().items() if r.get("status") in FINISHED}
    todo = [j for j in jobs if j.key not in done]
    report = SweepReport(Path(out), len(jobs), len(jobs) - len(todo))
    d.record_invocation(spec.definition(), _invocation(spec, len(jobs), len(todo)))
    try:
        if todo:
            ctx = (
                contextlib.nullcontext(client)
                if client is not None
                else dask_client(workers, scheduler)
            )
            with ctx as c:
                _submit_and_collect(c, d, todo, report, progress, on_row)
    except KeyboardInterrupt:
        report.interrupted = True
    finally:
        report.table = d.write_tables(spec.keys)
        report.figure = _figure(d, report.table, spec.keys)
    return report


def _submit_and_collect(
    client, d: SweepDir, todo: list[RunJob], report: SweepReport, progress, on_row
) -> None:
    from distributed import as_completed

    bar = _bar(len(todo) + report.skipped, report.skipped, progress)
    token = uuid.uuid4().hex[:8]  # fresh Dask keys: a rerun never gets an old erred result back
    jobs = {f"fleet-run-{j.key}-{token}": j for j in todo}
    pending = {k: client.submit(run_one, j, key=k, pure=False) for k, j in jobs.items()}
    seen: set[str] = set()
    try:
        for fut in as_completed(list(pending.values())):
            job = jobs[fut.key]
            row, summary = _outcome(fut, job, client, d)
            pending.pop(
                fut.key
            ).release()  # drop the result: a later worker death must not recompute it
            if job.key in seen:  # never two rows for one run in one invocation
                continue
            seen.add(job.key)
            d.append(row, summary)
            report.counts[row["status"]] = report.counts.get(row["status"], 0) + 1
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(_postfix(report.counts), refresh=False)
            if on_row is not None:
                on_row(row)
    finally:
        if bar is not None:
            bar.close()
        if pending and client.status == "running":  # (a lost scheduler has nothing to cancel)
            client.cancel(list(pending.values()))


def _outcome(fut, job: RunJob, client, d: SweepDir) -> tuple[dict, dict | None]:
    """The row of a finished future; a future that errored (worker died) is a failed row.

    Raises:
        ClusterError: the future was cancelled because the scheduler is gone.
    """
    try:
        res = fut.result()
        return res["row"], res["summary"]
    except Exception as exc:  # KilledWorker, ...: the run failed, the sweep goes on
        # run_one never raises: an OSError here (distributed's CommClosedError) is the
        # connection to the scheduler failing while the result was fetched.
        lost = getattr(exc, "reason", None) == "scheduler-connection-lost" or isinstance(exc, OSError)
        if lost or client.status != "running":
            raise _scheduler_lost(client, d) from None
        row = base_row(job)
        row.update(error=f"{type(exc).__name__}: {exc}", worker=None, finished_at=now_iso())
        return row, None


def _scheduler_lost(client, d: SweepDir) -> ClusterError:
    where = getattr(client.scheduler, "address", None) or "?"
    return ClusterError(
        f"lost the Dask scheduler ({where}) in the middle of the sweep; the finished runs are "
        f"saved in {d.log_path}, the others were not run: restart the scheduler and its workers, "
        "then rerun the same command to do the rest"
    )


def _bar(total: int, initial: int, enabled: bool):
    if not enabled:
        return None
    import sys

    from tqdm import tqdm

    return tqdm(
        total=total, initial=initial, unit="run", file=sys.stderr, dynamic_ncols=True, desc="sweep"
    )


def _postfix(counts: dict[str, int]) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items()) if k != "completed")


def _invocation(spec: SweepSpec, planned: int, todo: int) -> dict:
    return {
        "started": now_iso(),
        "scenario": spec.scenario,
        "vary": {p.key: list(p.texts) for p in spec.params},
        "seeds": _seeds_text(spec.seeds),
        "runs": planned,
        "to_run": todo,
    }


def _seeds_text(seeds: tuple[int, ...]) -> str:
    if len(seeds) > 1 and seeds == tuple(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}:{seeds[-1] + 1}"
    return ",".join(map(str, seeds))


def _figure(d: SweepDir, table, keys) -> Path | None:
    if table is None or len(table) == 0:
        return None
    from ..errors import FleetError
    from .figures import save_sweep_figure

    try:
        return save_sweep_figure(table, keys, d.path)
    except FleetError:
        raise
    except Exception as exc:  # noqa: BLE001 - matplotlib's many errors: the rows and tables are saved
        import warnings

        first = str(exc).strip().splitlines()[0][:160] if str(exc).strip() else ""
        warnings.warn(f"the sweep figure {d.path / 'summary.png'} could not be drawn ({type(exc).__name__}: "
                      f"{first}); the rows and tables are saved", stacklevel=2)
        return None
