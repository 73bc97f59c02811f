"""Self-contained HTML replays of a fleet run (Meshcat animation, no server).

The page holds meshcat's JavaScript, the robots' meshes and one animation
clip: key frames of every moving node's position, quaternion and (for graph
edges) scale. Key times follow the run's clock divided by ``speed``, so
subsampling frames never changes the playback speed, only its smoothness
(Three.js interpolates between keys). The number of frames F is the largest
that keeps the file under ``max_bytes``: the static part (JavaScript + meshes)
is measured, the cost per frame is measured on two short clips, and the clip
is rebuilt smaller in the rare case the estimate was optimistic. When the
static part alone takes more than :data:`MESH_SHARE` of ``max_bytes`` (two
Baxters, two SO-101s under 20 MB), the robots' meshes are decimated
(:func:`fleet.viewer.geometry.decimated`) until it fits, and the result says so
(``mesh_detail``, :func:`shrink_note`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import meshcat.geometry as mg
import numpy as np
import umsgpack

from ..errors import FleetError, RobotError, RunDirectoryError
from ..io.atomic import atomic_write_text, check_output_dir
from ..io.results import RunData
from ..robot import Robot
from ..robot.placement import Placement
from . import geometry as geo
from .geometry import segment_poses, solid
from .scene import TARGET_COLOR, FleetScene, Track, is_planar
from .static import command_bytes, html_page, recording_visualizer

MIN_FRAMES = 2
MESH_SHARE = 0.6  # meshes (and meshcat) over this share of max_bytes are decimated to fit it
MIN_DETAIL = 0.02  # never keep fewer than 2 % of the triangles (the page is refused instead)
CAMERA_SAMPLES = 200  # frames used to find the box the camera frames


def write_replay(
    path: str | Path,
    robots: Sequence[Robot],
    names: Sequence[str],
    t,
    qs: Sequence[np.ndarray],
    points,
    *,
    R: float,
    r: float,
    edges: Sequence[tuple[int, int]],
    target=None,
    owners: Sequence[int] | None = None,
    frames: Sequence[str] | None = None,
    max_bytes: int = 20_000_000,
    fps: float = 30.0,
    speed: float = 1.0,
    trace: int = 8,
    trace_window: float | None = None,
    planar: bool | None = None,
    show_radii: bool = True,
    repetitions: int = 1_000_000,
    overwrite: bool = False,
    closest_bodies=None,
    moving_target=None,
    obstacles: Sequence[dict] = (),
) -> dict:
    """Write a looping, self-contained ``replay.html`` of a fleet trajectory.

    Args:
        path: output file; an existing one is an error unless ``overwrite``.
        robots, names: one robot (with its base placement) and name per agent.
        t: sample times [s], shape (T,), non-decreasing.
        qs: per agent, configurations of shape (T, nq_i).
        points: avoidance points, shape (T, P, 3) or (T, P, 2) (z = 0); with
            the default ``owners`` the tracked points x_i (P = N). May be None
            with ``frames``.
        R, r, edges, target, owners, frames: as in :class:`~fleet.viewer.FleetScene`.
        max_bytes: upper bound on the file size [bytes].
        fps: most key frames per second of playback.
        speed: playback rate (0.5 plays the run at half speed).
        trace: fading ghosts per tracked point; ``trace_window`` their span
            [s of run time] (default a tenth of the run).
        planar: discs instead of spheres; default: every point at one height.
        show_radii: draw the r and R markers.
        repetitions: loops before the animation stops.
        closest_bodies: with body avoidance, the witness points of the closest body pair per
            sample, shape (T, 2, 3) [m] (``trajectory.npz``): drawn as a red rod between them.
        moving_target: the master's target x*(t) per sample, shape (T, 3) or (T, 2) (z = 0), when it
            moves (``[formation.path]``): the target's box follows it (needs ``target``).

    Returns:
        ``{"frames": F, "bytes": B, "duration_s": run length [s],
        "playback_s": one loop [s], "path": str}``.

    Raises:
        FleetError: bad shapes or options, or meshes alone over ``max_bytes`` even once
            decimated to :data:`MIN_DETAIL` of their triangles.
        RunDirectoryError: ``path`` exists and ``overwrite`` is False.
    """
    out = Path(path)
    if out.exists() and not overwrite:
        raise RunDirectoryError(f"'{out}' exists; delete it or pass overwrite=True")
    t, qs = _check_arrays(t, qs, len(robots))
    duration = float(t[-1] - t[0])
    if not (speed > 0 and fps > 0):
        raise FleetError(f"speed and fps must be > 0, got speed = {speed}, fps = {fps}")
    window = trace_window if trace_window is not None else max(duration / 10.0, 1e-9)

    def static_scene(detail: float):
        """The scene's static part at mesh ``detail``: (scene, vis, commands, legend, bytes, highlight, pts, x)."""
        vis, rec = recording_visualizer()
        scene = FleetScene(robots, names, R=R, r=r, edges=edges, target=target, vis=vis, owners=owners,
                           frames=frames, planar=planar, trace=trace, trace_window=window,
                           show_radii=show_radii, mesh_detail=detail, obstacles=obstacles)
        pts = scene.world_points(qs, points)  # (T, P, 3)
        if pts.shape[0] != len(t) or not np.all(np.isfinite(pts)):
            raise FleetError(
                f"points must be finite, one row per sample ({len(t)}), got shape {pts.shape}; "
                "replay the finite part of the run"
            )
        if planar is None:
            scene.set_planar(is_planar(pts))
        sample = _indices(t, CAMERA_SAMPLES)
        scene.frame_camera(*scene.view_spheres([q[sample] for q in qs], pts[sample]))
        highlight = _closest_pair(vis, closest_bodies, len(t), scene.r)
        static = list(rec.commands)
        legend = [(name, geo.agent_color(k), " (master)" if k == 0 else "") for k, name in enumerate(scene.names)]
        size = len(html_page(static, legend=legend).encode("utf-8"))  # repeated meshes are written once
        return scene, vis, static, legend, size, highlight, pts, scene.tracked(pts)

    detail = 1.0
    scene, vis, static, legend, static_bytes, highlight, pts, x = static_scene(detail)
    full_bytes, triangles = static_bytes, scene.triangles[0]
    for _ in range(6):  # over the cap's share for meshes: decimate, and again if the estimate was optimistic
        if static_bytes <= MESH_SHARE * max_bytes or scene.triangles[1] == 0 or detail <= MIN_DETAIL:
            break
        detail = max(MIN_DETAIL, detail * MESH_SHARE * max_bytes / static_bytes * 0.95)
        scene, vis, static, legend, static_bytes, highlight, pts, x = static_scene(detail)
    moving = None
    if moving_target is not None and target is not None:
        mt = np.asarray(moving_target, dtype=float)
        if mt.ndim != 2 or mt.shape[0] != len(t) or mt.shape[1] not in (2, 3) or not np.all(np.isfinite(mt)):
            raise FleetError(f"moving_target must be finite, shape ({len(t)}, 3) or ({len(t)}, 2), got {mt.shape}")
        moving = np.pad(mt, ((0, 0), (0, 3 - mt.shape[1])))

    def build(n_frames: int) -> bytes:
        idx = _indices(t, n_frames)
        ghosts = _ghosts(t, x, t[idx], window, trace)
        tracks = scene.tracks([q[idx] for q in qs], pts[idx], ghosts)
        if highlight is not None:
            tracks.append(Track(CLOSEST_PATH, *segment_poses(highlight[idx, 0], highlight[idx, 1])))
        if moving is not None:
            tracks.append(Track("target", moving[idx]))
        keys = (t[idx] - t[0]) / speed * fps  # [frames of the clip]
        return _animation_command(vis, tracks, keys, fps, repetitions)

    cap = min(len(t), math.ceil(duration / speed * fps) + 1)
    n, anim = _fit(build, cap, static_bytes, max_bytes)
    html = html_page(static + [anim], title=f"fleet replay: {', '.join(scene.names)}", legend=legend)
    check_output_dir(out.parent, "replay directory")
    atomic_write_text(out, html)  # no half-written page under the name (fleet.io.atomic)
    return {
        "frames": len(_indices(t, n)),
        "bytes": out.stat().st_size,
        "mesh_detail": detail,  # share of the meshes' triangles kept (1: as loaded)
        "triangles": [triangles, scene.triangles[1]],  # robots' mesh triangles: as loaded, as drawn
        "static_bytes": [full_bytes, static_bytes],  # meshcat + meshes [bytes]: at full detail, as written
        "duration_s": duration,
        "playback_s": duration / speed,
        "path": str(out),
    }


