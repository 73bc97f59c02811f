r"""Framing meshcat's default camera on a set of spheres.

Meshcat 0.3's orbit controls always look at the viewer's origin, whatever the
transform of the camera node (``/Cameras/default``). To look at the middle c of
a fleet, the scene's root node is translated by -c instead: node poses stay in
world coordinates, the grid is moved to stay at world z = 0 and the axes to
stay at the world origin. The camera sits at distance d along the unit vector
b (from azimuth and elevation), with d the smallest distance for which every
sphere (centre p, radius ρ) is inside the four side planes of the view frustum:

.. math::

    d \ge (p - c)\cdot b + \max\Big(
        \frac{|(p - c)\cdot e_r|}{\tan h} + \frac{\rho}{\sin h},\;
        \frac{|(p - c)\cdot e_u|}{\tan v} + \frac{\rho}{\sin v}\Big)

with v = 37.5 deg (half of meshcat's vertical field of view), h the matching
horizontal half angle for the page's aspect ratio, e_r and e_u the camera's
right and up axes; then 8 % more.
"""

from __future__ import annotations

import math

import meshcat
import numpy as np

from . import geometry as geo

FOV = 75.0  # [deg] vertical field of view of meshcat's default camera
MARGIN = 1.08


def view_distance(centers, radii, back: np.ndarray, center: np.ndarray, aspect: float) -> float:
    """Smallest camera distance along ``back`` that keeps every sphere in view."""
    right = np.cross(-back, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, -back)
    rel = np.asarray(centers, float).reshape(-1, 3) - center
    rho = np.asarray(radii, float).reshape(-1)
    half_v = math.radians(FOV / 2.0)
    half_h = math.atan(math.tan(half_v) * aspect)
    need_h = np.abs(rel @ right) / math.tan(half_h) + rho / math.sin(half_h)
    need_v = np.abs(rel @ up) / math.tan(half_v) + rho / math.sin(half_v)
    return MARGIN * max(float((rel @ back + np.maximum(need_h, need_v)).max()), 1e-3)


def direction(azimuth: float, elevation: float) -> np.ndarray:
    """Unit vector from the target to the camera, angles in [deg] (azimuth from +x)."""
    az, el = math.radians(azimuth), math.radians(elevation)
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def frame_camera(
    vis: meshcat.Visualizer,
    centers,
    radii,
    *,
    azimuth: float = -55.0,
    elevation: float = 20.0,
    aspect: float = 4 / 3,
) -> np.ndarray:
    """Aim the default camera at spheres (centres (M, 3), radii (M,)); return the middle (3,)."""
    c = np.asarray(centers, float).reshape(-1, 3)
    rho = np.asarray(radii, float).reshape(-1)
    lo, hi = (c - rho[:, None]).min(axis=0), (c + rho[:, None]).max(axis=0)
    center = (lo + hi) / 2.0
    back = direction(azimuth, elevation)
    dist = view_distance(c, rho, back, center, aspect)
    offset = dist * back
    shift = geo.matrix(-center)
    vis.set_transform(shift)
    vis["/Axes"].set_transform(shift)
    vis["/Cameras/default"].set_transform(np.eye(4))
    lens = vis["/Cameras/default/rotated/<object>"]  # a y-up frame: (x, y, z) -> (x, z, -y)
    lens.set_property("position", [float(offset[0]), float(offset[2]), float(-offset[1])])
    lens.set_property("near", dist / 200.0)
    lens.set_property("far", dist * 20.0)
    grid = geo.grid_scale(float(np.max((hi - lo)[:2])))
    vis["/Grid"].set_transform(geo.matrix([0.0, 0.0, -center[2]], scale=[grid] * 3))
    return center
