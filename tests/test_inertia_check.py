"""fleet.robot.inertia_check: URDF inertials and M(q) positive definiteness.

Bad inertias (negative, NaN, infinite mass; negative moments; a joint that
moves no mass) get exit 2 with the link or joint named; physically possible
tensors (any cloud of point masses, boxes, rods) pass; impossible ones that
published robots ship are loaded with one warning line.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from helpers import REPO

from fleet import Robot
from fleet.cli.main import main
from fleet.errors import RobotError
from fleet.robot.inertia_check import inertia_tensor_problem

TWO_LINK = (REPO / "robots" / "two_link_arm.urdf").read_text()
FLEET = (REPO / "demos" / "two_link_fleet.toml").read_text()


def _entries(tensor: np.ndarray) -> dict[str, float]:
    return {
        "ixx": tensor[0, 0], "ixy": tensor[0, 1], "ixz": tensor[0, 2],
        "iyy": tensor[1, 1], "iyz": tensor[1, 2], "izz": tensor[2, 2],
    }  # fmt: skip


def _arm(tmp_path, *, mass1="2.0", mass2="1.5", inertia1=None, inertia2=None):
    """The project's two-link arm with link masses (and optionally inertias) replaced."""
    text = TWO_LINK.replace('<mass value="2.0"/>', f'<mass value="{mass1}"/>')
    text = text.replace('<mass value="1.5"/>', f'<mass value="{mass2}"/>')
    tensors = re.findall(r"<inertia [^>]*/>", text)
    for old, new in zip(tensors, (inertia1, inertia2), strict=True):
        if new is not None:
            text = text.replace(old, new, 1)
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    return path


def _check_fleet(tmp_path, capsys, urdf) -> tuple[int, str]:
    scenario = tmp_path / "fleet.toml"
    scenario.write_text(FLEET.replace('robot = "two_link_arm"', f'robot = "{urdf}"'))
    code = main(["check", str(scenario)])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return code, err


ZERO = '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'


# ------------------------------------------------------------ the tensor rule
def test_every_cloud_of_point_masses_has_a_valid_tensor(rng):
    for _ in range(200):
        k = int(rng.integers(1, 6))
        m = rng.uniform(0.01, 5.0, size=k)  # [kg]
        r = rng.normal(scale=0.3, size=(k, 3))  # [m], about the centre of mass
        r -= (m[:, None] * r).sum(axis=0) / m.sum()
        tensor = sum(mi * (ri @ ri * np.eye(3) - np.outer(ri, ri)) for mi, ri in zip(m, r, strict=True))
        assert inertia_tensor_problem(float(m.sum()), _entries(tensor)) is None


def test_box_and_thin_rod_closed_forms_pass():
    m, a, b, c = 2.0, 0.3, 0.2, 0.1  # box [kg], sides [m]
    box = m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    assert inertia_tensor_problem(m, _entries(box)) is None
    rod = m * 0.5**2 / 12 * np.diag([0.0, 1.0, 1.0])  # along x: lambda1 + lambda2 = lambda3 exactly
    assert inertia_tensor_problem(m, _entries(rod)) is None


def test_impossible_tensors_are_described():
    assert "triangle" in inertia_tensor_problem(1.0, _entries(np.diag([0.1, 0.1, 0.3])))
    indefinite = np.array([[0.1, 0.2, 0.0], [0.2, 0.1, 0.0], [0.0, 0.0, 0.1]])  # eigenvalues -0.1, 0.1, 0.3
    assert "not positive semi-definite" in inertia_tensor_problem(1.0, _entries(indefinite))
    assert "mass 0 kg" in inertia_tensor_problem(0.0, _entries(np.diag([0.1, 0.1, 0.1])))


# --------------------------------------------------------------- the command
@pytest.mark.parametrize(
    ("mass", "expected"),
    [("-2.0", "<mass value> = -2 kg is negative"), ("nan", "'nan' must be a finite number"),
     ("inf", "'inf' must be a finite number"), ("two", "'two' is not a number")],
)  # fmt: skip
def test_bad_link_mass_exits_2_naming_the_link(tmp_path, capsys, mass, expected):
    code, err = _check_fleet(tmp_path, capsys, _arm(tmp_path, mass1=mass))
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "agents[0].robot" in err and "link 'link1'" in err and expected in err


def test_non_finite_inertial_origin_exits_2_instead_of_dropping_the_inertial(tmp_path, capsys):
    path = tmp_path / "arm.urdf"
    path.write_text(TWO_LINK.replace('<origin xyz="0.25 0 0"/>', '<origin xyz="nan 0 0"/>', 1))
    code, err = _check_fleet(tmp_path, capsys, path)
    assert code == 2 and "link 'link1'" in err and "<inertial><origin xyz> = 'nan'" in err


def test_negative_moment_about_an_axis_exits_2(tmp_path, capsys):
    bad = '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.04" iyz="0" izz="-0.04"/>'
    code, err = _check_fleet(tmp_path, capsys, _arm(tmp_path, inertia2=bad))
    assert code == 2 and "link 'link2'" in err and "<inertia izz> = -0.04" in err


def test_all_zero_masses_exit_2_instead_of_dividing_by_zero(tmp_path, capsys):
    urdf = _arm(tmp_path, mass1="0", mass2="0", inertia1=ZERO, inertia2=ZERO)
    code, err = _check_fleet(tmp_path, capsys, urdf)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "M(q) is not positive definite" in err and "smallest eigenvalue 0" in err
    assert re.search(r"joint 'joint[12]' moves no inertia", err)


def test_massless_last_link_names_its_joint_and_link(tmp_path):
    with pytest.raises(RobotError) as info:
        Robot.load(_arm(tmp_path, mass2="0", inertia2=ZERO))
    assert "joint 'joint2' moves no inertia" in str(info.value) and "link 'link2'" in str(info.value)


def test_armature_makes_a_massless_arm_loadable_with_m_equal_to_the_armature(tmp_path, rng):
    arm = Robot.load(_arm(tmp_path, mass1="0", mass2="0", inertia1=ZERO, inertia2=ZERO), armature=[0.3, 0.2])
    for _ in range(5):
        np.testing.assert_allclose(arm.mass_matrix(rng.uniform(-3, 3, size=2)), np.diag([0.3, 0.2]), atol=1e-15)


def test_impossible_but_harmless_tensor_loads_with_one_warning(tmp_path, capfd):
    bad = '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.05"/>'  # breaks the triangle rule
    path = _arm(tmp_path, inertia1=bad)
    arm = Robot.load(path)
    Robot.load(path)  # the same warning is not repeated
    err = capfd.readouterr().err
    assert arm.nv == 2 and len(err.strip().splitlines()) == 1
    assert err.startswith("fleet: warning:") and "link 'link1'" in err and "triangle" in err


@pytest.mark.parametrize("name", ["two_link_arm", "three_link_arm", "planar_point_mass", "point_mass_3d", "ur5"])
def test_shipped_robots_load_without_inertia_warnings(name, capfd):
    Robot.load(name)
    assert "warning" not in capfd.readouterr().err
