r"""Stand-in collision shapes: capsules (and spheres) fitted to geometry, convex hulls.

Two ways to turn a URDF geometry into the shape whose distance the controller uses
(``shape`` of the ``[bodies]`` table):

``"capsule"`` (default)
    Every body becomes the smallest capsule along one axis that *encloses* it: a
    sphere stays a sphere, a capsule stays itself, a cylinder of radius ρ and
    length ℓ becomes the capsule of radius ρ around its axis segment of length ℓ,
    and a box, cone or mesh becomes the capsule fitted to its corner points or
    vertices (:func:`enclosing_capsule`). A capsule is a segment swept by a ball,
    so the distance between two of them is the segment-to-segment distance minus
    the radii: cheap (closed form inside coal) and smooth wherever the closest
    points of the two segments are unique.

``"convex"``
    Primitive shapes (sphere, capsule, cylinder, box, cone, ellipsoid) are kept as
    they are and a mesh is replaced by its convex hull (coal ``buildConvexHull``,
    qhull). Tighter than capsules; the distance comes from GJK/EPA and has kinks
    where the pair of closest features (vertex, edge, face) changes.

Both stand-ins contain the body they replace, so their distance is a lower bound
of the distance between the real (mesh) bodies: keeping the stand-ins more than
r apart keeps the meshes more than r apart. Meshes themselves are never used:
coal's mesh-mesh distance is that of two triangle soups, not convex, with closest
points that jump between triangles.

Placements are 4x4 homogeneous matrices ``H`` mapping shape-frame coordinates to
the frame they are given in; coal capsules and cylinders lie along their local z.
"""

from __future__ import annotations

import coal
import numpy as np

from ..errors import RobotError

SHAPES = ("capsule", "convex")

_PRIMITIVES = (coal.Sphere, coal.Capsule, coal.Cylinder, coal.Box, coal.Cone, coal.Ellipsoid)


def rotation_z_to(u: np.ndarray) -> np.ndarray:
    """A rotation matrix (3, 3) whose third column is the unit vector ``u`` (3,)."""
    u = np.asarray(u, dtype=float)
    u = u / np.linalg.norm(u)
    helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, u)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(u, x), u])


