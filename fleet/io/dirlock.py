"""One command at a time per output directory: an advisory lock held while writing.

``fleet run`` and ``fleet sweep`` hold ``DIR/.fleet.lock`` from before they
look at ``DIR`` until they have written their last file; a second command on
the same directory is refused at once (exit code 2) with the holder named
(process id, host, command line, start time), instead of both writing and
one result being silently lost.

The lock is :func:`fcntl.flock` on the lock file (the standard library; no
extra dependency). The kernel drops it when the holder exits in any way, so a
killed run never leaves a stale lock: its left-over lock file is simply
locked again by the next command. The holder removes the file when it
releases the lock; a command that opened the file just before it was removed
notices (the inode it locked is no longer the one under the name) and tries
again. Local file systems only: ``flock`` is not reliable on some network
file systems.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import json
import os
import socket
import stat
import sys
from collections.abc import Iterator
from pathlib import Path

from ..errors import RunDirectoryError
from .atomic import check_output_dir

LOCK_NAME = ".fleet.lock"
_ATTEMPTS = 20  # retries when the lock file is replaced under us (only ever a handful)


@contextlib.contextmanager
def locked_dir(path: str | Path, option: str = "--out") -> Iterator[Path]:
    """Create the directory ``path`` if needed and hold its lock for the ``with`` block.

    Raises:
        RunDirectoryError: ``path`` is unusable (see :func:`fleet.io.atomic.check_output_dir`)
            or another command holds its lock (the message names it).
    """
    d = check_output_dir(path, option)
    lock = d / LOCK_NAME
    fd = _acquire(lock, option, d)
    try:
        _write_holder(fd)
        yield d
    finally:
        with contextlib.suppress(OSError):
            lock.unlink()
        os.close(fd)


def holder(lock: Path) -> dict | None:
    """Who holds (or last held) ``lock``: the JSON its holder wrote, or None.

    Read without following a symbolic link and at most 64 kB (a lock file
    replaced by a link to ``/dev/zero`` or a FIFO neither hangs nor fills memory).
    """
    try:
        fd = os.open(lock, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        info = json.loads(os.read(fd, 65536))
        return info if isinstance(info, dict) else None
    except (OSError, ValueError):
        return None
    finally:
        os.close(fd)


def _acquire(lock: Path, option: str, d: Path) -> int:
    for _ in range(_ATTEMPTS):
        try:  # never through a symbolic link: a lock linked to ~/.bashrc must not truncate it
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            if exc.errno == errno.ELOOP or os.path.islink(lock):
                raise RunDirectoryError(
                    f"{option} '{d}': the lock file '{lock}' is a symbolic link (to '{os.readlink(lock)}'); fleet "
                    "never writes through a link in a run directory: remove the link and run again"
                ) from None
            raise RunDirectoryError(f"{option} '{d}': cannot create the lock file '{lock}': {exc.strerror}") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise RunDirectoryError(f"{option} '{d}': the lock file '{lock}' is not a regular file; remove it")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise RunDirectoryError(_busy_message(option, d, holder(lock))) from None
        try:
            same = os.lstat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)  # the previous holder removed the file after we opened it: lock the new one
    raise RunDirectoryError(f"{option} '{d}': could not lock '{lock}' (it keeps being replaced)")


def _busy_message(option: str, d: Path, info: dict | None) -> str:
    if not info:
        who = "another fleet command (it has just started)"
    else:
        who = (
            f"another fleet command (pid {info.get('pid')} on {info.get('host')}, "
            f"started {info.get('started')}: {info.get('command')})"
        )
    return (
        f"{option} '{d}' is in use by {who}; wait for it to finish or choose another directory"
    )


def _write_holder(fd: int) -> None:
    info = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command": " ".join(["fleet", *sys.argv[1:]]),
    }
    with contextlib.suppress(OSError):  # best effort: a full disk must not stop the run here
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)


@contextlib.contextmanager
def locked_run(run_dir: str | Path, writes_into: bool = True) -> Iterator[Path]:
    """Hold the lock of an existing run directory (``fleet plot``, ``fleet replay``), never creating it.

    A ``fleet run --force`` on the same directory then waits its turn: it is
    refused while the replay or the figures are written, and vice versa. A
    command that only reads the run (``writes_into=False``: a replay to an
    ``--out`` elsewhere) reads a directory it cannot write without the lock
    (it cannot hold one there, and no ``fleet run`` of its user can rewrite it).
    """
    d = Path(run_dir)
    if not d.is_dir():
        raise RunDirectoryError(f"run directory '{d}' does not exist")
    if not writes_into and not os.access(d, os.W_OK):
        yield d
        return
    with locked_dir(d, "RUN_DIR") as held:
        yield held


def visible_entries(d: Path) -> list[Path]:
    """The entries of ``d`` other than its lock file (left over by a killed command)."""
    return [c for c in d.iterdir() if c.name != LOCK_NAME]
