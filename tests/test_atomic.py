"""Result files are atomic (fleet.io.atomic): a full disk or a failing writer leaves nothing
partial under a result's name, and the command says so in one line with exit 1; an
unwritable --out (under a file, read-only, not permitted) is refused with exit 2 first.

The full disk is real where the tests may mount a 200 kB tmpfs (root), and everywhere a
per-process file-size limit (RLIMIT_FSIZE) that makes the kernel refuse writes mid-file.
"""

from __future__ import annotations

import errno
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from helpers import PAPER_SIMPLE, REPO

from fleet.cli.main import main
from fleet.errors import OutputWriteError, RunDirectoryError
from fleet.io.atomic import TMP_SUFFIX, atomic_write, atomic_write_text, check_output_dir

SHORT = ["--set", "simulation.duration=0.5", "--set", "simulation.dt=0.002", "--set", "simulation.record_dt=0.01"]
# about 290 kB of trajectory.npz: more than the 200 kB disks below
LONG_RECORD = ["--set", "simulation.duration=1.5", "--set", "simulation.dt=0.002",
               "--set", "simulation.record_dt=0.002"]  # fmt: skip
PNG_END = b"IEND\xaeB`\x82"


def _leftovers(d: Path) -> list[Path]:
    return [p for p in d.rglob("*") if p.name.endswith(TMP_SUFFIX)]


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fleet: error: "), err
    assert "Traceback" not in err
    return lines[0]


# ------------------------------------------------------------------ the helper
def test_a_writer_that_fails_midway_leaves_the_old_file_and_no_temp(tmp_path):
    target = atomic_write_text(tmp_path / "summary.json", '{"old": true}\n')

    def half_then_full(f):
        f.write(b'{"new": ')
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(OutputWriteError, match=r"cannot write '.*summary.json': No space left on device"):
        atomic_write(target, half_then_full)
    assert target.read_text() == '{"old": true}\n'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_an_interrupted_writer_leaves_no_file_at_all(tmp_path):
    def interrupted(f):
        f.write(b"x" * 1000)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(tmp_path / "trajectory.npz", interrupted)
    assert list(tmp_path.iterdir()) == []


def test_an_atomic_file_gets_the_usual_permissions(tmp_path):
    umask = os.umask(0o022)
    os.umask(umask)
    p = atomic_write_text(tmp_path / "a.txt", "x")
    assert p.stat().st_mode & 0o777 == 0o666 & ~umask


# ------------------------------------------------------------------ full disks
def _limited_fsize(limit: int):
    def preexec():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit then fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return preexec


def _fleet(*args, preexec=None, timeout=120):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    return subprocess.run(
        [sys.executable, "-m", "fleet", *map(str, args)],
        capture_output=True, text=True, cwd=REPO, env=env, timeout=timeout, preexec_fn=preexec,
    )  # fmt: skip


def test_a_file_size_limit_mid_trajectory_leaves_no_partial_file(tmp_path):
    """The kernel refuses the write of trajectory.npz after 200 kB (EFBIG): exit 1, one
    line naming the file, no trajectory.npz, no summary.json, no temp file."""
    out = tmp_path / "run"
    proc = _fleet("run", PAPER_SIMPLE, "--out", out, "--quiet", "--no-plots", *LONG_RECORD,
                  preexec=_limited_fsize(200_000))  # fmt: skip
    assert proc.returncode == 1, proc.stderr
    line = _one_line(proc.stderr)
    assert f"cannot write '{out / 'trajectory.npz'}'" in line and "nothing partial" in line
    assert sorted(p.name for p in out.iterdir()) == []  # not even the lock file


