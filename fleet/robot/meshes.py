"""Where a URDF's visual meshes are, and which of them may be drawn or shared.

A URDF names meshes as ``package://PKG/rest``, ``file:///abs/path``, an absolute
path or a path relative to the URDF file. ``package://`` is resolved against,
in order:

1. the URDF's own ancestors (``.../PKG/urdf/robot.urdf`` finds ``PKG`` beside
   it or above it: each ancestor directory D is tried as ``D/PKG``, and an
   ancestor named ``PKG`` itself);
2. the installed example-robot-data share folder (``share/example-robot-data/robots``);
3. every entry of ``ROS_PACKAGE_PATH`` (``:``-separated).

A replay is made to be shared, so only files under the robot's *package
directories* are loaded: the URDF's directory, the nearest ancestor holding a
``package.xml`` (the URDF's own package; without one, ``PKG`` for a URDF in
``PKG/urdf/``), and the roots ``D/PKG`` of the
packages its ``package://`` URIs resolved to. A mesh outside them (an absolute
``file://`` path, ``../../`` out of the package, a symbolic link leading out)
is not read; like a missing or unreadable one, it is replaced by a small
sphere in the drawing, with a warning. Dynamics never need meshes.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote, urlparse

from .mesh_files import mesh_file_problem

#: Radius [m] of the sphere drawn in place of a mesh that cannot be used.
FALLBACK_RADIUS = 0.03


@dataclass(frozen=True)
class MeshRef:
    """One ``<visual>`` mesh of a URDF.

    Attributes:
        link: the link the visual belongs to.
        uri: the ``filename`` attribute as written.
        path: the resolved file, or None when not found.
        problem: why it cannot be used (None when it can).
    """

    link: str
    uri: str
    path: Path | None
    problem: str | None


def erd_share_dirs() -> list[Path]:
    """example-robot-data's ``robots`` folder and the ``share`` folder above it (for
    ``package://example-robot-data/robots/...``), if the package is installed."""
    out = []
    try:
        from example_robot_data.utils import getModelPath

        p = Path(getModelPath("ur_description/urdf/ur5_robot.urdf")).resolve()
        out += [p, p.parent.parent]  # .../share/example-robot-data/robots and .../share
    except Exception:  # noqa: BLE001 - not installed or moved: just no such folder
        pass
    return out


def ros_package_path() -> list[Path]:
    """Entries of ``ROS_PACKAGE_PATH`` that are directories."""
    raw = os.environ.get("ROS_PACKAGE_PATH", "")
    return [Path(p) for p in raw.split(os.pathsep) if p and Path(p).is_dir()]


def search_dirs(urdf: Path) -> list[Path]:
    """Directories a ``package://PKG`` is looked for in (``D/PKG``), in order."""
    urdf = Path(urdf).resolve()
    dirs = list(urdf.parents)
    for extra in erd_share_dirs() + ros_package_path():
        if extra not in dirs:
            dirs.append(extra)
    return dirs


def package_dirs(urdf: Path) -> tuple[str, ...]:
    """Package directories to give Pinocchio for ``urdf`` (see :func:`search_dirs`)."""
    return tuple(str(d) for d in search_dirs(urdf))


def own_package_root(urdf: Path) -> Path:
    """The URDF's own package: nearest ancestor with a ``package.xml``; else ``PKG`` for
    ``PKG/urdf/robot.urdf``; else the URDF's folder."""
    urdf = Path(urdf).resolve()
    for d in urdf.parents:
        if (d / "package.xml").is_file():
            return d
    if urdf.parent.name == "urdf":  # ROS layout PKG/urdf/robot.urdf without a package.xml
        return urdf.parent.parent
    return urdf.parent


def _resolve_package(pkg: str, rest: str, dirs: list[Path]) -> tuple[Path, Path] | None:
    """(file, package root) of ``package://pkg/rest``, or None."""
    for d in dirs:
        for root in ((d / pkg), d if d.name == pkg else None):
            if root is not None and (root / rest).exists():
                return root / rest, root
    return None


def mesh_refs(urdf: str | Path, dirs: list[Path] | None = None, element: str = "visual") -> list[MeshRef]:
    """Every ``<visual>`` (or ``<collision>``) mesh of ``urdf``, resolved and checked (see module docstring)."""
    urdf = Path(urdf).resolve()
    dirs = search_dirs(urdf) if dirs is None else dirs
    root = ET.parse(urdf).getroot()
    raw: list[tuple[str, str, Path | None, Path | None]] = []
    for link in root.iter("link"):
        for visual in link.findall(element):
            mesh = visual.find("geometry/mesh")
            if mesh is None or not mesh.get("filename"):
                continue
            uri = mesh.get("filename", "")
            raw.append((link.get("name", "?"), uri, *_locate(uri, urdf, dirs)))
    allowed = {urdf.parent, own_package_root(urdf)} | {r.resolve() for _, _, _, r in raw if r is not None}
    out = []
    for link_name, uri, path, _ in raw:
        out.append(MeshRef(link_name, uri, path, _problem(uri, path, allowed, dirs)))
    return out


