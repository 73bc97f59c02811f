"""A sweep directory: its manifest, the append-only log of rows, the results table.

Layout::

    DIR/sweep.json        what the sweep is (scenario hash, --set, varied keys, seed
                          semantics) and every invocation that wrote into DIR
    DIR/results.jsonl     one JSON row per finished run, appended as it arrives with a
                          single write of the whole line (O_APPEND) and fsync: the
                          record a rerun resumes from
    DIR/results.csv       the table: the latest row of every run, sorted by parameters
    DIR/results.parquet   the same table (per-agent lists as list columns)
    DIR/runs/<key>.json   the full summary of every run that produced one
    DIR/summary.png       the summary figure (fleet.sweep.figures)

``results.csv``/``.parquet`` are rewritten from the log at the end of a sweep
(also after Ctrl-C); a sweep killed outright still has its log, and the next
invocation writes the tables. Every file but the log is written atomically
(:mod:`fleet.io.atomic`).

A process killed in the middle of appending a row (or a full disk) can leave a
torn last line, without its newline. Reopening the directory repairs the log
before anything is appended (:meth:`SweepDir.repair_log`): lines that are not
complete JSON rows are dropped, with a warning naming them, so the runs they
belonged to are run again; a new row is never glued onto a torn one.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

from ..errors import RunDirectoryError
from ..io.atomic import atomic_write, atomic_write_text, check_output_dir, write_failure
from ..io.dirlock import visible_entries
from ..io.nofollow import refuse_links, remove_entry
from ..io.results import jsonable

MANIFEST, LOG, CSV, PARQUET, RUNS, FIGURE = (
    "sweep.json",
    "results.jsonl",
    "results.csv",
    "results.parquet",
    "runs",
    "summary.png",
)
OURS = (MANIFEST, LOG, CSV, PARQUET, RUNS, FIGURE)
LIST_COLUMNS = ("observer_error_final", "observer_error_late_max", "observer_error_bound")
JSON_COLUMNS = ("overrides", "q0")  # ragged: JSON text in both CSV and parquet
COLUMNS = (
    "run_key",
    "seed",
    "status",
    "collision_free",
    "min_distance",
    "avoidance_radius",
    "sensing_radius",
    *LIST_COLUMNS,
    "observer_error_ratio",
    "observer_within_bound",
    "formation_error_final",
    "sim_time_s",
    "steps",
    "wall_time_s",
    "run_time_s",
    "error",
    "worker",
    "finished_at",
    *JSON_COLUMNS,
)


class SweepDir:
    """The output directory of a sweep; created or reopened by :meth:`open`."""

    def __init__(self, path: Path):
        self.path = path
        self.log_path = path / LOG

    @classmethod
    def open(cls, path, definition: dict, *, force: bool = False) -> SweepDir:
        """Open ``path`` for the sweep ``definition``.

        A new or empty directory is created. A directory holding the same sweep
        (same :meth:`~fleet.sweep.plan.SweepSpec.definition`) is reopened: its
        finished runs are kept and skipped. Anything else is refused unless
        ``force``, which deletes the previous sweep's files (and only those).

        Raises:
            RunDirectoryError: ``path`` is a file, holds something else, or holds
                another sweep.
        """
        p = Path(path)
        check_output_dir(p)  # under a file, read-only, not permitted: exit 2 before any run
        if visible_entries(p):
            if force:
                for name in OURS:
                    remove_entry(p / name)  # a link: the link only, never what it points to
            else:
                refuse_links(p, OURS, "sweep directory")
                _check_same(p, definition)
        (p / RUNS).mkdir(parents=True, exist_ok=True)
        d = cls(p)
        d.repair_log()
        return d

    # ---------------------------------------------------------------- manifest
    def record_invocation(self, definition: dict, invocation: dict) -> None:
        m = self.manifest() or {"fleet_sweep": 1, **definition, "invocations": []}
        m["invocations"].append(invocation)
        atomic_write_text(self.path / MANIFEST, json.dumps(m, indent=2) + "\n")

    def manifest(self) -> dict | None:
        f = self.path / MANIFEST
        return json.loads(f.read_text()) if f.is_file() else None

    # --------------------------------------------------------------------- rows
    def rows(self) -> list[dict]:
        """Every row of the log, in arrival order (lines that are not complete rows are skipped)."""
        if not self.log_path.is_file():
            return []
        return [r for r in map(_parse_row, self.log_path.read_bytes().split(b"\n")) if r is not None]

    def repair_log(self) -> list[int]:
        """Drop every line of the log that is not a complete JSON row; returns their line numbers.

        A torn last line (no newline: the writer died mid-row) or a line glued from
        pieces is removed by rewriting the log atomically; the runs those lines
        belonged to have no row and are run again. A warning names the lines.
        """
        if not self.log_path.is_file():
            return []
        data = self.log_path.read_bytes()
        lines = data.split(b"\n")
        tail = lines.pop()  # b"" when the log ends with a newline, else a torn row
        bad = [n for n, line in enumerate(lines, 1) if _parse_row(line) is None]
        if tail:
            bad.append(len(lines) + 1)
        if not bad:
            return []
        keep = [line for n, line in enumerate(lines, 1) if n not in bad]
        atomic_write(self.log_path, lambda f: f.write(b"".join(line + b"\n" for line in keep)))
        print(
            f"fleet: warning: {self.log_path}: dropped {len(bad)} incomplete row(s) (line "
            f"{', '.join(map(str, bad))}), left by a sweep killed while writing; those runs are run again",
            file=sys.stderr,
        )
        return bad

    def latest(self) -> dict[str, dict]:
        """run_key -> the latest row of that run."""
        return {r["run_key"]: r for r in self.rows()}

    def append(self, row: dict, summary: dict | None = None) -> None:
        """Append one row to the log and flush it to disk; save the full summary first.

        The row is one ``os.write`` of the whole line on an ``O_APPEND`` descriptor,
        then ``fsync``: a reader never sees half a row unless the process dies or the
        disk fills inside that one call, and :meth:`repair_log` removes such a line.

        Raises:
            OutputWriteError: the disk refused the row (full, I/O error).
        """
        if summary is not None:
            atomic_write_text(
                self.path / RUNS / f"{row['run_key']}.json",
                json.dumps(jsonable(summary), indent=1, default=str),
            )
        line = (json.dumps(jsonable(row), default=str) + "\n").encode("utf-8")
        try:
            fd = os.open(self.log_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o644)
            try:
                written = os.write(fd, line)
                if written != len(line):
                    raise OSError(28, os.strerror(28))  # a short write: only a full disk does that
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as exc:
            raise write_failure(self.log_path, exc) from exc

    # -------------------------------------------------------------------- table
    def table(self, keys: tuple[str, ...]):
        """The results table (pandas DataFrame): the latest row of every run."""
        import pandas as pd

        rows = sorted(self.latest().values(), key=lambda r: (_sort_key(r, keys), r["seed"]))
        records = []
        for r in rows:
            rec = {k: r.get("params", {}).get(k) for k in keys}
            rec.update({c: r.get(c) for c in COLUMNS})
            for c in JSON_COLUMNS:
                rec[c] = None if rec[c] is None else json.dumps(rec[c])
            records.append(rec)
        return pd.DataFrame.from_records(records, columns=[*keys, *COLUMNS])

    def write_tables(self, keys: tuple[str, ...]):
        """Write ``results.csv`` and ``results.parquet``; returns the table."""
        df = self.table(keys)
        flat = df.copy()
        for c in (*LIST_COLUMNS, *keys):
            flat[c] = flat[c].map(lambda v: json.dumps(v) if isinstance(v, list | dict) else v)
        atomic_write(self.path / CSV, lambda f: flat.to_csv(f, index=False))
        atomic_write(self.path / PARQUET, lambda f: _parquet(df, keys).to_parquet(f, index=False))
        return df


def _parquet(df, keys):
    """Parquet wants one type per column: parameter lists become JSON text."""
    out = df.copy()
    for k in keys:
        if out[k].map(lambda v: isinstance(v, list | dict)).any():
            out[k] = out[k].map(json.dumps)
    return out


def _sort_key(row: dict, keys) -> tuple:
    vals = row.get("params", {})
    out = []
    for k in keys:
        v = vals.get(k)
        if isinstance(v, bool) or not isinstance(v, int | float):
            out.append((1, 0.0, json.dumps(v, default=str)))
        else:
            out.append((0, float(v) if math.isfinite(v) else math.inf, ""))
    return tuple(out)


def _check_same(p: Path, definition: dict) -> None:
    f = p / MANIFEST
    if not f.is_file():
        raise RunDirectoryError(
            f"--out '{p}' is not empty and holds no sweep; choose a new directory or pass --force"
        )
    try:
        old = json.loads(f.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise RunDirectoryError(
            f"'{f}' is damaged ({exc}); pass --force to start the sweep over"
        ) from exc
    diff = [k for k, v in definition.items() if old.get(k) != v]
    if diff:
        what = ", ".join("scenario file content" if k == "scenario_sha256" else
                         _changed_files(old.get(k), definition[k]) if k == "input_files" else k for k in diff)
        raise RunDirectoryError(
            f"--out '{p}' holds a different sweep (differs in: {what}); choose a new directory, "
            "or pass --force to delete its results and start over"
        )


def _changed_files(old, new: dict) -> str:
    """Which robot files (URDFs, meshes) differ from the ones the sweep started with."""
    if not isinstance(old, dict):
        return ("robot files (the sweep recorded none: an older fleet made it, so its rows may be of "
                "other models)")
    changed = sorted(p for p in set(old) | set(new) if old.get(p) != new.get(p))
    shown = ", ".join(f"'{p}' ({'new' if p not in old else 'gone' if p not in new else 'changed'})"
                      for p in changed[:5])
    more = f" and {len(changed) - 5} more" if len(changed) > 5 else ""
    return (f"robot files: {shown}{more}; the finished rows were run with the old files and would be mixed "
            "with new ones in one table")


def _parse_row(line: bytes) -> dict | None:
    """A log line as a row, or None when it is empty, torn or not a row."""
    try:
        row = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    return row if isinstance(row, dict) and "run_key" in row else None
