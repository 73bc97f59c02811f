r"""The collision bodies of one robot and their world placements.

Bodies come from the robot's URDF, in this order of preference (``origin``):

1. ``"collision"``: its ``<collision>`` elements (Pinocchio ``buildGeomFromUrdf``
   with ``GeometryType.COLLISION``), each replaced by its stand-in
   (:mod:`fleet.bodies.shapes`);
2. ``"visual"``: when the URDF has no collision element at all, the stand-ins of
   its ``<visual>`` elements;
3. ``"links"``: when it has neither, one capsule of radius ``link_radius`` per
   link *segment*: from each joint origin to the origin of each child joint and
   of each link frame attached to it (zero-length segments are skipped).

A robot for which all three are empty (a point mass: no geometry and every
joint at one origin) has nothing to stand in for its body: :func:`robot_bodies`
raises. Locked joints are handled as in :meth:`fleet.Robot.visual_model`
(``buildReducedModel`` moves the bodies onto the remaining joints).

The inter-robot pairs (:mod:`fleet.bodies.pairs`) join bodies of different robots only;
two bodies of one robot are the self-collision pairs of :mod:`fleet.bodies.self_collision`.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from ..errors import RobotError
from ..robot import Robot
from ..robot.locking import reduced_model
from .shapes import bounding_sphere, homogeneous, rotation_z_to, stand_in

ORIGINS = ("collision", "visual", "links", "excluded")

#: Default radius [m] of the capsules put on link segments of a URDF without geometry.
LINK_RADIUS = 0.05


@dataclass(frozen=True, eq=False)
class Body:
    """One collision body of a robot.

    Attributes:
        name: the URDF geometry name (e.g. ``forearm_link_0``) or
            ``segment:<joint>-><child>`` for a link segment.
        joint: index of the joint the body moves with in the robot's model
            (0: the body is fixed to the base).
        local: placement (4, 4) of the shape frame in that joint's frame; for
            bodies on joint 0, in the *world* frame (base placement included).
        shape: the coal shape distances are computed on.
        kind: ``"capsule"``, ``"sphere"``, ``"convex"``, ``"box"``, ...
        centre: centre (3,) of a bounding sphere in the joint frame (world for joint 0).
        radius: radius of that bounding sphere [m].
    """

    name: str
    joint: int
    local: np.ndarray
    shape: coal.CollisionGeometry
    kind: str
    centre: np.ndarray
    radius: float


@dataclass(frozen=True, eq=False)
class BodySet:
    """Every body of one robot, where they came from, and a one-line description."""

    robot: str
    bodies: tuple[Body, ...]
    origin: str
    description: str

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bodies)


def _models(urdf: str, package_dirs: tuple[str, ...], locked: tuple[str, ...], name: str):
    """(model, collision, visual) of a URDF, reduced like the robot's model (locked joints).

    Collision meshes are checked before Pinocchio loads them and a bad one is an error naming
    it (:func:`_collision_problem`); the visual geometry is built only when there is no
    collision geometry, with every unusable visual mesh replaced by a sphere and a warning
    (:func:`fleet.robot.meshes.drawable_urdf`), as the viewer does.
    """
    from ..robot.mesh_files import quiet_stdout
    from ..robot.meshes import package_dirs as search_package_dirs

    full = pin.buildModelFromUrdf(urdf)
    # package://PKG meshes of a URDF given by path: also PKG beside and above the file, in
    # example-robot-data's share folder and ROS_PACKAGE_PATH (as the viewer does)
    dirs = list(dict.fromkeys([*package_dirs, *search_package_dirs(Path(urdf))]))
    _refuse_bad_collision_meshes(urdf, name)
    with warnings.catch_warnings(), quiet_stdout():  # pin warns about its own package-dir overload
        warnings.simplefilter("ignore", UserWarning)
        try:
            collision = pin.buildGeomFromUrdf(full, urdf, pin.GeometryType.COLLISION, dirs)
        except (RuntimeError, ValueError) as exc:
            raise RobotError(_collision_failure(urdf, name, exc)) from None
        problems: list[str] = []
        if len(collision.geometryObjects):
            visual = pin.GeometryModel()
        else:
            visual, problems = _visual_geometry(full, urdf, dirs)
    if problems:
        from ..robot.meshes import FALLBACK_RADIUS, MeshWarning

        warnings.warn(f"robot '{name}': [bodies]: {len(problems)} visual mesh(es) stand in as spheres of radius "
                      f"{FALLBACK_RADIUS:g} m: " + "; ".join(problems), MeshWarning, stacklevel=3)
    geoms = [collision, visual]
    if not locked:
        return full, *geoms
    model, geoms = reduced_model(full, locked, Path(urdf).stem, geoms)  # by joint name (fleet.robot.locking)
    return model, *geoms


def _refuse_bad_collision_meshes(urdf: str, name: str) -> None:
    """Every ``<collision>`` mesh found, non-empty, a mesh by its header, and not too large; else a
    RobotError naming the mesh, the URDF and the reason (no loader is run: constant time per file)."""
    import xml.etree.ElementTree as ET

    from ..robot.mesh_files import mesh_file_problem
    from ..robot.meshes import mesh_refs

    try:
        refs = mesh_refs(urdf, element="collision")
    except (OSError, ET.ParseError):
        return  # the URDF itself was read by the robot loader
    for m in refs:
        why: str | None = (m.problem or "it was not found") if m.path is None else mesh_file_problem(m.path)
        if why is not None:
            raise RobotError(f"robot '{name}': collision mesh '{m.uri}' of link '{m.link}' in URDF '{urdf}' "
                             f"cannot be used: {why}")


def _refuse_non_finite(o, urdf: str, name: str) -> None:
    """A mesh whose vertices are not finite numbers (NaN in an STL) is refused, naming it."""
    if isinstance(o.geometry, coal.BVHModelBase):
        with np.errstate(all="ignore"):
            finite = bool(np.all(np.isfinite(np.asarray(o.geometry.vertices()))))
        if not finite:
            raise RobotError(f"robot '{name}': mesh '{o.meshPath}' of '{o.name}' in URDF '{urdf}' cannot be used: "
                             "its vertices are not all finite numbers")


def _collision_failure(urdf: str, name: str, exc: Exception) -> str:
    """The message for a collision geometry Pinocchio could not build: the first mesh the loader
    refuses, or Pinocchio's own first line when every mesh loads alone."""
    from ..robot.meshes import mesh_refs, unloadable

    for m in mesh_refs(urdf, element="collision"):
        why = unloadable(m.path.resolve()) if m.path is not None else m.problem
        if why is not None:
            return f"robot '{name}': collision mesh '{m.uri}' of link '{m.link}' in URDF '{urdf}' cannot be used: {why}"
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return f"robot '{name}': the collision geometry of URDF '{urdf}' could not be loaded: {first}"