def shrink_note(info: dict) -> str | None:
    """One sentence saying how a replay's meshes were decimated to fit its cap (None when they were not)."""
    if info.get("mesh_detail", 1.0) >= 1.0:
        return None
    (before, after), (full, kept) = info["triangles"], info["static_bytes"]
    return (f"meshes decimated to {after:,} of their {before:,} triangles ({after / max(before, 1):.0%}) to fit "
            f"the size cap: the scene alone was {full / 1e6:.1f} MB, now {kept / 1e6:.1f} MB")


CLOSEST_PATH = "bodies/closest"  # the closest body pair's witness points, joined by a red rod
CLOSEST_COLOR = TARGET_COLOR


def _closest_pair(vis, closest, T: int, r: float):
    """Static node for the closest body pair, and its witness points (T, 2, 3) with gaps filled (or None)."""
    if closest is None:
        return None
    w = np.asarray(closest, dtype=float)
    ok = np.isfinite(w).all(axis=(1, 2)) if w.shape == (T, 2, 3) else np.zeros(0, bool)
    if not ok.any():
        return None
    w = w.copy()
    w[~ok] = w[ok][0]  # samples without a pair: park the rod on the first one
    vis[CLOSEST_PATH].set_object(mg.Cylinder(1.0, 0.03 * r), solid(CLOSEST_COLOR))
    return w


