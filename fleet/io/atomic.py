"""Atomic result files: a file under its final name is always complete.

Every result ``fleet`` writes (``summary.json``, ``trajectory.npz``, figures,
``replay.html``, sweep tables) goes through :func:`atomic_write`: the bytes go
to a temporary file in the same directory (``.<name>.<random>.tmp``), which is
flushed and ``fsync``-ed, then renamed over the final name with
:func:`os.replace` (atomic on POSIX within one file system), and the directory
is ``fsync``-ed so the rename itself survives a crash. When anything fails
(a full disk, a quota, an I/O error, an exception of the writer, Ctrl-C) the
temporary file is removed and the final name keeps its previous content, or
stays absent.

A failing write raises :class:`~fleet.errors.OutputWriteError` (exit code 1:
a fault while saving, not bad input) naming the file and the system's reason.
:func:`check_output_dir` is the check made *before* a run starts, so that an
unusable ``--out`` (under a file, read-only, not permitted) is bad input
(exit code 2) and costs no simulation.
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

from ..errors import OutputWriteError, RunDirectoryError

TMP_SUFFIX = ".tmp"
_UMASK = os.umask(0o022)
os.umask(_UMASK)  # read once: mkstemp makes 0600 files, results get the usual 0666 & ~umask


def atomic_write(path: str | Path, write: Callable[[IO[bytes]], object]) -> Path:
    """Write a file atomically: ``write(f)`` fills a binary temp file, which then replaces ``path``.

    Args:
        path: the final file name; its directory must exist.
        write: called once with the open temporary file (binary mode).

    Returns:
        ``path`` as a :class:`~pathlib.Path`.

    Raises:
        OutputWriteError: the file system refused (ENOSPC, EROFS, EIO, ...);
            nothing is left under ``path`` that was not there before.
    """
    path = Path(path)
    try:
        with _temporary(path) as (f, tmp):
            write(f)
            f.flush()
            os.fsync(f.fileno())
            os.replace(tmp, path)
    except OSError as exc:
        raise write_failure(path, exc) from exc
    _fsync_dir(path.parent)
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """:func:`atomic_write` of ``data``."""
    return atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: str | Path, text: str) -> Path:
    """:func:`atomic_write` of ``text`` encoded as UTF-8."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def write_failure(path: Path, exc: OSError) -> OutputWriteError:
    """The error for a failed write of ``path``, with a hint for the usual causes."""
    reason = exc.strerror or str(exc)
    hint = {
        errno.ENOSPC: "free some space or choose another --out",
        errno.EDQUOT: "free some space or choose another --out",
        errno.EFBIG: "the file is larger than this file system or process allows",
        errno.EROFS: "the file system is read-only; choose another --out",
        errno.EACCES: "no permission to write there; choose another --out",
    }.get(exc.errno or 0, "check the disk and choose another --out if needed")
    return OutputWriteError(f"cannot write '{path}': {reason} ({hint}); nothing partial was left under that name")


def check_output_dir(path: str | Path, option: str = "--out") -> Path:
    """Create the directory ``path`` (and parents) and prove it is writable by writing a probe file.

    Raises:
        RunDirectoryError: ``path`` or one of its parents is a file, or the
            directory cannot be created or written (read-only, permission);
            the message names the path and the system's reason.
    """
    p = Path(path)
    blocker = next((a for a in (p, *p.parents) if a.exists() and not a.is_dir()), None)
    if blocker is not None:
        where = "is a file" if blocker == p else f"is under '{blocker}', which is a file"
        raise RunDirectoryError(f"{option} '{p}' {where}, not a directory; choose a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=p, prefix=".fleet-probe."):
            pass
    except OSError as exc:
        raise RunDirectoryError(
            f"{option} '{p}' cannot be written: {exc.strerror or exc}; choose a writable directory"
        ) from None
    return p


@contextlib.contextmanager
def _temporary(path: Path) -> Iterator[tuple[IO[bytes], str]]:
    """A temp file beside ``path``; removed unless it was renamed away."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TMP_SUFFIX)
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o666 & ~_UMASK)
            yield f, tmp
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _fsync_dir(d: Path) -> None:
    """Make a rename in ``d`` durable (best effort: some file systems refuse to fsync a directory)."""
    with contextlib.suppress(OSError):
        fd = os.open(d, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
