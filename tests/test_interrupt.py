"""SIGTERM is handled like Ctrl-C (fleet.cli.interrupt): a terminated `fleet run` saves its partial
run with status "interrupted" and exits 1, without a traceback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from helpers import PAPER_SIMPLE, REPO

from fleet.cli.interrupt import sigterm_as_interrupt
from fleet.io.dirlock import LOCK_NAME

# `fleet run` through fleet.cli.main, with the simulation's progress callback wrapped so
# that the test knows when the time loop runs (a file appears): no guess from CPU time.
# Everything else (signal handler, saving, exit code) is the command's own code.
RUN_WITH_MARKER = """
import sys
from pathlib import Path
import fleet.loop.simulation as simulation

real, marker = simulation.simulate, Path(sys.argv[1])

def simulate(sc, *, progress=None, on_sample=None):
    def tick(t):
        if t > 0 and not marker.exists():
            marker.touch()
        if progress is not None:
            progress(t)
    return real(sc, progress=tick, on_sample=on_sample)

simulation.simulate = simulate
from fleet.cli.main import main
sys.exit(main(sys.argv[2:]))
"""


def test_sigterm_during_fleet_run_saves_the_partial_run(tmp_path):
    out, marker = tmp_path / "run", tmp_path / "started"
    cmd = [sys.executable, "-c", RUN_WITH_MARKER, str(marker), "run", str(PAPER_SIMPLE), "--out", str(out),
           "--quiet", "--no-plots", "--set", "simulation.duration=1000"]  # fmt: skip
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        deadline = time.monotonic() + 90  # a hang guard, not a speed limit
        while time.monotonic() < deadline and not marker.exists() and p.poll() is None:
            time.sleep(0.05)
        assert marker.exists(), p.communicate(timeout=30)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=90)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 1, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert "interrupted" in err and f"partial results saved in {out}" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted"
    assert 0 < s["sim_time_s"] < 1000
    with np.load(out / "trajectory.npz") as z:
        assert len(z["t"]) >= 2 and z["t"][-1] <= s["sim_time_s"] + 1e-9
    assert not (out / LOCK_NAME).exists()


def test_the_handler_is_restored_and_raises_keyboardinterrupt():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
        with sigterm_as_interrupt():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # interrupted by the signal at once
    assert signal.getsignal(signal.SIGTERM) is before


def test_outside_the_main_thread_it_changes_nothing():
    seen = []

    def worker():
        with sigterm_as_interrupt():
            seen.append(signal.getsignal(signal.SIGTERM))

    before = signal.getsignal(signal.SIGTERM)
    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert seen == [before]
