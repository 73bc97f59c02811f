"""Input that used to crash or hang ``fleet``: every case gets exit 2 and one clear line, no traceback.

Deeply nested TOML (file, ``--set``, ``--vary``), FIFOs and ``/dev/zero`` as
scenario or URDF, oversized files, URDFs over the link and degree-of-freedom
caps, agent names outside the allowed set, fleets over the agent limit, and
``--seeds`` ranges over the run limit. Cases that could hang run the CLI as
``sys.executable -m fleet`` in a subprocess with a timeout, so a hang fails
the test instead of freezing the suite; the others call ``fleet.cli.main``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from helpers import PAPER_SIMPLE, point_mass_fleet, random_connected_edges, to_toml, write_scenario

from fleet import Robot
from fleet.cli.main import main
from fleet.errors import ScenarioError
from fleet.io.fleet_size import MAX_AGENTS, urdf_dof
from fleet.io.input_files import read_regular_file
from fleet.io.scenario import MAX_FILE_BYTES, validate
from fleet.io.toml_text import MAX_NESTING, nesting_depth
from fleet.mathematics.graph import CommunicationGraph
from fleet.robot import catalog
from fleet.robot.robot import _build_model
from fleet.robot.urdf_file import MAX_DOF, MAX_URDF_BYTES, MAX_URDF_LINKS, read_urdf
from fleet.sweep.plan import MAX_RUNS, parse_seeds

PANDA_FINGERS = ("panda_finger_joint1", "panda_finger_joint2")
TIMEOUT = 120  # [s] a subprocess that takes longer is hung; generous for a loaded machine


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _check(capsys, *args) -> str:
    code = main(["check", *map(str, args)])
    err = capsys.readouterr().err
    assert code == 2, err
    return _one_line(err)


def _cli(*args, timeout: float = TIMEOUT) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fleet", *map(str, args)], capture_output=True, text=True, timeout=timeout
    )


def _with_robot(tmp_path: Path, robot: str, name: str = "scenario.toml") -> Path:
    """The two-link fleet demo with every agent's robot replaced by ``robot``."""
    text = (PAPER_SIMPLE.parent / "two_link_fleet.toml").read_text()
    p = tmp_path / name
    p.write_text(text.replace('robot = "two_link_arm"', f'robot = "{robot}"'))
    return p


def _chain_urdf(path: Path, links: int) -> Path:
    """A chain of ``links`` unit-mass revolute links (nv = links)."""
    inertial = (
        '<inertial><origin xyz="0 0 0.1"/><mass value="1"/>'
        '<inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>'
    )
    parts = ['<robot name="chain">', f'<link name="l0">{inertial}</link>']
    for i in range(1, links + 1):
        parts.append(f'<link name="l{i}">{inertial}</link>')
        parts.append(
            f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
            '<origin xyz="0 0 0.2"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="10" velocity="1"/>'
            "</joint>"
        )
    parts.append("</robot>")
    path.write_text("\n".join(parts))
    return path


# ------------------------------------------------------------- nested TOML
def test_nesting_depth_counts_levels_of_tables_and_arrays():
    assert nesting_depth(3.0) == 0
    assert nesting_depth({}) == 1
    assert nesting_depth({"a": [1.0, {"b": [[2.0]]}]}) == 5
    deep: list = []
    node = deep
    for _ in range(10_000):  # far deeper than the recursion limit: the walk is iterative
        node.append([])
        node = node[0]
    assert nesting_depth(deep) == 10_001


def test_deeply_nested_toml_file_exits_2(tmp_path, capsys):
    p = tmp_path / "deep.toml"
    p.write_text(PAPER_SIMPLE.read_text() + "\nx = " + "[" * 5000 + "]" * 5000 + "\n")
    line = _check(capsys, p)
    assert str(p) in line and "nests" in line and f"at most {MAX_NESTING}" in line


def test_deep_table_header_exits_2(tmp_path, capsys):
    p = tmp_path / "header.toml"
    p.write_text("[" + ".".join(["a"] * 20_000) + "]\n")  # parses (tomllib loops), 20 001 levels deep
    line = _check(capsys, p)
    assert "20001 levels deep" in line and f"at most {MAX_NESTING}" in line


def test_deeply_nested_inline_tables_exit_2(tmp_path, capsys):
    p = tmp_path / "inline.toml"
    p.write_text("x = " + "{a = " * 3000 + "1" + "}" * 3000 + "\n")
    assert "nests" in _check(capsys, p)