@pytest.fixture
def small_disk(tmp_path):
    """A 200 kB tmpfs at tmp_path/disk (needs root and permission to mount)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a small tmpfs needs root")
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mnt)], capture_output=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_full_disk_mid_trajectory(small_disk):
    out = small_disk / "run"
    proc = _fleet("run", PAPER_SIMPLE, "--out", out, "--quiet", "--no-plots", *LONG_RECORD)
    assert proc.returncode == 1, proc.stderr
    line = _one_line(proc.stderr)
    assert f"cannot write '{out / 'trajectory.npz'}': No space left on device" in line
    assert list(out.iterdir()) == []
    assert shutil.disk_usage(small_disk).used < 50_000  # the temp file was removed as well


@pytest.mark.slow  # six figures drawn in a subprocess
def test_a_disk_that_fills_up_with_the_figures(small_disk):
    """The run's own files fit, the figures do not: exit 1, and every figure that is
    there is a whole PNG (none cut off), no temp file."""
    out = small_disk / "run"
    proc = _fleet("run", PAPER_SIMPLE, "--out", out, "--quiet", *SHORT)
    assert proc.returncode == 1, proc.stderr
    line = _one_line(proc.stderr)
    assert "No space left on device" in line and "/figures/" in line
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"
    with np.load(out / "trajectory.npz") as z:
        assert len(z["t"]) == 51
    pngs = sorted((out / "figures").iterdir())
    assert all(p.suffix == ".png" and p.read_bytes().endswith(PNG_END) for p in pngs), pngs
    assert _leftovers(out) == []


# ------------------------------------------------------------- unusable --out
@pytest.fixture
def read_only_dir(tmp_path):
    """A directory this process cannot write: a read-only tmpfs as root, else mode 0555."""
    d = tmp_path / "ro"
    d.mkdir()
    if os.geteuid() == 0:
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(d)], capture_output=True)
        if proc.returncode != 0:
            pytest.skip("root writes anywhere, and no read-only tmpfs can be mounted here")
        try:
            yield d
        finally:
            subprocess.run(["umount", "-l", str(d)], check=False)
    else:
        d.chmod(0o555)
        try:
            yield d
        finally:
            d.chmod(0o755)


def test_check_output_dir_names_what_is_wrong(tmp_path, read_only_dir):
    (tmp_path / "file").write_text("")
    with pytest.raises(RunDirectoryError, match=r"--out '.*file/run' is under '.*file', which is a file"):
        check_output_dir(tmp_path / "file" / "run")
    with pytest.raises(RunDirectoryError, match=r"--out '.*file' is a file, not a directory"):
        check_output_dir(tmp_path / "file")
    with pytest.raises(RunDirectoryError, match="cannot be written: Read-only file system|Permission denied"):
        check_output_dir(read_only_dir / "run")
    assert check_output_dir(tmp_path / "a" / "b").is_dir()


def test_run_into_unwritable_out_exits_2_before_running(tmp_path, read_only_dir, capsys):
    (tmp_path / "file").write_text("")
    for out, what in [(tmp_path / "file" / "run", "which is a file"), (read_only_dir / "run", "cannot be written")]:
        code = main(["run", str(PAPER_SIMPLE), "--out", str(out), "--quiet", "--no-plots", *SHORT])
        assert code == 2
        line = _one_line(capsys.readouterr().err)
        assert f"--out '{out}'" in line and what in line


def test_replay_and_sweep_into_unwritable_out_exit_2(tmp_path, read_only_dir, capsys):
    run = tmp_path / "run"
    assert main(["run", str(PAPER_SIMPLE), "--out", str(run), "--quiet", "--no-plots", *SHORT]) == 0
    (tmp_path / "file").write_text("")
    cases = [
        ["replay", str(run), "--out", str(tmp_path / "file" / "r.html")],
        ["replay", str(run), "--out", str(read_only_dir / "r.html")],
        ["replay", str(run), "--out", str(tmp_path)],  # a directory, not a file name
        ["sweep", str(PAPER_SIMPLE), "--out", str(tmp_path / "file" / "sw"), "--quiet", *SHORT],
        ["sweep", str(PAPER_SIMPLE), "--out", str(read_only_dir / "sw"), "--quiet", *SHORT],
    ]
    for argv in cases:
        assert main(argv) == 2, argv
        line = _one_line(capsys.readouterr().err)
        assert "--out '" in line, line
    assert not (run / "replay.html").exists()


def test_a_saved_run_reads_back_whole(tmp_path):
    """The npz written through a file object is an ordinary, complete npz archive."""
    out = tmp_path / "run"
    assert main(["run", str(PAPER_SIMPLE), "--out", str(out), "--quiet", "--no-plots", *SHORT]) == 0
    assert zipfile.ZipFile(out / "trajectory.npz").testzip() is None
    assert sorted(p.name for p in out.iterdir()) == ["summary.json", "trajectory.npz"]


def test_a_replay_that_does_not_fit_leaves_no_page(tmp_path, small_disk, capsys):
    """`fleet replay` onto a disk too small for the page (it embeds the Meshcat viewer):
    exit 1, one line, no replay.html (and no temp file) on that disk."""
    run = tmp_path / "run"
    assert main(["run", str(PAPER_SIMPLE), "--out", str(run), "--quiet", "--no-plots", *SHORT]) == 0
    page = small_disk / "replay.html"
    assert main(["replay", str(run), "--out", str(page)]) == 1
    line = _one_line(capsys.readouterr().err)
    assert f"cannot write '{page}': No space left on device" in line
    assert list(small_disk.iterdir()) == []