def _fit(build, cap: int, static_bytes: int, max_bytes: int) -> tuple[int, bytes]:
    """Largest frame count ``<= cap`` whose page stays under ``max_bytes``."""
    budget = max_bytes - static_bytes
    small = min(cap, 8)
    s1 = command_bytes(len(build(small)))
    if cap > small:
        big = min(cap, 32)
        s2 = command_bytes(len(build(big)))
        per = (s2 - s1) / (big - small)
        n = min(cap, int((budget - (s1 - per * small)) / max(per, 1.0) * 0.99))
    else:
        n = cap
    for _ in range(8):
        if n < min(MIN_FRAMES, cap):
            break
        anim = build(n)
        size = command_bytes(len(anim))
        if size <= budget:
            return n, anim
        n = min(n - 1, int(n * budget / size * 0.97))
    need_mb = math.ceil((static_bytes + s1) / 1e6 * 1.05 + 0.5)
    raise FleetError(
        f"a replay needs at least {static_bytes + s1:,} bytes (meshcat + meshes: "
        f"{static_bytes:,}), over the cap of {max_bytes:,}; raise the cap to {need_mb} MB or more "
        f"('fleet replay RUN --max-mb {need_mb}', 'fleet run ... --replay --replay-max-mb {need_mb}', "
        f"or max_bytes={need_mb * 1_000_000} in Python), or replay fewer robots"
    )


def _indices(t: np.ndarray, n: int) -> np.ndarray:
    """Indices of the samples nearest to n times spread evenly over [t0, tf] (ends included)."""
    T = len(t)
    if T == 1 or n <= 1:
        return np.zeros(1, dtype=int)
    want = np.linspace(t[0], t[-1], min(n, T))
    hi = np.clip(np.searchsorted(t, want), 1, T - 1)
    nearer = np.where(want - t[hi - 1] <= t[hi] - want, hi - 1, hi)
    return np.unique(nearer)


