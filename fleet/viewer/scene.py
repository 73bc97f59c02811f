"""One Meshcat scene holding a whole fleet: robots, radii, graph, target, traces.

Scene tree (paths below the visualizer's root, ``/meshcat``)::

    fleet/<name>/robot               base placement of agent <name> (static)
    fleet/<name>/robot/<visual>      one node per URDF visual, pose in the base frame
    fleet/<name>/points/<j>          avoidance point j of the agent (0: the tracked x_i)
    fleet/<name>/points/<j>/{dot,r,R}  marker, avoidance radius r, sensing radius R
    fleet/<name>/trace/<g>           g-th fading ghost: x_i a little earlier
    graph/<i>-<j>                    communication edge i~j (a thin stretched cylinder)
    target                           the master's target x*

Every marker size is a multiple of the avoidance radius ``r``, so the same
scene reads well for point masses 100 units apart and for arms of ~1 m. The
spheres have radius r and R around each point: no other agent's point may
enter the r-sphere (collision avoidance), points inside the R-sphere are
sensed. For a planar fleet (every point at one height) they are flat discs.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from meshcat.commands import SetTransform

from ..errors import FleetError
from ..robot import Robot
from . import camera
from . import geometry as geo
from .obstacles import draw_obstacles
from .server import MeshcatServer, disconnect

TARGET_COLOR = 0xD62728
SAME_POSE = 1e-4  # live view: a node whose transform moved less than this times r is not resent
EDGE_COLOR = 0x444444


@dataclass(frozen=True)
class Track:
    """Poses of one scene node over F frames (see :mod:`fleet.viewer.geometry`).

    Attributes:
        path: node path below the visualizer root, e.g. ``fleet/a/points/0``.
        position: shape (F, 3).
        quaternion: shape (F, 4) ``(x, y, z, w)``, or None (rotation left as is).
        scale: shape (F, 3), or None (scale left as is).
    """

    path: str
    position: np.ndarray
    quaternion: np.ndarray | None = None
    scale: np.ndarray | None = None


def as_points3(points, what: str = "points") -> np.ndarray:
    """Points (..., 2) or (..., 3) as (..., 3), with z = 0 for planar ones."""
    p = np.asarray(points, dtype=float)
    if p.ndim < 1 or p.shape[-1] not in (2, 3):
        raise FleetError(f"{what} must have last dimension 2 or 3, got shape {p.shape}")
    if p.shape[-1] == 2:
        p = np.concatenate([p, np.zeros(p.shape[:-1] + (1,))], axis=-1)
    return p


def is_planar(points) -> bool:
    """True when every point has the same z (to rounding)."""
    z = as_points3(points)[..., 2]
    return bool(np.ptp(z) <= 1e-9 * (1.0 + np.abs(z).max()))


class FleetScene:
    """A fleet drawn in one Meshcat scene (a live server or an offline recording).

    Args:
        robots: one :class:`~fleet.robot.robot.Robot` per agent (its ``base`` is used).
        names: agent names, unique, without ``/``; agent 0 is the master.
        R: sensing radius (unit of the points: [m] for arms).
        r: avoidance radius, 0 < r < R; every marker size is scaled from it.
        edges: communication graph as pairs of agent indices.
        target: master target x*, shape (3,) or (2,), or None for no marker.
        vis: a ``meshcat.Visualizer``; None starts a server on 127.0.0.1 that
            :meth:`close` stops.
        owners: agent of each avoidance point, shape (P,), grouped by agent; the
            first point of each agent is its tracked point. Default: one each.
        frames: per agent, a frame whose world position is the tracked point,
            computed from q (the points given to :meth:`show` are then ignored);
            for joint-space formations whose x is not a world point.
        planar: discs instead of spheres; None: discs when :meth:`show` gets 2-D points.
        trace: fading ghosts behind each tracked point (0: none).
        trace_window: time span of the ghosts [s].
        show_radii: draw the r and R markers.
        max_rate: most redraws per second of wall time in :meth:`show` [Hz].
        obstacles: the cell's static obstacles as plain dicts (:mod:`fleet.viewer.obstacles`).
        mesh_detail: share of each robot mesh's triangles drawn, in (0, 1]; replays over
            their size cap lower it (:func:`fleet.viewer.geometry.decimated`).
    """

    def __init__(
        self,
        robots: Sequence[Robot],
        names: Sequence[str],
        *,
        R: float,
        r: float,
        edges: Sequence[tuple[int, int]],
        target=None,
        vis: meshcat.Visualizer | None = None,
        owners: Sequence[int] | None = None,
        frames: Sequence[str] | None = None,
        planar: bool | None = None,
        trace: int = 8,
        trace_window: float = 2.0,
        show_radii: bool = True,
        max_rate: float = 30.0,
        obstacles: Sequence[dict] = (),
        mesh_detail: float = 1.0,
    ):
        self.robots, self.names = list(robots), [str(n) for n in names]
        self.R, self.r = float(R), float(r)
        self.edges = [(int(i), int(j)) for i, j in edges]
        self.target = None if target is None else as_points3(target, "target").reshape(3)
        n = len(self.robots)
        self.owners = np.arange(n) if owners is None else np.asarray(owners, dtype=int).reshape(-1)
        self.frames = None if frames is None else [str(f) for f in frames]
        self.planar = planar
        self.trace, self.trace_window = int(trace), float(trace_window)
        self.show_radii, self.max_rate = bool(show_radii), float(max_rate)
        self.obstacles = [dict(o) for o in obstacles]
        self.mesh_detail = float(mesh_detail)
        self.triangles = [0, 0]  # triangles of the robots' meshes: [as loaded, as drawn]
        self._validate()
        self._first = np.searchsorted(self.owners, np.arange(n))  # index of each tracked point
        self._kin = [_kinematics(rb) for rb in self.robots]
        self._drawn: list[list[int]] = []  # per agent: indices of the visuals drawn
        self._spheres: list[tuple[np.ndarray, np.ndarray]] = []  # their local bounding spheres
        self._history: deque = deque()
        self._last_draw = -math.inf
        self._framed_live = False
        self._sent: dict[str, np.ndarray] = {}  # last transform sent per node (live view)
        self.view_center = np.zeros(3)
        self._server, self._owns_vis = None, vis is None
        self.vis: Any = vis  # a meshcat.Visualizer once built
        try:
            if vis is None:
                self._server = MeshcatServer()
                self.vis = self._server.visualizer()
            self._build()
        except BaseException:
            self.close()
            raise

    def _validate(self) -> None:
        n = len(self.robots)
        if n == 0 or len(self.names) != n:
            raise FleetError(f"need one name per robot, got {len(self.names)} names for {n} robots")
        if len(set(self.names)) != n or any(not s or "/" in s for s in self.names):
            raise FleetError(f"agent names must be unique, non-empty and without '/': {self.names}")
        if not (math.isfinite(self.R) and math.isfinite(self.r) and 0 < self.r < self.R):
            raise FleetError(f"radii need 0 < r < R, got r = {self.r}, R = {self.R}")
        bad = [e for e in self.edges if not (0 <= e[0] < n and 0 <= e[1] < n) or e[0] == e[1]]
        if bad:
            raise FleetError(f"edges {bad} are not pairs of distinct agent indices in 0..{n - 1}")
        o = self.owners
        if np.any(np.diff(o) < 0) or set(o.tolist()) != set(range(n)):
            raise FleetError(f"owners must group points by agent 0..{n - 1} in order, got {o}")
        if self.frames is not None and (len(self.frames) != n or len(o) != n):
            raise FleetError("frames needs one frame per agent and one point per agent")
        for rb, f in zip(self.robots, self.frames or (), strict=False):
            rb.frame_id(f)  # RobotError listing the frames
        if not 0.0 < self.mesh_detail <= 1.0:
            raise FleetError(f"mesh_detail must be in (0, 1], got {self.mesh_detail}")
        if self.trace < 0 or not self.trace_window > 0 or not self.max_rate > 0:
            raise FleetError(
                "trace needs a count >= 0, trace_window and max_rate > 0, got "
                f"{self.trace}, {self.trace_window}, {self.max_rate}"
            )

    # ------------------------------------------------------------- properties
    @property
    def url(self) -> str | None:
        """Web address of the live viewer (None for an offline recording)."""
        return getattr(self.vis.window, "web_url", None)

    @property
    def server_pid(self) -> int | None:
        """Process id of the server this scene started (None if it started none)."""
        return None if self._server is None else self._server.pid

    def _point_paths(self) -> list[str]:
        local = np.arange(len(self.owners)) - self._first[self.owners]
        return [
            f"fleet/{self.names[k]}/points/{j}" for k, j in zip(self.owners, local, strict=True)
        ]

    # ------------------------------------------------------------ static scene
    def _build(self) -> None:
        v, r = self.vis, self.r
        for path in ("fleet", "graph", "target"):
            v[path].delete()
        for k, (robot, name) in enumerate(zip(self.robots, self.names, strict=True)):
            color = geo.agent_color(k)
            self._build_robot(k, robot, name, geo.lighten(color, 0.45))
            for g in range(1, self.trace + 1):
                fade = 1.0 - g / (self.trace + 1)
                ghost = mg.Sphere(r * (0.04 + 0.07 * fade))
                v[f"fleet/{name}/trace/{g}"].set_object(ghost, geo.solid(color, 0.15 + 0.6 * fade))
        for path, k in zip(self._point_paths(), self.owners, strict=True):
            v[path]["dot"].set_object(mg.Sphere(0.12 * r), geo.solid(geo.agent_color(k)))
        if self.planar is not None:
            self.set_planar(self.planar)
        for i, j in self.edges:
            rod = mg.Cylinder(1.0, 0.025 * r)
            v[f"graph/{i}-{j}"].set_object(rod, geo.solid(EDGE_COLOR, 0.8))
        draw_obstacles(v, self.obstacles)
        if self.target is not None:
            s = 0.3 * r
            v["target"].set_object(mg.Box([s, s, s]), geo.solid(TARGET_COLOR))
            v["target"].set_transform(geo.matrix(self.target))
        self.frame_camera(*self.view_spheres([rb.neutral()[None] for rb in self.robots], None))

    def _build_robot(self, k: int, robot: Robot, name: str, color: int) -> None:
        node = self.vis[f"fleet/{name}/robot"]
        node.set_transform(robot.base.to_se3().homogeneous)
        visuals = self._kin[k][2]
        drawn, spheres = [], []
        for i, g in enumerate(visuals.geometryObjects):
            mesh, loaded = geo.robot_mesh(g, self.mesh_detail)  # decimated when mesh_detail < 1
            if mesh is not None:
                self.triangles[0] += loaded
                self.triangles[1] += geo.triangle_count(mesh)
                node[g.name].set_object(mesh, geo.robot_material(color, mesh))
                drawn.append(i)
                spheres.append(geo.bounding_sphere(mesh))
        self._drawn.append(drawn)
        centers = np.array([c for c, _ in spheres]).reshape(-1, 3)
        self._spheres.append((centers, np.array([rho for _, rho in spheres])))

    def set_planar(self, planar: bool) -> None:
        """Draw the r and R markers as flat discs (``planar``) or as spheres."""
        self.planar = bool(planar)
        if not self.show_radii:
            return
        for path, k in zip(self._point_paths(), self.owners, strict=True):
            color = geo.agent_color(k)
            for key, radius, opacity in (("r", self.r, 0.3), ("R", self.R, 0.1)):
                node = self.vis[path][key]
                material = mg.MeshLambertMaterial(
                    color=color, opacity=opacity, transparent=True, depthWrite=False
                )
                if self.planar:  # a flat disc in the plane of the points
                    node.set_object(mg.Cylinder(0.01 * self.r, radius), material)
                    node.set_transform(geo.Y_TO_Z)
                else:
                    node.set_object(mg.Sphere(radius), material)

    def frame_camera(self, centers, radii, *, azimuth: float = -55.0, elevation=None) -> None:
        """Aim the camera so every sphere (centres (M, 3), radii (M,)) is in view.

        See :mod:`fleet.viewer.camera`. Default elevation: 50 deg for planar
        fleets, 25 deg otherwise.
        """
        el = elevation if elevation is not None else (50.0 if self.planar else 25.0)
        self.view_center = camera.frame_camera(
            self.vis, centers, radii, azimuth=azimuth, elevation=el
        )

    # ------------------------------------------------------------------ poses
    def robot_poses(self, k: int, q) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """Visual poses of agent k in its base frame over F configurations q (F, nq).

        Returns:
            (positions (F, G, 3), rotations (F, G, 3, 3), node paths (G,)).
        """
        model, data, visuals, gdata = self._kin[k]
        q = np.asarray(q, dtype=float)
        if q.ndim != 2 or q.shape[1] != model.nq:
            raise FleetError(
                f"configurations of agent '{self.names[k]}' need shape (F, {model.nq}), "
                f"got {q.shape}"
            )
        drawn = self._drawn[k]
        pos, rot = np.empty((len(q), len(drawn), 3)), np.empty((len(q), len(drawn), 3, 3))
        for f in range(len(q)):
            pin.forwardKinematics(model, data, q[f])
            pin.updateGeometryPlacements(model, data, visuals, gdata)
            for g, i in enumerate(drawn):
                pos[f, g] = gdata.oMg[i].translation
                rot[f, g] = gdata.oMg[i].rotation
        paths = [f"fleet/{self.names[k]}/robot/{visuals.geometryObjects[i].name}" for i in drawn]
        return pos, rot, paths

    def world_points(self, qs: Sequence[np.ndarray], points) -> np.ndarray:
        """The points to draw, shape (F, P, 3): ``points`` (F, P, 2 or 3), or the
        ``frames`` positions computed from ``qs`` (per agent (F, nq_i))."""
        if self.frames is None:
            p = as_points3(points)
            if p.ndim != 3 or p.shape[1] != len(self.owners):
                raise FleetError(
                    f"points need shape (F, {len(self.owners)}, 2 or 3), got {p.shape}"
                )
            return p
        per = [
            [rb.frame_position(qk, f) for qk in np.asarray(q, dtype=float)]
            for rb, f, q in zip(self.robots, self.frames, qs, strict=True)
        ]
        return np.array(per).transpose(1, 0, 2)

    def tracked(self, points3: np.ndarray) -> np.ndarray:
        """Each agent's tracked point from all points (F, P, 3), shape (F, N, 3)."""
        return points3[:, self._first]

    def tracks(self, qs: Sequence[np.ndarray], points3: np.ndarray, ghosts=None) -> list[Track]:
        """Every moving node's poses over F frames.

        Args:
            qs: per agent, configurations of shape (F, nq_i).
            points3: all points in the world frame, shape (F, P, 3) (see :meth:`world_points`).
            ghosts: earlier tracked points, shape (F, trace, N, 3) (ghost g is
                ``g * trace_window / trace`` back), or None to stack them on x_i.
        """
        if len(qs) != len(self.robots):
            raise FleetError(f"need {len(self.robots)} configuration arrays, got {len(qs)}")
        F = points3.shape[0]
        out: list[Track] = []
        for k in range(len(self.robots)):
            pos, rot, paths = self.robot_poses(k, qs[k])
            quat = geo.quaternions(rot.reshape(-1, 3, 3)).reshape(F, -1, 4)
            out += [Track(p, pos[:, g], quat[:, g]) for g, p in enumerate(paths)]
        out += [Track(p, points3[:, j]) for j, p in enumerate(self._point_paths())]
        x = self.tracked(points3)
        for k, name in enumerate(self.names):
            for g in range(1, self.trace + 1):
                past = x[:, k] if ghosts is None else ghosts[:, g - 1, k]
                out.append(Track(f"fleet/{name}/trace/{g}", past))
        for i, j in self.edges:
            out.append(Track(f"graph/{i}-{j}", *geo.segment_poses(x[:, i], x[:, j])))
        return out

    def view_spheres(self, qs: Sequence[np.ndarray], points3) -> tuple[np.ndarray, np.ndarray]:
        """Spheres the camera must see over F frames: (centres (M, 3), radii (M,)).

        Every drawn link's bounding sphere, the points (F, P, 3) or None with
        radius r (the faint R-spheres may be cut at the border), and the target.
        """
        centers, radii = [], []
        for k, rb in enumerate(self.robots):
            pos, rot, _ = self.robot_poses(k, qs[k])  # (F, G, 3), (F, G, 3, 3)
            local, rho = self._spheres[k]
            world = rb.base.apply(pos + np.einsum("fgij,gj->fgi", rot, local))
            centers.append(world.reshape(-1, 3))
            radii.append(np.broadcast_to(rho, world.shape[:2]).reshape(-1))
        if points3 is not None:
            p = as_points3(points3).reshape(-1, 3)
            centers.append(p)
            radii.append(np.full(len(p), self.r if self.show_radii else 0.25 * self.r))
        if self.target is not None:
            centers.append(self.target[None])
            radii.append(np.array([0.3 * self.r]))
        return np.concatenate(centers), np.concatenate(radii)

    # ------------------------------------------------------------------- live
    def show(self, qs: Sequence[np.ndarray], points=None, t: float | None = None, *, force=False, target=None):
        """Draw one instant: robots at ``qs``, markers at ``points``, traces behind.

        Redraws at most ``max_rate`` times per second of wall time (calls in
        between only feed the traces) unless ``force``; nodes whose transform
        changed by less than ``SAME_POSE · r`` since last sent are not resent.

        Args:
            qs: per agent configuration, shape (nq_i,).
            points: all avoidance points, shape (P, 3) or (P, 2) (z = 0);
                ignored (may be None) when the scene tracks ``frames``.
            t: time of this instant [s] for the traces (default: wall clock).
            target: the master's target x*(t) at this instant, shape (3,) or (2,), when it moves
                (``[formation.path]``): its box goes there (ignored when the scene has no target).
        """
        if target is not None and self.target is not None:
            self.target = as_points3(target, "target").reshape(3)
        q1 = [np.asarray(q, dtype=float)[None] for q in qs]
        p = self.world_points(q1, None if points is None else np.asarray(points)[None])
        now = time.monotonic() if t is None else float(t)
        self._history.append((now, self.tracked(p)[0]))
        while self._history and self._history[0][0] < now - 1.01 * self.trace_window:
            self._history.popleft()
        wall = time.monotonic()
        if not force and wall - self._last_draw < 1.0 / self.max_rate:
            return
        self._last_draw = wall
        if self.planar is None:  # 2-D points are planar for good; 3-D ones may leave the plane
            self.set_planar(points is not None and np.shape(points)[-1] == 2)
        if not self._framed_live:  # the first instant decides the view; the user may orbit
            self.frame_camera(*self.view_spheres(q1, p))
            self._framed_live = True
        batch = []
        for tr in self.tracks(q1, p, self._ghosts(now)[None]):
            T = geo.matrix(
                tr.position[0],
                None if tr.quaternion is None else tr.quaternion[0],
                None if tr.scale is None else tr.scale[0],
            )
            sent = self._sent.get(tr.path)
            if sent is not None and np.allclose(sent, T, rtol=0.0, atol=SAME_POSE * self.r):
                continue  # unchanged: each command is a round trip to the server
            self._sent[tr.path] = T
            batch.append(SetTransform(T, self.vis[tr.path].path))
        if self.target is not None:  # where the master's target is now (it moves with a [formation.path])
            T = geo.matrix(self.target)
            sent = self._sent.get("target")
            if sent is None or not np.allclose(sent, T, rtol=0.0, atol=SAME_POSE * self.r):
                self._sent["target"] = T
                batch.append(SetTransform(T, self.vis["target"].path))
        send_many = getattr(self.vis.window, "send_many", None)
        if send_many is not None:
            send_many(batch)  # pipelined: one wait for all replies (fleet.viewer.server)
        else:
            for command in batch:
                self.vis.window.send(command)

    def _ghosts(self, now: float) -> np.ndarray:
        """Tracked points ``g * trace_window / trace`` ago, shape (trace, N, 3)."""
        times = np.array([h[0] for h in self._history])
        pts = np.stack([h[1] for h in self._history])
        out = np.empty((self.trace,) + pts.shape[1:])
        for g in range(1, self.trace + 1):
            when = now - g * self.trace_window / self.trace
            out[g - 1] = pts[min(int(np.searchsorted(times, when)), len(times) - 1)]
        return out

    # ---------------------------------------------------------------- cleanup
    def close(self) -> None:
        """Disconnect, and stop the server if this scene started it (idempotent)."""
        if self._owns_vis and self.vis is not None:
            disconnect(self.vis)
        if self._server is not None:
            self._server.stop()

    def __enter__(self) -> FleetScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _kinematics(robot: Robot):
    """(model, its own data, visual model, visual data) for drawing one robot."""
    visuals = robot.visual_model()
    model = robot.model
    return model, model.createData(), visuals, pin.GeometryData(visuals)
