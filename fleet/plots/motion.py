"""Where the agents went: tracked-point trajectories (paper Figs. 1-2) and pair distances (Fig. 3)."""

from __future__ import annotations

import math

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

from .common import MAX_PAIRS, SIZE, _Context, _grid, _legend, _no_data, plain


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
    times = ", ".join(f"{ctx.t[i]:.3g}" for i in idx[:-1])
    extra = [Line2D([], [], ls="none", marker="o", mfc="none", mec="grey", ms=11,
                    label=f"radius r = {ctx.r:g} {ctx.lu}, at the end" if ctx.r else "radius r"),
             Line2D([], [], color="grey", lw=0.9, ls=(0, (3, 2)),
                    label="r dashed at t = " + (f"{times} s" if times else "-")),
             Line2D([], [], ls="none", marker="o", color="grey", ms=5, label="start"),
             Line2D([], [], ls="none", marker="s", color="grey", ms=5, label="end")]
    target = ctx.target_series()
    if target is not None and target.size and np.ptp(target, axis=0).max() > 0:  # moving: its path, then its end
        extra.append(Line2D([], [], color="red", lw=1.0, alpha=0.7, label="master target x*(t)"))
        extra.append(Line2D([], [], ls="none", marker="X", color="red", ms=9, label="x* at the end"))
    elif target is not None:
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
            final = j == len(idx) - 1
            alpha = 0.9 if final else 0.35 + 0.4 * (j + 1) / len(idx)
            owners = [k for k in range(ctx.N) if np.isfinite(x[i, k, [a, b]]).all()]
            # earlier circles dashed and drawn above the final ones, so none hides under them
            ax.add_collection(PatchCollection(
                [Circle((x[i, k, a], x[i, k, b]), ctx.r) for k in owners],
                facecolor="none", alpha=alpha, zorder=1 if final else 1.5,
                linestyle="-" if final else (0, (3, 2)),
                edgecolor=[ctx.colors[k] for k in owners],
                linewidth=[1.6 if k == 0 else 0.9 for k in owners]))
            for k in owners:
                ax.plot(x[i, k, a], x[i, k, b], ".", color=ctx.colors[k], alpha=alpha, ms=4)
    target = ctx.target_series()
    if target is not None and target.shape[1] > max(a, b):
        if np.ptp(target, axis=0).max(initial=0.0) > 0:  # a moving target: its path
            ax.plot(target[:, a], target[:, b], "-", color="red", lw=1.0, alpha=0.7, zorder=4)
        ax.plot(target[-1, a], target[-1, b], "X", color="red", ms=10, zorder=5)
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
    cell = any(ctx.run.summary.get(k) for k in ("min_obstacle_distance", "min_self_distance")) or (
        (ctx.run.summary.get("min_joint_limit_margin") or {}).get("clearance") is not None)
    fig, axes = ctx.figure(title, nrows=2 if cell else 1, size=(SIZE[0] * 1.25, SIZE[1] * 1.7) if cell else SIZE)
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
    handles += _body_distance(ax, ctx)
    if cell:
        _cell_panel(axes[1, 0], ctx)
    floors = _reach_floors(ctx)
    for key, colour in (("points", "C1"), ("bodies", "k")):
        if floors.get(key) is not None:
            handles.append(ax.axhline(floors[key], color=colour, lw=1.0, ls=(0, (1, 3)),
                                      label=f"{key}: certified floor {floors[key]:.3g} (run certificate)"))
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


def _reach_floors(ctx: _Context) -> dict:
    """The reach certificate's floors per class (points, bodies, obstacles, ...) when it held, else {}: every
    distance of the run stayed above them, proved hold by hold (docs/guarantees.md)."""
    rc = ((ctx.run.summary.get("theory") or {}).get("sampled") or {}).get("run_certificate") or {}
    return dict(rc.get("reach_floors") or {}) if rc.get("holds") and rc.get("kind") == "reach" else {}


