"""Reading input files a user names (scenarios, URDFs) without hanging or exhausting memory.

A path given by a user may be a FIFO (opening it blocks until a writer comes,
reading it blocks forever), a character device such as ``/dev/zero`` (endless
bytes, size 0 to ``stat``) or a huge file. :func:`read_regular_file` opens the
path without blocking, refuses anything but a regular file (symbolic links to
regular files are followed), and reads at most ``max_bytes`` bytes, so neither
case can hang or fill the memory. The file is read once: what is checked is
what is parsed (no second ``open`` that could meet a different file).
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from pathlib import Path

from ..errors import FleetError

_KINDS = {
    stat.S_IFIFO: "a FIFO (named pipe)",
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
    stat.S_IFSOCK: "a socket",
    stat.S_IFDIR: "a directory",
}


def file_kind(mode: int) -> str:
    """A readable name of the file type in ``st_mode`` (e.g. ``"a FIFO (named pipe)"``)."""
    return _KINDS.get(stat.S_IFMT(mode), "not a regular file")


def read_regular_file(
    path: str | os.PathLike, *, max_bytes: int, what: str, error: Callable[[str], FleetError]
) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` bytes.

    Args:
        path: the file.
        max_bytes: size cap [bytes]; a larger file is refused, not truncated.
        what: what the file should be, for messages (e.g. ``"a scenario"``).
        error: builds the exception from a message (it names the file itself).

    Raises:
        FleetError: from ``error``: missing, unreadable, not a regular file, or
            larger than ``max_bytes``.
    """
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(Path(path), flags)
    except FileNotFoundError:
        raise error("file does not exist") from None
    except IsADirectoryError:
        raise error(f"is a directory, not {what} file") from None
    except PermissionError:
        raise error("file cannot be read (permission denied)") from None
    except OSError as exc:
        raise error(f"file cannot be read: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise error(f"is a directory, not {what} file")
        if not stat.S_ISREG(st.st_mode):
            raise error(f"is {file_kind(st.st_mode)}, not a regular file; {what} must be a regular file")
        if st.st_size > max_bytes:
            raise error(f"file is {st.st_size} bytes; {what} file is at most {max_bytes} bytes")
        os.set_blocking(fd, True)
        data = _read_at_most(fd, max_bytes + 1)  # the file may have grown since fstat
    except OSError as exc:
        raise error(f"file cannot be read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if len(data) > max_bytes:
        raise error(f"file is more than {max_bytes} bytes; {what} file is at most {max_bytes} bytes")
    return data


def _read_at_most(fd: int, n: int) -> bytes:
    """Up to ``n`` bytes of an open file descriptor, looping over short reads until EOF."""
    chunks, left = [], n
    while left > 0:
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            break
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)
