"""The run summary (fleet.io.summary): judging observer errors against their bounds."""

from __future__ import annotations


def test_rounding_against_a_zero_bound_is_no_excess():
    """Without a disturbance the bound is 0 and d̂ carries ~1e-14 of rounding: 'ok', not 'EXCEEDS'."""
    from fleet.io.summary import within_bound

    assert within_bound(1.8e-14, 0.0) and within_bound(0.7142857, 0.7142857142857142)
    assert not within_bound(1e-6, 0.0) and not within_bound(0.72, 0.714)
