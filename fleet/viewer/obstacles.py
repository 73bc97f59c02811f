"""The cell's static obstacles in a Meshcat scene (the replay and the live view draw them under ``cell/``).

Obstacles arrive as plain dicts (:meth:`fleet.bodies.obstacles.Obstacle.spec`, also stored in
``summary.json`` under ``obstacles``): ``name``, ``kind``, ``H`` (4 x 4 world placement),
``dim`` (box half extents; radius and half-length; radius) and, for meshes, ``vertices``
(K, 3) of the convex hull in the obstacle frame. A halfspace is drawn as a thin 3 m square
plate below its plane.
"""

from __future__ import annotations

from collections.abc import Sequence

import meshcat.geometry as mg
import numpy as np

from . import geometry as geo

#: Colour and opacity of obstacles.
OBSTACLE_COLOR, OBSTACLE_OPACITY = 0x8C7B6B, 0.55
PLATE = (3.0, 3.0, 0.004)  # [m] the drawn part of a halfspace


def obstacle_geometry(spec: dict) -> tuple[mg.Geometry, np.ndarray]:
    """(Meshcat geometry, its 4 x 4 placement in the obstacle frame) of one obstacle spec."""
    kind, dim = spec["kind"], np.asarray(spec.get("dim", (0.0, 0.0, 0.0)), dtype=float)
    eye = np.eye(4)
    if kind == "box":
        return mg.Box(list(2.0 * dim)), eye
    if kind == "sphere":
        return mg.Sphere(float(dim[0])), eye
    if kind == "cylinder":
        return mg.Cylinder(2.0 * float(dim[1]), float(dim[0])), geo.Y_TO_Z
    if kind == "capsule":
        from pinocchio.visualize.meshcat_visualizer import createCapsule

        return createCapsule(2.0 * float(dim[1]), float(dim[0])), eye
    if kind == "halfspace":
        H = np.eye(4)
        H[2, 3] = -0.5 * PLATE[2]
        return mg.Box(list(PLATE)), H
    if kind == "mesh":
        from scipy.spatial import ConvexHull

        v = np.asarray(spec["vertices"], dtype=float).reshape(-1, 3)
        return mg.TriangularMeshGeometry(v, ConvexHull(v).simplices), eye
    raise ValueError(f"unknown obstacle kind {kind!r}")


def draw_obstacles(vis, obstacles: Sequence[dict]) -> None:
    """Draw every obstacle under ``cell/<name>`` (after deleting ``cell``)."""
    vis["cell"].delete()
    for spec in obstacles:
        mesh, local = obstacle_geometry(spec)
        node = vis["cell"][str(spec["name"]).replace("/", "_")]
        node.set_object(mesh, geo.solid(OBSTACLE_COLOR, OBSTACLE_OPACITY))
        node.set_transform(np.asarray(spec["H"], dtype=float) @ local)