def _visual_geometry(full: pin.Model, urdf: str, dirs: list[str]) -> tuple[pin.GeometryModel, list[str]]:
    """The visual geometry with unusable meshes replaced by spheres, and one line per such mesh."""
    from ..robot.meshes import drawable_urdf

    text, problems = drawable_urdf(urdf, check_loading=True)
    return pin.buildGeomFromUrdfString(full, text, pin.GeometryType.VISUAL, dirs), problems


def _link_segments(model: pin.Model) -> list[tuple[str, int, np.ndarray, np.ndarray]]:
    """(name, joint, start (3,), end (3,)) of every non-degenerate link segment, in joint frames."""
    out = []
    for j in range(model.njoints):
        ends = [(model.names[c], np.array(model.jointPlacements[c].translation))
                for c in range(1, model.njoints) if model.parents[c] == j]
        ends += [(f.name, np.array(f.placement.translation)) for f in model.frames
                 if f.parentJoint == j and f.type == pin.FrameType.BODY]
        seen: list[np.ndarray] = []
        for child, p in ends:
            if np.linalg.norm(p) > 1e-6 and not any(np.allclose(p, s) for s in seen):
                seen.append(p)
                out.append((f"segment:{model.names[j]}->{child}", j, np.zeros(3), p))
    return out