def _ghosts(t, pts, when, window: float, trace: int) -> np.ndarray:
    """Points at ``when - g * window / trace`` (g = 1..trace), shape (F, trace, N, 3)."""
    out = np.empty((len(when), trace) + pts.shape[1:])
    pos = np.arange(len(t), dtype=float)
    for g in range(1, trace + 1):
        u = np.interp(np.maximum(when - g * window / trace, t[0]), t, pos)
        i0 = np.minimum(np.floor(u).astype(int), len(t) - 1)
        i1 = np.minimum(i0 + 1, len(t) - 1)
        w = (u - i0)[:, None, None]
        out[:, g - 1] = (1.0 - w) * pts[i0] + w * pts[i1]
    return out


def _animation_command(vis, tracks: list[Track], keys, fps, repetitions: int) -> bytes:
    """One packed ``set_animation`` command (meshcat's format, 32-bit floats)."""
    times = [float(k) for k in keys]
    anims = []
    for tr in tracks:
        props = [(".position", "vector3", tr.position)]
        if tr.quaternion is not None:
            props.append((".quaternion", "quaternion", tr.quaternion))
        if tr.scale is not None:
            props.append((".scale", "vector3", tr.scale))
        clip_tracks = [
            {
                "name": name,
                "type": kind,
                "keys": [
                    {"time": s, "value": v} for s, v in zip(times, values.tolist(), strict=True)
                ],
            }
            for name, kind, values in props
        ]
        anims.append(
            {
                "path": vis[tr.path].path.lower(),
                "clip": {"fps": float(fps), "name": "default", "tracks": clip_tracks},
            }
        )
    cmd = {
        "type": "set_animation",
        "animations": anims,
        "path": "",
        "options": {"play": True, "repetitions": int(repetitions)},
    }
    return umsgpack.packb(cmd, force_float_precision="single")


def _check_arrays(t, qs, n: int):
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) < 1 or not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        raise FleetError(f"t must be finite, non-decreasing times of shape (T,), got {t.shape}")
    if len(qs) != n:
        raise FleetError(f"need one configuration array per agent ({n}), got {len(qs)}")
    qs = [np.asarray(q, dtype=float) for q in qs]
    for k, q in enumerate(qs):
        if q.ndim != 2 or q.shape[0] != len(t):
            raise FleetError(f"qs[{k}] must have shape ({len(t)}, nq), got {q.shape}")
    return t, qs


