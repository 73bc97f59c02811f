"""Meshcat objects for robots and markers, colours, and batched rigid transforms.

Robot meshes are sent as triangle soups (``float32`` vertices, ``uint32``
faces) taken from Pinocchio's loaded collision-library meshes rather than as
Collada text: a UR5 is then ~2.3 MB in a replay instead of ~9 MB, and every
agent can be drawn in its own colour. Mesh vertices already include the URDF
``scale``; primitives (sphere, box, cylinder, capsule) map to Three.js shapes.

Transforms are kept as ``(position, quaternion, scale)`` triples batched over
frames: positions of shape (F, 3), quaternions (F, 4) in Three.js order
``(x, y, z, w)``, scales (F, 3).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import coal
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from pinocchio.visualize.meshcat_visualizer import createCapsule, loadMesh
from scipy.spatial.transform import Rotation

#: One colour per agent (matplotlib's tab10), cycled.
PALETTE = (
    0x1F77B4, 0xFF7F0E, 0x2CA02C, 0xD62728, 0x9467BD,
    0x8C564B, 0xE377C2, 0x7F7F7F, 0xBCBD22, 0x17BECF,
)  # fmt: skip

#: Three.js cylinders run along their local y axis; this turns y into z.
Y_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])


def agent_color(k: int) -> int:
    """Colour of agent ``k`` as ``0xRRGGBB``."""
    return PALETTE[k % len(PALETTE)]


def lighten(color: int, amount: float) -> int:
    """Blend ``color`` towards white by ``amount`` in [0, 1]."""
    rgb = np.array([(color >> 16) & 255, (color >> 8) & 255, color & 255], dtype=float)
    r, g, b = (rgb + (255.0 - rgb) * amount).round().astype(int)
    return int((r << 16) | (g << 8) | b)


def solid(color: int, opacity: float = 1.0) -> mg.MeshLambertMaterial:
    """Matte material; ``opacity < 1`` makes it transparent."""
    return mg.MeshLambertMaterial(color=color, opacity=opacity)


class _YCylinder(mg.Cylinder):
    """A cylinder whose axis is the local z axis (URDF convention)."""

    def intrinsic_transform(self):
        return Y_TO_Z


#: Meshes with fewer triangles are never decimated (a box-like part keeps its corners).
MIN_TRIANGLES = 64


def decimated(mesh: mg.Geometry, detail: float) -> mg.Geometry:
    """``mesh`` with about ``detail`` (0 < detail <= 1) of its triangles, by quadric edge collapse.

    fast-simplification (Fast-Quadric-Mesh-Simplification) collapses the edges whose removal
    moves the surface least; a primitive, a mesh of fewer than :data:`MIN_TRIANGLES`
    triangles, or a result with none left, is returned unchanged.
    """
    if not isinstance(mesh, mg.TriangularMeshGeometry):
        return mesh
    faces = np.asarray(mesh.faces)
    if detail >= 1.0 or len(faces) < MIN_TRIANGLES:
        return mesh
    import fast_simplification

    keep = max(MIN_TRIANGLES, int(round(detail * len(faces))))
    points, tris = fast_simplification.simplify(
        np.asarray(mesh.vertices, dtype=np.float64), faces.astype(np.int32), target_count=keep
    )
    if len(tris) == 0:
        return mesh
    return mg.TriangularMeshGeometry(points.astype(np.float32), tris.astype(np.uint32))


_SOUPS: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}  # (file, stat, scale, detail) -> (vertices, faces)
_SOUP_LIMIT = 512  # meshes kept: one process draws a few robots' worth


def robot_mesh(geom: pin.GeometryObject, detail: float = 1.0) -> tuple[mg.Geometry | None, int]:
    """(meshcat geometry of a visual at ``detail``, its triangles as loaded) for :class:`FleetScene`.

    Triangle soups read from a mesh file are kept per (file, size, mtime, scale, detail), so
    two copies of one robot, or a replay rebuilt at a lower detail, read and decimate each
    file once; every call returns a new geometry object (its own uuid) over the same arrays.
    """
    key = None
    path = Path(geom.meshPath) if geom.meshPath else None
    if isinstance(geom.geometry, coal.BVHModelBase | coal.ConvexBase) and path is not None and path.is_file():
        st = path.stat()
        key = (str(path), st.st_size, st.st_mtime_ns, tuple(np.asarray(geom.meshScale).round(12)))
    if key is not None and (key, 1.0) in _SOUPS:
        full = _SOUPS[(key, 1.0)]
    else:
        mesh = geometry_object(geom)
        if key is None or not isinstance(mesh, mg.TriangularMeshGeometry):
            return (None if mesh is None else decimated(mesh, detail)), triangle_count(mesh) if mesh else 0
        full = (np.asarray(mesh.vertices), np.asarray(mesh.faces))
        _remember((key, 1.0), full)
    if (key, detail) not in _SOUPS:
        low = decimated(mg.TriangularMeshGeometry(*full), detail)
        _remember((key, detail), (np.asarray(low.vertices), np.asarray(low.faces)))
    return mg.TriangularMeshGeometry(*_SOUPS[(key, detail)]), len(full[1])


def _remember(key: tuple, soup: tuple[np.ndarray, np.ndarray]) -> None:
    if len(_SOUPS) >= _SOUP_LIMIT:
        _SOUPS.pop(next(iter(_SOUPS)))
    _SOUPS[key] = soup


def triangle_count(mesh: mg.Geometry) -> int:
    """Triangles of a triangle soup (0 for primitives)."""
    return len(mesh.faces) if isinstance(mesh, mg.TriangularMeshGeometry) else 0


def geometry_object(geom: pin.GeometryObject) -> mg.Geometry | None:
    """Meshcat geometry of one Pinocchio visual object, or ``None`` if unsupported."""
    shape = geom.geometry
    if isinstance(shape, coal.BVHModelBase | coal.ConvexBase):
        return loadMesh(shape)
    if isinstance(shape, coal.Sphere):
        return mg.Sphere(shape.radius)
    if isinstance(shape, coal.Box):
        return mg.Box(list(2.0 * np.asarray(shape.halfSide)))
    if isinstance(shape, coal.Cylinder):
        return _YCylinder(2.0 * shape.halfLength, shape.radius)
    if isinstance(shape, coal.Capsule):
        return createCapsule(2.0 * shape.halfLength, shape.radius)
    if isinstance(shape, coal.Ellipsoid):
        return mg.Ellipsoid(list(shape.radii))
    warnings.warn(
        f"visual '{geom.name}' ({type(shape).__name__}) is not drawn by fleet.viewer",
        stacklevel=3,
    )
    return None


def bounding_sphere(mesh: mg.Geometry) -> tuple[np.ndarray, float]:
    """A sphere (centre (3,) in the object's frame, radius) holding a meshcat geometry."""
    if isinstance(mesh, mg.TriangularMeshGeometry):
        v = np.asarray(mesh.vertices, dtype=float)
        c = (v.min(axis=0) + v.max(axis=0)) / 2.0
        return c, float(np.linalg.norm(v - c, axis=1).max())
    if isinstance(mesh, mg.Ellipsoid):
        return np.zeros(3), float(max(mesh.radii))
    if isinstance(mesh, mg.Sphere):
        return np.zeros(3), float(mesh.radius)
    if isinstance(mesh, mg.Box):
        return np.zeros(3), 0.5 * float(np.linalg.norm(mesh.lengths))
    if isinstance(mesh, mg.Cylinder):
        return np.zeros(3), float(np.hypot(mesh.height / 2.0, mesh.radiusBottom))
    return np.zeros(3), 0.0


def grid_scale(size: float) -> float:
    """Scale of meshcat's 20 x 20 grid (1-2-5 steps) so it spans 1.2 to 3 times ``size``."""
    decade = 10.0 ** math.floor(math.log10(max(size, 1e-9))) / 10.0
    for step in (1.0, 2.0, 5.0, 10.0, 20.0):
        if 20.0 * decade * step >= 1.2 * size:
            return decade * step
    return 50.0 * decade


def robot_material(color: int, mesh: mg.Geometry) -> mg.MeshPhongMaterial:
    """Material for robot links; triangle soups carry no normals, so shade them flat."""
    flat = isinstance(mesh, mg.TriangularMeshGeometry)
    return mg.MeshPhongMaterial(color=color, shininess=30.0, flatShading=flat)


# ----------------------------------------------------------- batched transforms
def quaternions(rotations: np.ndarray) -> np.ndarray:
    """Rotation matrices (F, 3, 3) to Three.js quaternions (F, 4), ``(x, y, z, w)``."""
    return Rotation.from_matrix(rotations).as_quat()


def segment_poses(a: np.ndarray, b: np.ndarray):
    """Poses that stretch a unit cylinder (axis y, centred) from ``a`` to ``b``.

    Args:
        a, b: segment ends, shape (F, 3).

    Returns:
        (position (F, 3), quaternion (F, 4), scale (F, 3)): midpoint, the rotation
        taking y onto ``b - a``, and scale ``(1, |b - a|, 1)``.
    """
    d = b - a
    length = np.linalg.norm(d, axis=1)
    u = d / np.maximum(length, 1e-12)[:, None]
    y = np.array([0.0, 1.0, 0.0])
    axis = np.cross(y, u)  # (F, 3): |axis| = sin(angle)
    cos = u @ y
    # half-angle quaternion (axis * sin(θ/2), cos(θ/2)) from (y × u, 1 + y·u), normalised
    quat = np.concatenate([axis, (1.0 + cos)[:, None]], axis=1)
    flip = (1.0 + cos) < 1e-9  # u = -y (or zero length): turn half a turn about x
    quat[flip] = (1.0, 0.0, 0.0, 0.0)
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    scale = np.ones_like(d)
    scale[:, 1] = np.maximum(length, 1e-9)
    return (a + b) / 2.0, quat, scale


def matrix(position, quaternion=None, scale=None) -> np.ndarray:
    """One homogeneous matrix (4, 4) from a position (3,), quaternion (4,), scale (3,)."""
    T = np.eye(4)
    if quaternion is not None:
        T[:3, :3] = Rotation.from_quat(quaternion).as_matrix()
    if scale is not None:
        T[:3, :3] = T[:3, :3] * np.asarray(scale)[None, :]
    T[:3, 3] = position
    return T
