r"""Disturbance signals :math:`d_i(t)` acting on an agent's joints, with their bounds.

A disturbance of agent i enters its dynamics as
:math:`M_i \ddot q_i + C_i \dot q_i + g_i = \tau_i + d_i(t)`, ``d_i(t)`` of shape
(dim,) = (nv,) [N or N m per joint]. Every model states bounds that the
observer theory needs, so that they can be derived instead of guessed:

- :meth:`Disturbance.sup_norm`: :math:`\ge \sup_t \|d(t)\|`;
- :meth:`Disturbance.sup_rate`: :math:`\ge \sup_t \|\dot d(t)\|` where d is
  differentiable (the advanced observer's :math:`\omega_i`, property P4);
- :meth:`Disturbance.max_jump`: :math:`\ge \|d(t^+) - d(t^-)\|` at a jump (the
  simple observer's error is reset by at most this much at every jump);
- :meth:`Disturbance.min_jump_interval`: time between two jumps [s] (lower bound).

For many agents use :class:`fleet.plant.disturbance_bank.DisturbanceBank`, which
stacks all the terms once and evaluates every agent's disturbance in a few
vectorised numpy calls.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..arrays import readonly
from ..errors import ScenarioError

#: Pulse values are generated in blocks of this many intervals.
PULSE_BLOCK = 256


def _check_dim(dim, what: str) -> int:
    if isinstance(dim, bool) or not isinstance(dim, int | np.integer) or dim < 1:
        raise ScenarioError(f"{what}: dim must be a positive integer, got {dim!r}")
    return int(dim)


def _number(value, what: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError) as e:
        raise ScenarioError(f"{what} must be a number, got {value!r}") from e


def _vector(value, what: str, dim: int | None = None) -> np.ndarray:
    """A finite 1-D float vector (scalars broadcast to ``dim``), read-only."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise ScenarioError(f"{what} must be a number or a list of numbers, got {value!r}") from e
    if a.ndim == 0 and dim is not None:
        a = np.full(dim, float(a))
    if a.ndim != 1 or a.size == 0 or (dim is not None and a.shape != (dim,)):
        want = f"{dim} numbers" if dim is not None else "a non-empty list of numbers"
        raise ScenarioError(f"{what} must be {want}, got {value!r}")
    if not np.all(np.isfinite(a)):
        raise ScenarioError(f"{what} must be finite numbers, got {a.tolist()!r}")
    return readonly(a, copy=False)


class Disturbance(ABC):
    """A signal d(t) of shape (dim,), with bounds on its size, rate and jumps."""

    dim: int

    @abstractmethod
    def __call__(self, t: float) -> np.ndarray:
        """Value d(t), shape (dim,), at time ``t`` [s]."""

    @abstractmethod
    def rate(self, t: float) -> np.ndarray:
        """Time derivative :math:`\\dot d(t)`, shape (dim,) (0 on flat parts and at jumps)."""

    @abstractmethod
    def sup_norm(self) -> float:
        """Upper bound on :math:`\\sup_t \\|d(t)\\|`."""

    @abstractmethod
    def sup_rate(self) -> float:
        """Upper bound on :math:`\\sup_t \\|\\dot d(t)\\|` where d is differentiable."""

    def max_jump(self) -> float:
        """Upper bound on :math:`\\|d(t^+) - d(t^-)\\|` at a jump (0: continuous)."""
        return 0.0

    def min_jump_interval(self) -> float:
        """Lower bound on the time between two jumps [s] (``inf``: no jumps)."""
        return math.inf

    def jump_grid(self) -> tuple[float, float] | None:
        """``(period, offset)`` [s] if jumps can only occur at ``offset + k period``."""
        return None

    def next_jump(self, t: float) -> float:
        """First time strictly after ``t`` [s] at which d may jump (``inf``: none)."""
        return math.inf

    def sample(self, times: np.ndarray) -> np.ndarray:
        """Values at many times, shape (T, dim), for times of shape (T,)."""
        values = [self(float(t)) for t in np.asarray(times, dtype=float).ravel()]
        return np.array(values).reshape(-1, self.dim)

    @property
    def is_continuous(self) -> bool:
        """True when d(t) never jumps."""
        return self.max_jump() == 0.0


