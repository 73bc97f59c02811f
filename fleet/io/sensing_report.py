r"""What the declared sensing does to the observers' bounds (``summary.json["sensing"]``).

The bounds η and c·ω of :mod:`fleet.mathematics.observers` assume exact q, q̇ and that the
torque the controller commanded is the one applied. Under a non-ideal ``[sensing]`` chain
(:mod:`fleet.loop.sensing`) they no longer hold, for three reasons the summary names:

1. velocity noise: d̂ = δ + p(q, q̇) contains p = L M q̇ (advanced) or s q̇ (simple), so noise n on
   q̇ reaches d̂ directly, high-passed by the observer: d̂_n = s/(s + L) · L M n (advanced; the
   simple observer: s/(s + s M⁻¹) · s n);
2. torque delay: the plant gets τ_{k−d} while the observer assumes τ_k; it estimates the
   difference as part of the disturbance, so the error in d grows by about ‖τ_k − τ_{k−d}‖;
3. measurement delay: the model terms are evaluated at a past state.

For (1) the summary gives an estimate, ``observer_noise_rms`` per agent: the root-mean-square
of d̂_n with M frozen at q0, quantisation modelled as white noise of variance Δ²/12 (valid when
the motion spans many quanta), position and velocity noise white, every stage the chain's own
discrete filter: the backward difference (1 − z⁻¹)/h, the velocity low-pass α/(1 − (1 − α) z⁻¹),
the observer's high-pass as its backward-Euler step, (1 − z⁻¹)/((1 + λh) − z⁻¹) with λ = L_jj
(advanced) or s / M_jj (simple), and the ``observer.filter_hz`` low-pass. Each stage is linear, so

.. math::  \mathrm{E}\,\|\hat d_n\|^2 = \sum_j \sum_k G_{jk}^2\, \sigma_k^2\, \|h_{jk}\|_2^2,

with G = L M (advanced) or s I (simple), σ_k the white input's standard deviation and h_jk the
impulse response of the cascade. It is an estimate, not a bound (reasons 2 and 3 are not in it).
For white velocity or position noise it matches the closed loop within 15 %
(``tests/test_sensing.py``); for the quantisation of a nearly resting arm, whose error is far
from white, it overestimates (1.3-1.7× on a two-link arm with 14-bit encoders).
"""

from __future__ import annotations

import numpy as np
import scipy.signal

from ..loop.sensing import AgentChain
from ..mathematics.observers import AdvancedObserver, SimpleObserver

IMPULSE = 20000  # samples of each cascade's impulse response (every pole here decays much faster)


def _cascade_gain(stages, n: int = IMPULSE) -> float:
    """‖h‖₂² of a cascade of (b, a) IIR stages: Σ h_k² of its impulse response."""
    x = np.zeros(n)
    x[0] = 1.0
    for b, a in stages:
        x = scipy.signal.lfilter(b, a, x)
    return float(x @ x)


def _low_pass(alpha: float):
    return ([alpha], [1.0, -(1.0 - alpha)])


def observer_noise_rms(agent, spec, h: float, filter_hz: float) -> float | None:
    """The estimate of the module docstring for one agent (None without an observer)."""
    obs, rb = agent.observer, agent.robot
    nv = rb.nv
    M = rb.mass_matrix(agent.q0)
    if isinstance(obs, AdvancedObserver):
        L = np.asarray(obs.L)
        G, lam = L @ M, np.diag(L)
    elif isinstance(obs, SimpleObserver):
        G, lam = obs.s * np.eye(nv), obs.s / np.diag(M)
    else:
        return None
    quantum = np.zeros(nv)
    if spec.encoder_bits:
        quantum = AgentChain(spec, rb, h, 0).quantum
    pos_var = np.full(nv, spec.position_noise**2) + quantum**2 / 12.0
    vel_lp = [_low_pass(spec.filter_alpha(h))] if spec.velocity_filter_hz > 0 else []
    d_lp = [_low_pass(1.0 - np.exp(-2 * np.pi * filter_hz * h))] if filter_hz > 0 else []
    total = 0.0
    for j in range(nv):
        hp = [([1.0, -1.0], [1.0 + lam[j] * h, -1.0])]
        tail = vel_lp + hp + d_lp
        g_vel = _cascade_gain(tail) * spec.velocity_noise**2
        g_pos = _cascade_gain([([1.0 / h, -1.0 / h], [1.0])] + tail) if spec.velocity == "difference" else 0.0
        for k in range(nv):
            total += G[j, k] ** 2 * (g_vel + g_pos * pos_var[k])
    return float(np.sqrt(total))


def sensing_report(sc, system, specs, filters, h: float) -> dict:
    """The summary's ``sensing`` block: per agent the chain, its latency and the noise estimate."""
    from ..controller.latency import joint_latencies

    out = []
    for a, s, f in zip(system.agents, specs, filters, strict=True):
        joints = joint_latencies(a.robot, a.q0, system.gains.b, s.latency(h), s.velocity_filter_hz)
        worst = min(joints, key=lambda j: j.margin)
        out.append({
            "agent": a.name, "chain": s.describe(), "ideal": s.ideal, "latency_s": s.latency(h),
            "worst_joint": worst.joint, "phase_margin_deg": float(np.degrees(worst.margin)),
            "observer_filter_hz": f,
            "observer_noise_rms": None if s.ideal and f == 0 else observer_noise_rms(a, s, h, f),
        })
    return {"agents": out, "ideal": all(s.ideal for s in specs)}


def sensing_reason(specs) -> tuple[bool, str]:
    """(holds, one line) of the ``sensing_is_ideal`` condition."""
    bad = [s for s in specs if not s.ideal]
    if not bad:
        return True, "exact, fresh measurements; torques applied when commanded"
    s = bad[0]
    why = []
    if s.velocity == "difference" or s.velocity_noise or s.encoder_bits or s.position_noise:
        why.append("velocity noise reaches d̂ through p(q, q̇) (see sensing.observer_noise_rms)")
    if s.torque_delay_ticks:
        why.append("the applied torque is not the commanded one the observer assumes")
    if s.delay_ticks:
        why.append("the model terms lag the state")
    return False, f"{s.describe()}: the bounds eta / c*omega assume exact sensing; " + "; ".join(why)
