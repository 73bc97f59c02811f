"""The summary figure of a sweep: one column per parameter combination.

Three panels share the combinations on the x axis:

1. outcome of the runs: fraction collision-free, with a collision, diverged,
   failed (stacked), with the number of runs on top;
2. the distribution of the smallest distance between any two tracked points
   of each run (box plot and the runs as dots), against the avoidance radius r;
3. the observer error against its bound: per run, max over agents of
   ``max ||e_i||`` over the second half of the run divided by the agent's bound
   (η_i or c_i ω_i); below 1 means within the bound.

Only :class:`matplotlib.figure.Figure` objects are used (no ``pyplot`` state).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..io.atomic import atomic_write
from .table import FIGURE

OUTCOMES = (  # (label, colour)
    ("collision-free", "#2ca02c"),
    ("collision", "#d62728"),
    ("diverged", "#ff7f0e"),
    ("failed", "#7f7f7f"),
)
DPI = 100
MAX_WIDTH = 24.0  # [in]; wider sweeps get rotated tick labels


def _short_names(keys) -> list[str]:
    short = [k.split(".")[-1] for k in keys]
    return short if len(set(short)) == len(short) else list(keys)


def _fmt(v) -> str:
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float):
        return f"{v:g}"
    return v if isinstance(v, str) else json.dumps(v)


def combinations(table, keys) -> tuple[list[str], list[np.ndarray]]:
    """Labels of the parameter combinations (in table order) and each one's row indices."""
    if not keys:
        return ["all runs"], [np.arange(len(table))]
    names = _short_names(keys)
    combos = table[list(keys)].map(lambda v: json.dumps(v, default=str)).agg("|".join, axis=1)
    labels, groups = [], []
    for combo in dict.fromkeys(combos):
        idx = np.flatnonzero((combos == combo).to_numpy())
        row = table.iloc[idx[0]]
        labels.append("\n".join(f"{n}={_fmt(row[k])}" for n, k in zip(names, keys, strict=True))
                      .replace("$", r"\$"))  # user values drawn literally, never as mathtext
        groups.append(idx)
    return labels, groups


def _outcome(row) -> str:
    if row["status"] == "completed":
        return "collision-free" if row["collision_free"] else "collision"
    if row["status"] == "diverged":
        return "diverged"
    return "failed"


def plot_sweep(table, keys) -> Figure:
    """The summary figure of a sweep results table (see the module docstring)."""
    labels, groups = combinations(table, keys)
    n = len(labels)
    longest = max(len(line) for lab in labels for line in lab.split("\n"))
    per = max(0.8, 0.085 * longest)  # [in] per combination, so tick labels do not overlap
    rotate = 2.5 + per * n > MAX_WIDTH
    width = min(MAX_WIDTH, max(7.0, 2.5 + (0.45 if rotate else per) * n))
    fig = Figure(figsize=(width, 10.0), dpi=DPI, layout="constrained")
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
    x = np.arange(n)
    _outcomes(ax1, x, groups, [_outcome(r) for _, r in table.iterrows()])
    completed = (table["status"] == "completed").to_numpy()
    done = [g[completed[g]] for g in groups]  # distributions: completed runs only
    _min_distances(ax2, x, done, table)
    _observer_ratios(ax3, x, done, table["observer_error_ratio"].to_numpy(dtype=float))
    ax3.set_xticks(
        x,
        labels,
        fontsize=9 if n <= 12 else 7,
        rotation=60 if rotate else 0,
        ha="right" if rotate else "center",
    )
    ax3.set_xlim(-0.6, n - 0.4)
    fig.suptitle(f"sweep: {len(table)} runs, {n} parameter combination{'s' if n != 1 else ''}")
    return fig


def _legend(ax) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, frameon=False)


def _min_distances(ax, x, groups, table) -> None:
    _distribution(ax, x, groups, table["min_distance"].to_numpy(dtype=float))
    radius = table["avoidance_radius"].to_numpy(dtype=float)
    for xi, g in zip(x, groups, strict=True):
        r = radius[g][np.isfinite(radius[g])]
        if r.size:
            ax.hlines(float(np.median(r)), xi - 0.45, xi + 0.45, color="#d62728", lw=2, zorder=3)
    ax.plot([], [], color="#d62728", lw=2, label="avoidance\nradius r")
    _legend(ax)
    ax.set_ylabel("min distance between agents")
    ax.set_title("smallest distance over each run (completed runs)", fontsize="medium")


def _observer_ratios(ax, x, groups, ratio: np.ndarray) -> None:
    ax.set_ylabel("late max ‖e‖ / bound")
    ax.set_title("observer error ÷ bound (worst agent, 2nd half, completed runs)", fontsize="medium")
    shown = np.concatenate([ratio[g] for g in groups]) if groups else ratio[:0]
    if not np.any(np.isfinite(shown)):
        ax.text(
            0.5,
            0.5,
            "no observer error bound in these runs",
            transform=ax.transAxes,
            ha="center",
            va="center",
            color="0.4",
        )
        return
    _distribution(ax, x, groups, ratio)
    ax.axhline(1.0, color="#d62728", lw=2, label="bound\n(η_i or c_i·ω_i)")
    finite = shown[np.isfinite(shown) & (shown > 0)]
    if finite.size and finite.max() / finite.min() > 100:
        ax.set_yscale("log")
    _legend(ax)


def _outcomes(ax, x, groups, outcome) -> None:
    bottom = np.zeros(len(groups))
    outcome = np.asarray(outcome, dtype=object)
    for label, color in OUTCOMES:
        frac = np.array([np.mean(outcome[g] == label) if len(g) else 0.0 for g in groups])
        if not frac.any():
            continue
        ax.bar(x, frac, bottom=bottom, color=color, width=0.7, label=label)
        bottom += frac
    free = np.asarray(outcome) == "collision-free"
    done = np.isin(outcome, ["collision-free", "collision"])  # completed runs, as in the printed table
    for xi, g in zip(x, groups, strict=True):
        others = len(g) - int(done[g].sum())
        text = f"{int(free[g].sum())}/{int(done[g].sum())} free" + (f"\n+{others} not completed" if others else "")
        ax.text(xi, 1.02, text, ha="center", va="bottom", fontsize=8)
    ax.set_ylim(0, 1.22)
    ax.set_yticks([0, 0.25, 0.5, 0.75, 1.0])
    ax.set_ylabel("fraction of runs")
    ax.set_title("collision-free rate")
    _legend(ax)


def _distribution(ax, x, groups, values) -> None:
    """A box plot per group plus the values as jittered dots (non-finite values left out)."""
    rng = np.random.default_rng(0)  # jitter only; fixed so figures are reproducible
    data = [values[g][np.isfinite(values[g])] for g in groups]
    keep = [i for i, d in enumerate(data) if d.size]
    if keep:
        ax.boxplot(
            [data[i] for i in keep],
            positions=x[keep],
            widths=0.5,
            showfliers=False,
            medianprops={"color": "black"},
            boxprops={"color": "0.3"},
        )
    for xi, d in zip(x, data, strict=True):
        ax.scatter(
            xi + rng.uniform(-0.15, 0.15, d.size), d, s=10, color="#1f77b4", alpha=0.6, zorder=2
        )
    ax.grid(axis="y", alpha=0.3)


def save_sweep_figure(table, keys, out_dir) -> Path:
    """Draw :func:`plot_sweep` into ``out_dir/summary.png``; returns the path."""
    path = Path(out_dir) / FIGURE
    fig = plot_sweep(table, keys)
    return atomic_write(path, lambda f: fig.savefig(f, format="png"))


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a rate k/n (for the printed table)."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))
