r"""``fleet bench``: the simulator's speed against the bare cost of its Pinocchio calls.

Every case of ``benchmarks/cases.toml`` runs once per integrator through
:func:`fleet.simulate`, and is measured in the same process on the same machine:

- wall time of the simulation loop per simulated second [s/s] and the
  real-time factor (simulated / wall time);
- µs per agent-step: loop wall time / (steps · N);
- the *floor*: the time of the bare Pinocchio calls the run needs, fixed so that
  it cannot be inflated: per agent and per evaluation of the dynamics one
  ``aba``, one ``computeRNEADerivatives`` (advanced observer) and one frame
  Jacobian (``computeFrameJacobian``, task space), each timed in a tight loop
  (best of several repeats) before and after the run, the faster of the two,
  times the run's evaluations (short runs are repeated and the fastest kept);
- the overhead ratio: loop time / floor, from wall times and from CPU times
  (which other processes on the machine disturb less).

The large fleets are generated here (:func:`ur5_circle`, :func:`point_mass_grid`).
"""

from __future__ import annotations

import functools
import math
import os
import platform
import subprocess
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numba
import numpy as np
import pinocchio as pin

from ..errors import FleetError, ScenarioError
from ..io.build import build_system
from ..io.scenario import Scenario, load_scenario, validate
from ..robot.robot import Robot

INTEGRATOR_TAGS = {"rk4": "rk4", "semi_implicit_euler": "sie"}
FLEETS = ("ur5_circle", "point_mass_grid")

#: Targets of issue #21 (2-core development machine; issue 6's were 2.0, 2.5 / 0.6 s and 60 s).
UR5_RATIO_TARGET = 1.5
PAPER_ADVANCED_WALL_TARGET = {"semi_implicit_euler": 0.3, "rk4": 0.8}  # [s] for 20 s simulated
PM_1024_WALL_TARGET = 4.0  # [s] for 10 s simulated, semi-implicit Euler

UR5_Q0 = (0.0, -1.9, 1.9, -1.57, -1.57, 0.0)  # [rad] tool 0.35 m in front of the base, 0.41 m up


@functools.cache
def repository() -> Path:
    """A folder holding ``benchmarks/`` and ``demos/``: the checkout this package runs from, or the
    installed copies (package data ``fleet.bench_data`` and ``fleet.demos_data``)."""
    here = Path(__file__).resolve().parent.parent  # fleet/
    checkout = here.parent
    if (checkout / "benchmarks" / "cases.toml").is_file() and (checkout / "demos").is_dir():
        return checkout
    return _installed_repository(here)


def _installed_repository(package: Path) -> Path:
    """A temporary folder linking ``benchmarks`` and ``demos`` to the installed package data."""
    import atexit
    import shutil
    import tempfile

    root = Path(tempfile.mkdtemp(prefix="fleet-bench-"))
    atexit.register(shutil.rmtree, root, True)
    for name, data in (("benchmarks", "bench_data"), ("demos", "demos_data")):
        if not (package / data).is_dir():
            raise FleetError(f"fleet bench needs {name}/ (the checkout's, or the installed fleet.{data})")
        (root / name).symlink_to(package / data, target_is_directory=True)
    return root