@dataclass(frozen=True, eq=False)
class Zero(Disturbance):
    """No disturbance: d(t) = 0, shape (dim,)."""

    dim: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "dim", _check_dim(self.dim, "Zero"))

    def __call__(self, t: float) -> np.ndarray:
        return np.zeros(self.dim)

    def rate(self, t: float) -> np.ndarray:
        return np.zeros(self.dim)

    def sup_norm(self) -> float:
        return 0.0

    def sup_rate(self) -> float:
        return 0.0

    def sample(self, times: np.ndarray) -> np.ndarray:
        return np.zeros((np.size(times), self.dim))


@dataclass(frozen=True, eq=False)
class Constant(Disturbance):
    """A constant disturbance d(t) = value, shape (dim,) = value's shape."""

    value: np.ndarray
    dim: int = field(init=False)

    def __post_init__(self) -> None:
        v = _vector(self.value, "Constant value")
        object.__setattr__(self, "value", v)
        object.__setattr__(self, "dim", v.size)

    def __call__(self, t: float) -> np.ndarray:
        return self.value.copy()

    def rate(self, t: float) -> np.ndarray:
        return np.zeros(self.dim)

    def sup_norm(self) -> float:
        return float(np.linalg.norm(self.value))

    def sup_rate(self) -> float:
        return 0.0

    def sample(self, times: np.ndarray) -> np.ndarray:
        return np.tile(self.value, (np.size(times), 1))


@dataclass(frozen=True, eq=False)
class Sine(Disturbance):
    """Sinusoids per component: :math:`d_k(t) = a_k \\sin(\\omega_k t + \\varphi_k)`.

    Attributes:
        amplitude: :math:`a`, shape (dim,) or a scalar broadcast to ``dim``.
        frequency: :math:`\\omega` [rad/s], shape (dim,) or scalar.
        phase: :math:`\\varphi` [rad], shape (dim,) or scalar.
        dim: number of components; inferred from the first array argument if omitted.
    """

    amplitude: np.ndarray
    frequency: np.ndarray
    phase: np.ndarray = 0.0  # type: ignore[assignment]  # scalars are broadcast
    dim: int = None  # type: ignore[assignment]  # None: inferred from the arrays

    def __post_init__(self) -> None:
        dim = self.dim
        if dim is None:
            sizes = [
                np.size(v) for v in (self.amplitude, self.frequency, self.phase) if np.ndim(v) > 0
            ]
            if not sizes:
                raise ScenarioError("Sine: give dim, or amplitude/frequency/phase as lists")
            dim = sizes[0]
        dim = _check_dim(dim, "Sine")
        for name in ("amplitude", "frequency", "phase"):
            v = _vector(getattr(self, name), f"Sine {name}", dim)
            object.__setattr__(self, name, v)
        object.__setattr__(self, "dim", dim)

    def __call__(self, t: float) -> np.ndarray:
        return self.amplitude * np.sin(self.frequency * t + self.phase)

    def rate(self, t: float) -> np.ndarray:
        return self.amplitude * self.frequency * np.cos(self.frequency * t + self.phase)

    def sample(self, times: np.ndarray) -> np.ndarray:
        t = np.asarray(times, dtype=float).reshape(-1, 1)
        return self.amplitude * np.sin(self.frequency * t + self.phase)

    def sup_norm(self) -> float:
        """:math:`\\|a\\|`: an upper bound, exact when all components can peak together."""
        return float(np.linalg.norm(self.amplitude))

    def sup_rate(self) -> float:
        """:math:`\\sqrt{\\sum_k (a_k \\omega_k)^2}`, an upper bound on :math:`\\|\\dot d\\|`.

        Exact when all the cosines can be ±1 at one time, e.g.
        :math:`[3 \\sin t, 2 \\sin 2t]` gives 5 (at t = 0).
        """
        return float(np.linalg.norm(self.amplitude * self.frequency))


def _generate_block(seed: int, dim: int, low: np.ndarray, high: np.ndarray, b: int) -> np.ndarray:
    # default_rng(seed) is Generator(PCG64(seed)); each double uses one 64-bit draw,
    # so advancing by b * PULSE_BLOCK * dim draws lands on row b * PULSE_BLOCK
    bits = np.random.PCG64(seed)
    bits.advance(b * PULSE_BLOCK * dim)
    return low + (high - low) * np.random.Generator(bits).random((PULSE_BLOCK, dim))