@pytest.mark.parametrize("depth", [100, 5000])  # 100: parsed, then refused; 5000: too deep for tomllib
def test_deeply_nested_set_value_exits_2(capsys, depth):
    line = _check(capsys, PAPER_SIMPLE, "--set", "control.b=" + "[" * depth + "]" * depth)
    assert "control.b" in line and "nests" in line and f"at most {MAX_NESTING}" in line


def test_integer_with_too_many_digits_exits_2(capsys):
    line = _check(capsys, PAPER_SIMPLE, "--set", "control.b=" + "1" * 5000)
    assert "control.b" in line and "too long" in line


def test_deeply_nested_vary_value_exits_2_before_any_worker(tmp_path, capsys):
    out = tmp_path / "sweep"
    code = main(["sweep", str(PAPER_SIMPLE), "--vary", "control.b=1," + "[" * 5000 + "]" * 5000, "--out", str(out)])
    line = _one_line(capsys.readouterr().err)
    assert code == 2 and "nests" in line and not out.exists()


# ------------------------------------------------- FIFOs, devices, big files
@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_fifo_scenario_exits_2_instead_of_hanging(tmp_path):
    fifo = tmp_path / "scenario.toml"
    os.mkfifo(fifo)
    proc = _cli("check", fifo)
    assert proc.returncode == 2 and "FIFO" in _one_line(proc.stderr) and str(fifo) in proc.stderr


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_fifo_urdf_exits_2_instead_of_hanging(tmp_path):
    fifo = tmp_path / "arm.urdf"
    os.mkfifo(fifo)
    proc = _cli("check", _with_robot(tmp_path, str(fifo)))
    line = _one_line(proc.stderr)
    assert proc.returncode == 2 and "agents[0].robot" in line and "FIFO" in line and str(fifo) in line


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="needs /dev/zero")
def test_dev_zero_is_not_read():
    proc = _cli("check", "/dev/zero")  # the URDF path goes through the same reader (FIFO test above)
    line = _one_line(proc.stderr)
    assert proc.returncode == 2 and "character device" in line and "regular file" in line


def test_oversized_scenario_names_the_cap(tmp_path, capsys):
    p = tmp_path / "huge.toml"
    with p.open("wb") as f:  # sparse: no disk space used
        f.truncate(MAX_FILE_BYTES + 1)
    line = _check(capsys, p)
    assert f"{MAX_FILE_BYTES + 1} bytes" in line and f"at most {MAX_FILE_BYTES} bytes" in line


def test_oversized_urdf_names_the_cap(tmp_path, capsys):
    urdf = tmp_path / "huge.urdf"
    with urdf.open("wb") as f:
        f.truncate(MAX_URDF_BYTES + 1)
    line = _check(capsys, _with_robot(tmp_path, str(urdf)))
    assert "agents[0].robot" in line and f"at most {MAX_URDF_BYTES} bytes" in line


def test_regular_file_is_read_whole_also_through_a_symlink(tmp_path):
    data = bytes(range(256)) * 5000  # 1.28 MB, more than one read() chunk
    p = tmp_path / "f.bin"
    p.write_bytes(data)
    link = tmp_path / "link.bin"
    link.symlink_to(p)
    for path in (p, link):
        assert read_regular_file(path, max_bytes=len(data), what="a test", error=ScenarioError) == data
    with pytest.raises(ScenarioError, match=f"at most {len(data) - 1} bytes"):
        read_regular_file(p, max_bytes=len(data) - 1, what="a test", error=ScenarioError)


# ------------------------------------------------------------- large URDFs
def test_urdf_over_the_link_cap_exits_2(tmp_path, capsys):
    urdf = _chain_urdf(tmp_path / "long.urdf", MAX_URDF_LINKS)  # + the base link: one too many
    line = _check(capsys, _with_robot(tmp_path, str(urdf)))
    assert f"{MAX_URDF_LINKS + 1} <link> elements" in line and f"at most {MAX_URDF_LINKS}" in line


def test_urdf_over_the_dof_cap_exits_2_before_pinocchio_data_exists(tmp_path, capsys):
    urdf = _chain_urdf(tmp_path / "dof.urdf", MAX_DOF + 1)
    line = _check(capsys, _with_robot(tmp_path, str(urdf)))
    assert f"{MAX_DOF + 1} degrees of freedom" in line and f"at most {MAX_DOF}" in line and "GB" in line


def test_urdf_at_the_dof_cap_loads(tmp_path):
    src = catalog.resolve(str(_chain_urdf(tmp_path / "ok.urdf", 20)))
    assert _build_model(src).nv == 20


