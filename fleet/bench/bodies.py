r"""Benchmark of body avoidance: the cost of one ``BodyAvoidance.generalized_forces`` call.

Cases (body radii R_body = 0.1 m, r_body = 0.02 m, capsules and convex hulls):

- ``ur5_fleet_initial``: the 3 UR5s of ``demos/ur5_fleet.toml`` at their q0 (no body
  pair within R_body: the broad phase alone);
- ``ur5_fleet_close``: the same arms with every tool at its formation goal
  (target + offset, found by damped least squares from q0), tools 0.17 m apart:
  wrists and tools within R_body of each other;
- ``ur5_circle_16``: 16 UR5s of :func:`fleet.bench.simulation.ur5_circle` at their q0 (bases
  0.44 m apart on a circle; the k-d tree broad phase).

Each is timed in a tight loop (best of several repeats, wall and CPU time) against
the sum over agents of one ``pin.aba`` at the same configurations.

Run: ``python -m fleet.bench.bodies [--quick]``. To make it a ``fleet bench`` case, call
:func:`bench_bodies` from ``fleet.bench.simulation.bench_command`` and append its rows.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from ..bodies import BodyAvoidance
from ..io.build import _placement as _base_placement
from ..io.scenario import load_scenario
from ..robot.robot import Robot
from .simulation import _tight, repository, ur5_circle

R_BODY, R_MIN = 0.1, 0.02  # [m]


def _robots(sc) -> tuple[list[Robot], list[np.ndarray], list[str]]:
    robots, qs = [], []
    for i, a in enumerate(sc.cfg.agents):
        robots.append(Robot.load(a.robot, base=_base_placement(sc, f"agents[{i}].base", a.base)))
        qs.append(np.array(a.q0, dtype=float))
    return robots, qs, [a.name for a in sc.cfg.agents]


def goal_configuration(robot: Robot, q0: np.ndarray, frame: str, goal: np.ndarray, iters: int = 200) -> np.ndarray:
    """q with ``frame`` at ``goal`` (3,) [m] by damped least squares from q0 (position only)."""
    q = q0.copy()
    for _ in range(iters):
        e = goal - robot.frame_position(q, frame)
        if np.linalg.norm(e) < 1e-6:
            break
        J = robot.frame_jacobian(q, frame)
        q = robot.integrate(q, J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(3), e))
    return q


def _cases():
    demo = load_scenario(repository() / "demos" / "ur5_fleet.toml")
    robots, q0, names = _robots(demo)
    target = np.array(demo.cfg.formation.target)
    close = [goal_configuration(rb, q, a.frame, target + np.array(a.offset) - np.array(demo.cfg.agents[0].offset))
             for rb, q, a in zip(robots, q0, demo.cfg.agents, strict=True)]
    yield "ur5_fleet_initial", robots, q0, names
    yield "ur5_fleet_close", robots, close, names
    from ..io.scenario import validate

    raw = ur5_circle(16, duration=1.0, dt=0.001, record_dt=0.01, integrator="rk4")
    sc16 = validate(raw, "<bench_bodies: ur5_circle_16>")
    yield ("ur5_circle_16", *_robots(sc16))


def bench_bodies(quick: bool = False, shapes=("capsule", "convex")) -> list[dict]:
    """One row per case and shape: µs per ``generalized_forces`` call and per Σ aba.

    Returns:
        rows with ``case``, ``shape``, ``agents``, ``bodies``, ``candidates``,
        ``active``, ``min_distance``, ``forces_us`` / ``forces_cpu_us``,
        ``aba_us`` / ``aba_cpu_us`` (the sum of one aba per agent) and ``ratio``
        (forces / aba, CPU times).
    """
    n = 50 if quick else 500
    rows = []
    for case, robots, qs, names in _cases():
        zero = [np.zeros(rb.nv) for rb in robots]

        def aba(robots=robots, qs=qs, zero=zero):
            for rb, q, v in zip(robots, qs, zero, strict=True):
                rb._aba(q, v, v)

        aba_wall, aba_cpu = _tight(aba, n)
        for shape in shapes:
            ba = BodyAvoidance(robots, names, sensing_radius=R_BODY, avoidance_radius=R_MIN, shape=shape)
            _, info = ba.generalized_forces(qs)
            wall, cpu = _tight(lambda ba=ba, qs=qs: ba.generalized_forces(qs), n)
            rows.append({
                "case": case, "shape": shape, "agents": len(robots), "bodies": len(ba.radii),
                "candidates": info.candidates, "active": info.active, "min_distance": info.min_distance,
                "forces_us": 1e6 * wall, "forces_cpu_us": 1e6 * cpu, "aba_us": 1e6 * aba_wall,
                "aba_cpu_us": 1e6 * aba_cpu, "ratio": cpu / aba_cpu,
            })
    return rows


def format_row(r: dict) -> str:
    return (f"{r['case']:<18} {r['shape']:<8} N={r['agents']:<3} bodies={r['bodies']:<4} "
            f"cand={r['candidates']:<4} active={r['active']:<3} dmin={r['min_distance']:<8.4g} "
            f"forces {r['forces_cpu_us']:8.1f} us  sum aba {r['aba_cpu_us']:6.1f} us  ratio {r['ratio']:5.1f}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fleet.bench.bodies", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--json", help="also write the rows to this file")
    args = p.parse_args(argv)
    rows = bench_bodies(args.quick)
    for r in rows:
        print(format_row(r))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