def homogeneous(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """The 4x4 matrix of a rotation (3, 3) and translation (3,)."""
    H = np.eye(4)
    H[:3, :3], H[:3, 3] = rotation, translation
    return H


def enclosing_capsule(points: np.ndarray) -> tuple[float, float, np.ndarray]:
    r"""A capsule containing every point (and so their convex hull).

    The axis is the principal axis of the points (largest singular vector of the
    centred points) through their centroid :math:`c`; the radius is the largest
    distance of a point from that axis, :math:`\rho = \max_k \rho_k`; the segment
    :math:`[c + a u, c + b u]` is the shortest that keeps every point inside:
    with :math:`t_k` the axial coordinate of point k and
    :math:`s_k = \sqrt{\rho^2 - \rho_k^2}`,

    .. math::  a = \min_k (t_k + s_k), \qquad b = \max_k (t_k - s_k),

    and a point is inside the capsule iff its axial distance to the segment is
    :math:`\le s_k`. When :math:`a > b` any centre in :math:`[b, a]` works and the
    capsule is a ball (half-length 0).

    Args:
        points: shape (K, 3) [m], K >= 1.

    Returns:
        (radius [m], half_length [m], H (4, 4) placement of the capsule frame,
        z along the axis, origin at the segment midpoint).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    c = pts.mean(axis=0)
    centred = pts - c
    if len(pts) > 1 and np.abs(centred).max() > 0.0:
        u = np.linalg.svd(centred, full_matrices=False)[2][0]
    else:
        u = np.array([0.0, 0.0, 1.0])
    t = centred @ u
    rho2 = np.maximum((centred * centred).sum(axis=1) - t * t, 0.0)
    rho = float(np.sqrt(rho2.max()))
    s = np.sqrt(np.maximum(rho * rho - rho2, 0.0))
    a, b = float((t + s).min()), float((t - s).max())
    lo, hi = (a, b) if a <= b else ((a + b) / 2, (a + b) / 2)
    radius = max(rho, 1e-9)  # a capsule needs a positive radius (points on one line)
    return radius, (hi - lo) / 2, homogeneous(rotation_z_to(u), c + 0.5 * (lo + hi) * u)


def _box_corners(half: np.ndarray) -> np.ndarray:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    return signs * half


def _points_of(geom) -> np.ndarray | None:
    """Points whose convex hull contains ``geom`` (None for spheres, capsules, cylinders, cones)."""
    if isinstance(geom, coal.Box):
        return _box_corners(np.asarray(geom.halfSide))
    if isinstance(geom, coal.Ellipsoid):
        return _box_corners(np.asarray(geom.radii))
    if isinstance(geom, coal.ConvexBase):
        return np.asarray(geom.points())
    if isinstance(geom, coal.BVHModelBase):
        return np.asarray(geom.vertices())
    return None


def capsule_for(geom, name: str) -> tuple[coal.CollisionGeometry, np.ndarray, str]:
    """The capsule (or sphere) enclosing one geometry, in the geometry's own frame.

    Returns:
        (coal shape, H (4, 4) shape frame in the geometry frame, kind name).
    """
    if isinstance(geom, coal.Sphere):
        return coal.Sphere(geom.radius), np.eye(4), "sphere"
    if isinstance(geom, coal.Capsule):
        return coal.Capsule(geom.radius, 2 * geom.halfLength), np.eye(4), "capsule"
    if isinstance(geom, (coal.Cylinder, coal.Cone)):  # a cone lies inside its bounding cylinder
        return coal.Capsule(geom.radius, 2 * geom.halfLength), np.eye(4), "capsule"
    pts = _points_of(geom)
    if pts is None or len(pts) == 0:
        raise RobotError(f"body '{name}': cannot fit a capsule to a {type(geom).__name__}")
    radius, half, H = enclosing_capsule(pts)
    if half == 0.0:
        return coal.Sphere(radius), H, "sphere"
    return coal.Capsule(radius, 2 * half), H, "capsule"


def convex_for(geom, name: str) -> tuple[coal.CollisionGeometry, np.ndarray, str]:
    """The geometry itself when it is a convex primitive, else its convex hull."""
    if isinstance(geom, _PRIMITIVES) or isinstance(geom, coal.ConvexBase):
        return geom.clone(), np.eye(4), type(geom).__name__.lower()
    if isinstance(geom, coal.BVHModelBase):
        if geom.num_vertices < 4:
            raise RobotError(f"body '{name}': a mesh of {geom.num_vertices} vertices has no convex hull")
        mesh = geom.clone()
        mesh.buildConvexHull(False, "Qt")
        return mesh.convex, np.eye(4), "convex"
    raise RobotError(f"body '{name}': unsupported geometry {type(geom).__name__} for shape = 'convex'")


def stand_in(geom, shape: str, name: str) -> tuple[coal.CollisionGeometry, np.ndarray, str]:
    """:func:`capsule_for` or :func:`convex_for` by ``shape`` (one of :data:`SHAPES`)."""
    if shape == "capsule":
        return capsule_for(geom, name)
    if shape == "convex":
        return convex_for(geom, name)
    raise RobotError(f"unknown body shape {shape!r}; valid: {', '.join(SHAPES)}")


def bounding_sphere(shape, H: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre (3,) in the frame of ``H`` and radius [m] of a sphere containing the shape."""
    if isinstance(shape, coal.Sphere):
        return H[:3, 3].copy(), float(shape.radius)
    if isinstance(shape, coal.Capsule):
        return H[:3, 3].copy(), float(shape.halfLength + shape.radius)
    if isinstance(shape, (coal.Cylinder, coal.Cone)):
        return H[:3, 3].copy(), float(np.hypot(shape.halfLength, shape.radius))
    pts = _points_of(shape)
    if pts is None:
        raise RobotError(f"no bounding sphere for a {type(shape).__name__}")
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    radius = float(np.sqrt(((pts - centre) ** 2).sum(axis=1).max()))
    return H[:3, :3] @ centre + H[:3, 3], radius