def _locate(uri: str, urdf: Path, dirs: list[Path]) -> tuple[Path | None, Path | None]:
    """(file, package root for package:// URIs) of one mesh filename."""
    if uri.startswith("package://"):
        pkg, _, rest = uri[len("package://"):].partition("/")
        hit = _resolve_package(pkg, rest, dirs)
        return (hit[0], hit[1]) if hit else (None, None)
    if uri.startswith("file://"):
        return Path(unquote(urlparse(uri).path)), None
    p = Path(uri)
    return (p if p.is_absolute() else urdf.parent / p), None


def _problem(uri: str, path: Path | None, allowed: set[Path], dirs: list[Path]) -> str | None:
    if path is None:
        pkg = uri[len("package://"):].partition("/")[0]
        where = ", ".join(str(d) for d in dirs[:3]) + (f" and {len(dirs) - 3} more" if len(dirs) > 3 else "")
        return f"package '{pkg}' holding it was not found (looked in the URDF's ancestors, {where}; " \
               "set ROS_PACKAGE_PATH to the folder holding it)"
    real = path.resolve()
    if not any(real == a or a in real.parents for a in allowed):
        return f"'{real}' is outside the robot's package directories and is not read"
    if not real.is_file():
        return f"'{real}' does not exist" if not real.exists() else f"'{real}' is not a regular file"
    if not os.access(real, os.R_OK):
        return f"'{real}' is not readable"
    return None


def mesh_problems(urdf: str | Path, check_loading: bool = False) -> list[str]:
    """One line per mesh that cannot be drawn: ``link 'l': mesh 'uri': why``; with
    ``check_loading`` every usable file is also test-loaded (slower: it parses the meshes)."""
    try:
        refs = mesh_refs(urdf)
    except (OSError, ET.ParseError):
        return []  # the URDF itself is checked (and refused) by the robot loader
    out = []
    for m in refs:
        problem = m.problem
        if problem is None and check_loading and m.path is not None:
            problem = unloadable(m.path.resolve())
        if problem:
            out.append(f"link '{m.link}': mesh '{m.uri}': {problem}")
    return out


def unloadable(path: Path) -> str | None:
    """Why the mesh loader (coal, assimp) cannot read ``path``, or None when it can.

    The file's size and header are checked first (:func:`fleet.robot.mesh_files.mesh_file_problem`:
    empty, garbage, too many triangles), so a huge mesh is refused without being loaded; the
    loader's own prints on stdout are silenced.
    """
    import coal
    import numpy as np

    from .mesh_files import quiet_stdout

    head = mesh_file_problem(path)
    if head is not None:
        return f"'{path}': {head}"
    try:
        with quiet_stdout():
            coal.MeshLoader().load(str(path), np.ones(3))
    except Exception as exc:  # noqa: BLE001 - assimp reports every failure as ValueError/RuntimeError
        lines = [ln for ln in str(exc).splitlines() if ln.strip() and "Hint" not in ln]
        return f"'{path}' cannot be loaded as a mesh ({lines[-1].strip() if lines else type(exc).__name__})"
    return None


def drawable_urdf(urdf: str | Path, check_loading: bool = False) -> tuple[str, list[str]]:
    """The URDF text with every mesh replaced by its resolved absolute path, and
    every unusable mesh by a sphere of :data:`FALLBACK_RADIUS`; plus the problems.
    With ``check_loading`` each mesh is also test-loaded (a corrupt file is unusable).

    Pinocchio then reads only the files checked here.
    """
    urdf = Path(urdf).resolve()
    refs = iter(mesh_refs(urdf))
    tree = ET.parse(urdf)
    problems = []
    for link in tree.getroot().iter("link"):
        for visual in link.findall("visual"):
            geom = visual.find("geometry")
            mesh = None if geom is None else geom.find("mesh")
            if mesh is None or not mesh.get("filename"):
                continue
            ref = next(refs)
            problem = ref.problem
            if problem is None and ref.path is not None:  # size and header: constant time, always
                head = mesh_file_problem(ref.path.resolve())
                problem = None if head is None else f"'{ref.path.resolve()}': {head}"
            if problem is None and ref.path is not None and check_loading:
                problem = unloadable(ref.path.resolve())
            if problem is None and ref.path is not None:
                mesh.set("filename", str(ref.path.resolve()))
                continue
            problems.append(f"link '{ref.link}': mesh '{ref.uri}': {problem}")
            assert geom is not None
            geom.remove(mesh)
            ET.SubElement(geom, "sphere", radius=str(FALLBACK_RADIUS))
    return ET.tostring(tree.getroot(), encoding="unicode"), problems


class MeshWarning(UserWarning):
    """A visual mesh that is drawn as a simple shape instead."""


def warn_meshes(robot: str, problems: list[str]) -> None:
    """One warning naming every mesh of ``robot`` drawn as a sphere instead."""
    if problems:
        import warnings

        warnings.warn(
            f"robot '{robot}': {len(problems)} mesh(es) drawn as spheres instead: " + "; ".join(problems),
            MeshWarning,
            stacklevel=3,
        )
