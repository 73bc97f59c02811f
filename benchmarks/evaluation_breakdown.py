"""Where one closed-loop evaluation (``FleetSystem.rates``) of a ``fleet bench`` case goes: each step timed
on its own in a tight loop (thread CPU time, best of 7 loops of 5000 calls) against the case's floor.

Run: ``PYTHONPATH=. python benchmarks/evaluation_breakdown.py ur5_4`` (any case of benchmarks/cases.toml;
prints a Markdown table).
"""

from __future__ import annotations

import sys

from benchmarks.timing import cpu_us
from fleet.bench import simulation as bench


def main(name: str) -> None:
    case = [c for c in bench.load_cases() if c.name == name][0]
    system, _ = bench.build_system(case.scenario_for("rk4", True))
    y = system.initial_state()
    rates = system.prepare()
    law, plant = system.law, system.plant
    kin = law.kinematics
    steps = [("measurement into the controller (FleetSystem.load)", lambda: system.load(y)),
             ("the plant's own state (Plant.set_state)", lambda: plant.set_state(y))]
    if kin.active and any(kin.active):
        steps += [(f"kinematics pass: {len(kin._jobs)} Pinocchio calls", lambda: [j() for j in kin._jobs]),
                  ("kinematics gather (one compiled call)", kin.gather)]
    if law._measure_jobs:
        steps.append((f"other nominal terms ({len(law._measure_jobs)} jobs)", lambda: [j() for j in law._measure_jobs]))
    if law._body_path is not None:
        steps.append(("body avoidance (one compiled call)", law._body_path.evaluate))
    steps += [("law (14) and δ̇: pair search and kernel (FleetLaw.torques)", lambda: law.torques(True, True))]
    if law._fused is not None:
        steps.append(("  (gather and law fused, one compiled call, as FleetLaw.evaluate runs them: "
                      "not in the sum)", lambda: law._fused[0](kin.bound, law._bound, law._fused[1], law._fused[2],
                                                              law._saturated, law._which[True, False])))
    drive = plant.driver(law.tau)
    steps += [("τ into the plant, d(t) cached, and q̈ (Plant.driver, as FleetSystem.rates)", lambda: drive(0.1)),
              ("  the same at a new t (d(t) evaluated)", lambda: (setattr(plant, "_d_time", -1.0), drive(0.1))),
              ("state update of RK4's stages (FleetSystem.advance)", lambda: system.advance(y, y, 1e-3))]
    rows = [(label, cpu_us(call)) for label, call in steps]
    whole = cpu_us(lambda: rates(0.1, y))
    floor = bench.floor_per_evaluation(system, y)
    print(f"| step ({name}, {system.N} agents) | µs (CPU) |\n|---|---:|")
    for label, us in rows:
        print(f"| {label} | {us:.2f} |")
    print(f"| sum of the steps | {sum(us for label, us in rows if not label.startswith('  ')):.2f} |")
    print(f"| **one evaluation (FleetSystem.rates)** | **{whole:.2f}** |")
    print(f"| floor (per agent aba + computeRNEADerivatives + frame Jacobian) | {1e6 * floor['cpu']:.2f} |")
    print(f"| evaluation / floor | {whole / (1e6 * floor['cpu']):.2f} |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "ur5_4")
