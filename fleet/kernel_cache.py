"""Where Numba caches fleet's compiled kernels: one directory per version of their sources.

Numba keys a cached kernel on the modification time and size of the file that defines it, and of
that file only. fleet's fused kernels inline kernels of other files and read structref types
defined elsewhere (:mod:`fleet.mathematics.bound_call`), so after an update that changes one of
those other files a cached kernel would keep running its old machine code: stale results, or a
segmentation fault when a structref's layout changed (seen on this project's machine after a
merge: ``fleet bench --case ur5_fleet_bodies`` died with SIGSEGV until the cache was deleted).

So, unless ``NUMBA_CACHE_DIR`` is set (then the user chose, and owns, the cache), :func:`configure`
points Numba at ``<cache root>/numba-<digest>``, the digest (SHA-256, 16 hex digits) of every
fleet source file that mentions Numba, with its path: any change to any of them starts a fresh
cache, and no compiled code outlives the sources it was compiled from. The cache root is
``fleet/__pycache__`` when writable (other ``numba-*`` directories there, older versions', are
removed), else ``$XDG_CACHE_HOME/fleet`` (default ``~/.cache/fleet``). It is set through the
environment (``NUMBA_CACHE_DIR``) before Numba is imported, so processes fleet starts (Dask
workers, the live viewer's drawer) use the same cache; if Numba was imported already, its
``config.CACHE_DIR`` is set too.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
PREFIX = "numba-"


def source_digest(package: Path = PACKAGE) -> str:
    """SHA-256 (16 hex digits) of the relative path and bytes of every ``*.py`` under ``package`` that
    mentions ``numba`` (the files whose code Numba may compile or inline)."""
    h = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        data = path.read_bytes()
        if b"numba" in data:
            h.update(path.relative_to(package).as_posix().encode() + b"\0" + data + b"\0")
    return h.hexdigest()[:16]


def _writable(directory: Path) -> bool:
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / f".probe-{os.getpid()}"
        probe.touch()
        probe.unlink()
        return True
    except OSError:
        return False


def cache_root(package: Path = PACKAGE) -> Path:
    """Where fleet keeps what it computes once per version: the package's ``__pycache__`` when writable,
    else ``$XDG_CACHE_HOME/fleet`` (default ``~/.cache/fleet``)."""
    local = package / "__pycache__"
    if _writable(local):
        return local
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "fleet"


def cache_dir(package: Path = PACKAGE, digest: str | None = None) -> Path:
    """``<cache root>/numba-<digest>`` (module docstring); removes other versions' directories in the
    package's own ``__pycache__``."""
    name = PREFIX + (digest or source_digest(package))
    root = cache_root(package)
    if root == package / "__pycache__":
        for old in root.glob(PREFIX + "*"):
            if old.name != name and old.is_dir():
                shutil.rmtree(old, ignore_errors=True)
    return root / name


def configure() -> Path | None:
    """Point Numba's cache at :func:`cache_dir` unless ``NUMBA_CACHE_DIR`` is set (returns the directory
    used, or None when the user's ``NUMBA_CACHE_DIR`` stands). Never raises: a cache that cannot be
    placed leaves Numba's default."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    try:
        where = cache_dir()
    except OSError:
        return None
    os.environ["NUMBA_CACHE_DIR"] = str(where)
    numba = sys.modules.get("numba")
    if numba is not None:  # imported before fleet: its config read the environment already
        numba.config.CACHE_DIR = str(where)
    return where
