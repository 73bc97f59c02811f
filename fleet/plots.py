"""Figures of one run: the paper's Figs. 1-4 and the diagnostics behind them.

:func:`plot_run` reads a run (a :class:`~fleet.results.RunData` or a run
directory) and writes one file per figure and format:

- ``trajectories``: paths of the tracked points x_i with avoidance circles of
  radius r around each agent at a few snapshot times (paper Figs. 1-2);
- ``distances``: every pairwise distance ||x_i - x_j|| with the avoidance radius r
  and the sensing radius R (Fig. 3);
- ``observer_errors``: ||e_i(t)|| = ||d_i - d_hat_i|| with each agent's bound
  (eta_i or c_i omega_i), linear and logarithmic (Fig. 4);
- ``torques``: tau_i per joint (few small agents) or ||tau_i||, with effort limits;
- ``formation_error``: the formation error and each agent's distance to the master;
- ``lyapunov``: the collision Lyapunov function V_col (18), largest increase marked.

A figure whose data the run did not record says so instead of failing, so a
partial run (diverged, interrupted) still gets every file; non-finite samples
are left out. With many agents legends name the master and a sample of the
others, and with more than 15 pairs the distances are drawn thin grey under
their minimum envelope.

Only :class:`matplotlib.figure.Figure` objects are used (no ``pyplot``), so
plotting changes no global matplotlib state and needs no display. Existing
files of the same name in the output directory are replaced: they are derived
data, regenerated from ``trajectory.npz``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from .errors import FleetError, RunDirectoryError
from .results import RunData

FIGURES = ("trajectories", "distances", "observer_errors", "torques", "formation_error",
           "lyapunov")
FORMATS = ("png", "svg", "pdf")
SIZE = (8.0, 5.0)  # [in], at DPI below
DPI = 100
MAX_LEGEND = 10  # agents named in a legend; the rest are summarised
MAX_PAIRS = 15  # above this, pair distances are drawn thin grey
MAX_SAMPLES = 3000  # time samples drawn per line (data are strided above this)
MASTER_COLOR = "black"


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
        and every format, in that order.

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
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ctx = _Context(run)
    makers = {
        "trajectories": lambda: _trajectories(ctx, snapshots),
        "distances": lambda: _distances(ctx),
        "observer_errors": lambda: _observer_errors(ctx),
        "torques": lambda: _torques(ctx),
        "formation_error": lambda: _formation_error(ctx),
        "lyapunov": lambda: _lyapunov(ctx),
    }
    written = []
    for name in FIGURES:
        fig = makers[name]()
        for fmt in fmts:
            path = out / f"{name}.{fmt}"
            fig.savefig(path, format=fmt, dpi=DPI)
            written.append(path)
    return written


def _check_formats(formats: Sequence[str]) -> list[str]:
    if isinstance(formats, str):
        formats = (formats,)
    fmts = [str(f).lower().lstrip(".") for f in formats]
    bad = [f for f in fmts if f not in FORMATS]
    if bad or not fmts:
        raise FleetError(f"formats={list(formats)!r}: choose among {', '.join(FORMATS)}")
    return list(dict.fromkeys(fmts))


# --------------------------------------------------------------------- context
class _Context:
    """What every figure needs: arrays as floats (inf -> nan), names, colours, units."""

    def __init__(self, run: RunData):
        self.run = run
        self.s = run.summary
        self.t = np.asarray(run.t, dtype=float)
        self.names = [str(n) for n in run.names]
        self.N = len(self.names)
        self.colors = _agent_colors(self.N)
        self.lu = str(self.s.get("length_unit", "m"))
        self.force_u = "N, N·m" if self.lu == "m" else "units"
        self.r = _float_or_none(self.s.get("avoidance_radius"))
        self.R = _float_or_none(self.s.get("sensing_radius"))
        self.stride = max(1, int(np.ceil(self.t.size / MAX_SAMPLES)))

    def array(self, key: str) -> np.ndarray | None:
        a = self.run.arrays.get(key)
        if a is None:
            return None
        a = np.array(a, dtype=float)
        a[~np.isfinite(a)] = np.nan
        return a

    def figure(self, title: str, nrows: int = 1, ncols: int = 1, size=SIZE, **kw):
        fig = Figure(figsize=size, dpi=DPI, layout="constrained")
        axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
        fig.suptitle(f"{title}{self.subtitle()}")
        return fig, axes

    def subtitle(self) -> str:
        bits = [str(self.s[k]) for k in ("scenario", "name") if self.s.get(k)][:1]
        obs = _observer_types(self.s, self.N)
        kinds = sorted({o for o in obs if o})
        if kinds:
            bits.append("/".join(kinds) + " DO")
        if self.s.get("formation_space"):
            bits.append(f"{self.s['formation_space']} space")
        return f" — {', '.join(bits)}" if bits else ""

    def agent_label(self, k: int) -> str:
        return f"{self.names[k]} (master)" if k == 0 else self.names[k]

    def style(self, k: int) -> dict:
        return {"color": self.colors[k], "lw": 2.2 if k == 0 else 1.2, "zorder": 3 if k == 0 else 2}


def _agent_colors(n: int) -> list:
    if n <= 10:
        palette = list(colormaps["tab10"].colors)  # type: ignore[attr-defined]  # a ListedColormap
        others = [c for i, c in enumerate(palette) if i != 7]  # tab10 grey is too close to black
        return [MASTER_COLOR] + others[: max(n - 1, 0)]
    cmap = colormaps["viridis"]
    return [MASTER_COLOR] + [cmap(x) for x in np.linspace(0.0, 0.95, n - 1)]


def _float_or_none(v) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if np.isfinite(f) else None


def _observer_types(summary: dict, n: int) -> list[str | None]:
    obs = summary.get("observers", summary.get("observer"))
    if obs is None and isinstance(summary.get("agents"), list):
        obs = [a.get("observer") if isinstance(a, dict) else None for a in summary["agents"]]
    if not isinstance(obs, list):
        obs = [obs] * n
    out = []
    for o in list(obs)[:n] + [None] * (n - len(obs)):
        if isinstance(o, dict):
            o = o.get("type", o.get("kind"))
        out.append(str(o) if o not in (None, "") else None)
    return out


def _per_agent(value, n: int) -> list:
    """A summary entry given per agent, or once for all agents, as a list of length n."""
    if isinstance(value, (list, tuple)) and len(value) == n:
        return list(value)
    return [value] * n


def _legend(ax: Axes, ctx: _Context, extra: Sequence = (), *, master: bool = True):
    """Legend outside the axes (right) naming at most MAX_LEGEND agents, plus ``extra``."""
    if ctx.N <= MAX_LEGEND:
        shown = list(range(ctx.N))
    else:  # master plus a sample spread over the colour map
        shown = sorted({0, *np.linspace(1, ctx.N - 1, MAX_LEGEND // 2).round().astype(int)})
    if not master:
        shown = [k for k in shown if k != 0]
    handles = [Line2D([], [], color=ctx.colors[k], lw=ctx.style(k)["lw"],
                      label=ctx.agent_label(k)) for k in shown]
    if ctx.N > MAX_LEGEND:
        hidden = ctx.N - len(shown) - (0 if master else 1)
        handles.append(Line2D([], [], ls="none", label=f"… {hidden} more (colour by index)"))
    handles += list(extra)
    return ax.legend(handles=handles, fontsize="small", loc="upper left",
                     bbox_to_anchor=(1.01, 1.0))


def _grid(ax: Axes, minor: bool = False):
    ax.grid(True, which="major", alpha=0.4)
    if minor:
        ax.grid(True, which="minor", alpha=0.12)


def _no_data(ctx: _Context, title: str, what: str) -> Figure:
    fig, axes = ctx.figure(title)
    ax = axes[0, 0]
    ax.text(0.5, 0.5, f"not recorded in this run: {what}", ha="center", va="center",
            transform=ax.transAxes)
    ax.set_axis_off()
    return fig


# ---------------------------------------------------------------- trajectories
def _trajectories(ctx: _Context, snapshots: int) -> Figure:
    """Paths of x_i (T, N, m) with radius-r circles at snapshot times (paper Figs. 1-2)."""
    title = "Trajectories of the tracked points"
    x = ctx.array("x")
    if x is None or x.ndim != 3 or x.shape[0] == 0:
        return _no_data(ctx, title, "x")
    m = x.shape[2]
    views = _views(x) if m == 3 else [(0, 1)]
    fig, axes = ctx.figure(title, 1, len(views), size=(11.0, 5.0) if m == 3 else SIZE)
    idx = _snapshot_indices(ctx.t, x, snapshots)
    for col, (a, b) in enumerate(views):
        ax = axes[0, col]
        _draw_paths(ax, ctx, x, a, b, idx)
        ax.set_xlabel(f"{_axis_name(ctx, a, m)} [{ctx.lu}]")
        ax.set_ylabel(f"{_axis_name(ctx, b, m)} [{ctx.lu}]")
        ax.set_aspect("equal", adjustable="datalim")
        _grid(ax)
        if m == 3:
            ax.set_title(f"{_axis_name(ctx, a, m, short=True)}–"
                         f"{_axis_name(ctx, b, m, short=True)} view", fontsize="medium")
    times = ", ".join(f"{ctx.t[i]:.3g}" for i in idx)
    extra = [Line2D([], [], ls="none", marker="o", mfc="none", mec="grey", ms=11,
                    label=f"radius r = {ctx.r:g} {ctx.lu}" if ctx.r else "radius r"),
             Line2D([], [], ls="none", label=f"   at t = {times} s"),
             Line2D([], [], ls="none", marker="o", color="grey", ms=5, label="start"),
             Line2D([], [], ls="none", marker="s", color="grey", ms=5, label="end")]
    if ctx.array("target") is not None:
        extra.append(Line2D([], [], ls="none", marker="X", color="red", ms=9,
                            label="master target x*"))
    _legend(axes[0, -1], ctx, extra)
    return fig


def _views(x: np.ndarray) -> list[tuple[int, int]]:
    """For 3-D points: the two axes of largest spread, then the first of them with the third."""
    spread = np.nanmax(x, axis=(0, 1)) - np.nanmin(x, axis=(0, 1))
    order = [int(i) for i in np.argsort(-np.nan_to_num(spread), kind="stable")]
    a, b = sorted(order[:2])
    return [(a, b), (order[0], order[2]) if order[0] < order[2] else (order[2], order[0])]


def _axis_name(ctx: _Context, i: int, m: int, short: bool = False) -> str:
    if ctx.s.get("formation_space") == "joint":
        return f"x{'₁₂₃'[i]}"
    return f"world {'xyz'[i]}" if m == 3 and not short else "xyz"[i]


def _snapshot_indices(t: np.ndarray, x: np.ndarray, n: int) -> list[int]:
    """n sample indices evenly spread in time, the last one the last finite sample."""
    finite = np.flatnonzero(np.all(np.isfinite(x), axis=(1, 2)))
    last = int(finite[-1]) if finite.size else t.size - 1
    if n == 1:
        return [last]
    times = np.linspace(t[0], t[last], n)
    return sorted({int(min(np.searchsorted(t, ti), last)) for ti in times})


def _draw_paths(ax: Axes, ctx: _Context, x: np.ndarray, a: int, b: int, idx: list[int]):
    s = ctx.stride
    for k in range(ctx.N):
        st = ctx.style(k)
        ax.plot(x[::s, k, a], x[::s, k, b], color=st["color"], lw=st["lw"] * 0.8,
                zorder=st["zorder"])
        ax.plot(x[0, k, a], x[0, k, b], "o", color=st["color"], ms=5, zorder=4)
        ax.plot(x[idx[-1], k, a], x[idx[-1], k, b], "s", color=st["color"], ms=5, zorder=4)
    if ctx.r:
        for j, i in enumerate(idx):
            alpha = 0.25 + 0.65 * (j + 1) / len(idx)
            owners = [k for k in range(ctx.N) if np.isfinite(x[i, k, [a, b]]).all()]
            ax.add_collection(PatchCollection(
                [Circle((x[i, k, a], x[i, k, b]), ctx.r) for k in owners],
                facecolor="none", alpha=alpha, zorder=1,
                edgecolor=[ctx.colors[k] for k in owners],
                linewidth=[1.6 if k == 0 else 0.9 for k in owners]))
            for k in owners:
                ax.plot(x[i, k, a], x[i, k, b], ".", color=ctx.colors[k], alpha=alpha, ms=4)
    target = ctx.array("target")
    if target is not None and target.size > max(a, b):
        ax.plot(target[a], target[b], "X", color="red", ms=10, zorder=5)
    ax.autoscale_view()


# ------------------------------------------------------------------- distances
def _pair_distances(x: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Distances (T, n_pairs) between every pair i < j of the points x (T, N, m)."""
    i, j = np.triu_indices(x.shape[1], k=1)
    out = np.empty((x.shape[0], i.size))
    chunk = max(1, 2_000_000 // max(i.size, 1))  # bound the (chunk, n_pairs, m) temporary
    for s in range(0, x.shape[0], chunk):
        out[s:s + chunk] = np.linalg.norm(x[s:s + chunk, i] - x[s:s + chunk, j], axis=-1)
    return out, list(zip(i.tolist(), j.tolist(), strict=True))


def _cross_agent_min(points: np.ndarray, owner: np.ndarray) -> np.ndarray:
    """Per sample, the smallest distance between points of different owners (T,)."""
    i, j = np.triu_indices(points.shape[1], k=1)
    keep = owner[i] != owner[j]
    i, j = i[keep], j[keep]
    out = np.full(points.shape[0], np.nan)
    if i.size == 0:
        return out
    chunk = max(1, 2_000_000 // i.size)
    for s in range(0, points.shape[0], chunk):
        d = np.linalg.norm(points[s:s + chunk, i] - points[s:s + chunk, j], axis=-1)
        out[s:s + chunk] = _nanmin(d, axis=1)
    return out


def _nanmin(a: np.ndarray, axis: int) -> np.ndarray:
    """np.nanmin without the all-nan warning: all-nan slices give nan."""
    filled = np.where(np.isnan(a), np.inf, a).min(axis=axis)
    return np.where(np.isinf(filled), np.nan, filled)


def _nanmax(a: np.ndarray, axis: int) -> np.ndarray:
    return -_nanmin(-a, axis)


def _distances(ctx: _Context) -> Figure:
    """Pairwise distances of the tracked points with the r and R lines (paper Fig. 3).

    Lines are drawn at the plotting stride; the closest approach (marker, min
    envelope) is found at every sample.
    """
    title = "Distances between agents"
    x = ctx.array("x")
    if x is None or x.ndim != 3 or ctx.N < 2:
        return _no_data(ctx, title, "x with at least two agents")
    t, s = ctx.t, ctx.stride
    dist, pairs = _pair_distances(x[::s])
    envelope = _cross_agent_min(x, np.arange(ctx.N))
    fig, axes = ctx.figure(title)
    ax = axes[0, 0]
    handles = []
    if len(pairs) <= MAX_PAIRS:
        cmap = colormaps["tab10" if len(pairs) <= 10 else "tab20"]
        for p, (i, j) in enumerate(pairs):
            (h,) = ax.plot(t[::s], dist[:, p], color=cmap(p % cmap.N), lw=1.2,
                           label=f"{ctx.names[i]}–{ctx.names[j]}")
            handles.append(h)
    else:
        segs = np.stack([np.broadcast_to(t[::s, None], dist.shape), dist], axis=-1)
        ax.add_collection(LineCollection(list(segs.transpose(1, 0, 2)), colors="0.6",
                                         linewidths=0.4, alpha=0.5))
        handles.append(Line2D([], [], color="0.6", lw=0.8, label=f"{len(pairs)} agent pairs"))
        handles += ax.plot(t, envelope, color="C0", lw=2.0, zorder=4,
                           label="closest pair (min envelope)")
    _mark_minimum(ax, ctx, x, envelope, handles)
    points, owner = ctx.array("points"), ctx.run.arrays.get("point_owner")
    if points is not None and owner is not None and points.ndim == 3 and points.shape[1] > ctx.N:
        handles += ax.plot(t, _cross_agent_min(points, np.asarray(owner)), color="C1", lw=1.5,
                           ls="-.", label="closest avoidance points")
    if ctx.r:
        handles.append(ax.axhline(ctx.r, color="red", lw=1.8, label="r (avoidance radius)"))
    if ctx.R:
        handles.append(ax.axhline(ctx.R, color="red", lw=1.4, ls="--",
                                  label="R (sensing radius)"))
    top = max(float(np.nanmax(dist, initial=0.0)), ctx.R or 0.0) or 1.0
    if len(pairs) > MAX_PAIRS and ctx.R and top > 4.0 * ctx.R:
        top = max(4.0 * ctx.R, 1.2 * float(np.nanmax(envelope, initial=0.0)))
        handles.append(Line2D([], [], ls="none", label=f"(y clipped at {top:.3g} {ctx.lu})"))
    ax.set_ylim(0.0, 1.05 * top)
    ax.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)
    ax.set(xlabel="time t [s]", ylabel=f"distance ||x_i − x_j|| [{ctx.lu}]")
    _grid(ax)
    ax.legend(handles=handles, fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0),
              ncol=2 if len(handles) > 18 else 1)
    return fig


