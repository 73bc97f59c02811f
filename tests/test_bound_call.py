"""fleet.mathematics.bound_call: a kernel's arguments bound once into one structref."""

from __future__ import annotations

import numba
import numpy as np

from fleet.mathematics.bound_call import Bound, bind, entry


@numba.njit(cache=True)
def _scaled_sum(x, y, out, a):
    for k in range(out.shape[0]):
        out[k] = a * x[k] + y[k]
    return out.shape[0]


@numba.njit(cache=True)
def _scaled_sum_bound(b, a):
    x, y, out = b.args
    return _scaled_sum(x, y, out, a)


def test_a_bound_call_reads_and_writes_the_callers_arrays():
    """The structref holds the arrays themselves: later changes to the inputs are read, the output is the
    caller's array; the entry point gives what the dispatcher and the plain kernel give."""
    rng = np.random.default_rng(0)
    x, y, out = rng.normal(size=5), rng.normal(size=5), np.zeros(5)
    b = bind(x, y, out)
    assert isinstance(b, Bound) and all(p is q for p, q in zip(b.args, (x, y, out), strict=True))
    call = entry(_scaled_sum_bound, b, 2.0)
    assert callable(call)
    x[...] = rng.normal(size=5)  # changed after binding: read at the call
    assert call(b, 2.0) == 5
    np.testing.assert_array_equal(out, 2.0 * x + y)
    want = np.zeros(5)
    _scaled_sum(x, y, want, -0.5)
    assert _scaled_sum_bound(b, -0.5) == 5
    np.testing.assert_array_equal(out, want)
