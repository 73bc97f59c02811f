"""Where one controller tick of ``demos/ur5_fleet.toml`` goes: each step of ``FleetController.__call__``
timed on its own in a tight loop (thread CPU time, best of 7 loops of 5000 calls), against the floor.

Run: ``PYTHONPATH=. python benchmarks/tick_breakdown.py [--bodies]`` (prints a Markdown table).
The steps are called exactly as the tick calls them, at the same measured state; the sum of the steps
is compared with a whole tick timed the same way (the rest is the glue of ``__call__``).
"""

from __future__ import annotations

import argparse

import numpy as np

from benchmarks.timing import cpu_us
from fleet.bench.simulation import floor_per_evaluation, repository
from fleet.bench.ticks import _scenario
from fleet.controller.controller import FleetController
from fleet.io.build import build_system


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--bodies", action="store_true", help="the demo with its [bodies] table")
    args = ap.parse_args()
    name = "tick_ur5_fleet_bodies" if args.bodies else "tick_ur5_fleet"
    sc = _scenario(name, repository)
    ctrl = FleetController.from_scenario(sc)
    system, law = build_system(sc)[0], ctrl.law  # the closed loop: for the floor's calls only
    q0, v0 = ctrl.initial_state
    rng = np.random.default_rng(0)
    q = [a.robot.integrate(x, 0.02 * rng.normal(size=a.nv)) for a, x in zip(system.agents, q0, strict=True)]
    v = [0.1 * rng.normal(size=a.nv) for a in system.agents]
    ctrl.reset(q, v)
    t = [0.0]

    def tick():
        t[0] += 1e-3
        ctrl(t[0], q, v)

    steps = [("measurement: shapes checked and loaded (FleetController._arrays, FleetLaw.load_agents)",
              lambda: law.load_agents(*ctrl._arrays(q, v))),
             ("observers, first half (tick_prepare)", lambda: law.tick_prepare(1e-3))]
    kin = law.kinematics
    steps.append((f"kinematics pass: {len(kin._jobs)} × computeRNEADerivatives", lambda: [j() for j in kin._jobs]))
    steps.append(("kinematics gather: M, ∂(M q̇)/∂q, frames, placements, J, g(q) (one compiled call)", kin.gather))
    if law._measure_jobs:
        steps.append((f"other nominal terms ({len(law._measure_jobs)} Pinocchio jobs)",
                      lambda: [j() for j in law._measure_jobs]))
    if law._body_path is not None:
        steps.append(("body avoidance (one compiled call)", law._body_path.evaluate))
    steps += [("observers, second half (tick_finish)", law.tick_finish),
              ("law (14): pair search and kernel (torques)", law.torques),
              ("torques out (Layout.rows)", lambda: ctrl.spec.layout.rows(law.tau))]
    rows = [(label, cpu_us(call)) for label, call in steps]
    whole = cpu_us(tick)
    y = np.concatenate([*q, *v, np.zeros(system.nv_total)])
    floor = floor_per_evaluation(system, y)
    print(f"| step ({name}) | µs (CPU) |\n|---|---:|")
    for label, us in rows:
        print(f"| {label} | {us:.2f} |")
    print(f"| sum of the steps | {sum(us for _, us in rows):.2f} |")
    print(f"| **one tick** (with the supervisor's screen and checks, not listed) | **{whole:.2f}** |")
    print(f"| floor (3 × aba + computeRNEADerivatives + frame Jacobian) | {1e6 * floor['cpu']:.2f} |")
    print(f"| tick / floor | {whole / (1e6 * floor['cpu']):.2f} |")


if __name__ == "__main__":
    main()
