r"""``fleet bench`` controller-tick cases: the latency of one :class:`~fleet.controller.FleetController` tick.

A tick is what a real-time loop calls at every control period: ``tau =
controller(t, q_list, v_list)`` — measurement in, the observers advanced over
the last period, law (14), torques out. Each case builds the controller of a
fleet, resets it, and times ``LATENCY_TICKS`` (10⁵) consecutive ticks at 50
different measured states (cycled, on a closed path that the supervisor passes), each tick on its own
(``time.perf_counter_ns`` before and after the call, about 0.1 µs of the
number), as a real-time loop sees them: the **median**, the **99th
percentile** and the **maximum** latency, and the mean CPU time per tick, with
BLAS threading left at its default and Python's garbage collector as it is.
Each tick is followed by one evaluation of the floor's calls (the same as the
simulator's cases, :func:`fleet.bench.simulation.floor_calls`: per agent one
``aba``, one ``computeRNEADerivatives`` and one frame Jacobian), timed the same
way, so that both see the same load of this shared machine: ratio = median tick
/ median floor sample, and the floor samples' 99th percentile / median is the
jitter that fixed work of that length has here (``floor_p99_over_median``). The
floor in tight loops (:func:`fleet.bench.simulation.floor_per_evaluation`, before
and after the ticks, the faster) is kept beside it (``floor_us``, ``tight_loop_ratio``).

Cases: ``tick_ur5_fleet`` (``demos/ur5_fleet.toml``: 3 UR5s, two avoidance
points each, its body avoidance and its table obstacle off: the floor has no
barrier term), ``tick_ur5_fleet_bodies`` (the same with the demo's ``[bodies]``
table on), ``tick_ur5_16`` and
``tick_ur5_64`` (the ``ur5_circle`` fleets of the simulator's cases). Targets
(issue 18): the demo's median tick ≤ 1.8 × the floor without its bodies and
≤ 2.0 × with them, the 99th percentile within 1.5 × the median; 64 UR5s within
1 ms (an aim). ``--quick`` times 2000 ticks (no targets).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

TICK_CASES = ("tick_ur5_fleet", "tick_ur5_fleet_bodies", "tick_ur5_16", "tick_ur5_64")
#: median tick / floor for demos/ur5_fleet.toml, without and with its [bodies] table (issue 18)
TICK_RATIO_TARGET = {"tick_ur5_fleet": 1.8, "tick_ur5_fleet_bodies": 2.0}
TICK_P99_TARGET = 1.5  # 99th percentile / median, the same two cases
TICK_64_AIM_S = 1e-3  # [s] one tick of 64 UR5s
LATENCY_TICKS = 100_000  # ticks timed one by one per case (issue 18: at least 10⁵)
QUICK_TICKS = 2000
N_STATES = 50  # measured states, cycled
WARM_TICKS = 500  # untimed ticks first (caches, branch predictors, the allocator's pools)


def _scenario(name: str, repository: Callable):
    from ..io.scenario import load_scenario, validate
    from .simulation import ur5_circle

    if name.startswith("tick_ur5_fleet"):  # the demo; its [bodies] table off unless the case says bodies
        on = "true" if name.endswith("_bodies") else "false"
        # the demo's table obstacle (the cell, issue 19) off: the law and its body avoidance alone
        return load_scenario(repository() / "demos" / "ur5_fleet.toml", [f"bodies.enabled={on}", "obstacles=[]"])
    n = int(name.rsplit("_", 1)[1])
    return validate(ur5_circle(n, duration=1.0, dt=1e-3, record_dt=0.01, integrator="rk4"), source=name)


def run_tick_case(name: str, repository: Callable, quick: bool = False) -> dict:
    """Time one controller tick of case ``name`` (module docstring); returns a result row."""
    from ..controller.controller import FleetController
    from ..io.build import build_system
    from .simulation import floor_calls, floor_per_evaluation

    sc = _scenario(name, repository)
    ctrl = FleetController.from_scenario(sc)
    system = build_system(sc)[0]  # the same fleet's closed loop: for the floor's Pinocchio calls only
    q0, v0 = ctrl.initial_state
    rng = np.random.default_rng(0)
    states = []
    # measured states near the start on a closed path: joint moves of ±0.02 rad, velocities of ±0.1 rad/s with
    # seeded phases; consecutive states (1 ms apart, cycled) move 2.5 mrad at most, which the supervisor's jump
    # screen passes (independent random states jumped 0.05-0.08 rad a tick: every tick tripped it)
    phases = [rng.uniform(0.0, 2.0 * np.pi, size=a.nv) for a in system.agents]
    for k in range(N_STATES):
        s = 2.0 * np.pi * k / N_STATES
        qs = [a.robot.integrate(q, 0.02 * np.sin(s + ph)) for a, q, ph in zip(system.agents, q0, phases, strict=True)]
        states.append((qs, [0.1 * np.cos(s + ph) for ph in phases]))
    ctrl.reset(*states[0])
    y = np.concatenate([*states[0][0], *states[0][1], np.zeros(system.nv_total)])
    floors = [floor_per_evaluation(system, y)]
    calls = [call for _, count, call in floor_calls(system, y) for _ in range(count)]
    lat, cpu, fixed = tick_latencies(ctrl, states, QUICK_TICKS if quick else LATENCY_TICKS, floor=calls)
    floors.append(floor_per_evaluation(system, y))
    f50, f99 = (float(x) for x in np.percentile(fixed, [50.0, 99.0]))
    floor = {"wall": min(f["wall"] for f in floors), "cpu": min(f["cpu"] for f in floors),
             "calls": min(floors, key=lambda f: f["wall"])["calls"]}
    median, p99, worst = (float(x) for x in np.percentile(lat, [50.0, 99.0, 100.0]))
    return {
        "case": name,
        "name": name,
        "agents": system.N,
        "status": "completed",
        "ticks": len(lat),
        "tick_us": 1e6 * median,
        "tick_p99_us": 1e6 * p99,
        "tick_max_us": 1e6 * worst,
        "tick_mean_us": 1e6 * float(lat.mean()),
        "p99_over_median": p99 / median,
        "tick_cpu_us": 1e6 * cpu,
        "floor_us": 1e6 * floor["wall"],
        "floor_cpu_us": 1e6 * floor["cpu"],
        "overhead_ratio": median / f50,  # both medians of interleaved samples
        "tight_loop_ratio": median / floor["wall"],
        "cpu_overhead_ratio": cpu / floor["cpu"],
        "floor_calls_us": floor["calls"],
        "floor_median_us": 1e6 * f50,
        "floor_p99_us": 1e6 * f99,
        "floor_p99_over_median": f99 / f50,
    }


def tick_latencies(ctrl, states: list, ticks: int, t: float = 0.0,
                   floor: list | None = None) -> tuple[np.ndarray, float, np.ndarray]:
    """(latency of each of ``ticks`` consecutive ticks [s] (ticks,), mean CPU time per tick [s], floor samples [s]).

    Control ticks 1 ms apart in controller time from t [s] on (the controller reset at or before t)
    at the measured ``states`` (cycled), after ``WARM_TICKS`` untimed ones; each tick timed on its
    own with ``time.perf_counter_ns``. With ``floor`` (the calls of one floor evaluation,
    :func:`fleet.bench.simulation.floor_calls`), each tick is followed by one floor evaluation timed
    the same way: both samples then see the same load of the machine (the CPU time is the ticks' alone).
    """
    clock, n_states = time.perf_counter_ns, len(states)
    calls = floor or []
    for k in range(WARM_TICKS):
        t += 1e-3
        ctrl(t, *states[k % n_states])
        for call in calls:
            call()
    lat = np.empty(ticks, dtype=np.int64)
    ref = np.empty(ticks if calls else 0, dtype=np.int64)
    cpu, thread_time = 0.0, time.thread_time
    for k in range(ticks):
        t += 1e-3
        q, v = states[k % n_states]
        c0 = thread_time()
        t0 = clock()
        ctrl(t, q, v)
        t1 = clock()
        cpu += thread_time() - c0
        lat[k] = t1 - t0
        if calls:
            t0 = clock()
            for call in calls:
                call()
            ref[k] = clock() - t0
    return 1e-9 * lat, cpu / ticks, 1e-9 * ref


TICK_HEADER = (f"{'tick case':<22} {'N':>4} {'ticks':>7} {'median µs':>10} {'p99 µs':>8} {'max µs':>8} "
               f"{'p99/med':>7} {'CPU µs':>7} {'floor med':>9} {'ratio':>6} {'floor p99/med':>13}")


def format_tick_row(r: dict) -> str:
    return (f"{r['name']:<22} {r['agents']:>4} {r['ticks']:>7} {r['tick_us']:>10.1f} {r['tick_p99_us']:>8.1f} "
            f"{r['tick_max_us']:>8.1f} {r['p99_over_median']:>7.2f} {r['tick_cpu_us']:>7.1f} "
            f"{r['floor_median_us']:>9.1f} {r['overhead_ratio']:>6.2f} {r['floor_p99_over_median']:>13.2f}")


def check_tick_targets(rows: list[dict]) -> list[dict]:
    """The controller targets the rows speak to."""
    out = []
    for r in rows:
        if r["case"] in TICK_RATIO_TARGET:
            limit = TICK_RATIO_TARGET[r["case"]]
            out.append({"target": f"{r['case']}: median tick / floor <= {limit}",
                        "value": r["overhead_ratio"], "met": r["overhead_ratio"] <= limit})
            out.append({"target": f"{r['case']}: p99 tick / median <= {TICK_P99_TARGET}",
                        "value": r["p99_over_median"], "met": r["p99_over_median"] <= TICK_P99_TARGET})
        if r["case"] == "tick_ur5_64":
            out.append({"target": "tick_ur5_64: one tick within 1 ms (aim)", "value": r["tick_us"] * 1e-6,
                        "met": r["tick_us"] * 1e-6 <= TICK_64_AIM_S})
    return out
