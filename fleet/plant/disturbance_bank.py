"""Every agent's disturbance evaluated together: :class:`DisturbanceBank`.

The simulator asks for d(t) of all N agents at every evaluation; calling each
agent's :class:`~fleet.plant.disturbances.Disturbance` costs a few Python calls per
agent and term. The bank groups the terms once (constants, sines, pulses
sharing a period and start) and evaluates them in a fixed number of numpy
calls whatever N, with the same floating-point operations as the terms
themselves (``tests/test_disturbances.py`` checks it to 1e-12).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import ScenarioError
from .disturbances import PULSE_BLOCK, Constant, Disturbance, Pulses, Sine, Sum, Zero


def _leaves(d: Disturbance) -> list[Disturbance]:
    return [leaf for term in d.terms for leaf in _leaves(term)] if isinstance(d, Sum) else [d]


class DisturbanceBank:
    """Every agent's disturbance, evaluated together.

    Terms are grouped once at construction: constants into one vector, sines
    into stacked amplitude/frequency/phase arrays, pulses by (period, start)
    into tables of stacked rows; other kinds are called one by one. One
    evaluation is then a handful of numpy calls whatever the number of agents.

    Args:
        disturbances: one disturbance per agent, in agent order.

    Attributes:
        disturbances: the per-agent disturbances.
        slices: ``slices[i]`` is agent i's part of the flat vector.
        dim: total size Σ dim.
    """

    def __init__(self, disturbances: Sequence[Disturbance]):
        self.disturbances = tuple(disturbances)
        if not all(isinstance(d, Disturbance) for d in self.disturbances):
            raise ScenarioError("DisturbanceBank needs one Disturbance per agent")
        ends = np.cumsum([0] + [d.dim for d in self.disturbances])
        self.slices = tuple(slice(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:], strict=True))
        self.dim = int(ends[-1])
        self._constant = np.zeros(self.dim)
        sines: list[tuple[np.ndarray, Sine]] = []
        pulses: dict[tuple[float, float], list[tuple[np.ndarray, Pulses]]] = {}
        self._others: list[tuple[slice, Disturbance]] = []
        for sl, d in zip(self.slices, self.disturbances, strict=True):
            idx = np.arange(sl.start, sl.stop)
            for leaf in _leaves(d):
                if isinstance(leaf, Constant):
                    self._constant[sl] += leaf.value
                elif isinstance(leaf, Sine):
                    sines.append((idx, leaf))
                elif isinstance(leaf, Pulses):
                    pulses.setdefault((leaf.period, leaf.start), []).append((idx, leaf))
                elif not isinstance(leaf, Zero):
                    self._others.append((sl, leaf))
        cat = np.concatenate
        self._sine_add = _Scatter(cat([i for i, _ in sines]) if sines else [], self.dim)
        self._amp = cat([s.amplitude for _, s in sines]) if sines else np.zeros(0)
        self._freq = cat([s.frequency for _, s in sines]) if sines else np.zeros(0)
        self._phase = cat([s.phase for _, s in sines]) if sines else np.zeros(0)
        self._pulse_groups = [_PulseGroup(ms, self.dim) for ms in pulses.values()]
        self._sines_only = (
            self._sine_add.mode == "all" and not self._constant.any() and not self._pulse_groups and not self._others
        )

    def __call__(self, t: float) -> np.ndarray:
        """Flat vector of all disturbances at ``t`` [s], shape (dim,)."""
        if self._amp.size:
            s = self._freq * t
            s += self._phase
            np.sin(s, out=s)
            s *= self._amp
            if self._sines_only:  # the sines cover every entry once: out = s
                return s
            out = self._constant.copy()
            self._sine_add(out, s)
        else:
            out = self._constant.copy()
        for g in self._pulse_groups:
            g.add(out, g.row(t))
        for sl, d in self._others:
            out[sl] += d(t)
        return out

    def sines(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(ω, φ, a) of shape (dim,) when every entry is one sine ``a sin(ω t + φ)`` (else None).

        Lets a caller evaluate such banks inline: ``a * sin(ω t + φ)`` with the
        same operations as :meth:`__call__`.
        """
        return (self._freq, self._phase, self._amp) if self._sines_only else None

    def rate(self, t: float) -> np.ndarray:
        """Flat vector of all rates :math:`\\dot d(t)`, shape (dim,)."""
        out = np.zeros(self.dim)
        if self._amp.size:
            w = self._freq
            self._sine_add(out, self._amp * w * np.cos(w * t + self._phase))
        for sl, d in self._others:
            out[sl] += d.rate(t)
        return out

    def agent(self, flat: np.ndarray, i: int) -> np.ndarray:
        """Agent i's part of a flat vector, shape (dim_i,)."""
        return flat[self.slices[i]]

    def next_jump(self, t: float) -> float:
        """First time after ``t`` [s] at which some agent's disturbance may jump."""
        times = [g.next_jump(t) for g in self._pulse_groups if g.jumps]
        times += [d.next_jump(t) for _, d in self._others]
        return min(times, default=math.inf)


class _Scatter:
    """``out[idx] += vals`` for a fixed index array, by the cheapest exact route."""

    def __init__(self, idx, size: int):
        self.idx = np.asarray(idx, dtype=np.intp)
        self.size = size
        if np.array_equal(self.idx, np.arange(size)):
            self.mode = "all"
        elif np.unique(self.idx).size == self.idx.size:
            self.mode = "unique"
        else:
            self.mode = "bincount"

    def __call__(self, out: np.ndarray, vals: np.ndarray) -> None:
        if self.mode == "all":
            out += vals
        elif self.mode == "unique":
            out[self.idx] += vals
        else:
            out += np.bincount(self.idx, vals, self.size)


class _PulseGroup:
    """Pulse terms sharing (period, start): one interval index, stacked value rows.

    Members with equal (seed, dim, low, high) produce equal values and are
    generated once per block.
    """

    def __init__(self, members: list[tuple[np.ndarray, Pulses]], size: int):
        self.members = [p for _, p in members]
        self.add = _Scatter(np.concatenate([i for i, _ in members]), size)
        self.clock = self.members[0]
        self.jumps = any(p.max_jump() > 0.0 for p in self.members)
        self._keys = [(p.seed, p.dim, p.low.tobytes(), p.high.tobytes()) for p in self.members]
        self._tables: dict[int, np.ndarray] = {}

    def next_jump(self, t: float) -> float:
        c = self.clock
        return c.start + (int(c.interval(t)) + 1) * c.period

    def row(self, t: float) -> np.ndarray:
        k = int(self.clock.interval(t))
        b = k // PULSE_BLOCK
        table = self._tables.get(b)
        if table is None:
            made: dict[tuple, np.ndarray] = {}
            for p, key in zip(self.members, self._keys, strict=True):
                if key not in made:
                    made[key] = p.generate_block(b)
            table = np.concatenate([made[key] for key in self._keys], axis=1)
            if len(self._tables) >= 2:
                self._tables.clear()
            self._tables[b] = table
        return table[k % PULSE_BLOCK]
