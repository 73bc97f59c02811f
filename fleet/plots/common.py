"""What every figure of :mod:`fleet.plots` shares: the run as float arrays, names, colours, legends."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..io.results import RunData

FORMATS = ("png", "svg", "pdf")
SIZE = (8.0, 5.0)  # [in], at DPI below
DPI = 100
MAX_LEGEND = 10  # agents named in a legend; the rest are summarised
MAX_PAIRS = 15  # above this, pair distances are drawn thin grey
MAX_SAMPLES = 3000  # time samples drawn per line (data are strided above this)
MASTER_COLOR = "black"


def plain(text: object) -> str:
    r"""``text`` as matplotlib draws it literally: every ``$`` escaped, so user text (a scenario's
    ``name``, ``length_unit``, agent names) never opens mathtext (``$\frac{$`` made it raise)."""
    return str(text).replace("$", r"\$")


# --------------------------------------------------------------------- context
class _Context:
    """What every figure needs: arrays as floats (inf -> nan), names, colours, units."""

    def __init__(self, run: RunData):
        self.run = run
        self.s = run.summary
        self.t = np.asarray(run.t, dtype=float)
        self.names = [plain(n) for n in run.names]
        self.N = len(self.names)
        self.colors = _agent_colors(self.N)
        self.lu = plain(self.s.get("length_unit", "m"))
        # the paper's scenarios have unitless lengths: say what the unit is made of, not "[units]"
        self.force_u = "N or N·m" if self.lu == "m" else f"mass·{self.lu}/s²"
        self.energy_u = "J" if self.lu == "m" else f"energy, mass·{self.lu}²/s²"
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

    def target_series(self) -> np.ndarray | None:
        """The master's target x*(t) per sample, (T, m) (runs before moving targets stored it as (m,))."""
        a = self.array("target")
        if a is None or a.size == 0:
            return None
        if a.ndim == 1:
            return np.broadcast_to(a, (len(self.t), a.size))
        return a

    def figure(self, title: str, nrows: int = 1, ncols: int = 1, size=SIZE, **kw):
        fig = Figure(figsize=size, dpi=DPI, layout="constrained")
        axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
        fig.suptitle(f"{title}{self.subtitle()}")
        return fig, axes

    def subtitle(self) -> str:
        bits = [plain(self.s[k]) for k in ("scenario", "name") if self.s.get(k)][:1]
        obs = _observer_types(self.s, self.N)
        kinds = sorted({o for o in obs if o})
        if kinds:
            bits.append("/".join(kinds) + " DO")
        if self.s.get("formation_space"):
            bits.append(f"{plain(self.s['formation_space'])} space")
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
