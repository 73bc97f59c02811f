"""The moving target: x*(t) and the master's tracked point per coordinate, and the tracking error.

Written as ``figures/target.<fmt>`` by :func:`fleet.plots.plot_run` whenever the run's target moves
(``[formation.path]`` or :meth:`fleet.FleetController.set_target`).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from .common import MASTER_COLOR, _Context, _grid

AXES = ("x", "y", "z")


def target_moves(ctx: _Context) -> bool:
    """Whether the recorded target x*(t) changes over the run."""
    target = ctx.target_series()
    return target is not None and len(target) > 1 and bool(np.nanmax(np.ptp(target, axis=0)) > 0.0)


def _target(ctx: _Context) -> Figure:
    """One panel per coordinate (target dashed red, master solid black), then ‖x_1 − x*‖."""
    target, x = ctx.target_series(), ctx.array("x")
    if target is None:  # only drawn when target_moves(ctx)
        raise ValueError("the run recorded no target")
    m = target.shape[1]
    title = "Master and its moving target"
    fig, axes = ctx.figure(title, m + 1, 1, sharex=True, size=(8.0, 1.7 * (m + 1) + 0.8))
    t, s = ctx.t, ctx.stride
    task = ctx.s.get("formation_space") == "task"
    unit = ctx.lu if task else "rad"
    names = AXES if task and m == 3 else tuple(f"q{k + 1}" for k in range(m))
    tr = ctx.s.get("tracking") or {}
    for k in range(m):
        ax = axes[k, 0]
        ax.plot(t[::s], target[::s, k], color="red", ls="--", lw=1.6, label="target x*(t)")
        if x is not None:
            ax.plot(t[::s], x[::s, 0, k], color=MASTER_COLOR, lw=1.4, label="master x₁(t)")
        ax.set_ylabel(f"{names[k]} [{unit}]")
        _grid(ax)
    axes[0, 0].legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax = axes[m, 0]
    if x is not None:
        err = np.linalg.norm(x[:, 0] - target, axis=1)
        ax.plot(t[::s], 1e3 * err[::s] if task else err[::s], color="C3", lw=1.4, label="‖x₁ − x*‖")
        scale = 1e3 if task else 1.0
        mean = float(np.nanmean(err))
        ax.axhline(scale * mean, color="C3", ls=":", lw=1.0, label=f"mean {scale * mean:.3g}")
        pos = err[np.isfinite(err) & (err > 0)]
        if pos.size:  # logarithmic: the gathering transient and mm-level tracking both readable
            hi = float(pos.max())
            ax.set_yscale("log")
            ax.set_ylim(scale * max(float(pos.min()), 1e-4 * hi), scale * hi * 1.5)
        ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ff = tr.get("feedforward")
    note = "" if ff is None else (" (with feedforward)" if ff else " (no feedforward)")
    ax.set_ylabel(f"tracking error [{'mm' if task else 'rad'}]")
    ax.set_title(f"tracking error{note}", fontsize="medium")
    ax.set_xlabel("time t [s]")
    _grid(ax)
    return fig
