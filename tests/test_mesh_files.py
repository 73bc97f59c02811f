"""Meshes a careless user or an attacker hands over (issue 22): a missing, empty, garbage or huge
collision mesh is named, with the URDF and the right reason, before any loader runs (nothing on
stdout); a missing visual mesh with [bodies] on is a warning and a sphere."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from fleet.cli.main import main
from fleet.robot.mesh_files import MAX_TRIANGLES, mesh_file_problem

ROOT = Path(__file__).resolve().parents[1]
ARM = (ROOT / "robots" / "two_link_arm.urdf").read_text()
LINK1_VISUAL = '<visual>\n      <origin xyz="0.25 0 0" rpy'
LINK1_CYLINDER = '<geometry><cylinder radius="0.03" length="0.5"/></geometry>'

SCENARIO = """
[simulation]
duration = 0.01
[formation]
space = "task"
sensing_radius = 0.3
avoidance_radius = 0.1
[control]
b = 5.0
k = 5.0
[bodies]
sensing_radius = 0.05
avoidance_radius = 0.01
[[agents]]
name = "a"
robot = "URDF"
frame = "ee"
q0 = [0.0, 0.5]
[[agents]]
name = "b"
robot = "URDF"
frame = "ee"
base = { position = [2.5, 0.0, 0.0], rpy = [0.0, 0.0, 3.14159] }
q0 = [0.0, 0.5]
"""


def _tetra_stl(path: Path) -> None:
    tris = [[(0, 0, 0), (0.1, 0, 0), (0, 0.1, 0)], [(0, 0, 0), (0, 0, 0.1), (0.1, 0, 0)],
            [(0, 0, 0), (0, 0.1, 0), (0, 0, 0.1)], [(0.1, 0, 0), (0, 0, 0.1), (0, 0.1, 0)]]
    with open(path, "wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", len(tris)))
        for t in tris:
            f.write(struct.pack("<12fH", 0, 0, 0, *[c for v in t for c in v], 0))


def _make(tmp_path: Path, kind: str, where: str = "collision") -> tuple[Path, Path]:
    """A URDF whose link1 has a ``where`` mesh of ``kind``, and a two-arm scenario with bodies."""
    mesh = tmp_path / f"{kind}.stl"
    if kind == "empty":
        mesh.write_bytes(b"")
    elif kind == "garbage":
        mesh.write_bytes(bytes(range(256)) * 4)
    elif kind == "huge":  # 2 million triangles, as a sparse file: the header says so, nothing is read
        with open(mesh, "wb") as f:
            f.write(b"\0" * 80 + struct.pack("<I", 2_000_000))
            f.truncate(84 + 50 * 2_000_000)
    elif kind == "ok":
        _tetra_stl(mesh)
    elif kind == "nan":  # a well-formed binary STL whose vertices are NaN
        with open(mesh, "wb") as f:
            f.write(b"\0" * 80 + struct.pack("<I", 4))
            for _ in range(4):
                f.write(struct.pack("<12fH", 0, 0, 0, *([float("nan")] * 9), 0))
    if where == "collision":
        collision = f'<collision><geometry><mesh filename="{mesh.name}"/></geometry></collision>\n    '
        text = ARM.replace(LINK1_VISUAL, collision + LINK1_VISUAL, 1)
    else:
        text = ARM.replace(LINK1_CYLINDER, f'<geometry><mesh filename="{mesh.name}"/></geometry>', 1)
    urdf = tmp_path / f"arm_{kind}_{where}.urdf"
    urdf.write_text(text)
    scen = tmp_path / f"s_{kind}_{where}.toml"
    scen.write_text(SCENARIO.replace("URDF", str(urdf)))
    return urdf, scen


@pytest.mark.parametrize(("kind", "reason"), [
    ("missing", "the file does not exist"),
    ("empty", "the file is empty"),
    ("garbage", "it is not an STL file"),
    ("huge", "100 MB, more than the 50 MB"),
])
def test_a_bad_collision_mesh_is_named_with_its_urdf_and_reason(tmp_path, capfd, kind, reason):
    urdf, scen = _make(tmp_path, kind)
    assert main(["check", str(scen)]) == 2
    out, err = capfd.readouterr()
    assert out == ""  # no loader chatter on stdout
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert f"collision mesh '{kind}.stl' of link 'link1'" in err and str(urdf) in err and reason in err
    assert "GeometryModel" not in err


def test_a_collision_mesh_of_nan_vertices_is_named_without_eigen_chatter(tmp_path, capfd):
    urdf, scen = _make(tmp_path, "nan")
    assert main(["check", str(scen)]) == 2
    out, err = capfd.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1, err  # no "eigen: too many iterations ..."
    assert "nan.stl" in err and str(urdf) in err and "not all finite numbers" in err


def test_a_good_collision_mesh_is_used(tmp_path, capfd):
    _, scen = _make(tmp_path, "ok")
    assert main(["check", str(scen)]) == 0
    out, _ = capfd.readouterr()
    assert "1 collision bodies from its URDF" in out


def test_a_missing_visual_mesh_with_bodies_is_a_warning_and_a_sphere(tmp_path, capfd):
    _, scen = _make(tmp_path, "missing", where="visual")
    assert main(["run", str(scen), "--out", str(tmp_path / "run"), "--no-plots", "--quiet"]) == 0
    _, err = capfd.readouterr()
    assert "fleet: warning:" in err and "[bodies]: 1 visual mesh(es) stand in as spheres" in err
    assert "missing.stl" in err and "Traceback" not in err
    assert (tmp_path / "run" / "summary.json").is_file()


def test_header_checks_need_no_loader(tmp_path):
    """Binary STL: the triangle count must match the size and stay under the cap; ASCII 'solid' passes."""
    p = tmp_path / "m.stl"
    _tetra_stl(p)
    assert mesh_file_problem(p) is None
    p.write_bytes(b"\0" * 80 + struct.pack("<I", 5) + b"\0" * 50)  # claims 5 triangles, holds 1
    assert "not an STL file" in mesh_file_problem(p)
    n = MAX_TRIANGLES + 1
    with open(p, "wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", n))
        f.truncate(84 + 50 * n)
    assert mesh_file_problem(p) is not None
    p.write_text("solid x\nfacet normal 0 0 1\nendfacet\nendsolid x\n")
    assert mesh_file_problem(p) is None
    d = tmp_path / "m.dae"
    d.write_bytes(b"\x89PNG garbage")
    assert "COLLADA" in mesh_file_problem(d)
