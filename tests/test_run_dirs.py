"""Run directories and resources under attack (issue 22): links never followed for writing or
deleting, no run nested in another, plot and replay take the lock, header bombs refused,
memory and process limits met up front with one line."""

from __future__ import annotations

import io
import json
import os
import resource
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fleet.cli.main import main
from fleet.io.dirlock import LOCK_NAME, locked_dir

ROOT = Path(__file__).resolve().parents[1]
SIMPLE = ROOT / "demos" / "paper_simple_do.toml"
SHORT = ["--set", "simulation.duration=0.2", "--set", "simulation.record_dt=0.01"]


def _err_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("fleet: error: "), err
    return lines[0]


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "base"
    assert main(["run", str(SIMPLE), "--out", str(out), "--quiet", *SHORT]) == 0
    return out


def _copy_run(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for name in ("summary.json", "trajectory.npz"):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


# ------------------------------------------------------------------ links
def test_a_lock_that_is_a_symlink_is_refused_and_its_target_untouched(tmp_path, capsys):
    victim = tmp_path / "bashrc"
    victim.write_text("export PATH=/usr/bin\n")
    out = tmp_path / "run"
    out.mkdir()
    (out / LOCK_NAME).symlink_to(victim)
    assert main(["run", str(SIMPLE), "--out", str(out), "--quiet", *SHORT]) == 2
    line = _err_line(capsys)
    assert "symbolic link" in line and LOCK_NAME in line
    assert victim.read_text() == "export PATH=/usr/bin\n"
    assert not (out / "summary.json").exists()


def test_force_over_a_symlinked_figures_dir_removes_the_link_not_its_target(tmp_path, saved_run, capsys):
    elsewhere = tmp_path / "precious"
    elsewhere.mkdir()
    (elsewhere / "thesis.tex").write_text("chapter 1")
    run = _copy_run(saved_run, tmp_path / "run")
    (run / "figures").symlink_to(elsewhere, target_is_directory=True)
    assert main(["run", str(SIMPLE), "--out", str(run), "--force", "--quiet", *SHORT]) == 0
    assert (elsewhere / "thesis.tex").read_text() == "chapter 1"
    assert sorted(p.name for p in elsewhere.iterdir()) == ["thesis.tex"]  # no figure written through it
    assert (run / "figures").is_dir() and not (run / "figures").is_symlink()
    assert (run / "figures" / "distances.png").is_file()


def test_plot_refuses_to_write_through_a_symlinked_figures_dir(tmp_path, saved_run, capsys):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    run = _copy_run(saved_run, tmp_path / "run")
    (run / "figures").symlink_to(elsewhere, target_is_directory=True)
    assert main(["plot", str(run)]) == 2
    assert "symbolic link" in _err_line(capsys)
    assert list(elsewhere.iterdir()) == []


def test_out_inside_another_run_is_refused_and_force_spares_a_nested_run(tmp_path, saved_run, capsys):
    run = _copy_run(saved_run, tmp_path / "run")
    (run / "figures").mkdir()
    assert main(["run", str(SIMPLE), "--out", str(run / "figures"), "--quiet", *SHORT]) == 2
    assert "inside the run directory" in _err_line(capsys)
    # a nested run made before this check existed: --force on the outer run deletes nothing
    nested = _copy_run(saved_run, run / "figures" / "inner")
    assert main(["run", str(SIMPLE), "--out", str(run), "--force", "--quiet", *SHORT]) == 2
    assert "nothing was deleted" in _err_line(capsys)
    assert (nested / "summary.json").is_file() and (run / "summary.json").is_file()


@pytest.mark.parametrize("command", ["replay", "plot"])
def test_replay_and_plot_take_the_run_directory_lock(tmp_path, saved_run, capsys, command):
    run = _copy_run(saved_run, tmp_path / "run")
    with locked_dir(run):  # a 'fleet run --force' is writing here
        assert main([command, str(run)]) == 2
        assert "is in use by another fleet command" in _err_line(capsys)
    assert not (run / "replay.html").exists() and not (run / "figures").exists()
    assert not (run / LOCK_NAME).exists()


def test_plot_of_a_summary_without_agents_is_one_line(tmp_path, saved_run, capsys):
    run = _copy_run(saved_run, tmp_path / "run")
    summary = json.loads((run / "summary.json").read_text())
    del summary["agents"]
    (run / "summary.json").write_text(json.dumps(summary))
    for command in ("plot", "replay"):
        assert main([command, str(run)]) == 2
        assert "'agents'" in _err_line(capsys)


# ------------------------------------------------------------------ header bomb
def _bomb(path: Path, samples: int = 10**9) -> None:
    """A trajectory.npz whose 't' header claims ``samples`` float64 (7.5 GiB) over a few bytes of data."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": (samples,)})
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("t.npy", buf.getvalue() + b"\0" * 64)


@pytest.mark.parametrize("command", ["plot", "replay"])
def test_a_header_claiming_1e9_samples_is_refused_without_allocating(tmp_path, saved_run, command):
    run = _copy_run(saved_run, tmp_path / "run")
    _bomb(run / "trajectory.npz")
    code = (  # 1 GiB of address space above the interpreter: allocating 7.5 GiB would fail loudly
        "import resource, sys\n"
        "from fleet.io.resources import _meminfo\n"
        "from fleet.cli.main import main\n"
        "import fleet.plots, fleet.viewer\n"
        "lim = int(_meminfo('VmSize')) + 2**30\n"
        "resource.setrlimit(resource.RLIMIT_AS, (lim, lim))\n"
        f"sys.exit(main([{command!r}, {str(run)!r}]))\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr and "MemoryError" not in p.stderr
    assert "claims shape (1000000000,)" in p.stderr and len(p.stderr.strip().splitlines()) == 1


# ------------------------------------------------------------------ resources
def _limited(limit_bytes: int):
    def preexec():
        resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))

    return preexec


def test_a_recording_that_cannot_fit_the_address_space_is_refused_up_front(tmp_path):
    """1.4 GB of samples under a 2 GiB address-space cap: refused at check and run, naming record_dt."""
    big = ["--set", "simulation.duration=2000", "--set", "simulation.record_dt=0.001"]  # 2e6 samples x 4 agents
    for cmd in (["check", str(SIMPLE)], ["run", str(SIMPLE), "--out", str(tmp_path / "r"), "--quiet"]):
        p = subprocess.run([sys.executable, "-m", "fleet", *cmd, *big], capture_output=True, text=True,
                           timeout=120, preexec_fn=_limited(2 * 2**30), env={**os.environ, "PYTHONPATH": str(ROOT)})
        assert p.returncode == 2, p.stderr
        assert "simulation.record_dt" in p.stderr and "ulimit -v" in p.stderr
        assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    assert not (tmp_path / "r" / "summary.json").exists()


def test_an_import_failure_under_ulimit_v_is_one_line_exit_1(tmp_path):
    p = subprocess.run([sys.executable, "-m", "fleet", "run", str(SIMPLE), "--out", str(tmp_path / "r"), *SHORT],
                       capture_output=True, text=True, timeout=120, preexec_fn=_limited(400 * 2**20),
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 1, p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "ulimit -v" in p.stderr


def test_a_sweep_of_a_million_combinations_is_refused_before_any_work(tmp_path, capsys):
    values = ",".join(str(i + 1) for i in range(1000))
    out = tmp_path / "sweep"
    assert main(["sweep", str(SIMPLE), "--vary", f"control.b={values}", "--vary", f"control.k={values}",
                 "--out", str(out)]) == 2
    assert "1000000 runs" in _err_line(capsys)
    assert not out.exists()


def test_workers_100000_is_refused(tmp_path, capsys):
    assert main(["sweep", str(SIMPLE), "--workers", "100000", "--out", str(tmp_path / "s")]) == 2
    assert "--workers must be between 1 and" in _err_line(capsys)


def test_a_sweep_directory_whose_runs_is_a_link_is_refused_and_force_removes_the_link_only(tmp_path):
    from fleet.errors import RunDirectoryError
    from fleet.sweep import SweepDir, SweepSpec

    spec = SweepSpec.create(str(SIMPLE), vary=("control.b=10,20",), seeds="0:1", overrides=())
    out = tmp_path / "sweep"
    d = SweepDir.open(out, spec.definition())
    d.record_invocation(spec.definition(), {"runs": 2})
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep.txt").write_text("mine")
    os.rmdir(out / "runs")
    (out / "runs").symlink_to(victim, target_is_directory=True)
    with pytest.raises(RunDirectoryError, match="symbolic link"):
        SweepDir.open(out, spec.definition())
    SweepDir.open(out, spec.definition(), force=True)
    assert (victim / "keep.txt").read_text() == "mine"
    assert (out / "runs").is_dir() and not (out / "runs").is_symlink()


def test_a_sweep_inside_a_run_directory_is_refused(tmp_path, saved_run, capsys):
    run = _copy_run(saved_run, tmp_path / "run")
    assert main(["sweep", str(SIMPLE), "--out", str(run / "figures" / "sweep")]) == 2
    assert "inside the run directory" in _err_line(capsys)
    assert not (run / "figures").exists()


def test_only_what_a_force_deletes_is_refused_as_nested(tmp_path, saved_run, capsys):
    from fleet.cli.outdir import SWEEP_RESULTS, refuse_nested
    from fleet.errors import RunDirectoryError
    from fleet.sweep.table import OURS

    assert SWEEP_RESULTS == OURS
    run = _copy_run(saved_run, tmp_path / "run")
    refuse_nested(run / "notes" / "another_run")  # --force on run deletes only its results: fine
    for inside in ("figures", "replay.html", "summary.json"):
        with pytest.raises(RunDirectoryError, match="inside the run directory"):
            refuse_nested(run / inside / "x")
