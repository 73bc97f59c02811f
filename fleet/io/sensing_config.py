"""The ``[sensing]`` table (and ``[agents.sensing]`` overrides) as one :class:`~fleet.loop.sensing.SensingSpec`
per agent, checked against the run: the chain acts between plant and controller of a sampled run only."""

from __future__ import annotations

import math

from ..loop.sensing import SensingSpec
from ..robot.joint_coordinates import joint_coordinates
from .scenario import Scenario


def sensing_specs(sc: Scenario, robots=None) -> list[SensingSpec]:
    """Per agent its chain: ``[sensing]`` updated by the agent's ``[agents.sensing]`` keys.

    Raises:
        ScenarioError: a non-ideal chain in a continuous-time run (``simulation.control_rate = 0``),
            or on a robot with a multi-degree-of-freedom joint (``robots`` given).
    """
    base = sc.cfg.sensing.model_dump() if sc.cfg.sensing is not None else {}
    specs = []
    for a in sc.cfg.agents:
        over = a.sensing.model_dump() if a.sensing is not None else {}
        specs.append(SensingSpec(**{**base, **{k: v for k, v in over.items() if v is not None}}))
    if sc.cfg.simulation.control_rate == 0:
        for i, s in enumerate(specs):
            if not s.ideal:
                key = f"agents[{i}].sensing" if sc.cfg.agents[i].sensing is not None else "sensing"
                raise sc.error(key, f"the measurement chain ({s.describe()}) acts between plant and controller of "
                               "a sampled run only: set simulation.control_rate > 0 (e.g. 1000) or remove it")
    for i, (s, rb) in enumerate(zip(specs, robots or [], strict=False)):
        if not s.ideal:
            try:
                joint_coordinates(rb.model)
            except ValueError as exc:
                raise sc.error(f"agents[{i}].robot", str(exc)) from None
    return specs


def check_latency(sc: Scenario, agents, b: float) -> None:
    r"""The guard before a sampled run: refuse a scenario whose loop latency a joint's damping loop
    does not tolerate (:mod:`fleet.controller.latency`: phase margin of b/M_jj with the declared
    delays, hold, difference and filter, at least :data:`~fleet.controller.latency.PHASE_MARGIN`).

    The message names every agent that needs a fix (grouped by robot and joint, the worst first),
    the numbers, and the fixes each of which alone makes the worst joint pass: armature, b, the
    control rate, the velocity filter.
    """
    from ..controller import latency as lat

    specs = sensing_specs(sc, [a.robot for a in agents])
    rate = sc.cfg.simulation.control_rate
    if rate <= 0:
        return
    h = 1.0 / rate
    failing: dict = {}  # (robot, joint) -> [(agent index, JointLatency)]
    cache: dict = {}
    for i, (a, s) in enumerate(zip(agents, specs, strict=True)):
        ck = (a.robot.name, a.robot.locked_joints, tuple(a.robot.armature), s)
        if ck not in cache:
            cache[ck] = lat.joint_latencies(a.robot, a.q0, b, s.latency(h), s.velocity_filter_hz)
        for j in cache[ck]:
            if not j.ok:
                failing.setdefault((a.robot.name, j.joint), []).append((i, j, s))
    if not failing:
        return
    groups = sorted(failing.values(), key=lambda g: min(x[1].margin for x in g))
    i, j, s = groups[0][0]
    names = ", ".join(f"'{agents[k].name}'" for k, _, _ in groups[0])
    ticks = s.latency(1.0)
    fx = lat.fixes(j, b, h, ticks)
    fc = s.velocity_filter_hz
    filt = f" and the {fc:g} Hz velocity filter's lag {1e3 / (2 * math.pi * fc):.3g} ms" if fc > 0 else ""
    parts = []
    if fx["armature"] is not None:
        where = ", ".join(f"agents[{k}]" for k, _, _ in groups[0])
        parts.append(f"armature >= {fx['armature'] * 1.01:.3g} on joint '{j.joint}' (entry {j.index} of the "
                     f".armature of {where})")
    parts.append(f"control.b <= {fx['b_max'] * 0.99:.3g}")
    if fx["rate_min"] is not None:
        parts.append(f"simulation.control_rate >= {fx['rate_min'] * 1.01:.4g} Hz (and dt <= 1/rate)")
    if fx["filter_min"] is not None:
        parts.append(f"velocity_filter_hz >= {fx['filter_min'] * 1.01:.3g} (or 0)")
    if s.delay_ticks or s.torque_delay_ticks:
        parts.append("fewer delay_ticks / torque_delay_ticks")
    more = ""
    if len(groups) > 1:
        rest = [f"{rb} joint '{jt}' of " + ", ".join(f"'{agents[k].name}'" for k, _, _ in g)
                for (rb, jt), g in list(failing.items()) if g is not groups[0]]
        more = f"; also failing: {'; '.join(rest[:4])}{' ...' if len(rest) > 4 else ''}"
    key = f"agents[{i}].sensing" if sc.cfg.agents[i].sensing is not None else "sensing"
    raise sc.error(
        f"{key}.delay_ticks",
        f"the loop latency is too long for the damping loop of joint '{j.joint}' ({agents[i].robot.name}) of "
        f"agents {names}: b / min M_jj = {b:g} / {j.inertia:.4g} = {j.lam:.4g} rad/s against a latency of "
        f"{j.latency * 1e3:.3g} ms ({s.delay_ticks} + {s.torque_delay_ticks} ticks of delay at {rate:g} Hz, "
        f"hold{', difference' if s.velocity == 'difference' else ''}){filt} leaves a phase margin of "
        f"{math.degrees(j.margin):.3g}° < {math.degrees(lat.PHASE_MARGIN):.3g}° (fleet.controller.latency; "
        f"it tolerates {lat.tolerated_latency(j.lam, s.velocity_filter_hz) * 1e3:.3g} ms); fixes, each alone: "
        f"{', '.join(parts)}{more}",
    )


def latency_summary(sc: Scenario, agents, b: float) -> str | None:
    """One line for ``fleet check`` of a sampled run: the chain and the smallest phase margin (None: continuous)."""
    from ..controller import latency as lat

    rate = sc.cfg.simulation.control_rate
    if rate <= 0:
        return None
    h = 1.0 / rate
    specs = sensing_specs(sc)
    worst = None
    for a, s in zip(agents, specs, strict=True):
        for j in lat.joint_latencies(a.robot, a.q0, b, s.latency(h), s.velocity_filter_hz):
            if worst is None or j.margin < worst[1].margin:
                worst = (a.name, j, s)
    if worst is None:  # robots without joints
        return None
    name, j, s = worst
    return (f"{s.describe()} at {rate:g} Hz: smallest phase margin of a damping loop "
            f"{math.degrees(j.margin):.3g}° (>= {math.degrees(lat.PHASE_MARGIN):.3g}°; joint '{j.joint}' of '{name}', "
            f"latency {j.latency * 1e3:.3g} ms, tolerated {lat.tolerated_latency(j.lam, j.filter_hz) * 1e3:.3g} ms)")
