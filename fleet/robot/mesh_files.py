"""Mesh files checked before a loader sees them: present, not empty, a mesh, and small enough.

Pinocchio (through coal and assimp) reports a missing, empty or corrupt mesh as
``Argument geometry_model should be a GeometryModel`` (the overload it fell
back to), names neither the mesh nor the reason, and prints its own line on
stdout; a 2-million-triangle mesh keeps it busy for a minute and gigabytes.
:func:`mesh_file_problem` looks at the file's size and first bytes only, in
constant time and memory:

- empty, not a regular file, unreadable;
- larger than :data:`MAX_MESH_BYTES`;
- binary STL: the triangle count of its header (bytes 80-84) must match the
  size (84 + 50 n bytes) and stay below :data:`MAX_TRIANGLES`; ASCII STL
  starts with ``solid``; COLLADA (``.dae``) is XML; OBJ is text;
  other formats are left to the loader.

:func:`quiet_stdout` silences a C++ loader's own prints on file descriptors 1 and 2.
"""

from __future__ import annotations

import contextlib
import os
import stat
import struct
import sys
from collections.abc import Iterator
from pathlib import Path

MAX_MESH_BYTES = 50_000_000  # [bytes] a 1-million-triangle binary STL; arms' meshes are < 5 MB
MAX_TRIANGLES = 1_000_000  # triangles of one mesh (a stand-in capsule or a drawing needs far fewer)
_HEAD = 4096


def mesh_file_problem(path: str | os.PathLike) -> str | None:
    """Why ``path`` cannot be a usable mesh (module docstring), or None; reads at most 4 kB."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        return "the file does not exist"
    except OSError as exc:
        return f"the file cannot be read ({exc.strerror or exc})"
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            return "it is not a regular file"
        head = os.read(fd, _HEAD)
    except OSError as exc:
        return f"the file cannot be read ({exc.strerror or exc})"
    finally:
        os.close(fd)
    size = st.st_size
    if size == 0:
        return "the file is empty"
    if size > MAX_MESH_BYTES:
        cap = MAX_MESH_BYTES / 1e6
        return f"the file is {size / 1e6:.0f} MB, more than the {cap:.0f} MB a mesh may have; decimate it"
    return _format_problem(p.suffix.lower(), head, size)


def _format_problem(suffix: str, head: bytes, size: int) -> str | None:
    if suffix == ".stl":
        return _stl_problem(head, size)
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    if suffix == ".dae" and not (text.startswith(b"<?xml") or text.startswith(b"<COLLADA")):
        return "it is not a COLLADA (.dae) file: it does not start with XML"
    if suffix == ".obj" and b"\x00" in head:
        return "it is not an OBJ file: it holds binary bytes"
    return None


def _stl_problem(head: bytes, size: int) -> str | None:
    if len(head) >= 84:
        (n,) = struct.unpack_from("<I", head, 80)
        if 84 + 50 * n == size:  # binary STL
            if n == 0:
                return "the STL file holds no triangle"
            if n > MAX_TRIANGLES:
                return f"the STL file has {n} triangles, more than {MAX_TRIANGLES}; decimate it"
            return None
    if head.lstrip().lower().startswith(b"solid") and b"\x00" not in head:
        triangles = size // 250  # an ASCII facet takes at least ~250 bytes
        if triangles > MAX_TRIANGLES:
            return f"the ASCII STL file has about {triangles} triangles, more than {MAX_TRIANGLES}; decimate it"
        return None
    return "it is not an STL file: neither a binary header whose triangle count matches its size nor ASCII 'solid'"


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Send what C/C++ code prints on file descriptors 1 and 2 to /dev/null for the ``with`` block
    (assimp's ``Caught: Mesh ... could not be found``, Eigen's ``too many iterations in Jacobi
    transform`` on a mesh of NaN vertices); Python exceptions still propagate."""
    saved: list[tuple[int, int]] = []
    try:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(AttributeError, ValueError, OSError):
                stream.flush()
        for fd in (1, 2):
            saved.append((fd, os.dup(fd)))
    except OSError:
        for _fd, copy in saved:
            os.close(copy)
        yield
        return
    try:
        with open(os.devnull, "wb") as null:
            for fd, _ in saved:
                os.dup2(null.fileno(), fd)
        yield
    finally:
        for fd, copy in saved:
            os.dup2(copy, fd)
            os.close(copy)
