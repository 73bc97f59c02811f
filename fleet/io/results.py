"""A run's recorded arrays and summary, and how they are saved and read back.

Layout of a run directory::

    DIR/summary.json        the summary dict (see SPEC section 4)
    DIR/trajectory.npz      the arrays below
    DIR/figures/*.png       plots (fleet.plots)
    DIR/replay.html         optional Meshcat replay (fleet.viewer)

Arrays in ``trajectory.npz`` (T samples, N agents, P avoidance points, m = 2 or 3):

- ``t`` (T,) [s]
- ``q``, ``v``, ``d``, ``d_lumped``, ``d_hat``, ``tau``: (T, N, n) when every agent has
  the same size n; otherwise one array per agent named ``q__<k>`` (T, n_k) and so on.
  ``d`` is the external disturbance; ``d_lumped`` what the observers estimate: d plus the
  model error (:mod:`fleet.plant.plant`), equal to ``d`` when the plant is the nominal model.
  ``d_hat`` is the estimate the controller applies (filtered when ``observer.filter_hz > 0``).
- ``q_measured``, ``v_measured``: sampled runs only, laid out like ``q``, ``v``: what the
  controller received at the last tick (through the ``[sensing]`` chain, :mod:`fleet.loop.sensing`).
- ``x`` (T, N, m): tracked points (joint space: x = q).
- ``points`` (T, P, m) and ``point_owner`` (P,): every avoidance point and its agent.
- ``e_norm`` (T, N): observer error norms ||d_lumped_i - d_hat_i||.
- ``V_col`` (T,): the collision Lyapunov function (18).
- ``formation_error`` (T,), ``min_distance`` (T,): per-sample diagnostics.
- ``min_body_distance`` (T,) [m], only with body avoidance: the closest enabled body pair of
  different robots at each sample (all pairs, :func:`fleet.bodies.checks.body_summary`), and
  ``closest_bodies`` (T, 2, 3) [m], that pair's witness points (the replay highlights them).
- ``min_obstacle_distance`` (T,) [m] with ``[[obstacles]]``, ``min_self_distance`` (T,) [m] with
  ``[self_collision]``: the closest body–obstacle and own-link pair per sample; and always
  ``min_joint_limit_margin`` (T,) [rad or m], the smallest distance of a bounded joint to a limit
  (:mod:`fleet.bodies.cell_checks`, docs/cell.md).
- ``target`` (T, m): the master's target x*(t) per sample (runs before moving targets stored (m,)),
  ``offsets`` (N, m), ``edges`` (E, 2).
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.lib import format as npformat

from ..errors import RunDirectoryError
from .atomic import atomic_write, atomic_write_text
from .input_files import read_regular_file

PER_AGENT = ("q", "v", "d", "d_lumped", "d_hat", "tau", "q_measured", "v_measured")


@dataclass
class RunData:
    """Everything recorded by one run. ``arrays[name]`` for stacked arrays,
    ``agent_arrays[name][k]`` for per-agent ones (always available)."""

    summary: dict
    arrays: dict[str, np.ndarray]
    agent_arrays: dict[str, list[np.ndarray]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for key in PER_AGENT:
            if key in self.agent_arrays or key not in self.arrays:
                continue
            a = self.arrays[key]
            self.agent_arrays[key] = [a[:, k] for k in range(a.shape[1])]

    @property
    def t(self) -> np.ndarray:
        return self.arrays["t"]

    @property
    def names(self) -> list[str]:
        return [a["name"] for a in self.summary["agents"]]

    # ------------------------------------------------------------------ saving
    def save(self, out_dir: str | Path) -> None:
        """Write ``summary.json`` and ``trajectory.npz`` into ``out_dir`` (created).

        Raises:
            OutputWriteError: a file could not be written (disk full, ...); no
                partial file is left under its name.
        """
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        payload = {k: v for k, v in self.arrays.items() if k not in PER_AGENT}
        for key in PER_AGENT:
            parts = self.agent_arrays.get(key)
            if not parts:
                continue
            if len({p.shape[1:] for p in parts}) == 1:
                payload[key] = np.stack(parts, axis=1)
            else:
                for k, p in enumerate(parts):
                    payload[f"{key}__{k}"] = p
        # Atomic writes (fleet.io.atomic): a full disk leaves no truncated file under either name,
        # and summary.json, which marks a directory as a run, is written last.
        atomic_write(out / "trajectory.npz", lambda f: np.savez_compressed(f, **payload))  # type: ignore[arg-type]
        atomic_write_text(out / "summary.json", json.dumps(jsonable(self.summary), indent=2) + "\n")

    @classmethod
    def load(cls, run_dir: str | Path) -> RunData:
        """Read a run directory written by :meth:`save`.

        Raises:
            RunDirectoryError: the directory does not exist or holds no run.
        """
        d = Path(run_dir)
        if not d.is_dir():
            raise RunDirectoryError(f"run directory '{d}' does not exist")
        sfile, tfile = d / "summary.json", d / "trajectory.npz"
        if not sfile.is_file() or not tfile.is_file():
            raise RunDirectoryError(
                f"'{d}' holds no run (needs summary.json and trajectory.npz, "
                "as written by 'fleet run SCENARIO --out DIR')"
            )
        try:
            summary = json.loads(read_regular_file(
                sfile, max_bytes=MAX_SUMMARY_BYTES, what="a summary.json",
                error=lambda msg: RunDirectoryError(f"'{sfile}': {msg}")))
            check_npz_sizes(tfile)
            with np.load(tfile, allow_pickle=False) as z:
                raw = {k: z[k] for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise RunDirectoryError(f"'{d}' holds a damaged run: {exc}") from exc
        _check_summary(summary, sfile)
        arrays: dict[str, np.ndarray] = {}
        agent: dict[str, dict[int, np.ndarray]] = {}
        for k, v in raw.items():
            if "__" in k and k.split("__")[0] in PER_AGENT:
                base, idx = k.split("__")
                agent.setdefault(base, {})[int(idx)] = v
            else:
                arrays[k] = v
        agent_arrays = {b: [parts[i] for i in sorted(parts)] for b, parts in agent.items()}
        return cls(summary, arrays, agent_arrays)


MAX_SUMMARY_BYTES = 64_000_000  # [bytes] a summary.json is a few kB; 64 MB is a damaged or hostile one
#: Deflate cannot shrink data more than about 1032:1; a zip member claiming more is a bomb.
DEFLATE_MAX_RATIO = 1100


def check_npz_sizes(path: Path, budget: float | None = None) -> int:
    """Refuse an ``.npz`` whose arrays would not fit, from its headers alone; returns their total size [bytes].

    Each member's ``.npy`` header (``numpy.lib.format.read_array_header_*``) gives
    its shape and dtype, hence its size; that size must fit in the member's
    uncompressed size, which must be reachable from its compressed size
    (:data:`DEFLATE_MAX_RATIO`), and the total must fit ``budget`` (default: the
    memory this process may still use, :func:`fleet.io.resources.memory_budget`).
    A header that claims 10⁹ samples is thus refused before anything is allocated.

    Raises:
        RunDirectoryError: a member's header lies or the arrays exceed the budget.
    """
    from .resources import memory_budget

    total = 0
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            with zf.open(info) as f:
                version = npformat.read_magic(f)
                if version == (1, 0):
                    shape, _, dtype = npformat.read_array_header_1_0(f, max_header_size=10_000)
                else:
                    shape, _, dtype = npformat.read_array_header_2_0(f, max_header_size=10_000)
            nbytes = math.prod(shape) * dtype.itemsize
            ratio = info.file_size / max(info.compress_size, 1)
            if nbytes > info.file_size or (info.compress_type != zipfile.ZIP_STORED and ratio > DEFLATE_MAX_RATIO):
                raise RunDirectoryError(
                    f"'{path}': array '{info.filename}' claims shape {shape} ({nbytes / 1e9:.4g} GB), more than its "
                    f"{info.compress_size} bytes in the file can hold: a damaged or hostile trajectory.npz"
                )
            total += nbytes
    cap = memory_budget() if budget is None else budget
    if total > cap:
        raise RunDirectoryError(f"'{path}' holds {total / 1e9:.4g} GB of arrays, more than the {cap / 1e9:.4g} GB of "
                                "memory available; read it on a larger machine")
    return total


def _check_summary(summary, sfile: Path) -> None:
    """The keys every reader of a run needs: a JSON object with ``agents``, a list of objects with a ``name``."""
    agents = summary.get("agents") if isinstance(summary, dict) else None
    if not isinstance(agents, list) or not agents or not all(isinstance(a, dict) and "name" in a for a in agents):
        raise RunDirectoryError(f"'{sfile}' holds a damaged run: it needs 'agents', a list of objects with a 'name' "
                                "each (as written by 'fleet run')")


def jsonable(obj):
    """Convert numpy scalars/arrays and non-finite floats into JSON-safe values."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj
