"""Entries of a run or sweep directory removed or refused without following symbolic links.

A link inside a result directory (``figures -> ~/thesis``, ``runs -> /``) must
never make ``fleet`` write or delete where it points: :func:`remove_entry`
removes the link itself, and a real directory with :func:`shutil.rmtree`,
which on Linux works on file descriptors and does not follow links met on the
way (``shutil.rmtree.avoids_symlink_attacks``); :func:`refuse_links` refuses a
directory whose result entries are links before anything is written there.
"""

from __future__ import annotations

import os
import shutil
import stat
from collections.abc import Iterable
from pathlib import Path

from ..errors import RunDirectoryError


def remove_entry(path: Path, option: str = "--force") -> None:
    """Remove a file, a link (the link, never its target) or a directory tree (links inside not followed).

    Raises:
        RunDirectoryError: the entry cannot be removed (permission, busy).
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    try:
        if stat.S_ISDIR(st.st_mode):
            shutil.rmtree(path)
        else:
            os.unlink(path)
    except OSError as exc:
        raise RunDirectoryError(f"{option} cannot remove '{path}': {exc.strerror or exc}") from None


def refuse_links(d: Path, names: Iterable[str], what: str) -> None:
    """Refuse ``d`` if one of its entries ``names`` is a symbolic link (fleet would write through it).

    Raises:
        RunDirectoryError: naming the link and where it points.
    """
    for name in names:
        p = d / name
        if os.path.islink(p):
            raise RunDirectoryError(
                f"'{p}' in the {what} is a symbolic link (to '{os.readlink(p)}'); fleet never writes through a "
                "link in a result directory: remove it (or pass --force, which removes the link only)"
            )
