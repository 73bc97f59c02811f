"""Resolving robot names and URDF paths."""

from __future__ import annotations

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
