r"""Interval arithmetic over numpy arrays, rounded outward: the enclosures the certificates prove with.

An :class:`Interval` holds arrays ``lo`` and ``hi`` of one shape (many boxes at once: the
branch-and-bound of :mod:`fleet.mathematics.certificate` evaluates ~10⁴ boxes per call). Every
operation returns an interval that contains every value the operation can take on its operands:

- ``+``, ``-``, ``*`` and :meth:`Interval.square` compute the endpoints in floating point, then
  move each one ulp outward (``np.nextafter``). IEEE 754 round-to-nearest puts the computed
  endpoint within half an ulp of the exact one, so one ulp outward contains it.
- :meth:`Interval.reciprocal` (operands > 0) and :meth:`Interval.sqrt` (operands ≥ 0) are monotone:
  endpoints from the endpoints, rounded outward the same way (both correctly rounded in IEEE 754).
- Scalars (Python floats) are exact points.

Why not a library: python-flint's ``arb`` balls (on PyPI) are one Python object per number;
the branch-and-bound needs the same arithmetic on arrays of 10⁴ boxes, where a per-number
object costs ~10³ times more. ``tests/test_intervals.py`` checks every operation encloses
its values at random points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

_INF = np.inf
_TINY = 5e-324  # the smallest positive subnormal: nextafter(±0, ±inf)


@numba.njit(cache=True, nogil=True, boundscheck=False)
def _step(x, out, up):  # pragma: no cover - compiled
    """out = np.nextafter(x, +inf if up else -inf) elementwise, x and out 1-D contiguous float64.

    Bit for bit the same as numpy's: a finite nonzero double one ulp further from zero has its
    bit pattern (as int64, sign apart) one higher, one ulp closer to zero one lower; zeros step
    to ±5e-324, ∓inf towards ±inf to ∓max, NaN and the infinity stepped towards stay.
    """
    xb = x.view(np.int64)
    ob = out.view(np.int64)
    for k in range(x.shape[0]):
        v = x[k]
        if v != v or (up and v == np.inf) or (not up and v == -np.inf):
            out[k] = v
        elif v == 0.0:
            out[k] = _TINY if up else -_TINY
        elif (v > 0.0) == up:  # away from zero
            ob[k] = xb[k] + 1
        else:
            ob[k] = xb[k] - 1


def _outward(x, up: bool):
    """One ulp towards ±inf (np.nextafter), compiled for large arrays: the branch-and-bound's hot spot."""
    a = x if type(x) is np.ndarray and x.dtype == np.float64 else np.asarray(x, dtype=float)
    if a.size < 64:  # the compiled call's overhead (~1 µs) outweighs numpy's loop
        return np.nextafter(a, _INF if up else -_INF)
    flat = a.ravel() if a.flags.c_contiguous else np.ascontiguousarray(a).ravel()
    out = np.empty_like(flat)
    _step(flat, out, up)
    return out.reshape(a.shape)


def _down(x):
    return _outward(x, False)


def _up(x):
    return _outward(x, True)


@dataclass(frozen=True)
class Interval:
    """Closed intervals [lo, hi] elementwise; ``lo`` and ``hi`` float arrays of one shape."""

    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def point(cls, x) -> Interval:
        """The degenerate interval [x, x] (exact: x is a float)."""
        a = np.asarray(x, dtype=float)
        return cls(a, a)

    def __getitem__(self, idx) -> Interval:
        return Interval(self.lo[idx], self.hi[idx])

    def __add__(self, other) -> Interval:
        if isinstance(other, Interval):
            return Interval(_down(self.lo + other.lo), _up(self.hi + other.hi))
        return Interval(_down(self.lo + other), _up(self.hi + other))

    __radd__ = __add__

    def __neg__(self) -> Interval:
        return Interval(-self.hi, -self.lo)

    def __sub__(self, other) -> Interval:
        if isinstance(other, Interval):
            return Interval(_down(self.lo - other.hi), _up(self.hi - other.lo))
        return Interval(_down(self.lo - other), _up(self.hi - other))

    def __rsub__(self, other) -> Interval:
        return Interval(_down(other - self.hi), _up(other - self.lo))

    def __mul__(self, other) -> Interval:
        if not isinstance(other, Interval):
            c = float(other)
            a, b = self.lo * c, self.hi * c
            return Interval(_down(np.minimum(a, b)), _up(np.maximum(a, b)))
        a, b = self.lo * other.lo, self.lo * other.hi
        c, d = self.hi * other.lo, self.hi * other.hi
        lo = np.minimum(np.minimum(a, b), np.minimum(c, d))
        return Interval(_down(lo), _up(np.maximum(np.maximum(a, b), np.maximum(c, d))))

    __rmul__ = __mul__

    def square(self) -> Interval:
        """{x² : x ∈ [lo, hi]} (tighter than x·x: 0 when the interval holds 0)."""
        a, b = self.lo * self.lo, self.hi * self.hi
        hi = _up(np.maximum(a, b))
        lo = np.where((self.lo <= 0) & (self.hi >= 0), 0.0, _down(np.minimum(a, b)))
        return Interval(np.maximum(lo, 0.0), hi)

    def reciprocal(self) -> Interval:
        """1/x for intervals with lo > 0 (callers ensure it)."""
        return Interval(_down(1.0 / self.hi), _up(1.0 / self.lo))

    def sqrt(self) -> Interval:
        """√x for intervals with lo ≥ 0 (negative lo clipped to 0)."""
        return Interval(np.maximum(_down(np.sqrt(np.maximum(self.lo, 0.0))), 0.0), _up(np.sqrt(self.hi)))

    def contains(self, x) -> np.ndarray:
        """Elementwise lo ≤ x ≤ hi (for tests)."""
        return (self.lo <= x) & (x <= self.hi)


def norm_squared(components: list[Interval]) -> Interval:
    """‖v‖² = Σ_c v_c² for a vector given as intervals per component."""
    out = components[0].square()
    for c in components[1:]:
        out = out + c.square()
    return out


def hull(a: Interval, b: Interval) -> Interval:
    """The smallest interval holding both."""
    return Interval(np.minimum(a.lo, b.lo), np.maximum(a.hi, b.hi))