def _mark_minimum(ax: Axes, ctx: _Context, x: np.ndarray, envelope: np.ndarray, handles: list):
    """Mark the closest approach of two tracked points over the whole run."""
    if not np.isfinite(envelope).any():
        return
    k = int(np.nanargmin(envelope))
    d_k, pairs = _pair_distances(x[k:k + 1])
    i, j = pairs[int(np.nanargmin(d_k[0]))]
    label = f"min {envelope[k]:.3g} {ctx.lu} ({ctx.names[i]}–{ctx.names[j]}, t = {ctx.t[k]:.3g} s)"
    handles += ax.plot(ctx.t[k], envelope[k], "v", color="red", ms=8, zorder=5, clip_on=False,
                       label=label)


# ------------------------------------------------------------- observer errors
def _error_norms(ctx: _Context) -> np.ndarray | None:
    e = ctx.array("e_norm")
    if e is not None:
        return e
    d, dh = ctx.run.agent_arrays.get("d"), ctx.run.agent_arrays.get("d_hat")
    if not d or not dh:
        return None
    return np.column_stack([np.linalg.norm(np.asarray(a, float) - np.asarray(b, float), axis=1)
                            for a, b in zip(d, dh, strict=True)])


def _observer_errors(ctx: _Context) -> Figure:
    """||e_i(t)|| with its bound, linear (left) and log (right) y-axis (paper Fig. 4)."""
    title = "Disturbance observer errors"
    e = _error_norms(ctx)
    if e is None:
        return _no_data(ctx, title, "e_norm (or d and d_hat)")
    bounds = [_float_or_none(b) for b in _per_agent(ctx.s.get("observer_error_bound"), ctx.N)]
    fig, axes = ctx.figure(title, 1, 2, size=(10.0, 5.0), sharex=True)
    t, s = ctx.t, ctx.stride
    for col, ax in enumerate(axes[0]):
        for k in range(ctx.N):
            st = ctx.style(k)
            y = e[::s, k] if col == 0 else np.where(e[::s, k] > 0, e[::s, k], np.nan)
            ax.plot(t[::s], y, color=st["color"], lw=st["lw"] * 0.8, zorder=st["zorder"])
            if bounds[k] is not None:
                ax.axhline(bounds[k], color=st["color"], ls="--", lw=1.0, alpha=0.8)
        ax.set_xlabel("time t [s]")
        _grid(ax, minor=bool(col))
    axes[0, 0].set_ylabel(f"||e_i|| = ||d_i − d̂_i|| [{ctx.force_u}]")
    axes[0, 0].set_ylim(bottom=0.0)
    axes[0, 0].set_title("linear scale", fontsize="medium")
    axes[0, 1].set_yscale("log")
    axes[0, 1].set_title("log scale", fontsize="medium")
    extra = [Line2D([], [], color="grey", ls="--", label=_bound_label(ctx))]
    if ctx.N > 1 and np.allclose(e, e[:, :1], rtol=1e-6, atol=1e-9, equal_nan=True):
        extra.append(Line2D([], [], color="none", label="all agents' errors coincide"))
    _legend(axes[0, 1], ctx, extra)
    return fig


