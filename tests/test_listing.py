"""``fleet robots``: kinds, what loads, what is refused and why (fleet.robot.listing)."""

from __future__ import annotations

from fleet.cli.main import main
from fleet.robot import catalog, listing


def test_every_listed_robot_loads_and_has_a_kind():
    from fleet import Robot

    rows = listing.list_robots()
    names = [r["name"] for r in rows]
    assert {"ur3", "ur5", "panda", "so100", "so101", "baxter", "two_link_arm"} <= set(names)
    for r in rows:
        assert r["kind"] in {"project robot", "fixed-base arm", "dual-arm torso", "humanoid torso", "pendulum",
                             "hand", "mobile manipulator"}, r
    assert {r["name"]: r["kind"] for r in rows}["allegro_right_hand"] == "hand"
    assert {r["name"]: r["kind"] for r in rows}["tiago"] == "mobile manipulator"
    assert Robot.load(names[-1]).nv == rows[-1]["nv"]


def test_bravo7_gripper_is_not_listed_but_refused_with_its_reason():
    assert "bravo7_gripper" not in [r["name"] for r in listing.list_robots()]
    refused = {r["name"]: r["reason"] for r in listing.refused_robots()}
    assert "moves no inertia" in refused["bravo7_gripper"] and "lock the joint" in refused["bravo7_gripper"]


def test_arm_names_are_fixed_base_arms():
    arms = listing.arm_names()
    assert {"ur3", "ur5", "ur10", "panda", "kinova", "so100", "so101", "xarm7", "z1", "baxter"} <= set(arms)
    assert not {"allegro_right_hand", "tiago", "double_pendulum", "solo12", "bravo7_gripper"} & set(arms)


def test_fleet_robots_prints_kinds_notes_and_what_is_left_out(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    table = out.split("\n\n")[0].splitlines()
    assert table[0].split()[:2] == ["name", "kind"]
    ur3 = next(ln for ln in table if ln.split()[0] == "ur3")
    assert "fixed-base arm" in ur3 and "tool0" in ur3
    assert "ur3: example-robot-data" in out and "UR3Loader" in out
    assert "bravo7_gripper (fixed-base arm):" in out
    floating = next(ln for ln in out.splitlines() if ln.startswith("not listed:"))
    assert "solo12" in floating and f"{len(catalog.floating_robot_names())} floating-base" in floating
    assert not any(ln.split()[0] == "solo12" for ln in table if ln.strip())
