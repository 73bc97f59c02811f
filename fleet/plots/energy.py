"""Convergence: the formation error, distances to the master, and V_col (18)."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .common import MASTER_COLOR, _Context, _grid, _legend, _no_data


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
    offsets = ctx.array("offsets")
    if offsets is not None and ctx.N > 1 and offsets.size and np.all(offsets == 0.0):
        top.text(0.98, 0.95, "every formation offset is 0: the agents cannot all reach x* without\n"
                 "coming within r of each other, so this error cannot reach 0",
                 transform=top.transAxes, ha="right", va="top", fontsize="small",
                 bbox={"boxstyle": "round", "facecolor": "lightyellow", "alpha": 0.9})
    top.set_ylim(bottom=0.0)
    _grid(top)
    extra = []
    if x is not None:
        target = ctx.target_series()
        if target is not None and target.shape == x.shape[::2]:
            bottom.plot(t[::s], np.linalg.norm(x[::s, 0] - target[::s], axis=1), color=MASTER_COLOR,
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
    # V_col of (18) adds to ½ q̇ᵀMq̇ in the Lyapunov function, so it is an energy
    ax.set(xlabel="time t [s]", ylabel=f"V_col [{ctx.energy_u}]")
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
