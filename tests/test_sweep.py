"""Sweeps on Dask (fleet.sweep): planning, random initial states outside Ω, rows that
arrive exactly once, resuming, failed runs, a worker killed mid-sweep, Ctrl-C.

The clusters are real ``distributed.LocalCluster``s with two single-threaded worker
processes on 127.0.0.1 (no dashboard), closed at the end of each test or module.
Runs are the paper's simple-DO scenario shortened to 1 s (about 0.6 s each).
Every test that starts a cluster is marked ``slow`` (``pytest -m "not slow"`` skips them).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fleet.cli.main import main
from fleet.errors import RunDirectoryError, ScenarioError
from fleet.io.build import build_system
from fleet.io.scenario import load_scenario
from fleet.loop.simulation import simulate
from fleet.sweep import (
    SweepDir,
    SweepSpec,
    parse_seeds,
    parse_vary,
    random_initial_configurations,
    run_sweep,
)
from fleet.sweep.figures import plot_sweep
from fleet.sweep.initial import CLEARANCE, JOINT_STEP, joint_space_box
from fleet.sweep.plan import split_values
from fleet.sweep.runner import local_cluster

ROOT = Path(__file__).resolve().parents[1]
SIMPLE = str(ROOT / "demos" / "paper_simple_do.toml")
SHORT = ("simulation.duration=1", "simulation.dt=0.001", "simulation.record_dt=0.02")


def _cluster(**config):
    """Two single-threaded worker processes on 127.0.0.1 (the command's own local cluster)."""
    import dask

    with dask.config.set(config):
        return local_cluster(2)


@pytest.fixture(scope="module")
def client():
    from distributed import Client

    with _cluster() as cluster, Client(cluster) as c:
        yield c


def _spec(vary=("control.b=10,20",), seeds="0:3", overrides=SHORT, **kw) -> SweepSpec:
    return SweepSpec.create(SIMPLE, vary=vary, seeds=seeds, overrides=overrides, **kw)


def _log(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]


def _assert_once(out: Path, spec: SweepSpec) -> pd.DataFrame:
    """Every planned run is exactly one row of the CSV and the parquet table."""
    keys = sorted(j.key for j in spec.jobs())
    csv = pd.read_csv(out / "results.csv")
    pq = pd.read_parquet(out / "results.parquet")
    assert sorted(csv["run_key"]) == keys
    assert sorted(pq["run_key"]) == keys
    return csv


# ---------------------------------------------------------------------- planning
def test_vary_values_split_outside_brackets_and_parse_as_toml():
    assert split_values("[7.0, 7.0],[20, 20]") == ["[7.0, 7.0]", "[20, 20]"]
    assert split_values('"a,b",c') == ['"a,b"', "c"]
    p = parse_vary("observer.L=7,[20.0, 30.0]", "x")
    assert p.key == "observer.L" and p.values == (7, [20.0, 30.0])


@pytest.mark.parametrize("text,seeds", [("0:4", (0, 1, 2, 3)), ("5", (5,)), ("1,2,5", (1, 2, 5))])
def test_seed_ranges(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("bad", ["4:2", "-1:3", "a:b", "1,1", "", "1.5"])
def test_bad_seeds_are_refused(bad):
    with pytest.raises(ScenarioError, match="seed"):
        parse_seeds(bad)


@pytest.mark.parametrize(
    "vary,overrides,kw,match",
    [
        (["control.b"], (), {}, "KEY=V1,V2"),
        (["control.b=1,1"], (), {}, "repeated"),
        (["control.b=5", "control.b=6"], (), {}, "twice"),
        (["control.b=5,6"], ("control.b=3",), {}, "both --set and --vary"),
        (["simulation.seed=1,2"], (), {}, "--seeds"),
        (["control.b=5"], ("simulation.seed=3",), {}, "--seeds"),
        (["agents[0].q0=[0.0, 0.0]"], (), {}, "--no-randomize"),
        (["control.b=5,-1"], (), {}, r"control\.b.*-1"),
        (["control.bb=5"], (), {}, "did you mean 'b'"),
    ],
)
def test_bad_sweeps_are_refused_before_any_run(vary, overrides, kw, match):
    with pytest.raises(ScenarioError, match=match):
        SweepSpec.create(SIMPLE, vary=vary, overrides=overrides, **kw)


def test_plan_is_the_product_and_keys_follow_scenario_content(tmp_path):
    spec = _spec(vary=("control.b=5,10,20", "control.k=5,10"), seeds="0:4")
    jobs = spec.jobs()
    assert len(jobs) == 3 * 2 * 4
    assert len({j.key for j in jobs}) == len(jobs)
    assert [j.key for j in jobs] == [j.key for j in _spec(vary=spec_vary(spec), seeds="0:4").jobs()]
    assert {(j.params["control.b"], j.params["control.k"], j.seed) for j in jobs} == {
        (b, k, s) for b in (5, 10, 20) for k in (5, 10) for s in range(4)
    }
    edited = tmp_path / "edited.toml"
    edited.write_text(Path(SIMPLE).read_text() + "\n# a comment changes the content\n")
    other = SweepSpec.create(str(edited), vary=spec_vary(spec), seeds="0:4", overrides=SHORT)
    assert not {j.key for j in other.jobs()} & {j.key for j in jobs}
    no_rand = _spec(vary=spec_vary(spec), seeds="0:4", randomize=False)
    assert not {j.key for j in no_rand.jobs()} & {j.key for j in jobs}


def spec_vary(spec: SweepSpec) -> list[str]:
    return [f"{p.key}={','.join(p.texts)}" for p in spec.params]


# ----------------------------------------------------------- initial states
def test_joint_space_draws_lie_in_the_box_outside_omega():
    system, _ = build_system(load_scenario(SIMPLE))
    lo, hi = joint_space_box(system)
    assert np.allclose(lo, [-65.0, -65.0]) and np.allclose(hi, [65.0, 65.0])
    draws = [np.array(random_initial_configurations(system, s)) for s in range(30)]
    for q in draws:
        assert np.all(q >= lo) and np.all(q <= hi)
        d = np.linalg.norm(q[:, None] - q[None, :], axis=-1)[np.triu_indices(4, 1)]
        assert d.min() > CLEARANCE * system.r
    assert np.array_equal(draws[0], random_initial_configurations(system, 0))
    assert not np.allclose(draws[0], draws[1])


@pytest.mark.parametrize("demo", ["two_link_fleet", "mixed_fleet"])
def test_task_space_draws_perturb_joints_and_keep_points_apart(demo):
    system, _ = build_system(load_scenario(ROOT / "demos" / f"{demo}.toml"))
    for seed in range(5):
        qs = random_initial_configurations(system, seed)
        pts = []
        for a, q in zip(system.agents, qs, strict=True):
            assert q.shape == (a.nq,)
            step = a.robot.difference(a.q0, q)  # the tangent step, also for nq != nv
            assert np.all(np.abs(step) <= JOINT_STEP + 1e-12) and np.any(step != 0)
            pts.append(np.array([a.robot.frame_position(q, f) for f in (a.frame, *a.extra_frames)]))
        for i in range(len(pts)):
            for j in range(i):
                assert (
                    np.linalg.norm(pts[i][:, None] - pts[j][None], axis=-1).min()
                    > CLEARANCE * system.r
                )


# ----------------------------------------------------------------- sweeps on Dask
@pytest.mark.slow
def test_sweep_writes_each_row_once_resumes_and_extends(client, tmp_path):
    out = tmp_path / "sweep"
    spec = _spec(seeds="0:2")
    report = run_sweep(spec, out, client=client)
    assert (report.planned, report.skipped, report.counts) == (4, 0, {"completed": 4})
    csv = _assert_once(out, spec)
    assert len(_log(out)) == 4
    assert list(csv.columns[:3]) == ["control.b", "run_key", "seed"]
    assert csv["collision_free"].all() and (csv["min_distance"] > 10.0).all()
    assert (csv["observer_error_ratio"] < 1.0).all() and csv["observer_within_bound"].all()
    assert sorted(zip(csv["control.b"], csv["seed"], strict=True)) == [
        (b, s) for b in (10, 20) for s in range(2)
    ]
    pq = pd.read_parquet(out / "results.parquet")
    assert len(pq["observer_error_late_max"].iloc[0]) == 4  # per-agent list column
    assert (out / "summary.png").stat().st_size > 10_000
    assert len(list((out / "runs").glob("*.json"))) == 4

    again = run_sweep(spec, out, client=None, workers=0)  # nothing to do: no cluster is started
    assert (again.skipped, again.counts) == (4, {})
    assert len(_log(out)) == 4

    more = _spec(seeds="0:3")
    report = run_sweep(more, out, client=client)
    assert (report.skipped, report.counts) == (4, {"completed": 2})
    _assert_once(out, more)
    assert len(_log(out)) == 6


@pytest.mark.slow
def test_a_row_reproduces_with_its_overrides(client, tmp_path):
    out = tmp_path / "sweep"
    run_sweep(_spec(vary=(), seeds="7"), out, client=client)
    row = _log(out)[0]
    assert row["seed"] == 7 and any(o.startswith("agents[3].q0=") for o in row["overrides"])
    result = simulate(load_scenario(SIMPLE, row["overrides"]))
    assert result.summary["min_distance"] == row["min_distance"]
    q0 = [a["q0"] for a in load_scenario(SIMPLE, row["overrides"]).raw["agents"]]
    assert q0 == row["q0"]


@pytest.mark.slow
def test_runs_that_raise_are_failed_rows_and_are_retried(client, tmp_path):
    out = tmp_path / "sweep"
    spec = _spec(vary=("formation.avoidance_radius=10,20",), seeds="0:2")  # r = 20 > R = 15 fails
    report = run_sweep(spec, out, client=client)
    assert report.counts == {"completed": 2, "failed": 2}
    csv = _assert_once(out, spec)
    bad = csv[csv["formation.avoidance_radius"] == 20]
    assert (bad["status"] == "failed").all()
    assert bad["error"].str.contains("ScenarioError.*must be larger than avoidance_radius").all()
    again = run_sweep(spec, out, client=client)  # finished runs skipped, failed ones retried
    assert (again.skipped, again.counts) == (2, {"failed": 2})
    _assert_once(out, spec)
    assert len(_log(out)) == 6


@pytest.mark.slow
@pytest.mark.parametrize("allowed_failures", [0, 3])
def test_a_worker_killed_mid_sweep(client, tmp_path, allowed_failures):
    """Kill a busy worker process after the first row: with allowed-failures 3 Dask reruns
    its task elsewhere; with 0 the task is a failed row (KilledWorker). Either way every
    run is exactly one row, and a rerun completes the failed ones. (The module's cluster,
    its scheduler's ``allowed_failures`` set for the test; its nanny restarts the worker.)"""
    out = tmp_path / "sweep"
    spec = _spec(seeds="0:4")
    killed = []
    c = client
    c.wait_for_workers(2, timeout=120)  # the worker a previous test killed is back
    scheduler = c.cluster.scheduler
    default, scheduler.allowed_failures = scheduler.allowed_failures, allowed_failures
    try:
        pids = c.run(os.getpid)

        def kill_busy_worker(row):
            if killed:
                return
            busy = [w for w, tasks in c.processing().items() if tasks and w in pids]
            os.kill(pids[busy[0]], signal.SIGKILL)
            killed.append(busy[0])

        report = run_sweep(spec, out, client=c, on_row=kill_busy_worker)
        assert killed
        log = _log(out)
        assert sorted(r["run_key"] for r in log) == sorted(j.key for j in spec.jobs())
        failed = [r for r in log if r["status"] == "failed"]
        if allowed_failures:
            assert report.counts == {"completed": 8}
        else:
            assert failed and all("KilledWorker" in r["error"] for r in failed)
            assert report.counts == {"completed": 8 - len(failed), "failed": len(failed)}
            again = run_sweep(spec, out, client=c)
            assert again.counts == {"completed": len(failed)}
    finally:
        scheduler.allowed_failures = default
    csv = _assert_once(out, spec)
    assert (csv["status"] == "completed").all()


# ------------------------------------------------------------ sweep directories
def test_a_directory_holding_something_else_is_refused(tmp_path):
    spec = _spec()
    d = SweepDir.open(tmp_path / "s", spec.definition())
    d.record_invocation(spec.definition(), {"runs": 6})
    d.append({"run_key": "x", "seed": 0, "status": "completed"})
    other = _spec(vary=("control.k=5,10",))
    with pytest.raises(RunDirectoryError, match="different sweep.*vary_keys"):
        SweepDir.open(tmp_path / "s", other.definition())
    SweepDir.open(tmp_path / "s", other.definition(), force=True)
    assert not (tmp_path / "s" / "results.jsonl").exists()
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "summary.json").write_text("{}")
    with pytest.raises(RunDirectoryError, match="holds no sweep"):
        SweepDir.open(tmp_path / "run", spec.definition())
    (tmp_path / "file").write_text("")
    with pytest.raises(RunDirectoryError, match="is a file"):
        SweepDir.open(tmp_path / "file", spec.definition())


def test_a_torn_last_line_of_the_log_is_redone(tmp_path):
    spec = _spec()
    d = SweepDir.open(tmp_path / "s", spec.definition())
    d.append({"run_key": "a", "seed": 0, "status": "completed"})
    with d.log_path.open("a") as f:
        f.write('{"run_key": "b", "seed')  # the process died mid-write
    assert list(d.latest()) == ["a"]


def test_summary_figure_copes_with_failed_and_unbounded_runs():
    rows = [
        {
            "control.b": 5,
            "status": "completed",
            "collision_free": True,
            "min_distance": 10.5,
            "avoidance_radius": 10.0,
            "observer_error_ratio": None,
        },
        {
            "control.b": 5,
            "status": "failed",
            "collision_free": None,
            "min_distance": None,
            "avoidance_radius": None,
            "observer_error_ratio": None,
        },
        {
            "control.b": 20,
            "status": "diverged",
            "collision_free": False,
            "min_distance": 9.0,
            "avoidance_radius": 10.0,
            "observer_error_ratio": None,
        },
    ]
    fig = plot_sweep(pd.DataFrame(rows), ("control.b",))
    assert len(fig.axes) == 3
    assert [t.get_text() for t in fig.axes[2].get_xticklabels()] == ["b=5", "b=20"]


def test_a_zero_observer_bound_gives_no_ratio_rather_than_a_division_by_zero():
    from fleet.sweep.worker import summary_columns

    base = {"status": "completed", "collision_free": True, "min_distance": 11.0, "avoidance_radius": 10.0,
            "sensing_radius": 15.0, "formation_error_final": 0.1, "sim_time_s": 1.0, "steps": 10, "wall_time_s": 0.1}
    row = summary_columns({**base, "observer_error_late_max": [0.0, 0.2], "observer_error_bound": [0.0, 0.4]})
    assert row["observer_error_ratio"] == 0.5 and row["observer_within_bound"] is True  # agent 0 (bound 0) left out
    row = summary_columns({**base, "observer_error_late_max": [0.0], "observer_error_bound": [0.0]})
    assert row["observer_error_ratio"] is None and row["observer_within_bound"] is None


# -------------------------------------------------------------------- command line
@pytest.mark.slow
def test_fleet_sweep_command(client, tmp_path, capsys):
    """The command on the module's cluster (``--scheduler``); its own local cluster
    (``--workers``) is started by the real ``fleet sweep`` processes of the Ctrl-C tests."""
    out = tmp_path / "cli"
    argv = [
        "sweep",
        SIMPLE,
        "--vary",
        "control.b=10,20",
        "--seeds",
        "0:2",
        "--scheduler",
        client.scheduler.address,
        "--out",
        str(out),
        *sum((["--set", s] for s in SHORT), []),
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "b=10" in text and "2/2" in text and "results.csv" in text
    assert len(pd.read_csv(out / "results.csv")) == 4
    assert main([*argv, "--vary", "control.k=5,10"]) == 2  # another sweep: refused
    assert "different sweep" in capsys.readouterr().err
    assert main([*argv, "--quiet"]) == 0  # the same sweep: all skipped
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize(
    "extra,match",
    [
        (["--vary", "control.bb=5,10"], "unknown key 'bb'"),
        (["--seeds", "9:3"], "--seeds"),
        (
            ["--vary", "formation.graph=path,star", "--set", "agents[0].robot=no_such_robot"],
            "no_such_robot",
        ),
        (
            ["--scheduler", "tcp://127.0.0.1:1", "--set", "simulation.duration=0.01"],
            "cannot connect",
        ),
    ],
)
def test_fleet_sweep_bad_input_exits_2(tmp_path, capsys, monkeypatch, extra, match):
    monkeypatch.setattr("fleet.sweep.runner.CONNECT_TIMEOUT", 2.0)
    assert main(["sweep", SIMPLE, "--out", str(tmp_path / "o"), "--quiet", *extra]) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err


def _alive(pids: list[int], grace: float = 30.0) -> list[int]:
    """The processes of ``pids`` still running (not zombies) after up to ``grace`` s."""

    def running(pid: int) -> bool:
        try:
            return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
        except OSError:
            return False

    deadline = time.monotonic() + grace  # a hang guard: they exit within a second or two
    while time.monotonic() < deadline and any(map(running, pids)):
        time.sleep(0.1)
    return [p for p in pids if running(p)]


@pytest.mark.slow
@pytest.mark.parametrize("how", ["ctrl-c", "sigterm"])
def test_ctrl_c_keeps_every_finished_row(tmp_path, how):
    """SIGINT to the whole process group (as a terminal's Ctrl-C), or SIGTERM to the client
    alone (as `kill` or a batch system's time limit), mid-sweep: exit 1, the rows written so
    far are in the log and the table, and no worker process is left running."""
    out = tmp_path / "sweep"
    cmd = [
        sys.executable,
        "-m",
        "fleet",
        "sweep",
        SIMPLE,
        "--seeds",
        "0:40",
        "--workers",
        "2",
        "--out",
        str(out),
        *sum((["--set", s] for s in SHORT), []),
    ]
    p = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        cwd=tmp_path,
    )
    log = out / "results.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (
        not log.exists() or len(log.read_text().splitlines()) < 3
    ):
        time.sleep(0.1)
    children = [int(x) for t in Path(f"/proc/{p.pid}/task").iterdir() for x in (t / "children").read_text().split()]
    if how == "ctrl-c":
        os.killpg(p.pid, signal.SIGINT)
    else:
        p.send_signal(signal.SIGTERM)
    stdout, stderr = p.communicate(timeout=60)
    alive = _alive(children)
    assert children and not alive, [Path(f"/proc/{c}/cmdline").read_bytes() for c in alive]
    assert p.returncode == 1, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    rows = _log(out)
    assert 3 <= len(rows) < 40 and len({r["run_key"] for r in rows}) == len(rows)
    assert len(pd.read_csv(out / "results.csv")) == len(rows)
