"""Every fixed-base arm of example-robot-data, two copies facing each other (issue 22).

Task space, bodies on, 0.2 s: ``fleet check`` passes, ``fleet run --replay`` exits 0,
the run is collision-free (points beyond r, bodies beyond r_body at every sample) and
the replay is written under the 20 MB cap (meshes decimated when they alone exceed
60 % of it: two Baxters, two SO-101s). The cells come from :mod:`arm_cell`; where
``fleet check`` finds control.b too stiff for an arm's lightest joint, the cell takes
the armature the message asks for, per agent, as a user would paste it.
"""

from __future__ import annotations

import json

import pytest
from arm_cell import cell_that_builds
from helpers import scenario, write_scenario

from fleet.cli.main import main
from fleet.io.build import build_system
from fleet.robot.listing import arm_names

ARMS = arm_names()


def test_the_arms_are_the_fixed_base_arms():
    assert len(ARMS) >= 20
    assert {"ur3", "ur5", "ur10", "panda", "kinova", "so100", "so101", "xarm7", "z1", "baxter"} <= set(ARMS)


@pytest.mark.slow
@pytest.mark.parametrize("name", ARMS)
def test_two_arms_facing_each_other_pass_check_and_run_collision_free_with_a_replay(name, tmp_path, capsys):
    raw, armature = cell_that_builds(name, lambda r: build_system(scenario(r)), duration=0.2)
    path = write_scenario(tmp_path, raw)
    assert main(["check", str(path)]) == 0
    out = tmp_path / "run"
    assert main(["run", str(path), "--out", str(out), "--no-plots", "--replay"]) == 0, capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "completed" and s["collision_free"] is True
    assert s["min_distance"] > s["avoidance_radius"]
    body = s["min_body_distance"]
    assert body["samples"] == s["samples"] and body["value"] > body["avoidance_radius"]
    html = out / "replay.html"
    assert html.is_file() and html.stat().st_size == s["replay_bytes"] <= 20_000_000
    assert s["replay_frames"] >= 2
    if s["replay_mesh_detail"] < 1.0:  # shrunk to fit, and the run said so
        assert "meshes decimated" in s["replay_note"] and "meshes decimated" in capsys.readouterr().out
