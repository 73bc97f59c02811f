"""The cell in closed loop (issue 19): the table, each arm's own links and the joint limits hold.

Every class is checked at every recorded sample by its independent path
(fleet.bodies.cell_checks: Pinocchio's geometry placements and coal on every pair; the
recorded q against the URDF limits), not by the controller's own distances.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from helpers import DEMOS, shipped_demo_run

from fleet.bodies.cell_checks import joint_limit_summary
from fleet.io.build import build_system
from fleet.io.scenario import load_scenario, validate
from fleet.loop.simulation import simulate


def _run(path_or_raw, sets=(), name="cell"):
    sc = validate(path_or_raw, f"<{name}>") if isinstance(path_or_raw, dict) else load_scenario(path_or_raw, sets)
    res = simulate(sc)
    return sc, res


def test_target_below_the_table_top_keeps_every_body_above_it():
    """ur5_fleet with the master's target 5 cm below the table top: no body within r_obs of the table.

    Without the table barrier a wrist goes centimetres into the table (issue 19); with it the
    independent check (every moving body against the table at every sample) stays above
    r_obs > 0, so no body is below the table plane, and the summary names the closest approach.
    """
    sc, res = _run(DEMOS / "ur5_fleet.toml", ["simulation.duration=1.5", "formation.target=[0.1, 0.0, -0.1]"])
    assert res.ok, res.summary["error"]
    _, extra = build_system(sc)
    oa = extra["cell"].obstacles
    D = np.array([oa.distances([q[k] for q in res.agent_arrays["q"]]) for k in range(len(res.t))])  # (T, M, 1)
    r_obs = oa.r[0]
    assert D.min() > r_obs > 0.0  # every body above the table top at every sample
    s = res.summary
    entry = s["min_obstacle_distance"]
    assert entry["value"] == pytest.approx(float(D.min()), abs=1e-12) and entry["obstacle"] == "table"
    assert entry["samples"] == len(res.t) and entry["body"] and entry["agent"] and math.isfinite(entry["time"])
    assert s["collision_free"] is True
    wrists = [m for m, b in enumerate(oa.moving) if oa.bodies.pairs.name(b)[1].startswith("wrist")]
    assert D[:, wrists].min() < oa.R[0]  # a wrist came within R_obs: the barrier acted
    assert D[0, wrists].min() > 0.2  # ... having started 20 cm above the table


def _pulled_to_own_base() -> dict:
    """One UR5 whose tool is pulled toward its own shoulder (what inter-arm avoidance does in issue 19)."""
    return {
        "simulation": {"duration": 1.0, "dt": 1e-3},
        "formation": {"space": "task", "target": [0.0, 0.12, 0.25], "graph": "path", "sensing_radius": 0.2,
                      "avoidance_radius": 0.1, "avoidance_gain": 0.05},
        "control": {"b": 3.0, "k": 60.0},
        "observer": {"type": "advanced", "L": 20.0},
        "bodies": {"sensing_radius": 0.05, "avoidance_radius": 0.01},
        "self_collision": {"srdf": "auto"},
        "agents": [{"name": "a1", "robot": "ur5", "frame": "tool0", "q0": [0.0, -1.9, 1.9, -1.57, -1.57, 0.0]}],
    }


def test_wrist_pushed_toward_its_own_base_stays_off_its_upper_arm():
    raw = _pulled_to_own_base()
    sc, res = _run(raw, name="pulled to own base")
    assert res.ok, res.summary["error"]
    entry = res.summary["min_self_distance"]
    assert entry["value"] > entry["avoidance_radius"] and entry["samples"] == len(res.t)
    _, extra = build_system(sc)
    sa = extra["cell"].self_collision
    names = [sa.pair_name(a, b)[1:] for a, b in zip(sa.I, sa.J, strict=True)]
    wrist_arm = [k for k, (a, b) in enumerate(names) if a == "upper_arm_link_0" and b.startswith("wrist")]
    d_on = np.array([sa.distances([q[k] for q in res.agent_arrays["q"]])[wrist_arm] for k in range(len(res.t))])
    assert d_on.min() > sa.r
    # without the self-collision barrier the same pull drives a wrist into its own upper arm
    raw_off = {**raw, "self_collision": {"enabled": False}}
    _, off = _run(raw_off, name="pulled, no self-collision")
    d_off = np.array([sa.distances([q[k] for q in off.agent_arrays["q"]])[wrist_arm] for k in range(len(off.t))])
    assert d_off.min() < sa.r < d_on.min()


@pytest.mark.parametrize("barrier", [True, False])
def test_target_outside_the_workspace_keeps_every_joint_clear_of_its_limits(barrier):
    """mixed_fleet pulled to a point 1.5 m below the cell (no table): every bounded joint of every robot
    (the Kinova's joints 2, 3, 5 included) stays more than the clearance inside its limits; without
    the barrier the Panda's joint 2 and the Kinova's joint 2 go past theirs."""
    sets = ["simulation.duration=1.0", "obstacles=[]", "self_collision.enabled=false", "control.k=200.0",
            "formation.target=[0.1, 0.0, -1.5]"]
    if not barrier:
        sets.append("joint_limits.enabled=false")
    sc, res = _run(DEMOS / "mixed_fleet.toml", sets)
    assert res.ok, res.summary["error"]
    system, _ = build_system(sc)
    clearance = 0.05
    margins = {}
    for i, a in enumerate(system.agents):
        e, _, _ = joint_limit_summary([a.robot], [a.name], res.t, [res.agent_arrays["q"][i]], clearance)
        margins[a.name] = e["value"]
    assert set(margins) == {"ur5", "panda", "kinova"}
    if barrier:
        assert min(margins.values()) > clearance, margins
        assert margins["panda"] < clearance + 0.2  # the Panda's joint came within the barrier's reach
        entry = res.summary["min_joint_limit_margin"]
        assert entry["value"] == pytest.approx(min(margins.values())) and entry["clearance"] == clearance
        assert res.summary["collision_free"] is True
    else:
        assert margins["panda"] < 0.0 and margins["kinova"] < clearance, margins


# ------------------------------------------------------------------ V_col
def _random_cell(rng: np.random.Generator) -> dict:
    """Two two-link arms of the demo, a table halfspace below them and a sphere and a box in their way,
    joint limits on; simple observers, a constant disturbance, no boundary layer (V_col monotone, SPEC (19))."""
    with open(DEMOS / "two_link_fleet.toml", "rb") as f:
        raw = tomllib.load(f)
    raw["simulation"].update(duration=0.6)
    raw["formation"]["graph"] = "path"
    raw["control"]["boundary_layer"] = 0.0
    raw["disturbance"] = [{"type": "constant", "value": [0.5, -0.3]}]
    raw["agents"] = raw["agents"][:2]
    for a in raw["agents"]:
        a["q0"] = (np.array(a["q0"]) + rng.normal(0.0, 0.15, 2)).tolist()
    centre = np.array(raw["formation"]["target"]) - np.array(raw["agents"][0]["offset"])
    ball = centre + np.r_[rng.uniform(-0.25, 0.25, 2), rng.uniform(-0.25, -0.1)]
    raw["obstacles"] = [
        {"name": "table", "shape": "halfspace", "normal": [0.0, 0.0, 1.0],
         "position": [0.0, 0.0, float(rng.uniform(-0.15, -0.05))], "sensing_radius": 0.1, "avoidance_radius": 0.01},
        {"name": "ball", "shape": "sphere", "radius": float(rng.uniform(0.03, 0.08)), "position": ball.tolist(),
         "sensing_radius": 0.15, "avoidance_radius": 0.01},
        {"name": "box", "shape": "box", "size": rng.uniform(0.05, 0.15, 3).tolist(),
         "rpy": rng.uniform(-1, 1, 3).tolist(),
         "position": (centre + np.r_[rng.uniform(-0.3, 0.3, 2), 0.05]).tolist(), "sensing_radius": 0.15,
         "avoidance_radius": 0.01},
    ]
    raw["joint_limits"] = {"margin": 3.0, "clearance": 0.05, "gain": 0.5}  # wide: the barrier acts all along
    raw["self_collision"] = {"srdf": "none"}
    return raw


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lyapunov_with_every_barrier_never_increases(seed):
    """V_col of (18) with the body, obstacle, self and joint-limit potentials does not rise over a random cell
    (up to RK4's error at dt = 1 ms: 1e-6 of V_col(0) between samples); the cell's potential took part."""
    rng = np.random.default_rng(seed)
    for _ in range(20):  # a draw that starts within an avoidance radius is refused by the build: draw again
        raw = _random_cell(rng)
        try:
            sc = validate(raw, f"<random cell {seed}>")
            system, extra = build_system(sc)
            break
        except Exception:  # noqa: BLE001 - any refusal of a draw: draw again
            continue
    else:
        pytest.fail("no valid random cell in 20 draws")
    res = simulate(sc)
    assert res.ok, res.summary["error"]
    V = res.arrays["V_col"]
    assert np.all(np.isfinite(V))
    assert np.diff(V).max() <= 1e-6 * V[0], np.diff(V).max()
    cell = extra["cell"]
    parts = []
    for k in range(len(res.t)):
        cell.potential([q[k] for q in res.agent_arrays["q"]])
        parts.append([cell.last["obstacles"].potential, cell.last["joint_limits"].potential])
    assert np.all(np.max(parts, axis=0) > 0.0)  # the obstacle and joint-limit barriers acted
    assert res.summary["collision_free"] is True


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ur5_fleet", "mixed_fleet", "cell_fixture"])
def test_cell_demos_full_run_keep_every_class_clear(name):
    """The demos with their tables: every class above its radius at every recorded sample, and the floors of
    the theory block below what the run measured."""
    sc, res = shipped_demo_run(name)
    assert res.ok, res.summary["error"]
    s = res.summary
    assert s["collision_free"] is True
    for key, floor in (("min_obstacle_distance", "obstacle_floor"), ("min_self_distance", "self_floor")):
        entry = s[key]
        if entry is None:
            continue
        assert entry["value"] > entry["avoidance_radius"] and entry["samples"] == len(res.t)
        assert s["theory"][floor] <= entry["value"] + 1e-12
    jl = s["min_joint_limit_margin"]
    if jl["clearance"] is not None:
        assert jl["value"] > jl["clearance"] and s["theory"]["joint_limit_floor"] <= jl["value"] + 1e-12
