"""The output directory of ``fleet run``: created, writable, and never silently overwritten.

Symbolic links inside a run directory are never followed for writing or
deleting: ``--force`` removes a link itself, never what it points to, and
:func:`shutil.rmtree` (file-descriptor based on Linux, safe against links
swapped in while it runs) removes the real directories. A run directory is
never put inside another run (or sweep) directory, and ``--force`` never
deletes a run nested in the one it replaces.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from ..errors import RunDirectoryError
from ..io.nofollow import remove_entry

#: Files that mark a directory as a run (``fleet run``) or a sweep (``fleet sweep``).
RUN_MARKERS = ("summary.json", "trajectory.npz")
SWEEP_MARKERS = ("sweep.json", "results.jsonl")
RESULTS = ("summary.json", "trajectory.npz", "replay.html", "figures")  # what --force on a run deletes
#: what --force on a sweep deletes (fleet.sweep.table.OURS; not imported: fleet.sweep pulls in Dask)
SWEEP_RESULTS = ("sweep.json", "results.jsonl", "results.csv", "results.parquet", "runs", "summary.png")


def holds_run(d: Path) -> str | None:
    """``"run"`` or ``"sweep"`` when directory ``d`` holds one (or a fleet command works in it), else None."""
    from ..io.dirlock import LOCK_NAME

    if any(os.path.lexists(d / m) for m in RUN_MARKERS):
        return "run"
    if any(os.path.lexists(d / m) for m in SWEEP_MARKERS):
        return "sweep"
    if os.path.lexists(d / LOCK_NAME):
        return "run"
    return None


def refuse_nested(out: Path, option: str = "--out") -> None:
    """Refuse an output directory inside what a ``--force`` on an enclosing run or sweep directory
    deletes (``RUN/figures/...``, ``SWEEP/runs/...``); elsewhere below such a directory is fine."""
    here = Path(os.path.abspath(out))
    for parent in here.parents:
        kind = holds_run(parent)
        below = here.relative_to(parent).parts[0]
        if kind is not None and below in (RESULTS if kind == "run" else SWEEP_RESULTS):
            raise RunDirectoryError(
                f"{option} '{out}' is inside the {kind} directory '{parent}'; a --force there would delete it: "
                "choose a directory outside it"
            )


def prepare_out_dir(out: Path, force: bool) -> None:
    """Create ``out``; refuse to overwrite a directory holding anything unless ``force``.

    ``out`` must be writable (exit 2 otherwise, before any run); its lock file
    (:mod:`fleet.io.dirlock`) does not count as content. With ``force`` every
    old result is checked before any is deleted (a nested run refuses the
    whole replacement), then removed without following links.
    """
    from ..io.atomic import check_output_dir
    from ..io.dirlock import visible_entries

    refuse_nested(out)
    check_output_dir(out)
    if visible_entries(out):
        if not force:
            raise RunDirectoryError(f"--out '{out}' is not empty; choose a new directory or pass --force")
        doomed = [(out / c, os.lstat(out / c)) for c in RESULTS if os.path.lexists(out / c)]
        for path, st in doomed:
            if stat.S_ISDIR(st.st_mode):
                nested = _nested_run(path)
                if nested is not None:
                    raise RunDirectoryError(
                        f"--force on '{out}' would delete the {holds_run(nested)} in '{nested}'; move it out "
                        "first (nothing was deleted)"
                    )
        for path, _ in doomed:
            remove_entry(path)
    out.mkdir(parents=True, exist_ok=True)


def _nested_run(d: Path, depth: int = 4) -> Path | None:
    """A run or sweep directory at or below ``d`` (not through links, at most ``depth`` levels), or None."""
    if holds_run(d) is not None:
        return d
    if depth == 0:
        return None
    try:
        children = list(os.scandir(d))
    except OSError:
        return None
    for c in children:
        if c.is_dir(follow_symlinks=False):
            found = _nested_run(Path(c.path), depth - 1)
            if found is not None:
                return found
    return None