# ------------------------------------------------------------------ fleets
def ur5_circle(n: int, *, duration: float, dt: float, record_dt: float, integrator: str) -> dict:
    """A raw scenario: n UR5s on a circle facing its centre, tools in formation (task space).

    The base circle is large enough for the tools to start 1.5 R apart; the
    formation offsets are the tools' initial positions relative to the master's,
    whose target is 5 cm away (+x, +z), so the whole formation moves.
    """
    R, r = 0.2, 0.1
    radius = max(0.7, 0.35 + 1.5 * R * n / (2 * math.pi))  # [m]
    agents, tools = [], []
    for i in range(n):
        phi = 2 * math.pi * i / n
        pos, rpy = [radius * math.cos(phi), radius * math.sin(phi), 0.0], [0.0, 0.0, phi + math.pi]
        robot = Robot.load("ur5", base=_placement(pos, rpy))
        tools.append(robot.frame_position(UR5_Q0, "tool0"))
        agents.append({"name": f"ur5_{i}", "robot": "ur5", "frame": "tool0", "q0": list(UR5_Q0),
                       "base": {"position": pos, "rpy": rpy}})
    for a, x in zip(agents, tools, strict=True):
        a["offset"] = (x - tools[0]).tolist()
    target = (tools[0] + np.array([0.05, 0.0, 0.05])).tolist()
    return {
        "name": f"ur5_circle_{n}",
        "simulation": {"duration": duration, "dt": dt, "integrator": integrator, "record_dt": record_dt},
        "formation": {"space": "task", "target": target, "graph": "ring" if n > 2 else "path",
                      "sensing_radius": R, "avoidance_radius": r, "avoidance_gain": 0.05},
        "control": {"b": 3.0, "k": 60.0},
        "observer": {"type": "advanced", "L": 20.0, "r": "identity"},
        "disturbance": [{"type": "sine", "amplitude": 2.0, "frequency": 1.5,
                         "phase": [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]}],
        "agents": agents,
    }


