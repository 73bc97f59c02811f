r"""How much loop latency a joint's damping loop tolerates, and the guard built on it.

The damping term −b q̇ of (14) closes, on each joint j, the loop M_jj v̇_j = −b v_j,measured. A
real cell measures and drives late: the measured velocity is delayed by T [s] (measurement and
torque delay, half a period of zero-order hold, half a period for a backward difference) and
passed through the velocity filter F(s) = 1/(1 + s/ω_f), ω_f = 2π f_c. The open loop is

.. math::  G(s) = \frac{\lambda}{s}\, e^{-sT} F(s), \qquad \lambda = b / M_{jj},

its crossover ω_c solves |G(iω_c)| = 1, i.e. ω_c² (1 + ω_c²/ω_f²) = λ², and its phase margin is

.. math::  \varphi = \frac{\pi}{2} - \omega_c T - \arctan(\omega_c / \omega_f).

Without a filter φ > 0 is the exact stability condition λT < π/2 of v̇ = −λ v(t − T). The guard
asks for :data:`PHASE_MARGIN` (30°, the usual least phase margin of a design) instead of 0: the
damping loop is not alone (the formation, avoidance and observer terms close further loops through
the same delay) and the hold and the difference are only approximately delays. Measured on
``demos/ur5_fleet.toml`` at 1 kHz (19-bit encoders, differences filtered at 100 Hz; the wrist's
λ = b / M₆₆ = 175 rad/s): 3 + 1 ticks of delay (φ = 26°) and 4 + 1 (φ = 17°) run stably, 5 + 1
(φ = 7°) oscillates at the wrist and loses the formation (docs/controller.md). λ uses the smallest
M_jj over the sampled configurations (the fastest the loop gets). The latencies are those of
:mod:`fleet.loop.sensing`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PHASE_MARGIN = math.radians(30.0)  # [rad] the margin the guard asks of every joint's damping loop


def crossover(lam: float, omega_f: float) -> float:
    """ω_c [rad/s] with |G(iω_c)| = 1 for G = λ/s · 1/(1 + s/ω_f) (ω_f = inf: no filter)."""
    if not math.isfinite(omega_f):
        return lam
    a = (lam / omega_f) ** 2
    return omega_f * math.sqrt((math.sqrt(1.0 + 4.0 * a) - 1.0) / 2.0)


def phase_margin(lam: float, latency: float, filter_hz: float = 0.0) -> float:
    """φ [rad] of the damping loop λ = b/M_jj [1/s] with delay T [s] and a first-order filter at f_c [Hz]."""
    omega_f = 2 * math.pi * filter_hz if filter_hz > 0 else math.inf
    wc = crossover(lam, omega_f)
    return math.pi / 2 - wc * latency - (math.atan(wc / omega_f) if math.isfinite(omega_f) else 0.0)


def tolerated_latency(lam: float, filter_hz: float = 0.0, margin: float = PHASE_MARGIN) -> float:
    """The largest delay T [s] with φ ≥ ``margin`` (0 if the filter alone leaves less)."""
    slack = phase_margin(lam, 0.0, filter_hz) - margin
    return max(slack, 0.0) / crossover(lam, 2 * math.pi * filter_hz if filter_hz > 0 else math.inf)


def smallest_diagonal_inertia(robot, q0, samples: int = 64, seed: int = 0) -> np.ndarray:
    """min_q M_jj(q), shape (nv,), over q0 and ``samples`` seeded random configurations [kg m² or kg]."""
    rng = np.random.default_rng(seed)
    qs = [np.asarray(q0, float)] + [robot.random_configuration(rng) for _ in range(samples)]
    return np.min([np.diag(robot.mass_matrix(q)) for q in qs], axis=0)


@dataclass(frozen=True)
class JointLatency:
    """The guard's verdict on one joint's damping loop."""

    joint: str
    index: int
    inertia: float  # min M_jj [kg m²]
    lam: float  # b / M_jj [1/s]
    latency: float  # T [s]
    filter_hz: float
    margin: float  # φ [rad]

    @property
    def ok(self) -> bool:
        return self.margin >= PHASE_MARGIN


def joint_latencies(robot, q0, b: float, latency: float, filter_hz: float) -> list[JointLatency]:
    """Every joint's damping loop under a latency T [s] and a velocity filter at f_c [Hz]."""
    M = smallest_diagonal_inertia(robot, q0)
    names = robot.joint_names
    return [JointLatency(names[j], j, float(M[j]), b / float(M[j]), latency, filter_hz,
                         phase_margin(b / float(M[j]), latency, filter_hz)) for j in range(len(M))]


def _bisect(ok, good: float, bad: float, iters: int = 60) -> float:
    """The boundary of a monotone predicate between ``good`` (ok) and ``bad`` (not ok), on the good side."""
    for _ in range(iters):
        mid = 0.5 * (good + bad)
        good, bad = (mid, bad) if ok(mid) else (good, mid)
    return good


def fixes(j: JointLatency, b: float, h: float, ticks: float) -> dict:
    """What makes joint j pass, each alone: the largest b, the smallest armature to add, the smallest
    control rate [Hz] (the delays being ``ticks`` periods of h), the smallest filter cut-off [Hz]
    (None where that fix alone cannot reach the margin)."""
    lam_max = _bisect(lambda lam: phase_margin(lam, j.latency, j.filter_hz) >= PHASE_MARGIN, 0.0, j.lam)
    out: dict = {"b_max": lam_max * j.inertia, "armature": b / lam_max - j.inertia if lam_max > 0 else None}
    if phase_margin(j.lam, 0.0, j.filter_hz) > PHASE_MARGIN:
        h_max = _bisect(lambda x: phase_margin(j.lam, ticks * x, j.filter_hz) >= PHASE_MARGIN, 0.0, h)
        out["rate_min"] = 1.0 / h_max if h_max > 0 else None
    else:
        out["rate_min"] = None
    if j.filter_hz > 0 and phase_margin(j.lam, j.latency) > PHASE_MARGIN:
        f_hi = j.filter_hz
        while phase_margin(j.lam, j.latency, f_hi) < PHASE_MARGIN:
            f_hi *= 2.0
        out["filter_min"] = _bisect(lambda f: phase_margin(j.lam, j.latency, f) >= PHASE_MARGIN, f_hi, j.filter_hz)
    else:
        out["filter_min"] = None
    return out
