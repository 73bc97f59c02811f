"""Disturbance signals: values, determinism of pulses, and the bounds the observers use."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from fleet.errors import ScenarioError
from fleet.plant.disturbance_bank import DisturbanceBank
from fleet.plant.disturbances import (
    PULSE_BLOCK,
    Constant,
    Disturbance,
    Pulses,
    Sine,
    Sum,
    Zero,
    evaluate,
)

TIMES = np.linspace(-1.0, 40.0, 40001)  # dense samples [s], 1 ms apart


@dataclass(frozen=True, eq=False)
class Ramp(Disturbance):
    """A kind the bank does not know: d = slope * t, to exercise its fallback path."""

    slope: float
    dim: int = 2

    def __call__(self, t):
        return np.full(self.dim, self.slope * t)

    def rate(self, t):
        return np.full(self.dim, self.slope)

    def sup_norm(self):
        return math.inf

    def sup_rate(self):
        return abs(self.slope) * math.sqrt(self.dim)


def observed_jumps(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample indices where a piecewise-constant signal changes, and the jump sizes."""
    step = np.linalg.norm(np.diff(values, axis=0), axis=1)
    where = np.flatnonzero(step > 0)
    return where, step[where]


def test_pulses_match_the_seeded_stream_in_any_query_order(rng):
    p = Pulses(-3.0, [3.0, 1.0], period=0.5, seed=7, start=2.0)
    k = np.arange(3 * PULSE_BLOCK + 17)
    stream = np.random.default_rng(7).random((k.size, 2))
    expected = np.array([-3.0, -3.0]) + np.array([6.0, 4.0]) * stream
    times = 2.0 + (k + 0.5) * 0.5
    order = rng.permutation(k.size)
    fresh = Pulses(-3.0, [3.0, 1.0], period=0.5, seed=7, start=2.0)
    shuffled = np.array([fresh(float(times[i])) for i in order])
    np.testing.assert_array_equal(shuffled, expected[order])
    np.testing.assert_array_equal(p.sample(times), expected)
    np.testing.assert_array_equal(p(times[5]), expected[5])
    other = Pulses(-3.0, [3.0, 1.0], period=0.5, seed=8, start=2.0)
    assert not np.array_equal(other.sample(times), expected)


def test_pulses_are_piecewise_constant_with_jumps_exactly_at_k_periods():
    start, period = 0.3, 0.1
    p = Pulses(-3.0, 3.0, period=period, seed=1, dim=2, start=start)
    for k in range(1, 300):
        edge = start + k * period
        before = np.nextafter(edge, -np.inf)
        np.testing.assert_array_equal(p(edge), p(np.nextafter(start + (k + 1) * period, 0)))
        assert not np.array_equal(p(edge), p(before))
        assert p.next_jump(before) == edge and p.next_jump(edge) == start + (k + 1) * period
    # before the start and during the first interval: interval 0's value, no jump
    np.testing.assert_array_equal(p(-5.0), p(start + 0.5 * period))
    assert p.next_jump(-5.0) == start + period


def test_pulse_values_stay_in_their_box():
    low, high = np.array([-3.0, 0.5, 2.0]), np.array([3.0, 0.5, 4.0])
    v = Pulses(low, high, period=0.01, seed=3).sample(TIMES)
    assert np.all(v >= low) and np.all(v <= high)
    assert np.all(v[:, 1] == 0.5)
    assert v[:, 0].min() < -2.9 and v[:, 0].max() > 2.9  # the box is actually filled


def test_pulse_bounds_hold_on_dense_samples():
    p = Pulses(-3.0, 3.0, period=0.25, seed=11, dim=2)
    v = p.sample(TIMES)
    assert np.linalg.norm(v, axis=1).max() <= p.sup_norm() == pytest.approx(3 * math.sqrt(2))
    where, size = observed_jumps(v)
    assert size.max() <= p.max_jump() == pytest.approx(6 * math.sqrt(2))
    assert np.diff(TIMES[where]).min() >= p.min_jump_interval() - 2e-3
    assert p.sup_rate() == 0.0 and not p.is_continuous
    np.testing.assert_array_equal(p.rate(1.0), 0.0)
    flat = Pulses(1.0, 1.0, period=0.25, seed=0, dim=2)
    assert flat.is_continuous and flat.min_jump_interval() == math.inf