def point_mass_grid(n: int, *, duration: float, dt: float, record_dt: float, integrator: str) -> dict:
    """A raw scenario: n planar point masses on a square grid of spacing 18 (R = 15, r = 10).

    Simple observers (s = 20) against pulses in [-3, 3] (period 1.5 s, one
    seed per agent), path graph, all-pairs avoidance; offsets keep the grid,
    the master's target is 10 units away.
    """
    side = math.ceil(math.sqrt(n))
    spacing = 18.0
    grid = [(spacing * (i % side), spacing * (i // side)) for i in range(n)]
    agents = []
    for i, (x, y) in enumerate(grid):
        agents.append({
            "name": f"pm_{i}", "robot": "planar_point_mass", "q0": [x, y], "offset": [x, y],
            "disturbance": [{"type": "pulses", "low": -3.0, "high": 3.0, "period": 1.5, "seed": i}],
        })
    return {
        "name": f"point_mass_grid_{n}",
        "length_unit": "units",
        "simulation": {"duration": duration, "dt": dt, "integrator": integrator, "record_dt": record_dt},
        "formation": {"space": "joint", "target": [10.0, 5.0], "graph": "path",
                      "sensing_radius": 15.0, "avoidance_radius": 10.0, "avoid": "all"},
        "control": {"b": 10.0, "k": 10.0},
        "observer": {"type": "simple", "s": 20.0},
        "agents": agents,
    }


def _placement(pos, rpy):
    from ..robot.placement import Placement

    return Placement.from_rpy(pos, rpy)


# ------------------------------------------------------------------- cases
@dataclass(frozen=True)
class BenchCase:
    """One entry of ``benchmarks/cases.toml`` (see the comments there)."""

    name: str
    duration: float
    quick_duration: float
    dt: float
    record_dt: float
    integrators: tuple[str, ...]
    scenario: str | None = None
    fleet: str | None = None
    agents: int = 0

    def __post_init__(self) -> None:
        if (self.scenario is None) == (self.fleet is None):
            raise ScenarioError("give exactly one of 'scenario' and 'fleet'", key=f"case {self.name}")
        if self.fleet is not None and self.fleet not in FLEETS:
            raise ScenarioError(f"unknown fleet {self.fleet!r}; valid: {', '.join(FLEETS)}", key=f"case {self.name}")
        if self.fleet is not None and not (isinstance(self.agents, int) and self.agents >= 1):
            raise ScenarioError(f"'agents' must be a positive integer, got {self.agents!r}", key=f"case {self.name}")
        for key in ("duration", "quick_duration", "dt", "record_dt"):
            if not (isinstance(getattr(self, key), int | float) and getattr(self, key) > 0):
                raise ScenarioError(f"'{key}' must be a positive number [s]", key=f"case {self.name}")
        bad = [i for i in self.integrators if i not in INTEGRATOR_TAGS]
        if bad:
            raise ScenarioError(
                f"unknown integrator {bad[0]!r}; valid: {', '.join(INTEGRATOR_TAGS)}", key=f"case {self.name}"
            )

    def scenario_for(self, integrator: str, quick: bool) -> Scenario:
        """The scenario of this case with one integrator, full or quick duration."""
        duration = self.quick_duration if quick else self.duration
        if self.scenario is not None:
            path = repository() / self.scenario
            return load_scenario(path, [
                f"simulation.duration={duration!r}", f"simulation.dt={self.dt!r}",
                f"simulation.record_dt={self.record_dt!r}", f'simulation.integrator="{integrator}"',
            ])
        make = ur5_circle if self.fleet == "ur5_circle" else point_mass_grid
        raw = make(self.agents, duration=duration, dt=self.dt, record_dt=self.record_dt, integrator=integrator)
        return validate(raw, f"<fleet bench: {self.name}>")


CASE_KEYS = {"name", "scenario", "fleet", "agents", "duration", "quick_duration", "dt", "record_dt", "integrators"}


def load_cases(path: Path | None = None) -> list[BenchCase]:
    """The cases of ``benchmarks/cases.toml`` (defaults applied)."""
    path = path or repository() / "benchmarks" / "cases.toml"
    if not path.is_file():
        raise ScenarioError("fleet bench needs the repository's benchmarks/cases.toml", source=str(path))
    with path.open("rb") as f:
        try:
            raw = tomllib.load(f)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"invalid TOML: {exc}", source=str(path)) from None
    defaults = raw.get("defaults", {})
    cases = []
    for k, entry in enumerate(raw.get("case", [])):
        merged = {**defaults, **entry}
        unknown = sorted(set(merged) - CASE_KEYS)
        if unknown or "name" not in merged or "duration" not in merged:
            what = f"unknown key '{unknown[0]}'" if unknown else "'name' and 'duration' are required"
            valid = ", ".join(sorted(CASE_KEYS))
            raise ScenarioError(f"{what}; valid keys: {valid}", source=str(path), key=f"case[{k}]")
        merged["integrators"] = tuple(merged.get("integrators", ("rk4", "semi_implicit_euler")))
        merged.setdefault("quick_duration", 0.05)
        merged.setdefault("dt", 0.001)
        merged.setdefault("record_dt", 0.01)
        cases.append(BenchCase(**merged))
    return cases


def select(cases: list[BenchCase], names: list[str]) -> list[tuple[BenchCase, str]]:
    """(case, integrator) pairs for ``--case`` names: ``ur5_4`` (every integrator) or ``ur5_4/sie``."""
    runs = [(c, i) for c in cases for i in c.integrators]
    if not names:
        return runs
    valid = [c.name for c in cases] + [f"{c.name}/{INTEGRATOR_TAGS[i]}" for c, i in runs]
    out = []
    for name in names:
        base, _, tag = name.partition("/")
        picked = [(c, i) for c, i in runs if c.name == base and (not tag or INTEGRATOR_TAGS[i] == tag)]
        if not picked:
            raise FleetError(f"unknown benchmark case {name!r}; valid: {', '.join(valid)}")
        out += [p for p in picked if p not in out]
    return out


# ------------------------------------------------------------------- floor
def tight_loop(call, n: int, repeats: int = 9) -> tuple[float, float]:
    """(wall, CPU) seconds per call of ``call()``: best of ``repeats`` loops of n calls."""
    wall, cpu = math.inf, math.inf
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.thread_time()
        for _ in range(n):
            call()
        w1, c1 = time.perf_counter(), time.thread_time()
        wall, cpu = min(wall, (w1 - w0) / n), min(cpu, (c1 - c0) / n)
    return wall, cpu


def floor_calls(system, y: np.ndarray) -> list[tuple[str, int, Callable[[], object]]]:
    """The fixed Pinocchio calls of one evaluation of the dynamics: ``(name, count, call)`` per distinct call.

    Per agent: ``aba``, plus ``computeRNEADerivatives`` of a zero-gravity copy
    of the model for the advanced observer, plus ``computeFrameJacobian`` of
    the tracked frame in task space, at the agent's (q, q̇) in ``y``. Agents
    with equal models, observers and frames share one call, counted ``count`` times.
    """
    qs, vs, _ = system.split(y)
    groups: list[tuple[int, int]] = []  # (representative agent, count)
    for i, a in enumerate(system.agents):
        for k, (j, c) in enumerate(groups):
            b = system.agents[j]
            if (a.robot.shares_dynamics(b.robot) and a.observer.kind == b.observer.kind
                    and system.fids[i][:1] == system.fids[j][:1]):
                groups[k] = (j, c + 1)
                break
        else:
            groups.append((i, 1))
    out: list[tuple[str, int, Callable[[], object]]] = []
    rng = np.random.default_rng(0)
    for j, count in groups:
        a = system.agents[j]
        model = a.robot.model
        data = model.createData()
        zero_g = model.copy()
        zero_g.gravity = pin.Motion.Zero()
        data0 = zero_g.createData()
        q, v = np.array(qs[j]), np.array(vs[j])
        tau, zero = rng.normal(size=a.nv), np.zeros(a.nv)
        out.append((f"{a.robot.name}:aba", count, partial(pin.aba, model, data, q, v, tau)))
        if a.observer.kind == "advanced":
            out.append((f"{a.robot.name}:computeRNEADerivatives", count,
                        partial(pin.computeRNEADerivatives, zero_g, data0, q, zero, v)))
        if not system.joint_space:
            fid, lwa = system.fids[j][0], pin.LOCAL_WORLD_ALIGNED
            out.append((f"{a.robot.name}:computeFrameJacobian", count,
                        partial(pin.computeFrameJacobian, model, data, q, fid, lwa)))
    return out


def floor_per_evaluation(system, y: np.ndarray, n: int = 2000) -> dict:
    """Time of the fixed Pinocchio calls of one evaluation of the dynamics (:func:`floor_calls`), summed over agents,
    each call timed in a tight loop (:func:`tight_loop`).

    Returns:
        ``{"wall": s, "cpu": s, "calls": {name: µs per call}}`` per evaluation.
    """
    wall, cpu = 0.0, 0.0
    calls: dict[str, float] = {}
    for name, count, call in floor_calls(system, y):
        w_call, c_call = tight_loop(call, n)
        wall, cpu = wall + count * w_call, cpu + count * c_call
        calls[name] = 1e6 * w_call
    return {"wall": wall, "cpu": cpu, "calls": calls}


# -------------------------------------------------------------------- runs
#: Runs whose loop takes less than this [s] are repeated (``REPEATS`` times in
#: all) and the fastest is kept: on a shared machine single short runs vary by
#: ±20 %, and the floor is a best-of measurement too. ``--quick`` (a smoke test) runs each case once.
REPEAT_BELOW_S = 3.0
REPEATS = 3


def run_case(case: BenchCase, integrator: str, quick: bool) -> dict:
    """Simulate one case with one integrator and measure it (see the module docstring)."""
    from ..loop.simulation import simulate

    sc = case.scenario_for(integrator, quick)
    system, _ = build_system(sc)
    floors = [floor_per_evaluation(system, system.initial_state())]
    w0 = time.perf_counter()
    result = simulate(sc)
    total = time.perf_counter() - w0
    runs = 1
    while not quick and runs < REPEATS and result.summary["wall_time_s"] < REPEAT_BELOW_S:  # a smoke test: once
        again = simulate(sc)
        runs += 1
        if again.summary["wall_time_s"] < result.summary["wall_time_s"]:
            result = again
    s = result.summary
    q = [result.agent_arrays["q"][i][-1] for i in range(system.N)]
    v = [result.agent_arrays["v"][i][-1] for i in range(system.N)]
    floors.append(floor_per_evaluation(system, np.concatenate([*q, *v, np.zeros(system.nv_total)])))
    # the bare calls' cost: the fastest of the measurements before and after the runs
    floor = min(floors, key=lambda f: f["wall"])
    floor = {**floor, "cpu": min(f["cpu"] for f in floors)}
    wall, cpu, sim, steps, evals = s["wall_time_s"], result.cpu_time_s, s["sim_time_s"], s["steps"], s["evaluations"]
    floor_wall, floor_cpu = floor["wall"] * evals, floor["cpu"] * evals
    return {
        "case": case.name,
        "integrator": integrator,
        "name": f"{case.name}/{INTEGRATOR_TAGS[integrator]}",
        "agents": system.N,
        "status": s["status"],
        "dt": s["dt"],
        "sim_time_s": sim,
        "steps": steps,
        "evaluations": evals,
        "wall_time_s": wall,
        "cpu_time_s": cpu,
        "total_time_s": total,
        "runs": runs,
        "wall_per_sim_s": wall / sim if sim > 0 else math.nan,
        "real_time_factor": sim / wall if wall > 0 else math.inf,
        "us_per_agent_step": 1e6 * wall / (steps * system.N) if steps else math.nan,
        "floor_s": floor_wall,
        "floor_us_per_evaluation": 1e6 * floor["wall"],
        "floor_calls_us": floor["calls"],
        "overhead_ratio": wall / floor_wall if floor_wall > 0 else math.nan,
        "cpu_overhead_ratio": cpu / floor_cpu if floor_cpu > 0 else math.nan,
        "collision_free": s["collision_free"],
    }


def check_targets(rows: list[dict], quick: bool) -> list[dict]:
    """The issue's targets that the measured rows speak to; none for ``--quick``: its 50-step runs are
    dominated by per-run costs (ur5_4/sie: 6× the floor warm, 250× on a cold Numba cache), so their
    ratios say nothing about the target (a smoke test, not a measurement)."""
    out: list[dict] = []
    if quick:
        return out
    for r in rows:
        if r["case"].startswith("ur5_"):
            out.append({"target": f"{r['name']}: overhead ratio <= {UR5_RATIO_TARGET}",
                        "value": r["overhead_ratio"], "met": r["overhead_ratio"] <= UR5_RATIO_TARGET,
                        "cpu_ratio": r.get("cpu_overhead_ratio", math.nan)})
        if r["case"] == "paper_advanced" and abs(r["sim_time_s"] - 20.0) < 1e-9:
            limit = PAPER_ADVANCED_WALL_TARGET[r["integrator"]]
            out.append({"target": f"{r['name']}: 20 s in <= {limit} s wall", "value": r["wall_time_s"],
                        "met": r["wall_time_s"] <= limit, "cpu_s": r.get("cpu_time_s", math.nan)})
        if r["case"] == "pm_1024" and r["integrator"] == "semi_implicit_euler" and abs(r["sim_time_s"] - 10.0) < 1e-9:
            out.append({"target": f"{r['name']}: 10 s in <= {PM_1024_WALL_TARGET} s wall", "value": r["wall_time_s"],
                        "met": r["wall_time_s"] <= PM_1024_WALL_TARGET, "cpu_s": r.get("cpu_time_s", math.nan)})
    return out


def machine() -> dict:
    """Where the numbers were measured."""
    info = {"nproc": os.cpu_count(), "cpu": platform.processor() or platform.machine(),
            "python": platform.python_version(), "numpy": np.__version__, "pinocchio": pin.__version__,
            "numba": numba.__version__, "platform": platform.platform()}
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10, check=False).stdout
    except (OSError, subprocess.SubprocessError):
        out = ""
    for line in out.splitlines():
        if line.startswith("Model name:"):
            info["cpu"] = line.split(":", 1)[1].strip()
    try:
        info["load_average"] = os.getloadavg()
    except OSError:
        pass
    return info


HEADER = (f"{'case':<22} {'N':>5} {'sim s':>6} {'steps':>6} {'wall s':>8} {'s/sim s':>8} {'RTF':>7} "
          f"{'us/agent-step':>13} {'floor s':>8} {'ratio':>6} {'cpu ratio':>9}")


def format_row(r: dict) -> str:
    return (f"{r['name']:<22} {r['agents']:>5} {r['sim_time_s']:>6.2f} {r['steps']:>6} {r['wall_time_s']:>8.3f} "
            f"{r['wall_per_sim_s']:>8.3f} {r['real_time_factor']:>7.2f} {r['us_per_agent_step']:>13.2f} "
            f"{r['floor_s']:>8.3f} {r['overhead_ratio']:>6.2f} {r['cpu_overhead_ratio']:>9.2f}")
