"""Task-space fleets of URDF arms (issue: manipulator fleets).

Checks the three arm demos end to end, the Lyapunov function (18) in task
space, random arm fleets, the agreement of the task- and joint-space paths on
point masses, and the errors for bad arm scenarios.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers import shipped_demo_run

from fleet.cli.main import main
from fleet.errors import ScenarioError
from fleet.io.build import build_system
from fleet.io.scenario import load_scenario, validate
from fleet.loop.simulation import simulate

DEMOS = Path(__file__).resolve().parents[1] / "demos"
ARM_DEMOS = [
    "two_link_fleet",
    pytest.param("ur5_fleet", marks=pytest.mark.slow),  # over 5 s each
    pytest.param("mixed_fleet", marks=pytest.mark.slow),
]


@pytest.fixture(scope="module", params=ARM_DEMOS)
def demo_run(request):
    return request.param, shipped_demo_run(request.param)[1]


def test_arm_demo_is_collision_free_and_gathers(demo_run):
    name, res = demo_run
    s = res.summary
    assert res.ok, s["error"]
    assert s["collision_free"] is True
    assert s["min_distance"] > s["avoidance_radius"]
    # every recorded sample: all avoidance points of different agents farther than r
    assert np.nanmin(res.arrays["min_distance"]) > s["avoidance_radius"]
    # formation error at the end far below its start
    assert s["formation_error_final"] < 0.1 * s["formation_error_initial"], name
    # tools gathered around the master's target: master within 3 cm, others within 0.3 m
    x = res.arrays["x"][-1]
    target = np.array(s["target"])
    assert np.linalg.norm(x[0] - target) < 0.03
    assert np.max(np.linalg.norm(x - x[0], axis=1)) < 0.3


def test_arm_demo_observer_errors_within_bounds(demo_run):
    name, res = demo_run
    s = res.summary
    t = res.t
    late = t > 2.0
    for i, bound in enumerate(s["observer_error_bound"]):
        assert bound is not None, name
        assert np.max(res.arrays["e_norm"][late, i]) <= bound * (1 + 1e-6), (name, i)


def _two_link_simple(tmp_path, extra=()):
    sc = load_scenario(
        DEMOS / "two_link_fleet.toml",
        ["simulation.duration=3.0", "control.boundary_layer=0.0", *extra],
    )
    return sc


def test_task_space_lyapunov_never_increases(tmp_path):
    """(19) in task space: V_col with joint kinetic energy is non-increasing (simple DO)."""
    res = simulate(_two_link_simple(tmp_path))
    V = res.arrays["V_col"]
    assert np.all(np.isfinite(V))
    rises = np.diff(V)
    # integration error only: a tiny fraction of the initial value
    assert rises.max() <= 1e-6 * V[0], rises.max()
    assert V[-1] < 0.05 * V[0]


def _point_mass_scenario(space: str) -> dict:
    target = [0.0, 0.0] if space == "joint" else [0.0, 0.0, 0.0]
    agents = []
    for i, q0 in enumerate([[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]]):
        agents.append({"name": f"a{i + 1}", "robot": "planar_point_mass", "q0": q0})
    return {
        "simulation": {"duration": 3.0, "dt": 0.002},
        "formation": {"space": space, "target": target, "graph": "path", "sensing_radius": 15.0,
                      "avoidance_radius": 10.0},
        "control": {"b": 10.0, "k": 10.0},
        "observer": {"type": "advanced", "L": [7.0, 7.0]},
        "disturbance": [{"type": "sine", "amplitude": [3.0, 2.0], "frequency": [1.0, 2.0]}],
        "agents": agents,
    }


def test_task_space_point_masses_equal_joint_space():
    """For point masses x = (q1, q2, 0) and J = [I; 0]: both paths must agree."""
    joint = simulate(validate(_point_mass_scenario("joint"), "joint"))
    task = simulate(validate(_point_mass_scenario("task"), "task"))
    qj = np.stack(joint.agent_arrays["q"], axis=1)
    qt = np.stack(task.agent_arrays["q"], axis=1)
    np.testing.assert_allclose(qt, qj, rtol=0, atol=1e-9)
    np.testing.assert_allclose(task.arrays["x"][..., :2], joint.arrays["x"], atol=1e-9)
    np.testing.assert_allclose(task.arrays["x"][..., 2], 0.0, atol=1e-12)
    np.testing.assert_allclose(task.arrays["V_col"], joint.arrays["V_col"], rtol=1e-9)


def _random_arm_fleet(rng: np.random.Generator) -> dict:
    """2-4 planar arms on a circle with random yaw jitter, frames and joint angles."""
    n = int(rng.integers(2, 5))
    agents = []
    for i in range(n):
        phi = 2 * np.pi * i / n + rng.uniform(-0.2, 0.2)
        radius = rng.uniform(0.65, 0.8)
        robot = str(rng.choice(["two_link_arm", "three_link_arm"]))
        nv = 2 if robot == "two_link_arm" else 3
        q0 = [1.5 + rng.uniform(-0.15, 0.15), -1.2 + rng.uniform(-0.15, 0.15)] + ([0.0] if nv == 3 else [])
        frame = str(rng.choice(["ee", "link2"]))
        agents.append({
            "name": f"arm{i}",
            "robot": robot,
            "frame": frame,
            "base": {"position": [radius * np.cos(phi), radius * np.sin(phi), rng.uniform(0, 0.1)],
                     "rpy": [0.0, 0.0, phi + np.pi]},
            "q0": q0,
            # reflected rotor inertia: keeps s·max eig(M^-1)·dt inside RK4's stability region
            "armature": 0.01,
        })
    return {
        "simulation": {"duration": 2.0, "dt": 0.001, "seed": int(rng.integers(0, 1000))},
        "formation": {"space": "task", "target": [0.0, 0.0, 0.45], "graph": "complete",
                      "sensing_radius": 0.2, "avoidance_radius": 0.1, "avoidance_gain": 0.05},
        "control": {"b": float(rng.uniform(1.0, 4.0)), "k": float(rng.uniform(30.0, 90.0))},
        "observer": {"type": str(rng.choice(["simple", "advanced"])), "s": 10.0, "L": 20.0},
        "disturbance": [{"type": "sine", "amplitude": float(rng.uniform(0.0, 1.0)), "frequency": 1.5}],
        "agents": agents,
    }


@pytest.mark.parametrize("seed", range(6))
def test_random_arm_fleets_never_collide(seed):
    rng = np.random.default_rng(1000 + seed)
    raw = _random_arm_fleet(rng)
    try:
        sc = validate(raw, f"random-{seed}")
        build_system(sc)
    except ScenarioError as exc:  # a draw that starts within r is not a valid start
        assert "within the avoidance radius" in str(exc)
        pytest.skip("random draw started inside Ω")
    res = simulate(sc)
    assert res.ok, res.error
    assert res.summary["collision_free"], res.summary["min_distance"]
    assert res.summary["min_distance"] > 0.1


def _write(tmp_path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


BASE = """
[formation]
space = "{space}"
sensing_radius = 0.2
avoidance_radius = 0.1
[control]
b = 2.0
k = 50.0
[[agents]]
name = "a1"
robot = "{robot1}"
{extra1}
[[agents]]
name = "a2"
robot = "{robot2}"
base = {{ position = [1.0, 0.0, 0.0], {orientation} }}
"""


def _bad(tmp_path, capsys, **kw):
    fields = {"space": "task", "robot1": "ur5", "robot2": "ur5", "extra1": "",
              "orientation": "rpy = [0.0, 0.0, 3.14159]"}
    fields.update(kw)
    path = _write(tmp_path, BASE.format(**fields))
    code = main(["check", str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(path) in err
    return err


def test_unknown_frame_lists_frames(tmp_path, capsys):
    err = _bad(tmp_path, capsys, extra1='frame = "tool9"')
    assert "agents[0].frame" in err and "tool9" in err and "tool0" in err


def test_initial_points_within_r_name_agents_and_distance(tmp_path, capsys):
    # both UR5s at the same yaw, bases 5 cm apart: their tools start 5 cm apart
    text = BASE.format(space="task", robot1="ur5", robot2="ur5", extra1="", orientation="rpy = [0.0, 0.0, 0.0]")
    path = _write(tmp_path, text.replace("[1.0, 0.0, 0.0]", "[0.05, 0.0, 0.0]"))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "'a1' and 'a2'" in err and "apart" in err and "r = 0.1" in err


def test_joint_space_with_mismatched_nv(tmp_path, capsys):
    err = _bad(tmp_path, capsys, space="joint", robot2="panda")
    assert "formation.space" in err and "nv=6" in err and "nv=9" in err and "task" in err


def test_base_orientation_not_a_rotation(tmp_path, capsys):
    err = _bad(tmp_path, capsys, orientation="rotation = [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]")
    assert "agents[1].base" in err and "rotation" in err
    err = _bad(tmp_path, capsys, orientation="quaternion = [0.0, 0.0, 0.5, 0.5]")
    assert "agents[1].base" in err and "quaternion" in err


def test_joint_space_refuses_continuous_joints(tmp_path, capsys):
    err = _bad(tmp_path, capsys, space="joint", robot1="kinova", robot2="kinova")
    assert "nq" in err and "task" in err


def test_torque_limits_are_counted_and_flagged():
    sc = load_scenario(DEMOS / "ur5_fleet.toml",
                       ["simulation.duration=0.5", "control.torque_limits=true", "control.k=4000.0"])
    res = simulate(sc)
    s = res.summary
    assert s["torque_limits"] is True
    assert sum(s["saturated_evaluations"]) > 0
    assert s["guarantees_hold"] is False and "guarantees" in s["warning"]
    lim = np.array(s["agents"][0]["effort_limit"])
    assert np.all(np.abs(res.agent_arrays["tau"][0]) <= lim + 1e-9)