def test_sine_values_rates_and_bounds():
    s = Sine([3.0, 2.0], [1.0, 2.0])  # the paper's advanced-DO disturbance
    assert s.sup_rate() == pytest.approx(5.0) and s.sup_norm() == pytest.approx(math.sqrt(13))
    assert np.linalg.norm(s.rate(0.0)) == pytest.approx(5.0)  # attained at t = 0
    v = s.sample(TIMES)
    np.testing.assert_allclose(v[:, 1], 2.0 * np.sin(2.0 * TIMES))
    fd = np.diff(v, axis=0) / np.diff(TIMES)[:, None]
    assert np.linalg.norm(fd, axis=1).max() <= s.sup_rate()
    assert np.linalg.norm(v, axis=1).max() <= s.sup_norm()
    h = 1e-6
    for t in (0.3, 1.7, 12.0):
        np.testing.assert_allclose(s.rate(t), (s(t + h) - s(t - h)) / (2 * h), atol=1e-8)
    assert s.is_continuous and s.max_jump() == 0.0
    broadcast = Sine(2.0, 3.0, phase=0.5, dim=3)
    np.testing.assert_allclose(broadcast(1.0), 2.0 * np.sin(3.5) * np.ones(3))
    assert broadcast.sup_rate() == pytest.approx(6.0 * math.sqrt(3))


def test_sum_bounds_add_up_and_hold():
    bias = Constant([5.0, 5.0])
    pulses = Pulses(-3.0, 3.0, period=0.5, seed=2, dim=2)
    wave = Sine([1.0, 0.5], [4.0, 3.0], [0.0, 1.0])
    d = Sum((bias, pulses, wave))
    assert d.sup_norm() == pytest.approx(bias.sup_norm() + pulses.sup_norm() + wave.sup_norm())
    assert d.sup_rate() == pytest.approx(wave.sup_rate())
    assert d.max_jump() == pulses.max_jump() and d.min_jump_interval() == 0.5
    v = d.sample(TIMES)
    np.testing.assert_allclose(v, bias.sample(TIMES) + pulses.sample(TIMES) + wave.sample(TIMES))
    assert np.linalg.norm(v, axis=1).max() <= d.sup_norm()
    # away from the jumps the finite-difference rate stays below sup_rate
    fd = np.diff(v, axis=0) / np.diff(TIMES)[:, None]
    smooth = np.ones(len(fd), bool)
    smooth[observed_jumps(pulses.sample(TIMES))[0]] = False
    assert np.linalg.norm(fd[smooth], axis=1).max() <= d.sup_rate()
    jumps = np.linalg.norm(np.diff(v, axis=0), axis=1)[~smooth]
    assert jumps.max() <= d.max_jump() + wave.sup_rate() * 1e-3


def test_sum_jump_intervals():
    def p(period, start, seed=0):
        return Pulses(-1.0, 1.0, period=period, seed=seed, dim=1, start=start)

    same_grid = Sum((p(0.5, 0.0), p(0.5, 1.5, seed=1)))
    assert same_grid.min_jump_interval() == 0.5 and same_grid.max_jump() == 4.0
    assert Sum((p(1.0, 0.0), p(1.0, 0.25))).min_jump_interval() == pytest.approx(0.25)
    assert Sum((p(1.0, 0.0), p(0.7, 0.0))).min_jump_interval() == 0.0  # can come arbitrarily close
    assert Sum((p(1.0, 0.3), p(0.7, 0.0))).next_jump(0.0) == pytest.approx(0.7)
    assert Sum((Zero(1), Constant([2.0]))).min_jump_interval() == math.inf


