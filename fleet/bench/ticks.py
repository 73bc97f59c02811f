r"""``fleet bench`` controller-tick cases: the latency of one :class:`~fleet.controller.FleetController` tick.

A tick is what a real-time loop calls at every control period: ``tau =
controller(t, q_list, v_list)`` — measurement in, the observers advanced over
the last period, law (14), torques out. Each case builds the controller of a
fleet, resets it, and times ``TICKS`` ticks at 50 different measured states
(cycled), best of ``REPEATS`` loops, in wall-clock and thread CPU time, with
BLAS threading left at its default. It is compared with the same floor as the
simulator's cases (:func:`fleet.bench.simulation.floor_per_evaluation`: per agent one
``aba``, one ``computeRNEADerivatives`` and one frame Jacobian, timed in tight
loops in the same process): ratio = tick / floor.

Cases: ``tick_ur5_fleet`` (``demos/ur5_fleet.toml``: 3 UR5s, two avoidance
points each, its body avoidance off: the floor has no body term),
``tick_ur5_fleet_bodies`` (the same with the demo's ``[bodies]`` table on: no
target, its cost is body avoidance's own budget), ``tick_ur5_16`` and
``tick_ur5_64`` (the ``ur5_circle`` fleets of the simulator's cases). Targets:
the demo's ratio ≤ 2.5; 64 UR5s within 1 ms (an aim).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

TICK_CASES = ("tick_ur5_fleet", "tick_ur5_fleet_bodies", "tick_ur5_16", "tick_ur5_64")
TICK_RATIO_TARGET = 2.5  # tick / floor for demos/ur5_fleet.toml
TICK_64_AIM_S = 1e-3  # [s] one tick of 64 UR5s
REPEATS = 5


def _scenario(name: str, repository: Callable):
    from ..io.scenario import load_scenario, validate
    from .simulation import ur5_circle

    if name.startswith("tick_ur5_fleet"):  # the demo; its [bodies] table off unless the case says bodies
        on = "true" if name.endswith("_bodies") else "false"
        return load_scenario(repository() / "demos" / "ur5_fleet.toml", [f"bodies.enabled={on}"])
    n = int(name.rsplit("_", 1)[1])
    return validate(ur5_circle(n, duration=1.0, dt=1e-3, record_dt=0.01, integrator="rk4"), source=name)


def run_tick_case(name: str, repository: Callable, quick: bool = False) -> dict:
    """Time one controller tick of case ``name`` (module docstring); returns a result row."""
    from ..controller.controller import FleetController
    from ..io.build import build_system
    from .simulation import floor_per_evaluation

    sc = _scenario(name, repository)
    ctrl = FleetController.from_scenario(sc)
    system = build_system(sc)[0]  # the same fleet's closed loop: for the floor's Pinocchio calls only
    q0, v0 = ctrl.initial_state
    rng = np.random.default_rng(0)
    states = []
    for _ in range(50):  # measured states near the start: small joint moves, random velocities
        qs = [a.robot.integrate(q, 0.02 * rng.normal(size=a.nv)) for a, q in zip(system.agents, q0, strict=True)]
        states.append((qs, [0.1 * rng.normal(size=a.nv) for a in system.agents]))
    ctrl.reset(*states[0])
    ticks = 200 if quick else max(500, 20000 // system.N)
    wall, cpu, t = math.inf, math.inf, 0.0
    for _ in range(2 if quick else REPEATS):
        w0, c0 = time.perf_counter(), time.thread_time()
        for k in range(ticks):
            t += 1e-3
            ctrl(t, *states[k % 50])
        w1, c1 = time.perf_counter(), time.thread_time()
        wall, cpu = min(wall, (w1 - w0) / ticks), min(cpu, (c1 - c0) / ticks)
    y = np.concatenate([*states[0][0], *states[0][1], np.zeros(system.nv_total)])
    floor = floor_per_evaluation(system, y)
    return {
        "case": name,
        "name": name,
        "agents": system.N,
        "status": "completed",
        "ticks": ticks,
        "tick_us": 1e6 * wall,
        "tick_cpu_us": 1e6 * cpu,
        "floor_us": 1e6 * floor["wall"],
        "floor_cpu_us": 1e6 * floor["cpu"],
        "overhead_ratio": wall / floor["wall"],
        "cpu_overhead_ratio": cpu / floor["cpu"],
        "floor_calls_us": floor["calls"],
    }


def format_tick_row(r: dict) -> str:
    return (f"{r['name']:<16} {r['agents']:>4} agents  tick {r['tick_us']:9.1f} µs (CPU {r['tick_cpu_us']:8.1f})"
            f"  floor {r['floor_us']:8.1f} µs  ratio {r['overhead_ratio']:5.2f} (CPU {r['cpu_overhead_ratio']:4.2f})")


def check_tick_targets(rows: list[dict]) -> list[dict]:
    """The controller targets the rows speak to."""
    out = []
    for r in rows:
        if r["case"] == "tick_ur5_fleet":
            out.append({"target": f"tick_ur5_fleet: tick / floor <= {TICK_RATIO_TARGET}",
                        "value": r["overhead_ratio"], "met": r["overhead_ratio"] <= TICK_RATIO_TARGET})
        if r["case"] == "tick_ur5_64":
            out.append({"target": "tick_ur5_64: one tick within 1 ms (aim)", "value": r["tick_us"] * 1e-6,
                        "met": r["tick_us"] * 1e-6 <= TICK_64_AIM_S})
    return out