@lru_cache(maxsize=1024)  # <= 1024 * PULSE_BLOCK * dim * 8 bytes (2 MB per dim)
def _cached_block(seed: int, dim: int, low: bytes, high: bytes, b: int) -> np.ndarray:
    lo, hi = np.frombuffer(low), np.frombuffer(high)
    return readonly(_generate_block(seed, dim, lo, hi, b), copy=False)


@dataclass(frozen=True, eq=False)
class Pulses(Disturbance):
    """Seeded piecewise-constant pulses, uniform in [low, high] per component.

    On interval k, :math:`[s + kT, s + (k+1)T)`, the value is
    ``low + (high - low) * u_k`` where ``u_k`` is row k of
    ``np.random.default_rng(seed).random((K, dim))``: it depends only on
    (seed, k), whatever the order of the queries (rows are produced in blocks
    of :data:`PULSE_BLOCK`; the generator is advanced to a block directly).
    Before the start s the value is that of interval 0, so the first jump is at
    s + T and jumps happen only at s + kT, k >= 1.

    Attributes:
        low: lower bound per component, shape (dim,) or scalar.
        high: upper bound per component, ``high >= low``.
        period: T [s], > 0.
        seed: non-negative integer seed.
        dim: number of components (inferred from array ``low``/``high`` if omitted).
        start: s [s].
    """

    low: np.ndarray
    high: np.ndarray
    period: float
    seed: int
    dim: int = None  # type: ignore[assignment]  # None: inferred from the arrays
    start: float = 0.0

    def __post_init__(self) -> None:
        dim = self.dim
        if dim is None:
            sizes = [np.size(v) for v in (self.low, self.high) if np.ndim(v) > 0]
            if not sizes:
                raise ScenarioError("Pulses: give dim, or low/high as lists")
            dim = sizes[0]
        dim = _check_dim(dim, "Pulses")
        low, high = _vector(self.low, "Pulses low", dim), _vector(self.high, "Pulses high", dim)
        if np.any(low > high):
            raise ScenarioError(
                f"Pulses needs low <= high per component, got low = {low.tolist()}, "
                f"high = {high.tolist()}"
            )
        period = _number(self.period, "Pulses period")
        start = _number(self.start, "Pulses start")
        if not (math.isfinite(period) and period > 0.0):
            raise ScenarioError(f"Pulses period must be a positive time [s], got {self.period!r}")
        if not math.isfinite(start):
            raise ScenarioError(f"Pulses start must be a finite time [s], got {self.start!r}")
        seed = self.seed
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ScenarioError(f"Pulses seed must be a non-negative integer, got {self.seed!r}")
        for name, v in (
            ("low", low),
            ("high", high),
            ("period", period),
            ("start", start),
            ("dim", dim),
            ("seed", int(self.seed)),
        ):
            object.__setattr__(self, name, v)

    def interval(self, t):
        """Interval index k (>= 0) of time(s) ``t``: :math:`s + kT \\le t < s + (k+1)T`.

        The test is done on ``start + k * period`` as computed in floating point,
        so a jump happens exactly at the float ``start + k * period``.
        """
        if isinstance(t, float | int):
            s, T = self.start, self.period
            k = math.floor((t - s) / T)
            if s + (k + 1) * T <= t:
                k += 1
            elif s + k * T > t:
                k -= 1
            return max(k, 0)
        t = np.asarray(t, dtype=float)
        k = np.floor((t - self.start) / self.period)
        # make the edges exact in floating point: k is the k with start + k T <= t
        k = np.where(self.start + (k + 1) * self.period <= t, k + 1, k)
        k = np.where(self.start + k * self.period > t, k - 1, k)
        return np.maximum(k, 0).astype(np.int64)

    def block(self, b: int) -> np.ndarray:
        """Values of intervals ``b B .. (b+1) B - 1``, shape (B, dim), B = PULSE_BLOCK (read-only).

        Memoised per (seed, dim, low, high, b) by a small module-level cache.
        """
        return _cached_block(self.seed, self.dim, self.low.tobytes(), self.high.tobytes(), b)

    def generate_block(self, b: int) -> np.ndarray:
        """Like :meth:`block`, freshly computed (not cached), shape (B, dim)."""
        return _generate_block(self.seed, self.dim, self.low, self.high, b)

    def __call__(self, t: float) -> np.ndarray:
        k = int(self.interval(t))
        return self.block(k // PULSE_BLOCK)[k % PULSE_BLOCK].copy()

    def sample(self, times: np.ndarray) -> np.ndarray:
        k = self.interval(np.asarray(times, dtype=float).ravel())
        out = np.empty((k.size, self.dim))
        for b in np.unique(k // PULSE_BLOCK):
            sel = k // PULSE_BLOCK == b
            out[sel] = self.block(int(b))[k[sel] % PULSE_BLOCK]
        return out

    def rate(self, t: float) -> np.ndarray:
        return np.zeros(self.dim)

    def sup_norm(self) -> float:
        return float(np.linalg.norm(np.maximum(np.abs(self.low), np.abs(self.high))))

    def sup_rate(self) -> float:
        return 0.0

    def max_jump(self) -> float:
        """:math:`\\|high - low\\|` (= (high - low) sqrt(dim) for scalar bounds)."""
        return float(np.linalg.norm(self.high - self.low))

    def min_jump_interval(self) -> float:
        return self.period if self.max_jump() > 0.0 else math.inf

    def jump_grid(self) -> tuple[float, float] | None:
        return (self.period, self.start % self.period) if self.max_jump() > 0.0 else None

    def next_jump(self, t: float) -> float:
        if self.max_jump() == 0.0:
            return math.inf
        return self.start + (int(self.interval(t)) + 1) * self.period


@dataclass(frozen=True, eq=False)
class Sum(Disturbance):
    """Sum of disturbances of one dim, e.g. a constant bias plus pulses.

    Bounds add up (triangle inequality): sup_norm, sup_rate and max_jump are the
    sums of the terms' bounds (jumps of several terms may coincide).
    """

    terms: tuple[Disturbance, ...]
    dim: int = field(init=False)

    def __post_init__(self) -> None:
        terms = tuple(self.terms)
        if not terms or not all(isinstance(d, Disturbance) for d in terms):
            raise ScenarioError(f"Sum needs one or more Disturbance terms, got {self.terms!r}")
        dims = sorted({d.dim for d in terms})
        if len(dims) != 1:
            raise ScenarioError(f"Sum terms must all have the same dim, got dims {dims}")
        object.__setattr__(self, "terms", terms)
        object.__setattr__(self, "dim", dims[0])

    def __call__(self, t: float) -> np.ndarray:
        return sum((d(t) for d in self.terms[1:]), self.terms[0](t))

    def rate(self, t: float) -> np.ndarray:
        return sum((d.rate(t) for d in self.terms[1:]), self.terms[0].rate(t))

    def sample(self, times: np.ndarray) -> np.ndarray:
        return sum((d.sample(times) for d in self.terms[1:]), self.terms[0].sample(times))

    def sup_norm(self) -> float:
        return float(sum(d.sup_norm() for d in self.terms))

    def sup_rate(self) -> float:
        return float(sum(d.sup_rate() for d in self.terms))

    def max_jump(self) -> float:
        return float(sum(d.max_jump() for d in self.terms))

    def jump_grid(self) -> tuple[float, float] | None:
        grids = {d.jump_grid() for d in self.terms if not d.is_continuous}
        return grids.pop() if len(grids) == 1 else None

    def min_jump_interval(self) -> float:
        """Smallest time between jumps of the terms combined [s].

        One jumping term, or several on one grid: its interval. Terms on grids
        of one period with different offsets: the smallest gap between the
        offsets. Otherwise jumps of different terms can come arbitrarily close
        together and the only safe bound is 0.
        """
        jumping = [d for d in self.terms if not d.is_continuous]
        if len(jumping) <= 1:
            return jumping[0].min_jump_interval() if jumping else math.inf
        grids = [g for g in (d.jump_grid() for d in jumping) if g is not None]
        if len(grids) < len(jumping) or len({g[0] for g in grids}) != 1:
            return 0.0
        period = grids[0][0]
        offsets = np.sort([g[1] % period for g in grids])
        gaps = np.diff(np.append(offsets, offsets[0] + period))
        gaps = gaps[gaps > 1e-9 * period]  # offsets equal up to rounding share their jumps
        return float(gaps.min()) if gaps.size else period

    def next_jump(self, t: float) -> float:
        return min(d.next_jump(t) for d in self.terms)


def evaluate(disturbances: Sequence[Disturbance], t: float) -> np.ndarray:
    """All agents' disturbances at time ``t`` [s], concatenated: shape (Σ dim,).

    A one-off convenience; build a :class:`~fleet.plant.disturbance_bank.DisturbanceBank` once to evaluate
    many agents at many times.
    """
    return np.concatenate([d(t) for d in disturbances])