def test_bank_equals_per_agent_evaluation(rng):
    agents: list[Disturbance] = []
    for i in range(300):
        kind = i % 6
        if kind == 0:
            agents.append(
                Sum(
                    (
                        Sine([3.0, 2.0], [1.0, 2.0], rng.uniform(0, 6, 2)),
                        Pulses(-3.0, 3.0, 0.5, seed=i, dim=2),
                    )
                )
            )
        elif kind == 1:
            agents.append(Sum((Constant([5.0, 5.0]), Pulses(-3.0, 3.0, 0.5, seed=0, dim=2))))
        elif kind == 2:
            agents.append(Zero(3))
        elif kind == 3:
            agents.append(Pulses(-1.0, 2.0, period=0.3, seed=i, dim=1, start=0.1))
        elif kind == 4:
            inner = Sum((Sine(1.0, 5.0, dim=2), Sine(0.5, 2.0, 0.3, dim=2)))
            agents.append(Sum((inner, Ramp(0.1), Constant([1.0, -1.0]))))
        else:
            agents.append(Sine(rng.uniform(0, 2, 6), rng.uniform(0, 5, 6), rng.uniform(0, 6, 6)))
    bank = DisturbanceBank(agents)
    assert bank.dim == sum(d.dim for d in agents)
    for t in np.concatenate([[-1.0, 0.0, 0.5, 0.1 + 0.3 * 7], rng.uniform(0, 500, 50)]):
        flat = bank(float(t))
        np.testing.assert_allclose(flat, evaluate(agents, float(t)), rtol=0, atol=1e-12)
        rates = np.concatenate([d.rate(float(t)) for d in agents])
        np.testing.assert_allclose(bank.rate(float(t)), rates, rtol=0, atol=1e-12)
        for i in (0, 2, 7, 299):
            np.testing.assert_allclose(bank.agent(flat, i), agents[i](float(t)), atol=1e-12)
        assert bank.next_jump(float(t)) == min(d.next_jump(float(t)) for d in agents)


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: Pulses(3.0, -3.0, 0.5, seed=0, dim=2), r"low <= high"),
        (lambda: Pulses(-3.0, 3.0, 0.0, seed=0, dim=2), r"period must be a positive time"),
        (lambda: Pulses(-3.0, 3.0, float("nan"), seed=0, dim=2), r"period"),
        (lambda: Pulses(-3.0, [3.0, 1.0, 2.0], 0.5, seed=0, dim=2), r"high must be 2 numbers"),
        (lambda: Pulses(-3.0, 3.0, 0.5, seed=-1, dim=2), r"seed must be a non-negative integer"),
        (lambda: Pulses(-3.0, 3.0, 0.5, seed=0), r"give dim"),
        (lambda: Pulses([float("inf")], [1.0], 0.5, seed=0), r"low must be finite"),
        (lambda: Sine([1.0, 2.0], [1.0, 2.0, 3.0]), r"frequency must be 2 numbers"),
        (lambda: Sine([1.0, float("nan")], 1.0), r"amplitude must be finite"),
        (lambda: Constant([[1.0, 2.0]]), r"Constant value must be a non-empty list"),
        (lambda: Constant("abc"), r"Constant value must be a number"),
        (lambda: Zero(0), r"dim must be a positive integer"),
        (lambda: Sum((Zero(2), Zero(3))), r"same dim, got dims \[2, 3\]"),
        (lambda: Sum(()), r"one or more Disturbance"),
    ],
)
def test_invalid_disturbances_are_rejected_with_a_message(make, message):
    with pytest.raises(ScenarioError, match=message):
        make()


def test_sample_matches_pointwise_calls():
    ts = np.linspace(-0.5, 3.0, 37)
    for d in (
        Zero(2),
        Constant([1.0, 2.0]),
        Sine([1.0, 2.0], [3.0, 4.0]),
        Pulses(-1.0, 1.0, 0.2, seed=4, dim=2, start=0.1),
        Ramp(0.5),
    ):
        np.testing.assert_allclose(d.sample(ts), np.array([d(float(t)) for t in ts]), atol=1e-15)