@pytest.mark.parametrize("name", ["two_link_arm", "three_link_arm", "planar_point_mass", "ur5", "panda"])
def test_model_built_from_the_checked_xml_equals_pinocchios_own_parse(name):
    src = catalog.resolve(name)
    assert _build_model(src) == pin.buildModelFromUrdf(str(src.urdf))


# -------------------------------------------------------------- agent names
@pytest.mark.parametrize("name", ["a/1", "", "a b", "-a", ".a", "a$b", "é", "a\nb", "x" * 65])
def test_agent_name_outside_the_allowed_set_exits_2_before_anything_is_written(tmp_path, capsys, name):
    raw = point_mass_fleet([[0.0, 0.0], [20.0, 0.0]], duration=0.1)
    raw["agents"][0]["name"] = name
    path = write_scenario(tmp_path, raw)
    out = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out), "--quiet", "--no-plots"])
    line = _one_line(capsys.readouterr().err)
    assert code == 2 and "agents[0].name" in line and "ASCII letters" in line and repr(name)[:20] in line
    assert not out.exists()


@pytest.mark.parametrize("name", ["a1", "ur5_left", "A-2", "_x", "arm.left", "7", "x" * 64])
def test_allowed_agent_names_pass(name):
    raw = point_mass_fleet([[0.0, 0.0], [20.0, 0.0]])
    raw["agents"][0]["name"] = name
    assert validate(raw, "t.toml").cfg.agents[0].name == name


# ------------------------------------------------------------- large fleets
def test_100000_agents_are_refused_with_the_estimate_before_validation():
    raw = point_mass_fleet([[0.0, 0.0]])
    raw["agents"] = [{"name": f"a{i}", "robot": "planar_point_mass"} for i in range(100_000)]
    with pytest.raises(ScenarioError, match="100000 agents") as info:
        validate(raw, "big.toml")
    msg = str(info.value)
    assert "big.toml: agents:" in msg and "400 GB" in msg and f"at most {MAX_AGENTS}" in msg


def test_one_agent_over_the_limit_exits_2_from_the_cli(tmp_path, capsys):
    raw = point_mass_fleet([[0.0, 0.0]])
    raw["agents"] = [{"name": f"a{i}", "robot": "planar_point_mass"} for i in range(MAX_AGENTS + 1)]
    path = tmp_path / "big.toml"
    path.write_text(to_toml(raw))
    line = _check(capsys, path)
    assert f"{MAX_AGENTS + 1} agents" in line and f"at most {MAX_AGENTS}" in line


def test_connection_gram_is_s_transpose_s(rng):
    for n in (1, 2, 7, 30):
        names = [f"a{i}" for i in range(n)]
        graph = CommunicationGraph(tuple(names), tuple(random_connected_edges(rng, n)))
        S = graph.connection_matrix(1)
        np.testing.assert_allclose(graph.connection_gram(), S.T @ S, atol=1e-12)


@pytest.mark.parametrize("seeds", ["0:10000000000", "0:100000000", f"5:{MAX_RUNS + 6}"])
def test_seed_range_over_the_limit_is_refused_before_it_is_built(tmp_path, capsys, seeds):
    out = tmp_path / "sweep"
    code = main(["sweep", str(PAPER_SIMPLE), "--seeds", seeds, "--out", str(out), "--quiet"])
    line = _one_line(capsys.readouterr().err)
    a, b = (int(s) for s in seeds.split(":"))
    assert code == 2 and f"is {b - a} seeds" in line and f"at most {MAX_RUNS}" in line and not out.exists()


def test_seed_range_at_the_limit_is_built():
    assert parse_seeds(f"3:{MAX_RUNS + 3}") == tuple(range(3, MAX_RUNS + 3))


def test_fleet_of_large_robots_is_refused_with_the_memory_estimate_before_any_is_built(tmp_path, capsys):
    raw = point_mass_fleet([[0.0, 0.0]])
    raw["formation"] = {"space": "task", "sensing_radius": 0.2, "avoidance_radius": 0.1}
    raw["agents"] = [
        {"name": f"t{i}", "robot": "tiago_dual", "base": {"position": [2.0 * i, 0.0, 0.0]}} for i in range(40)
    ]
    line = _check(capsys, write_scenario(tmp_path, raw))
    assert "agents:" in line and "40 agents of robot 'tiago_dual' with nv = 101" in line and "GB" in line


@pytest.mark.parametrize(("name", "locked"), [("ur5", ()), ("two_link_arm", ()), ("panda", PANDA_FINGERS)])
def test_urdf_dof_counts_the_models_degrees_of_freedom(name, locked):
    src = catalog.resolve(name)
    root, _ = read_urdf(src.urdf)
    assert urdf_dof(root, locked) == Robot.load(name, locked_joints=locked).nv