def _bound_label(ctx: _Context) -> str:
    kinds = {o for o in _observer_types(ctx.s, ctx.N) if o}
    if kinds == {"simple"}:
        return "bound η_i (dashed)"
    if kinds == {"advanced"}:
        return "ultimate bound c_i ω_i (dashed)"
    return "bound η_i or c_i ω_i (dashed)"


# --------------------------------------------------------------------- torques
def _torque_limits(ctx: _Context, k: int, n: int) -> np.ndarray | None:
    """Effort limits (n,) of agent k if the summary says torques are limited, else None.

    Accepted ``summary['torque_limits']``: ``True`` (limits then read from
    ``agents[k]['effort_limit']``), a per-agent list of scalars/lists/None, or a
    dict ``{"enabled": bool, "limits": <per-agent list>}``.
    """
    spec = ctx.s.get("torque_limits")
    if isinstance(spec, dict):
        if not spec.get("enabled", spec.get("on", True)):
            return None
        spec = spec.get("limits", spec.get("per_agent", True))
    if spec is None or spec is False:
        return None
    value = ctx.s["agents"][k].get("effort_limit") if spec is True else \
        _per_agent(spec, ctx.N)[k]
    if value is None or isinstance(value, bool):
        return None
    lim = np.broadcast_to(np.asarray(value, dtype=float).ravel(), (n,)) \
        if np.size(value) in (1, n) else None
    return None if lim is None or not np.isfinite(lim).any() else np.asarray(lim)