# ------------------------------------------------------------------ from a run
def replay_from_run(
    run_dir: str | Path, out: str | Path | None = None, *, overwrite: bool = True, **options
) -> dict:
    """Rebuild a run's fleet from ``summary.json`` + ``trajectory.npz``, write a replay.

    Reads ``summary["agents"]`` (``name``, ``robot`` (or ``urdf``), ``base``
    with ``position`` and ``rotation``, optional ``locked_joints`` and
    ``frame``), ``avoidance_radius``, ``sensing_radius``, ``edges`` and
    ``target`` (the last two also from the arrays). The points drawn are the
    recorded avoidance ``points`` with ``point_owner`` (else ``x``) when they
    are world points (m = 2 or 3); for joint-space formations of other sizes
    the agents' tracked frames are drawn instead, without radii or target.

    Args:
        run_dir: a directory written by ``fleet run SCENARIO --out DIR``.
        out: the HTML file (default ``run_dir/replay.html``).
        overwrite: replace an existing file (the replay is derived from the run;
            ``fleet replay`` refuses to overwrite without ``--force`` itself).
        options: passed to :func:`write_replay` (``max_bytes``, ``fps``, ``speed``...).

    Raises:
        RunDirectoryError: no run in ``run_dir``, or a run missing what a replay needs.
    """
    run = RunData.load(run_dir)  # RunDirectoryError: missing directory or files
    where = Path(run_dir) / "summary.json"
    s = run.summary
    agents = _key(s, "agents", where)
    robots = [_robot(a, k, where) for k, a in enumerate(agents)]
    qs = run.agent_arrays.get("q")
    if not qs or len(qs) != len(robots):
        raise RunDirectoryError(f"'{Path(run_dir) / 'trajectory.npz'}' has no q for every agent")
    pts, owners = run.arrays.get("points"), run.arrays.get("point_owner")
    if pts is None or owners is None:
        pts, owners = run.arrays.get("x"), None
    world = pts is not None and pts.shape[-1] in (2, 3)
    if world and pts is not None:
        target = s.get("target")
        if target is None and run.arrays.get("target") is not None:
            target = np.asarray(run.arrays["target"]).reshape(-1, pts.shape[-1])[-1]  # x*(t): where it ends
        frames = None
    else:
        frames = [a.get("frame") or rb.default_frame for a, rb in zip(agents, robots, strict=True)]
        pts, owners, target = None, None, None
    edges = s.get("edges", run.arrays.get("edges"))
    if edges is None:
        raise RunDirectoryError(f"'{where}' has no 'edges' (nor trajectory.npz)")
    n = _finite_prefix(run.t, qs, pts)  # a diverged run: replay what it had before
    if n == 0:
        raise RunDirectoryError(f"'{run_dir}' holds no finite sample to replay")
    options.setdefault("show_radii", world)
    options.setdefault("obstacles", s.get("obstacles") or [])  # the cell's obstacles (docs/cell.md)
    closest = run.arrays.get("closest_bodies")  # body avoidance: highlight the closest pair
    if closest is not None and len(closest) >= n:
        options.setdefault("closest_bodies", closest[:n])
    tgt = run.arrays.get("target")  # a moving target (x*(t), (T, m)): its box follows it
    if (world and target is not None and tgt is not None and np.ndim(tgt) == 2 and len(tgt) >= n
            and np.shape(tgt)[1] in (2, 3) and np.ptp(np.asarray(tgt[:n]), axis=0).max() > 0):
        options.setdefault("moving_target", np.asarray(tgt[:n]))
    return write_replay(
        Path(out) if out is not None else Path(run_dir) / "replay.html",
        robots,
        [a.get("name", f"agent{k}") for k, a in enumerate(agents)],
        run.t[:n],
        [q[:n] for q in qs],
        None if pts is None else pts[:n],
        R=_key(s, "sensing_radius", where),
        r=_key(s, "avoidance_radius", where),
        edges=[(int(i), int(j)) for i, j in np.asarray(edges, dtype=int).reshape(-1, 2)],
        target=target,
        owners=None if owners is None else [int(o) for o in np.asarray(owners, dtype=int).reshape(-1)],
        frames=frames,
        overwrite=overwrite,
        **options,
    )


def _finite_prefix(t, qs, pts) -> int:
    """Number of leading samples whose time, configurations and points are all finite."""
    ok = np.isfinite(t) & np.all([np.isfinite(q).all(axis=1) for q in qs], axis=0)
    if pts is not None:
        ok &= np.isfinite(pts).reshape(len(t), -1).all(axis=1)
    return len(t) if ok.all() else int(np.argmin(ok))


def _key(summary: dict, key: str, where: Path):
    if key not in summary or summary[key] is None:
        raise RunDirectoryError(f"'{where}' has no '{key}'; was it written by 'fleet run'?")
    return summary[key]


def _robot(agent: dict, k: int, where: Path) -> Robot:
    """The agent's robot: by name, else from the recorded URDF path."""
    source = agent.get("robot") or agent.get("urdf")
    if not isinstance(source, str):
        raise RunDirectoryError(f"'{where}': agents[{k}] names no 'robot'")
    base = agent.get("base") or {}
    placement = Placement(
        np.asarray(base.get("position", (0.0, 0.0, 0.0)), dtype=float),
        np.asarray(base.get("rotation", np.eye(3)), dtype=float),
    )
    locked = agent.get("locked_joints") or ()
    try:
        return Robot.load(source, base=placement, locked_joints=locked)
    except RobotError:
        if not agent.get("urdf") or not Path(agent["urdf"]).is_file():
            raise
        return Robot.load(agent["urdf"], base=placement, locked_joints=locked)