def _body_distance(ax: Axes, ctx: _Context) -> list:
    """With body avoidance: the closest body pair of different robots per sample, and r_body."""
    d = ctx.run.arrays.get("min_body_distance")
    entry = ctx.run.summary.get("min_body_distance") or {}
    if d is None or len(d) != len(ctx.t):
        return []
    out = ax.plot(ctx.t, d, color="k", lw=1.5, ls=":", label="closest bodies (stand-ins)")
    if entry.get("avoidance_radius"):
        out.append(ax.axhline(entry["avoidance_radius"], color="k", lw=1.2, ls="--",
                              label="r_body (body avoidance radius)"))
    if entry.get("agents") and math.isfinite(entry.get("value", math.inf)):
        (a, b), (ba, bb) = entry["agents"], entry["bodies"]
        out += ax.plot(entry["time"], entry["value"], "v", color="k", ms=7, zorder=5, clip_on=False,
                       label=f"min {entry['value']:.3g} {ctx.lu} ({a}:{ba}–{b}:{bb})")
    return out


#: The cell's classes in the distances figure: (array and summary key, colour, label, radius label, name keys).
_CELL = (
    ("min_obstacle_distance", "saddlebrown", "closest body–obstacle", "r_obs", ("agent", "body", "obstacle")),
    ("min_self_distance", "purple", "closest own links", "r_self", ("agent", "bodies")),
)


def _cell_panel(ax: Axes, ctx: _Context) -> None:
    """The cell's classes (lower panel): the closest body–obstacle and own-link pairs against their r [m],
    and the smallest joint-limit margin against the clearance on a right-hand axis [rad or m]."""
    out: list = []
    for key, colour, label, rname, names in _CELL:
        d, entry = ctx.run.arrays.get(key), ctx.run.summary.get(key) or {}
        if d is None or len(d) != len(ctx.t):
            continue
        out += ax.plot(ctx.t, d, color=colour, lw=1.4, ls="-", label=f"{label} (stand-ins)")
        if entry.get("avoidance_radius"):
            out.append(ax.axhline(entry["avoidance_radius"], color=colour, lw=1.0, ls="--", label=rname))
        floor = _reach_floors(ctx).get({"min_obstacle_distance": "obstacles", "min_self_distance": "self"}[key])
        if floor is not None:
            out.append(ax.axhline(floor, color=colour, lw=1.0, ls=(0, (1, 3)),
                                  label=f"certified floor {floor:.3g} (run certificate)"))
        if math.isfinite(entry.get("value", math.inf)) and entry.get("agent"):
            who = ":".join(str(v if not isinstance(v, list) else "–".join(v)) for v in (entry[n] for n in names))
            out += ax.plot(entry["time"], entry["value"], "v", color=colour, ms=7, zorder=5, clip_on=False,
                           label=f"min {entry['value']:.3g} {ctx.lu} ({plain(who)})")  # names from the user
    d, entry = ctx.run.arrays.get("min_joint_limit_margin"), ctx.run.summary.get("min_joint_limit_margin") or {}
    if d is not None and len(d) == len(ctx.t) and entry.get("clearance") is not None:
        right = ax.twinx()
        out += right.plot(ctx.t, d, color="teal", lw=1.4, label="smallest joint-limit margin (right axis)")
        out.append(right.axhline(entry["clearance"], color="teal", lw=1.0, ls="--", label="clearance (right axis)"))
        if math.isfinite(entry.get("value", math.inf)):
            where = plain(f"{entry['agent']}:{entry['joint']}, {entry['limit']}")  # names from the user and URDF
            out += right.plot(entry["time"], entry["value"], "v", color="teal", ms=7, zorder=5, clip_on=False,
                              label=f"min {entry['value']:.3g} ({where})")
        right.set_ylim(0.0, 1.05 * max(float(np.nanmax(d, initial=0.0)), entry["clearance"] + (entry["margin"] or 0)))
        right.set_ylabel("joint-limit margin [rad or m]", color="teal")
    ax.set_ylim(bottom=0.0)
    ax.set_xlim(ctx.t[0], ctx.t[-1] if ctx.t[-1] > ctx.t[0] else ctx.t[0] + 1.0)
    ax.set(xlabel="time t [s]", ylabel=f"distance [{ctx.lu}]", title="the cell: obstacles, own links, joint limits")
    _grid(ax)
    ax.legend(handles=out, fontsize="x-small", loc="upper left", bbox_to_anchor=(1.14, 1.0))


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
