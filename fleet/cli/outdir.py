"""The output directory of ``fleet run``: created, writable, and never silently overwritten."""

from __future__ import annotations

import shutil
from pathlib import Path

from ..errors import RunDirectoryError


def prepare_out_dir(out: Path, force: bool) -> None:
    """Create ``out``; refuse to overwrite a directory holding anything unless ``force``.

    ``out`` must be writable (exit 2 otherwise, before any run); its lock file
    (:mod:`fleet.io.dirlock`) does not count as content.
    """
    from ..io.atomic import check_output_dir
    from ..io.dirlock import visible_entries

    check_output_dir(out)
    if visible_entries(out):
        if not force:
            raise RunDirectoryError(f"--out '{out}' is not empty; choose a new directory or pass --force")
        for child in ("summary.json", "trajectory.npz", "replay.html", "figures"):
            c = out / child
            if c.is_dir():
                shutil.rmtree(c)
            elif c.exists():
                c.unlink()
    out.mkdir(parents=True, exist_ok=True)
