"""One command per output directory (fleet.io.dirlock): a second `fleet run` on an --out in use
is refused with exit 2 naming the holder, and nothing of the first run is lost."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest
from helpers import PAPER_SIMPLE, REPO

from fleet.cli.main import main
from fleet.errors import RunDirectoryError
from fleet.io.dirlock import LOCK_NAME, holder, locked_dir

SHORT = ["--set", "simulation.duration=0.5", "--set", "simulation.dt=0.002", "--set", "simulation.record_dt=0.01"]


def test_the_lock_excludes_a_second_holder_and_is_removed_after(tmp_path):
    d = tmp_path / "out"
    with locked_dir(d):
        info = holder(d / LOCK_NAME)
        assert info["pid"] == os.getpid()
        busy = rf"--out '{d}' is in use by another fleet command \(pid {os.getpid()}"
        with pytest.raises(RunDirectoryError, match=busy), locked_dir(d):
            pass  # pragma: no cover - refused
    assert list(d.iterdir()) == []
    with locked_dir(d):  # free again
        pass


def test_a_stale_lock_file_of_a_killed_command_is_no_obstacle(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / LOCK_NAME).write_text(json.dumps({"pid": 999999, "host": "gone"}))  # nobody holds it
    assert main(["run", str(PAPER_SIMPLE), "--out", str(out), "--quiet", "--no-plots", *SHORT]) == 0
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"
    assert not (out / LOCK_NAME).exists()


def test_a_second_run_on_the_same_out_gets_exit_2_and_the_first_one_its_result(tmp_path, capsys):
    """A `fleet run` subprocess holds --out (seen by its lock file); a second run on the
    same --out, with or without --force, exits 2 at once naming it; the first one finishes
    with exit 0 and a complete result."""
    out = tmp_path / "run"
    first = subprocess.Popen(
        [sys.executable, "-m", "fleet", "run", str(PAPER_SIMPLE), "--out", str(out), "--quiet", "--no-plots",
         "--set", "simulation.duration=6", "--set", "simulation.record_dt=0.05"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60  # a hang guard, not a speed limit
        while time.monotonic() < deadline and (holder(out / LOCK_NAME) or {}).get("pid") != first.pid:
            assert first.poll() is None, first.communicate()
            time.sleep(0.05)
        for extra in ([], ["--force"]):
            code = main(["run", str(PAPER_SIMPLE), "--out", str(out), "--quiet", "--no-plots", *SHORT, *extra])
            err = capsys.readouterr().err
            assert code == 2, err
            assert err.count("\n") == 1 and "Traceback" not in err
            assert f"--out '{out}' is in use by another fleet command (pid {first.pid} on " in err
            assert "fleet run" in err
        _, err = first.communicate(timeout=300)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 0, err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["sim_time_s"] == pytest.approx(6.0)
    assert sorted(p.name for p in out.iterdir()) == ["summary.json", "trajectory.npz"]