def _torques(ctx: _Context) -> Figure:
    """tau_i per joint (at most 4 agents of at most 3 joints) or ||tau_i|| otherwise."""
    title = "Commanded joint torques"
    taus = ctx.run.agent_arrays.get("tau")
    if not taus:
        return _no_data(ctx, title, "tau")
    taus = [np.where(np.isfinite(a), a, np.nan).astype(float) for a in taus]
    if ctx.N <= 4 and max(a.shape[1] for a in taus) <= 3:
        return _torques_per_joint(ctx, title, taus)
    limits = [_torque_limits(ctx, k, tau.shape[1]) for k, tau in enumerate(taus)]
    use = [lim is not None for lim in limits]
    fig, axes = ctx.figure(title, 2 if any(use) else 1, 1, sharex=True)
    ax, s = axes[0, 0], ctx.stride
    for k, tau in enumerate(taus):
        st = ctx.style(k)
        ax.plot(ctx.t[::s], np.linalg.norm(tau[::s], axis=1), color=st["color"],
                lw=st["lw"] * 0.8, zorder=st["zorder"])
    ax.set_ylabel(f"||τ_i|| [{ctx.force_u}]")
    ax.set_ylim(bottom=0.0)
    _grid(ax)
    extra = []
    if any(use):
        _torque_utilisation(axes[1, 0], ctx, taus, limits)
        extra = [Line2D([], [], color="red", lw=1.2, label="effort limit (100 %)")]
    axes[-1, 0].set_xlabel("time t [s]")
    _legend(ax, ctx, extra)
    return fig