def _make_body(name: str, joint: int, H: np.ndarray, shape, kind: str, base: np.ndarray) -> Body:
    if joint == 0:
        H = base @ H
    centre, radius = bounding_sphere(shape, H)
    for a in (H, centre):
        a.setflags(write=False)
    return Body(name, joint, H, shape, kind, centre, radius)


def _describe(name: str, origin: str, bodies: list[Body], link_radius: float) -> str:
    kinds = sorted({b.kind for b in bodies})
    n = len(bodies)
    if origin == "collision":
        return f"{name}: {n} collision bodies from its URDF, as {'/'.join(kinds)}"
    if origin == "visual":
        return f"{name}: no collision bodies; {n} {'/'.join(kinds)} fitted to its visual geometry stand in"
    return (f"{name}: no collision or visual geometry; {n} capsules of radius {link_radius:g} m "
            "on its link segments stand in")


def robot_bodies(robot: Robot, shape: str = "capsule", link_radius: float = LINK_RADIUS) -> BodySet:
    """The bodies of ``robot`` (base placement included for bodies fixed to the base).

    Args:
        robot: the robot, with its base placement and locked joints.
        shape: ``"capsule"`` or ``"convex"`` (see :mod:`fleet.bodies.shapes`).
        link_radius: radius [m] of link-segment capsules (used only without geometry).

    Raises:
        RobotError: the robot has no collision, visual or link geometry at all, or a
            geometry that cannot be fitted.
    """
    if not (np.isfinite(link_radius) and link_radius > 0):
        raise RobotError(f"link_radius must be a positive number [m], got {link_radius!r}")
    src = robot.source
    origin, items = _prototypes(str(src.urdf), tuple(src.package_dirs), tuple(robot.locked_joints),
                                robot.name, shape, float(link_radius))
    base = homogeneous(np.array(robot.base.rotation), np.array(robot.base.position))
    bodies = [_make_body(n, j, H.copy(), s, k, base) for n, j, H, s, k in items]
    return BodySet(robot.name, tuple(bodies), origin, _describe(robot.name, origin, bodies, link_radius))


def excluded(robot: Robot) -> BodySet:
    """The empty body set of a robot left out of body avoidance."""
    return BodySet(robot.name, (), "excluded", f"{robot.name}: left out of body avoidance (bodies.agents)")


@functools.lru_cache(maxsize=64)
def _prototypes(urdf: str, package_dirs: tuple[str, ...], locked: tuple[str, ...], name: str, shape: str,
                link_radius: float) -> tuple[str, tuple]:
    """(origin, body prototypes (name, joint, H in the joint/base frame, shape, kind)), cached per URDF.

    Shapes are shared between robots of one URDF (coal shapes are never modified here).
    """
    try:
        model, collision, visual = _models(urdf, package_dirs, locked, name)
    except (RuntimeError, ValueError) as exc:  # a visual geometry pinocchio still refuses
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RobotError(f"robot '{name}': the geometry of URDF '{urdf}' could not be loaded: {first}") from exc
    for origin, geom in (("collision", collision), ("visual", visual)):
        if len(geom.geometryObjects):
            items = []
            for o in geom.geometryObjects:
                _refuse_non_finite(o, urdf, name)
                s, H, k = stand_in(o.geometry, shape, o.name)
                items.append((o.name, int(o.parentJoint), o.placement.homogeneous @ H, s, k))
            return origin, tuple(items)
    items = []
    for n, j, a, b in _link_segments(model):
        length = float(np.linalg.norm(b - a))
        items.append((n, j, homogeneous(rotation_z_to(b - a), 0.5 * (a + b)), coal.Capsule(link_radius, length),
                      "capsule"))
    if not items:
        raise RobotError(
            f"robot '{name}' ({urdf}) has no collision or visual geometry and no link of non-zero length: "
            "there is no body to keep apart"
        )
    return "links", tuple(items)
