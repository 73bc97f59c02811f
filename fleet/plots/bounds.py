"""The run against the theory's bounds: ‖ξ(t)‖ against the ultimate bound, V_col(t) against V̄.

Top: ‖ξ(t)‖ = √(‖Z‖² + ‖Ẋ‖²) (joint space; Z = X − goal) and the formation error ‖S Z‖,
with the ultimate bound √(c₂/c₁)·ν_ε of Theorems 1-2 (summary ``theory.ultimate_bound``),
the bound ``theory.state_bound`` that V_col ≤ V̄ gives for all t, and the certified late bounds
(``theory.certified``: ‖SZ‖, and the master error ‖x_1 − x*‖ drawn with its bound). Bottom: V_col(t) of
(18) against V̄ = V_col(0) + W (``theory.V_col_bound``). Log axes: the a-priori bounds
are typically orders of magnitude above the run (docs/guarantees.md).
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..mathematics.theory import state_norm
from .common import _Context, _grid, _no_data


def _bounds(ctx: _Context) -> Figure:
    """‖ξ‖ against the ultimate bound (top) and V_col against its bound (bottom)."""
    title = "The run against the theory's bounds"
    th = ctx.s.get("theory") or {}
    v = ctx.array("V_col")
    if v is None and ctx.array("x") is None:
        return _no_data(ctx, title, "V_col, x")
    fig, axes = ctx.figure(title, 2, 1, sharex=True, size=(8.0, 6.5))
    _state_panel(ctx, axes[0, 0], th)
    _lyapunov_panel(ctx, axes[1, 0], th, v)
    axes[1, 0].set_xlabel("time t [s]")
    return fig


def _xi(ctx: _Context) -> np.ndarray | None:
    x, vs = ctx.array("x"), ctx.run.agent_arrays.get("v")
    target, off = ctx.target_series(), ctx.array("offsets")
    if ctx.s.get("formation_space") != "joint" or x is None or not vs or target is None or off is None:
        return None
    return state_norm(x, [np.asarray(a, dtype=float) for a in vs], target, off)


def _hline(ax: Axes, value, color: str, ls: str, label: str, digits: int = 3) -> None:
    if value is not None and np.isfinite(value) and value > 0:
        ax.axhline(float(value), color=color, ls=ls, lw=1.4, label=f"{label} = {float(value):.{digits}g}")


def _state_panel(ctx: _Context, ax: Axes, th: dict) -> None:
    xi = _xi(ctx)
    if xi is None:
        ax.text(0.5, 0.5, "task space: no ultimate bound\n(Theorems 1-2 do not carry over)",
                ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return
    t, s = ctx.t, ctx.stride
    ax.plot(t[::s], xi[::s], color="C0", lw=1.6, label=r"$\|\xi(t)\| = \|[X - X_{goal};\ \dot X]\|$")
    fe = ctx.array("formation_error")
    if fe is not None:
        ax.plot(t[::s], fe[::s], color="C2", lw=1.2, ls="--", label=r"formation error $\|S Z\|$")
    ok = "guaranteed" if th.get("ultimate_bound_guaranteed") else "NOT guaranteed"
    _hline(ax, th.get("ultimate_bound"), "red", "-", f"ultimate bound ({ok})")
    _hline(ax, th.get("state_bound"), "darkorange", "-.", r"bound for all t, from $V_{col}$")
    cert = th.get("certified") or {}
    _hline(ax, cert.get("formation_error"), "C2", ":", r"certified late bound on $\|SZ\|$")
    x = ctx.array("x")
    if cert.get("master_error") is not None and x is not None:
        x1 = np.linalg.norm(x[:, 0] - ctx.array("target"), axis=1)
        ax.plot(t[::s], x1[::s], color="C4", lw=1.0, label=r"master error $\|x_1 - x^*\|$")
        _hline(ax, cert["master_error"], "C4", ":", r"certified late bound on $\|x_1 - x^*\|$")
    ax.set_yscale("log")
    top = np.nanmax(xi) if np.any(np.isfinite(xi)) else np.nan
    if np.isfinite(top) and top > 0:  # ξ(0) = 0 (start at the goal) would stretch the log axis
        low = (cert.get("measured") or {}).get("master_error_late_max") or 1e-3 * top
        ax.set_ylim(bottom=min(1e-3 * top, 0.3 * low))
    ax.set_ylabel(f"[{ctx.lu}, {ctx.lu}/s]")
    _grid(ax, minor=True)
    ax.legend(fontsize="small", loc="best")


def _lyapunov_panel(ctx: _Context, ax: Axes, th: dict, v: np.ndarray | None) -> None:
    if v is None:
        ax.text(0.5, 0.5, "not recorded in this run: V_col", ha="center", transform=ax.transAxes)
        return
    t, s = ctx.t, ctx.stride
    ax.plot(t[::s], v[::s], color="C0", lw=1.6, label=r"$V_{col}(t)$ (18)")
    w = th.get("transient_energy") or 0.0
    label = r"bound $V_{col}(0) + W$" if w > 0 else r"bound $V_{col}(0)$"
    sampled = th.get("sampled") or {}
    cert = sampled.get("run_certificate") or {}
    if sampled.get("control_rate"):  # a zero-order hold: V_col(0) bounds the continuous law, not this run
        label += " (continuous-time law)"
    _hline(ax, th.get("V_col_bound"), "red", "-", label)
    if cert.get("holds") and cert.get("V_cert_max") is not None:
        _hline(ax, cert["V_cert_max"], "black", "--",
               r"run certificate: $V_{col}$ at every tick $\leq V_{cert,max}$", digits=10)
    if w > 0:
        _hline(ax, th.get("V_col_initial"), "grey", ":", r"$V_{col}(0)$ (the transient can exceed it)")
    pos = v[np.isfinite(v) & (v > 0)]
    if pos.size and pos.max() / pos.min() > 30.0:
        ax.set_yscale("log")
    ax.set_ylabel("V_col [-]")
    _grid(ax, minor=ax.get_yscale() != "linear")
    ax.legend(fontsize="small", loc="best")
