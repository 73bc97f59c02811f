"""Resolving robot names and URDF paths."""

from __future__ import annotations

import numpy as np
import pytest

from fleet import RobotError
from fleet.robot import catalog


def test_project_robots_are_listed_first():
    names = catalog.known_robot_names()
    local = catalog.project_robot_names()
    assert local == ["planar_point_mass", "point_mass_3d", "three_link_arm", "two_link_arm"]
    assert names[: len(local)] == local
    assert {"ur5", "panda", "kinova", "double_pendulum"} <= set(names)
    assert len(names) == len(set(names))


def test_floating_base_robots_are_not_listed():
    assert "solo12" not in catalog.known_robot_names()
    assert "solo12" in catalog._floating_erd_names()


def test_project_name_resolves_to_its_urdf():
    src = catalog.resolve("two_link_arm")
    assert src.origin == "fleet" and src.urdf.name == "two_link_arm.urdf" and src.urdf.is_file()


def test_example_robot_data_name_resolves_to_an_existing_urdf():
    src = catalog.resolve("ur5")
    assert src.origin == "example-robot-data" and src.urdf.suffix == ".urdf" and src.urdf.is_file()


def test_path_resolves_to_a_file(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text("<robot name='arm'/>")
    src = catalog.resolve(path)
    assert (src.name, src.urdf, src.origin) == ("arm", path.resolve(), "file")


def test_unknown_name_suggests_and_lists():
    with pytest.raises(RobotError, match="unknown robot 'pand'; did you mean 'panda'") as info:
        catalog.resolve("pand")
    msg = str(info.value)
    assert "two_link_arm" in msg and "ur5" in msg and ".urdf" in msg


def test_unknown_name_without_close_match_still_lists():
    with pytest.raises(RobotError, match="known robots: planar_point_mass") as info:
        catalog.resolve("zzzzzz")
    assert "did you mean" not in str(info.value)


@pytest.mark.parametrize(
    ("name", "pattern"),
    [
        ("solo12", "floating base"),
        ("", "robot name is empty"),
        ("missing/arm.urdf", "does not exist"),
        ("arm.urdf", "does not exist"),
    ],
)
def test_bad_sources(name, pattern):
    with pytest.raises(RobotError, match=pattern):
        catalog.resolve(name)


def test_directory_is_refused(tmp_path):
    with pytest.raises(RobotError, match="is a directory, not a URDF file"):
        catalog.resolve(tmp_path)


# ---------------------------------------------- example-robot-data as it really is (issue 22)
def test_ur3_loads_the_ur3_urdf_not_the_ur5():
    """example-robot-data 5.0.0 maps 'ur3' to UR5Loader; fleet loads the UR3's own URDF."""
    from fleet import Robot

    ur3, ur5 = catalog.resolve("ur3"), catalog.resolve("ur5")
    assert ur3.urdf.name == "ur3_robot.urdf" and ur3.urdf.is_file() and ur3.alias_of is None
    assert ur5.urdf.name == "ur5_robot.urdf"
    # the UR3 is the smaller, lighter arm: a shorter reach and a smaller M at the same q
    a, b = Robot.load("ur3"), Robot.load("ur5")
    q = a.neutral()
    reach = [float(abs(r.frame_position(q, "tool0")[0])) for r in (a, b)]
    assert reach[0] < 0.7 * reach[1], reach
    assert np.trace(a.mass_matrix(q)) < 0.5 * np.trace(b.mass_matrix(q))
    note = catalog.erd_robot("ur3").note
    assert note is not None and "UR5Loader" in note and "ur3_robot.urdf" in note


def test_names_sharing_one_urdf_are_marked_aliases(tmp_path):
    urdf = tmp_path / "arm5_robot.urdf"
    robots = {n: catalog.ErdRobot(n, urdf, str(tmp_path), False, "fixed-base arm") for n in ("arm3", "arm5")}
    robots["other"] = catalog.ErdRobot("other", tmp_path / "other.urdf", str(tmp_path), False, "fixed-base arm")
    out = catalog._with_aliases(robots)
    assert out["arm3"].alias_of == "arm5"  # the name of the file keeps it
    assert out["arm5"].alias_of is None and out["other"].alias_of is None


def test_loading_an_alias_warns_once(monkeypatch, capfd):
    from fleet import Robot
    from fleet.robot import robot as robot_mod

    real = catalog.resolve("ur5")
    alias = catalog.RobotSource("ur3x", real.urdf, real.package_dirs, real.origin, alias_of="ur5")
    monkeypatch.setattr(catalog, "resolve", lambda name: alias)
    monkeypatch.setattr(robot_mod, "_WARNED", set())
    Robot.load("ur3x")
    Robot.load("ur3x")
    err = capfd.readouterr().err
    assert err.count("is an alias of 'ur5'") == 1 and "ur5_robot.urdf" in err


@pytest.mark.parametrize("name", ["so100", "so101"])
def test_so_arms_are_fixed_base_arms_by_name(name):
    """Their loader says free-flyer, their URDFs are fixed-base desk arms."""
    from fleet import Robot

    assert catalog.erd_robot(name).free_flyer and not catalog.erd_robot(name).floating
    assert name in catalog.example_robot_names() and name not in catalog.floating_robot_names()
    robot = Robot.load(name)
    assert (robot.nq, robot.nv) == (6, 6)
    assert np.linalg.eigvalsh(robot.mass_matrix(robot.neutral()))[0] > 0


def test_floating_names_say_their_kind():
    with pytest.raises(RobotError, match=r"'solo12' \(floating base\) has a floating base"):
        catalog.resolve("solo12")
