"""How well the observers estimate: ||d_i − d̂_i|| against each agent's bound (paper Fig. 4)."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .common import _Context, _float_or_none, _grid, _legend, _no_data, _observer_types, _per_agent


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
    if np.any(e > 0) or any(b is not None and b > 0 for b in bounds):  # log needs something positive to draw
        axes[0, 1].set_yscale("log")
        axes[0, 1].set_title("log scale", fontsize="medium")
    else:
        axes[0, 1].set_title("every error is 0 (no log scale)", fontsize="medium")
    extra = [Line2D([], [], color="grey", ls="--", label=_bound_label(ctx))]
    if ctx.N > 1 and np.allclose(e, e[:, :1], rtol=1e-6, atol=1e-9, equal_nan=True):
        extra.append(Line2D([], [], color="none", label="all agents' errors coincide"))
    _legend(axes[0, 1], ctx, extra)
    return fig


def _bound_label(ctx: _Context) -> str:
    kinds = {o for o in _observer_types(ctx.s, ctx.N) if o}
    listed = ctx.s.get("agents")
    agents = listed if isinstance(listed, list) else []
    filtered = any(isinstance(a, dict) and isinstance(a.get("observer"), dict) and "filter_lag_bound" in a["observer"]
                   for a in agents)
    lag = " + filter lag" if filtered else ""
    if kinds == {"simple"}:
        return f"bound η_i{lag} (dashed)"
    if kinds == {"advanced"}:
        return f"ultimate bound c_i ω_i{lag} (dashed)"
    return f"bound η_i or c_i ω_i{lag} (dashed)"