def _torque_utilisation(ax: Axes, ctx: _Context, taus: list[np.ndarray], limits: list):
    """max_j |tau_ij| / tau_max,ij [%] per agent that has effort limits."""
    s = ctx.stride
    for k, (tau, lim) in enumerate(zip(taus, limits, strict=True)):
        if lim is None:
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.abs(tau[::s]) / np.where(lim > 0, lim, np.nan)
        st = ctx.style(k)
        ax.plot(ctx.t[::s], 100.0 * _nanmax(ratio, axis=1), color=st["color"],
                lw=st["lw"] * 0.8, zorder=st["zorder"])
    ax.axhline(100.0, color="red", lw=1.2)
    ax.set_ylabel("max_j |τ_ij| / limit [%]")
    ax.set_ylim(0.0, max(110.0, ax.get_ylim()[1]))
    _grid(ax)


def _torques_per_joint(ctx: _Context, title: str, taus: list[np.ndarray]) -> Figure:
    ncols = 1 if ctx.N == 1 else 2
    nrows = int(np.ceil(ctx.N / ncols))
    fig, axes = ctx.figure(title, nrows, ncols, sharex=True)
    s = ctx.stride
    for k, ax in enumerate(axes.flat):
        if k >= ctx.N:
            ax.set_axis_off()
            continue
        lim = _torque_limits(ctx, k, taus[k].shape[1])
        for j in range(taus[k].shape[1]):
            ax.plot(ctx.t[::s], taus[k][::s, j], color=f"C{j}", lw=1.0, label=f"τ{'₁₂₃'[j]}")
            if lim is not None and np.isfinite(lim[j]):
                ax.axhline(lim[j], color=f"C{j}", ls="--", lw=0.9)
                ax.axhline(-lim[j], color=f"C{j}", ls="--", lw=0.9)
        ax.set_title(ctx.agent_label(k), fontsize="medium")
        ax.set_ylabel(f"τ [{ctx.force_u}]")
        _grid(ax)
        if k == 0:
            handles, _ = ax.get_legend_handles_labels()
            if lim is not None:
                handles.append(Line2D([], [], color="grey", ls="--", label="± effort limit"))
            ax.legend(handles=handles, fontsize="small", loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("time t [s]")
    if ctx.N % ncols and nrows > 1:
        axes[-2, -1].xaxis.set_tick_params(labelbottom=True)
        axes[-2, -1].set_xlabel("time t [s]")
    return fig


# ------------------------------------------------------------- formation error
def _formation_error(ctx: _Context) -> Figure:
    """Formation error (top) and ||x_i − x_master|| per agent, ||x_master − x*|| (bottom)."""
    title = "Formation error and distances to the master"
    fe, x = ctx.array("formation_error"), ctx.array("x")
    if fe is None and x is None:
        return _no_data(ctx, title, "formation_error, x")
    fig, axes = ctx.figure(title, 2, 1, sharex=True)
    top, bottom = axes[0, 0], axes[1, 0]
    t, s = ctx.t, ctx.stride
    if fe is not None:
        top.plot(t[::s], fe[::s], color="C0", lw=1.5, label="formation error")
        top.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    top.set_ylabel(f"formation error [{ctx.lu}]")
    top.set_ylim(bottom=0.0)
    _grid(top)
    extra = []
    if x is not None:
        target = ctx.array("target")
        if target is not None and target.size == x.shape[2]:
            bottom.plot(t[::s], np.linalg.norm(x[::s, 0] - target, axis=1), color=MASTER_COLOR,
                        lw=2.0, ls=":")
            extra.append(Line2D([], [], color=MASTER_COLOR, lw=2.0, ls=":",
                                label="master to target x*"))
        for k in range(1, ctx.N):
            st = ctx.style(k)
            bottom.plot(t[::s], np.linalg.norm(x[::s, k] - x[::s, 0], axis=1), color=st["color"],
                        lw=st["lw"] * 0.8)
        if ctx.r:
            extra.append(bottom.axhline(ctx.r, color="red", lw=1.2, label="r (avoidance radius)"))
    bottom.set(xlabel="time t [s]", ylabel=f"distance to master [{ctx.lu}]")
    bottom.set_ylim(bottom=0.0)
    _grid(bottom)
    _legend(bottom, ctx, extra, master=False)
    return fig


# -------------------------------------------------------------------- lyapunov
def _lyapunov(ctx: _Context) -> Figure:
    """V_col(t) of (18); log y-axis when it spans more than two decades."""
    title = "Collision Lyapunov function V_col (18)"
    v = ctx.array("V_col")
    if v is None:
        return _no_data(ctx, title, "V_col")
    fig, axes = ctx.figure(title)
    ax, t = axes[0, 0], ctx.t
    ax.plot(t[::ctx.stride], v[::ctx.stride], color="C0", lw=1.6, label="V_col(t)")
    pos = v[np.isfinite(v) & (v > 0)]
    if pos.size and pos.max() / pos.min() > 100.0:
        if np.any(v[np.isfinite(v)] <= 0):
            ax.set_yscale("symlog", linthresh=float(pos.min()))
        else:
            ax.set_yscale("log")
    _annotate_increase(ax, t, v)
    if not pos.size:
        ax.text(0.5, 0.5, "V_col = 0 throughout: no pair ever within R", ha="center",
                transform=ax.transAxes)
    ax.set(xlabel="time t [s]", ylabel="V_col [–] (dimensionless)")
    _grid(ax, minor=ax.get_yscale() != "linear")
    ax.legend(fontsize="small", loc="best")
    return fig


def _annotate_increase(ax: Axes, t: np.ndarray, v: np.ndarray):
    """Mark the largest rise of v over one uninterrupted increasing stretch."""
    rising = np.diff(v) > 0  # nan compares False
    edges = np.diff(np.concatenate([[0], rising.astype(int), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    if starts.size == 0:
        if np.isfinite(v).sum() > 1:
            ax.plot([], [], ls="none", label="non-increasing over the run")
        return
    rise = v[ends] - v[starts]
    k = int(np.argmax(rise))
    a, b = starts[k], ends[k]
    rel = rise[k] / max(float(np.nanmax(np.abs(v))), np.finfo(float).tiny)
    ax.plot([t[a], t[b]], [v[a], v[b]], "o", color="red", ms=6, zorder=5,
            label=f"largest increase +{rise[k]:.3g} ({rel:.1e} of max), "
                  f"t = {t[a]:.3g}–{t[b]:.3g} s")
    ax.annotate("", (t[b], v[b]), xytext=(t[a], v[a]),
                arrowprops={"arrowstyle": "->", "color": "red", "lw": 1.5})
