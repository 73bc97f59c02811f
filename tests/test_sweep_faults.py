"""Sweeps under faults: torn log lines, full disks, a second sweep on the same directory,
losing the Dask scheduler, and the must-show: a real `dask scheduler` with two
`dask worker` processes (127.0.0.1), one worker killed mid-sweep, the client killed and
rerun, every row exactly once and equal to a clean run.

The cluster tests start real processes (``python -m dask scheduler|worker``, ``python -m
fleet sweep``) in their own sessions; a fixture kills every one of them at the end, and
every wait has a deadline (a hang guard, not a speed limit).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from fleet.errors import OutputWriteError, RunDirectoryError
from fleet.sweep import SweepDir, SweepSpec, run_sweep

ROOT = Path(__file__).resolve().parents[1]
SIMPLE = str(ROOT / "demos" / "paper_simple_do.toml")
SHORT = ("simulation.duration=1", "simulation.dt=0.001", "simulation.record_dt=0.02")
# columns that depend on where and when a run ran, not on what it computed
CIRCUMSTANCES = ["worker", "finished_at", "wall_time_s", "run_time_s"]


def _spec(seeds="0:3") -> SweepSpec:
    return SweepSpec.create(SIMPLE, vary=(), seeds=seeds, overrides=SHORT)


def _open(path: Path) -> SweepDir:
    """Open (or reopen, as a rerun does) the sweep directory of :func:`_spec`."""
    spec = _spec()
    d = SweepDir.open(path, spec.definition())
    d.record_invocation(spec.definition(), {"runs": 3})
    return d


def _lines(d: SweepDir) -> list[str]:
    return d.log_path.read_text().splitlines()


# ------------------------------------------------------------------ the log
def test_a_resumed_sweep_does_not_glue_its_row_onto_a_torn_line(tmp_path, capsys):
    d = _open(tmp_path / "s")
    d.append({"run_key": "a", "seed": 0, "status": "completed"})
    with d.log_path.open("a") as f:
        f.write('{"run_key": "b", "seed')  # the process died mid-write
    d = _open(tmp_path / "s")  # the rerun
    assert "dropped 1 incomplete row(s) (line 2)" in capsys.readouterr().err
    d.append({"run_key": "b", "seed": 1, "status": "completed"})
    assert [json.loads(x)["run_key"] for x in _lines(d)] == ["a", "b"]
    assert list(d.latest()) == ["a", "b"]


def test_a_glued_line_left_by_an_older_fleet_is_dropped_and_its_runs_redone(tmp_path, capsys):
    d = _open(tmp_path / "s")
    d.log_path.write_text(
        '{"run_key": "a", "status": "completed"}\n'
        '{"run_key": "b", "se{"run_key": "c", "status": "completed"}\n'
        '{"run_key": "d", "status": "completed"}\n'
    )
    assert _open(tmp_path / "s").repair_log() == []  # repaired on open
    assert "(line 2)" in capsys.readouterr().err
    assert [json.loads(x)["run_key"] for x in _lines(d)] == ["a", "d"]


def test_each_row_is_one_write_of_a_whole_line_in_append_mode(tmp_path, monkeypatch):
    d = _open(tmp_path / "s")
    calls = []
    real = os.write

    def spy(fd, data):
        calls.append((fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_APPEND, bytes(data)))
        return real(fd, data)

    monkeypatch.setattr(os, "write", spy)
    d.append({"run_key": "a", "seed": 0, "status": "completed", "note": "x" * 100_000})
    monkeypatch.undo()
    assert len(calls) == 1
    flag, data = calls[0]
    assert flag and data.endswith(b"\n") and json.loads(data)["run_key"] == "a"


def test_a_disk_full_while_appending_a_row_is_an_error_and_the_rerun_repairs(tmp_path, monkeypatch, capsys):
    d = _open(tmp_path / "s")
    d.append({"run_key": "a", "status": "completed"})
    real = os.write
    monkeypatch.setattr(os, "write", lambda fd, data: real(fd, data[: len(data) // 2]))  # the disk fills
    with pytest.raises(OutputWriteError, match=r"results.jsonl': No space left on device"):
        d.append({"run_key": "b", "status": "completed"})
    monkeypatch.undo()
    d = _open(tmp_path / "s")
    assert "(line 2)" in capsys.readouterr().err
    assert list(d.latest()) == ["a"]


def test_a_second_sweep_into_a_directory_in_use_is_refused(tmp_path):
    from fleet.io.dirlock import locked_dir

    with locked_dir(tmp_path / "s"), pytest.raises(RunDirectoryError, match="is in use by another fleet command"):
        run_sweep(_spec(), tmp_path / "s", client=None, workers=1)


# ------------------------------------------------------------ real clusters
@pytest.fixture
def procs(tmp_path):
    """start(name, argv) -> Popen in its own session, output in tmp_path/<name>.log;
    every process started is killed (with its session) at the end."""
    started: list[subprocess.Popen] = []
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")

    def start(name: str, argv: list[str]) -> subprocess.Popen:
        log = open(tmp_path / f"{name}.log", "w")  # noqa: SIM115 - closed with the process
        p = subprocess.Popen([sys.executable, *argv], stdout=log, stderr=subprocess.STDOUT,
                             start_new_session=True, cwd=tmp_path, env=env)  # fmt: skip
        p.log = log  # type: ignore[attr-defined]
        started.append(p)
        return p

    yield start
    for p in started:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=30)
        p.log.close()  # type: ignore[attr-defined]


def _wait(what, predicate, timeout=120.0):
    deadline = time.monotonic() + timeout  # a hang guard, not a speed limit
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.05)


def _cluster(start, tmp_path: Path, tag: str, workers: int) -> tuple[str, subprocess.Popen, list]:
    """A `dask scheduler` and `workers` single-threaded `dask worker` processes (no nanny:
    a killed worker stays dead), all on 127.0.0.1; returns (address, scheduler, workers)."""
    f = tmp_path / f"scheduler-{tag}.json"
    sched = start(f"scheduler-{tag}", ["-m", "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                                        "--no-dashboard", "--scheduler-file", str(f)])  # fmt: skip
    _wait("the scheduler file", lambda: f.is_file() and f.stat().st_size > 0)
    _wait("the scheduler address", lambda: "address" in json.loads(f.read_text() or "{}"))
    address = json.loads(f.read_text())["address"]
    ws = [
        start(f"worker-{tag}-{i}", ["-m", "dask", "worker", address, "--nthreads", "1", "--no-nanny",
                                    "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{i}"])  # fmt: skip
        for i in range(workers)
    ]
    return address, sched, ws


def _monitor(address: str, workers: int):
    from distributed import Client

    c = Client(address, timeout=60)
    c.wait_for_workers(workers, timeout=120)
    return c


def _sweep_argv(address: str, out: Path, seeds: str) -> list[str]:
    return ["-m", "fleet", "sweep", SIMPLE, "--seeds", seeds, "--scheduler", address, "--out", str(out),
            "--quiet", *sum((["--set", s] for s in SHORT), [])]  # fmt: skip


def _rows(out: Path) -> list[dict]:
    log = out / "results.jsonl"
    if not log.is_file():
        return []
    return [json.loads(x) for x in log.read_text().splitlines() if x.endswith("}")]


def _finish(p: subprocess.Popen, timeout=300) -> int:
    try:
        return p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{p.args} did not finish")


def _table(out: Path) -> pd.DataFrame:
    t = pd.read_csv(out / "results.csv").drop(columns=CIRCUMSTANCES)
    return t.sort_values("run_key").reset_index(drop=True)


@pytest.mark.slow
def test_a_killed_worker_and_a_killed_client_still_give_every_row_once(tmp_path, procs):
    """The must-show: a clean sweep, then the same sweep with one of the two workers killed
    (SIGKILL) while it runs a task and then the client killed (SIGKILL) mid-sweep, leaving
    half a row at the end of its log; the rerun repairs the log and does the rest. Every run
    is exactly one row, and the table equals the clean one."""
    seeds, n = "0:12", 12
    address, _, workers = _cluster(procs, tmp_path, "a", 2)
    mon = _monitor(address, 2)
    try:
        clean = tmp_path / "clean"
        assert _finish(procs("clean", _sweep_argv(address, clean, seeds))) == 0
        out = tmp_path / "faulty"
        client = procs("client", _sweep_argv(address, out, seeds))
        _wait("the first rows", lambda: len(_rows(out)) >= 2 or client.poll() is not None)
        pids = mon.run(os.getpid)
        busy = [w for w, keys in mon.processing().items() if keys and w in pids]
        assert busy, "no worker busy: the sweep ended before the fault"
        os.kill(pids[busy[0]], signal.SIGKILL)
        at_worker_kill = len(_rows(out))
        _wait("rows after the worker died", lambda: len(_rows(out)) >= at_worker_kill + 2 or client.poll() is not None)
        os.killpg(client.pid, signal.SIGKILL)
        client.wait(timeout=30)
        at_client_kill = _rows(out)
        assert at_worker_kill < n and len(at_client_kill) < n, "the faults came too late to test anything"
        missing = sorted({j.key for j in _spec(seeds).jobs()} - {r["run_key"] for r in at_client_kill})
        with (out / "results.jsonl").open("a") as f:
            f.write(f'{{"run_key": "{missing[0]}", "params": {{}}, "se')  # killed while writing a row
        rerun = procs("rerun", _sweep_argv(address, out, seeds))
        assert _finish(rerun) == 0, (tmp_path / "rerun.log").read_text()
    finally:
        mon.close()
    assert "dropped 1 incomplete row(s)" in (tmp_path / "rerun.log").read_text()
    rows = _rows(out)
    keys = [r["run_key"] for r in rows]
    assert sorted(keys) == sorted(j.key for j in _spec(seeds).jobs())  # every run exactly once
    assert all(r["status"] == "completed" for r in rows)
    pd.testing.assert_frame_equal(_table(out), _table(clean))
    assert len(list((out / "runs").glob("*.json"))) == n
    assert not list(out.glob(".*.tmp")) and not (out / ".fleet.lock").exists()
    assert workers[0].poll() is not None or workers[1].poll() is not None  # one worker really died


@pytest.mark.slow
def test_losing_the_scheduler_is_one_error_and_a_rerun_resumes(tmp_path, procs):
    """The scheduler is killed mid-sweep: the client exits 1 with one line (no Dask
    traceback) and no run is marked failed; on a new scheduler the rerun does the rest."""
    seeds, n = "0:10", 10
    address, sched, _ = _cluster(procs, tmp_path, "a", 2)
    out = tmp_path / "sweep"
    client = procs("client", _sweep_argv(address, out, seeds))
    _wait("the first rows", lambda: len(_rows(out)) >= 2 or client.poll() is not None)
    os.killpg(sched.pid, signal.SIGKILL)
    assert _finish(client, timeout=120) == 1
    err = (tmp_path / "client.log").read_text()
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert f"fleet: error: lost the Dask scheduler ({address})" in err and "rerun the same command" in err
    before = _rows(out)
    assert 2 <= len(before) < n and all(r["status"] == "completed" for r in before)
    assert len(pd.read_csv(out / "results.csv")) == len(before)  # the tables were written
    address2, _, _ = _cluster(procs, tmp_path, "b", 2)
    rerun = procs("rerun", _sweep_argv(address2, out, seeds))
    assert _finish(rerun) == 0, (tmp_path / "rerun.log").read_text()
    rows = _rows(out)
    assert sorted(r["run_key"] for r in rows) == sorted(j.key for j in _spec(seeds).jobs())
    assert all(r["status"] == "completed" for r in rows)
    assert rows[: len(before)] == before  # the finished rows were kept, not redone
