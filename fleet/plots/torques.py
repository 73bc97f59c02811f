"""What the control law commands: τ_i per joint or ||τ_i||, with effort limits."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .common import _Context, _grid, _legend, _no_data, _per_agent
from .motion import _nanmax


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
