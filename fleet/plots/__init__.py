"""Figures of one run: the paper's Figs. 1-4 and the diagnostics behind them.

:func:`plot_run` reads a run (a :class:`~fleet.io.results.RunData` or a run
directory) and writes one file per figure and format:

- ``trajectories``: paths of the tracked points x_i with avoidance circles of
  radius r around each agent at a few snapshot times (paper Figs. 1-2);
- ``distances``: every pairwise distance ||x_i - x_j|| with the avoidance radius r
  and the sensing radius R (Fig. 3);
- ``observer_errors``: ||e_i(t)|| = ||d_i - d_hat_i|| with each agent's bound
  (eta_i or c_i omega_i), linear and logarithmic (Fig. 4);
- ``torques``: tau_i per joint (few small agents) or ||tau_i||, with effort limits;
- ``formation_error``: the formation error and each agent's distance to the master;
- ``lyapunov``: the collision Lyapunov function V_col (18), largest increase marked;
- ``bounds``: ||xi(t)|| against the ultimate bound and V_col against its bound
  (:mod:`~fleet.plots.bounds`, docs/guarantees.md);
- ``target``, only when the master's target moves (:mod:`~fleet.plots.target`): x*(t) and the
  master per coordinate, and the tracking error ||x_1 − x*||.

A figure whose data the run did not record says so instead of failing, so a
partial run (diverged, interrupted) still gets every file; non-finite samples
are left out. With many agents legends name the master and a sample of the
others, and with more than 15 pairs the distances are drawn thin grey under
their minimum envelope.

One module per family of figures: :mod:`~fleet.plots.motion` (trajectories,
distances), :mod:`~fleet.plots.estimation` (observer errors),
:mod:`~fleet.plots.torques`, :mod:`~fleet.plots.energy` (formation error,
V_col), sharing :mod:`~fleet.plots.common`.

Only :class:`matplotlib.figure.Figure` objects are used (no ``pyplot``), so
plotting changes no global matplotlib state and needs no display. Existing
files of the same name in the output directory are replaced: they are derived
data, regenerated from ``trajectory.npz``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from functools import partial
from pathlib import Path

from ..errors import FleetError, RunDirectoryError
from ..io.atomic import atomic_write, check_output_dir
from ..io.results import RunData
from .bounds import _bounds
from .common import DPI, FORMATS, _Context
from .energy import _formation_error, _lyapunov
from .estimation import _observer_errors
from .motion import _distances, _trajectories
from .target import _target, target_moves
from .torques import _torques

FIGURES = ("trajectories", "distances", "observer_errors", "torques", "formation_error",
           "lyapunov", "bounds")


def figure_names() -> list[str]:
    """Stems of the files written by :func:`plot_run`, in order."""
    return list(FIGURES)


def plot_run(
    run: RunData | str | Path,
    out_dir: str | Path | None = None,
    *,
    formats: Sequence[str] = ("png",),
    snapshots: int = 4,
) -> list[Path]:
    """Write every figure of a run and return the written paths.

    Args:
        run: the run, or its directory (read with :meth:`RunData.load`).
        out_dir: where to write; default ``<run_dir>/figures`` (required when
            ``run`` is a :class:`RunData` held in memory). Created if missing.
        formats: file formats, each one of ``png``, ``svg``, ``pdf``.
        snapshots: number of snapshot times (>= 1, first and last sample
            included) at which avoidance circles are drawn.

    Returns:
        ``out_dir/<name>.<format>`` for every name of :func:`figure_names`
        and every format, in that order; then ``target.<format>`` when the target moved.

    Raises:
        RunDirectoryError: ``run`` is a path that holds no run, or no
            ``out_dir`` is given for an in-memory run.
        FleetError: an unknown format or a snapshot count below 1.
    """
    fmts = _check_formats(formats)
    if isinstance(snapshots, bool) or not isinstance(snapshots, int) or snapshots < 1:
        raise FleetError(f"snapshots={snapshots!r}: give an integer >= 1 (e.g. 4)")
    if isinstance(run, RunData):
        if out_dir is None:
            raise RunDirectoryError(
                "plot_run(RunData) needs out_dir: an in-memory run has no run directory")
    else:
        run_dir = Path(run)
        run = RunData.load(run_dir)
        out_dir = run_dir / "figures" if out_dir is None else out_dir
        if os.path.islink(out_dir):
            raise RunDirectoryError(f"'{out_dir}' is a symbolic link (to '{os.readlink(out_dir)}'); figures are "
                                    "never written through a link in a run directory: remove it")
    out = check_output_dir(out_dir, "figures directory")
    ctx = _Context(run)
    makers = {
        "trajectories": lambda: _trajectories(ctx, snapshots),
        "distances": lambda: _distances(ctx),
        "observer_errors": lambda: _observer_errors(ctx),
        "torques": lambda: _torques(ctx),
        "formation_error": lambda: _formation_error(ctx),
        "lyapunov": lambda: _lyapunov(ctx),
        "bounds": lambda: _bounds(ctx),
    }
    if target_moves(ctx):
        makers["target"] = lambda: _target(ctx)
    written: list[Path] = []
    failed: list[str] = []
    for name in makers:
        try:
            fig = makers[name]()
            for fmt in fmts:
                path = out / f"{name}.{fmt}"
                atomic_write(path, partial(fig.savefig, format=fmt, dpi=DPI))  # never a cut-off image
                written.append(path)
        except FleetError:
            raise
        except Exception as exc:  # noqa: BLE001 - matplotlib's many errors: the other figures are still drawn
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            failed.append(f"{name} ({type(exc).__name__}: {first[:160]})")
    if failed:
        raise FigureError(out, written, failed)
    return written


class FigureError(FleetError):
    """Some figures could not be drawn (exit code 1); the others were written.

    Attributes:
        written: the files that were written.
        failed: one ``name (reason)`` per figure not drawn.
    """

    exit_code = 1

    def __init__(self, out: Path, written: list[Path], failed: list[str]):
        self.written, self.failed = written, failed
        super().__init__(f"{len(failed)} of {len(FIGURES)} figures could not be drawn in '{out}': "
                         f"{'; '.join(failed)}; {len(written)} files were written")


def _check_formats(formats: Sequence[str]) -> list[str]:
    if isinstance(formats, str):
        formats = (formats,)
    fmts = [str(f).lower().lstrip(".") for f in formats]
    bad = [f for f in fmts if f not in FORMATS]
    if bad or not fmts:
        raise FleetError(f"formats={list(formats)!r}: choose among {', '.join(FORMATS)}")
    return list(dict.fromkeys(fmts))
