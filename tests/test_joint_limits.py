"""q0 inside the URDF joint limits (fleet.io.joint_limits) and an honest terminal line when a run leaves them."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import write_scenario

from fleet import Robot
from fleet.cli.main import main
from fleet.io.joint_limits import limited_coordinates, q0_outside_limits

UR5_Q0 = [0.0, -1.9, 1.9, -1.57, -1.57, 0.0]


def _two_limited_ur5s(q0_b, v0_b=None, duration=0.3) -> dict:
    b = {"name": "a2", "robot": "ur5_limited", "q0": q0_b,
         "base": {"position": [1.2, 0.0, 0.0], "rpy": [0.0, 0.0, np.pi]}}
    if v0_b is not None:
        b["v0"] = v0_b
    return {
        "simulation": {"duration": duration, "dt": 0.001, "record_dt": 0.01},
        "formation": {"space": "task", "target": [0.0, 0.0, 0.5], "sensing_radius": 0.2, "avoidance_radius": 0.1},
        "control": {"b": 3.0, "k": 60.0},
        "agents": [{"name": "a1", "robot": "ur5_limited", "q0": UR5_Q0}, b],
    }


def test_limits_skip_continuous_and_empty_joints():
    kinova = Robot.load("kinova")  # three continuous joints (cos, sin), three limited ones
    joints = {name for name, *_ in limited_coordinates(kinova)}
    assert joints == {"j2s6s200_joint_2", "j2s6s200_joint_3", "j2s6s200_joint_5"}
    assert limited_coordinates(Robot.load("double_pendulum")) == []  # its URDF limits are empty (0, 0)
    ur5 = Robot.load("ur5_limited")
    assert q0_outside_limits(ur5, np.array(UR5_Q0)) == []
    q = np.array(UR5_Q0)
    q[2] = np.pi  # on the limit itself: inside
    assert q0_outside_limits(ur5, q) == []
    q[2] = 3.5
    (name, k, v, lo, hi), = q0_outside_limits(ur5, q)
    assert (name, k, v) == ("elbow_joint", 2, 3.5) and lo == pytest.approx(-np.pi) and hi == pytest.approx(np.pi)


def test_check_refuses_q0_outside_a_limit(tmp_path, capsys):
    path = write_scenario(tmp_path, _two_limited_ur5s([0.0, -1.9, 3.5, -1.57, -1.57, 0.0]))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    for part in (str(path), "agents[1].q0", "'a2'", "elbow_joint", "3.5", "[-3.14159, 3.14159]"):
        assert part in err, part


def test_the_neutral_default_outside_the_limits_is_refused_and_says_so(tmp_path, capsys):
    raw = _two_limited_ur5s(UR5_Q0)
    raw["agents"][0] = {"name": "a1", "robot": "panda", "locked_joints": ["panda_finger_joint1",
                                                                          "panda_finger_joint2"]}
    assert main(["check", str(write_scenario(tmp_path, raw))]) == 2
    err = capsys.readouterr().err
    assert "agents[0].q0" in err and "panda_joint4" in err and "q0 not given" in err


def test_a_run_that_leaves_the_limits_does_not_print_that_avoidance_holds(tmp_path, capsys):
    # a2 starts 0.04 rad inside its elbow limit and moving out at 3 rad/s
    raw = _two_limited_ur5s([0.0, -1.9, 3.1, -1.57, -1.57, 0.0], [0.0, 0.0, 3.0, 0.0, 0.0, 0.0])
    assert main(["run", str(write_scenario(tmp_path, raw)), "--out", str(tmp_path / "run"), "--no-plots"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("guarantees"))
    assert "NOT for the real arms" in line and "a2 " in line and "holds (every" not in line
    import json

    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    n = summary["joint_limit_violations"][1]
    assert n > 0 and f"a2 {n} of {summary['samples']}" in line

