"""fleet.viewer: replays (content, size budget, subsampling), runs, live scene, geometry.

Replays are checked by decoding the Meshcat commands embedded in the HTML and
comparing them with independent computations (Pinocchio placements, the input
points); the live scene runs against a real local server that must be gone
afterwards.
"""

from __future__ import annotations

import base64
import os
import re
import time
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from fleet.errors import FleetError, RunDirectoryError
from fleet.io.results import RunData
from fleet.robot.placement import Placement
from fleet.robot.robot import Robot
from fleet.viewer import FleetScene, camera, replay_from_run, scene_for_system, serve, write_replay
from fleet.viewer.geometry import quaternions, segment_poses
from fleet.viewer.server import connect
from fleet.viewer.static import recording_visualizer

R_SENSE, R_AVOID = 15.0, 10.0  # the paper's R and r [units]
NAMES = ["p0", "p1", "p2"]
EDGES = [(0, 1), (1, 2)]


# ------------------------------------------------------------------ helpers
def commands(html: str) -> list[dict]:
    """Every Meshcat command of a replay page, decoded, in page order: what its fleetCommand, fleetKeep and
    fleetCopy lines hand to the viewer (a copy is its kept command with the patch applied, as the page does)."""
    import copy
    import json

    out, kept = [], {}
    for m in re.finditer(r'(?P<kind>fleetCommand|fleetKeep)\("(?P<b64>[A-Za-z0-9+/=]+)"(?:, (?P<key>\d+))?\);\n'
                         r'|fleetCopy\((?P<src>\d+), (?P<patch>.*)\);\n', html):
        if m["b64"] is not None:
            cmd = umsgpack.unpackb(base64.b64decode(m["b64"]))
            if m["kind"] == "fleetKeep":
                kept[m["key"]] = copy.deepcopy(cmd)
        else:
            cmd = copy.deepcopy(kept[m["src"]])
            for keys, value in json.loads(m["patch"]):
                node = cmd
                for k in keys[:-1]:
                    node = node[k]
                node[keys[-1]] = value
        out.append(cmd)
    return out


def server_commands(html: str) -> list[dict]:
    """Every command of meshcat's own static_html (a live server's scene)."""
    found = re.findall(r"base64,([A-Za-z0-9+/=]+)\"", html)
    return [umsgpack.unpackb(base64.b64decode(c)) for c in found]


def animation(cmds: list[dict]) -> dict[tuple[str, str], list[dict]]:
    """{(node path, track name): keys} of the (single) set_animation command."""
    anims = [c for c in cmds if c["type"] == "set_animation"]
    assert len(anims) == 1
    return {
        (a["path"], tr["name"]): tr["keys"]
        for a in anims[0]["animations"]
        for tr in a["clip"]["tracks"]
    }


def objects(cmds: list[dict]) -> dict[str, dict]:
    return {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}


def point_mass_run(T: int = 301, duration: float = 10.0):
    """Three planar point masses converging on a triangle: (t, qs, points (T, 3, 2))."""
    t = np.linspace(0.0, duration, T)
    start = np.array([[0.0, 0.0], [100.0, 0.0], [50.0, 90.0]])
    goal = np.array([[40.0, 40.0], [60.0, 40.0], [50.0, 57.0]])
    s = (1.0 - np.exp(-t / 2.0))[:, None, None]
    x = start + (goal - start) * s
    return t, [x[:, k].copy() for k in range(3)], x


def point_masses(n: int = 3) -> list[Robot]:
    return [Robot.load("planar_point_mass") for _ in range(n)]


def ur5_fleet() -> list[Robot]:
    bases = [
        Placement.from_rpy((0.8 * np.cos(a), 0.8 * np.sin(a), 0.0), (0, 0, a + np.pi))
        for a in 2 * np.pi * np.arange(3) / 3
    ]
    return [Robot.load("ur5", base=b) for b in bases]


def ur5_motion(robots, T: int = 121):
    t = np.linspace(0.0, 4.0, T)
    qs = []
    for k, _ in enumerate(robots):
        q = np.zeros((T, 6))
        q[:, 0] = np.sin(2 * np.pi * t / 4 + k)
        q[:, 1] = -1.6 + 0.5 * np.sin(2 * np.pi * t / 4)
        q[:, 2] = 1.5
        qs.append(q)
    tools = np.array(
        [[rb.frame_position(qk, "tool0") for qk in q] for rb, q in zip(robots, qs, strict=True)]
    )
    return t, qs, tools.transpose(1, 0, 2)


# ------------------------------------------------------------------ replays
def test_point_mass_replay_holds_scene_and_animation(tmp_path):
    t, qs, x = point_mass_run()
    out = tmp_path / "replay.html"
    info = write_replay(
        out,
        point_masses(),
        NAMES,
        t,
        qs,
        x,
        R=R_SENSE,
        r=R_AVOID,
        edges=EDGES,
        target=(50.0, 45.0),
        fps=30,
    )
    html = out.read_text()
    assert info["bytes"] == out.stat().st_size < 20_000_000
    assert info["frames"] == 301 and info["duration_s"] == pytest.approx(10.0)
    assert re.search(r"<script[^>]*\bsrc=|<link\b", html) is None  # nothing fetched
    cmds = commands(html)
    assert cmds[-1]["type"] == "set_animation"  # bound after every object exists
    assert cmds[-1]["options"]["play"] and cmds[-1]["options"]["repetitions"] > 1000
    objs = objects(cmds)
    for name in NAMES:
        assert f"/meshcat/fleet/{name}/robot/body_0" in objs
        for radius in ("r", "R"):  # planar fleet: discs
            geom = objs[f"/meshcat/fleet/{name}/points/0/{radius}"]["geometries"][0]
            assert geom["type"] == "CylinderGeometry"
    assert "/meshcat/target" in objs and "/meshcat/graph/1-2" in objs
    anim = animation(cmds)
    keys = anim[("/meshcat/fleet/p1/points/0", ".position")]
    assert len(keys) == info["frames"]
    assert keys[0]["time"] == 0.0 and keys[-1]["time"] == pytest.approx(10.0 * 30)
    for k in (0, -1):  # float32 in the page
        np.testing.assert_allclose(keys[k]["value"], [*x[k, 1], 0.0], atol=1e-4)
    body = anim[("/meshcat/fleet/p2/robot/body_0", ".position")]
    np.testing.assert_allclose(body[-1]["value"], [*x[-1, 2], 0.0], atol=1e-4)  # joints = x, y
    ghost = anim[("/meshcat/fleet/p0/trace/1", ".position")]
    np.testing.assert_allclose(ghost[0]["value"], [*x[0, 0], 0.0], atol=1e-4)  # clamped at t0
    edge = anim[("/meshcat/graph/0-1", ".scale")]
    d01 = np.linalg.norm(x[-1, 0] - x[-1, 1])
    np.testing.assert_allclose(edge[-1]["value"], [1.0, d01, 1.0], rtol=1e-5)


def test_ur5_replay_matches_pinocchio_placements(tmp_path):
    robots = ur5_fleet()
    t, qs, tools = ur5_motion(robots)
    info = write_replay(
        tmp_path / "ur5.html",
        robots,
        ["a", "b", "c"],
        t,
        qs,
        tools,
        R=0.3,
        r=0.15,
        edges=EDGES,
        target=(0.0, 0.0, 0.5),
    )
    assert info["bytes"] < 20_000_000 and info["frames"] == len(t)
    cmds = commands((tmp_path / "ur5.html").read_text())
    objs = objects(cmds)
    links = [p for p in objs if p.startswith("/meshcat/fleet/b/robot/")]
    assert len(links) == 7  # every UR5 visual, as a triangle mesh
    assert objs["/meshcat/fleet/b/points/0/R"]["geometries"][0]["type"] == "SphereGeometry"
    anim = animation(cmds)
    rb, k = robots[1], 60
    visuals = rb.visual_model()
    data, gdata = rb.model.createData(), pin.GeometryData(visuals)
    pin.forwardKinematics(rb.model, data, qs[1][k])
    pin.updateGeometryPlacements(rb.model, data, visuals, gdata)
    gid = visuals.getGeometryId("forearm_link_0")
    path = "/meshcat/fleet/b/robot/forearm_link_0"
    np.testing.assert_allclose(
        anim[(path, ".position")][k]["value"], gdata.oMg[gid].translation, atol=1e-5
    )
    quat = np.array(anim[(path, ".quaternion")][k]["value"])
    expected = quaternions(gdata.oMg[gid].rotation[None])[0]
    assert min(np.abs(quat - expected).max(), np.abs(quat + expected).max()) < 1e-5
    tool = anim[("/meshcat/fleet/b/points/0", ".position")][k]["value"]
    np.testing.assert_allclose(tool, rb.frame_position(qs[1][k], "tool0"), atol=1e-5)


def test_long_run_is_subsampled_under_max_bytes(tmp_path):
    t, qs, x = point_mass_run(T=60_001, duration=600.0)
    out = tmp_path / "long.html"
    info = write_replay(
        out, point_masses(), NAMES, t, qs, x, R=R_SENSE, r=R_AVOID, edges=EDGES, max_bytes=2_000_000
    )
    assert info["bytes"] == out.stat().st_size <= 2_000_000
    assert 100 < info["frames"] < 600 * 30  # fewer frames than 30 per second of run
    anim = animation(commands(out.read_text()))
    keys = anim[("/meshcat/fleet/p0/points/0", ".position")]
    assert len(keys) == info["frames"]
    assert keys[-1]["time"] == pytest.approx(600.0 * 30)  # same playback speed: real time
    np.testing.assert_allclose(keys[-1]["value"], [*x[-1, 0], 0.0], atol=1e-3)


def test_replay_too_small_for_meshes_says_how_to_fix(tmp_path):
    robots = ur5_fleet()
    t, qs, tools = ur5_motion(robots, T=5)
    with pytest.raises(FleetError, match=r"raise the cap to \d+ MB or more .*--max-mb"):
        write_replay(
            tmp_path / "x.html",
            robots,
            ["a", "b", "c"],
            t,
            qs,
            tools,
            R=0.3,
            r=0.15,
            edges=EDGES,
            max_bytes=1_000_000,
        )
    assert not (tmp_path / "x.html").exists()


def test_replay_does_not_overwrite_silently(tmp_path):
    t, qs, x = point_mass_run(T=11)
    out = tmp_path / "replay.html"
    args = (out, point_masses(), NAMES, t, qs, x)
    write_replay(*args, R=R_SENSE, r=R_AVOID, edges=EDGES)
    with pytest.raises(RunDirectoryError, match="exists"):
        write_replay(*args, R=R_SENSE, r=R_AVOID, edges=EDGES)
    write_replay(*args, R=R_SENSE, r=R_AVOID, edges=EDGES, overwrite=True)


def test_replay_rejects_bad_arrays(tmp_path):
    t, qs, x = point_mass_run(T=11)
    kw = dict(R=R_SENSE, r=R_AVOID, edges=EDGES)
    with pytest.raises(FleetError, match="points need shape"):
        write_replay(tmp_path / "a.html", point_masses(), NAMES, t, qs, x[:, :2], **kw)
    x_nan = x.copy()
    x_nan[5, 1, 0] = np.nan
    with pytest.raises(FleetError, match="finite"):
        write_replay(tmp_path / "b.html", point_masses(), NAMES, t, qs, x_nan, **kw)
    with pytest.raises(FleetError, match="non-decreasing"):
        write_replay(tmp_path / "c.html", point_masses(), NAMES, t[::-1], qs, x, **kw)


# --------------------------------------------------------------------- runs
def test_replay_from_run_without_a_run_is_a_clear_error(tmp_path):
    with pytest.raises(RunDirectoryError, match=r"holds no run .*fleet run SCENARIO --out DIR"):
        replay_from_run(tmp_path)
    with pytest.raises(RunDirectoryError, match="does not exist"):
        replay_from_run(tmp_path / "missing")


def _saved_run(tmp_path, **summary_changes):
    t, qs, x = point_mass_run(T=101)
    base = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    summary = {
        "agents": [
            {
                "name": n,
                "robot": "planar_point_mass",
                "nv": 2,
                "base": {"position": p, "rotation": np.eye(3).tolist()},
                "locked_joints": [],
            }
            for n, p in zip(NAMES, base, strict=True)
        ],
        "avoidance_radius": R_AVOID,
        "sensing_radius": R_SENSE,
        "edges": [list(e) for e in EDGES],
        "target": [50.0, 45.0],
    }
    summary.update(summary_changes)
    arrays = {"t": t, "q": np.stack(qs, 1), "x": x, "points": x, "point_owner": np.arange(3)}
    run_dir = tmp_path / "run"
    RunData(summary, arrays).save(run_dir)
    return run_dir, x


def test_replay_from_run_rebuilds_the_fleet(tmp_path):
    run_dir, x = _saved_run(tmp_path)
    info = replay_from_run(run_dir)
    out = run_dir / "replay.html"
    assert info["path"] == str(out) and info["frames"] == 101
    anim = animation(commands(out.read_text()))
    keys = anim[("/meshcat/fleet/p2/points/0", ".position")]
    np.testing.assert_allclose(keys[-1]["value"], [*x[-1, 2], 0.0], atol=1e-4)


def test_replay_of_a_diverged_run_stops_before_the_first_nan(tmp_path):
    run_dir, x = _saved_run(tmp_path)
    run = RunData.load(run_dir)
    run.arrays["points"] = run.arrays["points"].copy()
    run.arrays["points"][60:, 1] = np.nan  # diverged at sample 60
    run.save(run_dir)
    info = replay_from_run(run_dir)
    assert info["frames"] == 60
    assert info["duration_s"] == pytest.approx(float(run.t[59] - run.t[0]))


def test_replay_from_run_names_a_missing_summary_key(tmp_path):
    run_dir, _ = _saved_run(tmp_path, sensing_radius=None)
    with pytest.raises(RunDirectoryError, match="sensing_radius"):
        replay_from_run(run_dir)


# ------------------------------------------------------------------- scenes
def test_scene_rejects_bad_arguments():
    vis, _ = recording_visualizer()
    kw = dict(R=R_SENSE, r=R_AVOID, edges=EDGES, vis=vis)
    with pytest.raises(FleetError, match="unique"):
        FleetScene(point_masses(), ["a", "a", "b"], **kw)
    with pytest.raises(FleetError, match="0 < r < R"):
        FleetScene(point_masses(), NAMES, **{**kw, "R": 5.0})
    with pytest.raises(FleetError, match="edges"):
        FleetScene(point_masses(), NAMES, **{**kw, "edges": [(0, 3)]})


def test_show_traces_are_earlier_points_and_redraws_are_throttled():
    vis, rec = recording_visualizer()
    scene = FleetScene(
        point_masses(), NAMES, R=R_SENSE, r=R_AVOID, edges=EDGES, vis=vis, trace=5, trace_window=0.5
    )
    path = lambda p: vis[p].path.lower()  # noqa: E731
    for step in range(11):  # t = 0, 0.1, ..., 1.0; x of p0 = (10 t, 0)
        pts = np.array([[10.0 * step / 10, 0.0], [50.0, 0.0], [0.0, 50.0]])
        scene.show([p for p in pts], pts, t=step / 10, force=True)
    last = {}
    for c in map(umsgpack.unpackb, rec.commands):
        if c["type"] == "set_transform":
            last[c["path"]] = np.array(c["matrix"]).reshape(4, 4).T
    np.testing.assert_allclose(last[path("fleet/p0/points/0")][:3, 3], [10.0, 0.0, 0.0])
    for g in range(1, 6):  # ghost g is 0.1 g earlier
        np.testing.assert_allclose(
            last[path(f"fleet/p0/trace/{g}")][:3, 3], [10.0 * (1.0 - 0.1 * g), 0.0, 0.0], atol=1e-9
        )
    n = len(rec.commands)
    slow = FleetScene(
        point_masses(), NAMES, R=R_SENSE, r=R_AVOID, edges=EDGES, vis=vis, max_rate=0.01
    )
    pts = np.zeros((3, 2)) + np.arange(3)[:, None] * 20.0
    slow.show(list(pts), pts)
    drawn = len(rec.commands)
    assert drawn > n
    slow.show(list(pts), pts)  # within 100 s of the last draw: history only
    assert len(rec.commands) == drawn


def test_scene_for_system_uses_avoidance_points():
    robots = point_masses()
    agents = [
        SimpleNamespace(name=n, robot=rb, frame="ee") for n, rb in zip(NAMES, robots, strict=True)
    ]
    system = SimpleNamespace(
        agents=agents,
        R=R_SENSE,
        r=R_AVOID,
        edges=EDGES,
        joint_space=False,
        m=3,
        target=np.zeros(3),
        point_owner=np.array([0, 1, 1, 2]),
        bodies=None,  # no body or cell barriers (FleetSystem.bodies)
    )
    vis, rec = recording_visualizer()
    scene = scene_for_system(system, vis)
    paths = {umsgpack.unpackb(c)["path"] for c in rec.commands}
    assert "/meshcat/fleet/p1/points/1/dot" in paths  # the extra avoidance point of p1
    pts = np.array([[0.0, 0, 0], [30, 0, 0], [30, 5, 0], [0, 30, 0]])
    scene.show([np.zeros(2)] * 3, pts, force=True)
    ends = [c for c in map(umsgpack.unpackb, rec.commands) if c["path"].endswith("graph/1-2")]
    scale = np.linalg.norm(np.array(ends[-1]["matrix"]).reshape(4, 4).T[:3, 1])
    assert scale == pytest.approx(np.linalg.norm(pts[3] - pts[1]))  # edge between tracked points


def test_live_scene_on_a_local_server_then_gone(capsys):
    t, qs, x = point_mass_run(T=3)
    scene = serve(point_masses(), NAMES, R=R_SENSE, r=R_AVOID, edges=EDGES, target=(50.0, 45.0))
    pid = scene.server_pid
    try:
        assert capsys.readouterr() == ("", "")  # the caller prints the URL, not serve()
        assert scene.url.startswith("http://127.0.0.1:")
        assert scene.vis.window.zmq_url.startswith("tcp://127.0.0.1:")
        for k in range(3):
            scene.show([q[k] for q in qs], x[k], t=t[k], force=True)
        state = server_commands(scene.vis.static_html())
        moved = [c for c in state if c["path"] == "/meshcat/fleet/p1/points/0"]
        where = np.array(moved[-1]["matrix"]).reshape(4, 4).T[:3, 3]
        np.testing.assert_allclose(where, [*x[2, 1], 0.0])
    finally:
        scene.close()
    deadline = time.monotonic() + 60.0  # a hang guard: the process is gone long before
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        pytest.fail(f"meshcat server {pid} still running after close()")


def test_a_silent_server_is_an_error_not_a_hang():
    """The message proves the 0.3 s reply timeout fired (the only path that raises it); the
    thread's join is a hang guard with a wide margin, not a speed limit."""
    import threading

    raised: list[BaseException] = []

    def attempt():
        try:
            connect("tcp://127.0.0.1:9", timeout=0.3)  # nothing listens on the discard port
        except BaseException as exc:  # noqa: BLE001 - handed to the test thread
            raised.append(exc)

    t = threading.Thread(target=attempt, daemon=True)
    t.start()
    t.join(120)
    assert not t.is_alive(), "connect() to a silent server hangs"
    assert len(raised) == 1 and isinstance(raised[0], FleetError), raised
    assert "did not answer within 0.3 s" in str(raised[0])


# ----------------------------------------------------------------- geometry
def test_segment_poses_stretch_the_unit_rod_between_the_ends(rng):
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    b[0] = a[0] - [0.0, 2.0, 0.0]  # antiparallel to the rod's axis
    pos, quat, scale = segment_poses(a, b)
    from scipy.spatial.transform import Rotation

    rods = Rotation.from_quat(quat).apply(np.array([0.0, 1.0, 0.0])) * scale[:, 1:2]
    np.testing.assert_allclose(pos - rods / 2, a, atol=1e-12)
    np.testing.assert_allclose(pos + rods / 2, b, atol=1e-12)


def test_camera_distance_keeps_every_sphere_inside_the_frustum(rng):
    centers, radii = rng.uniform(-5, 5, size=(40, 3)), rng.uniform(0.1, 1.0, 40)
    back = camera.direction(-55.0, 25.0)
    mid = centers.mean(axis=0)
    d = camera.view_distance(centers, radii, back, mid, aspect=4 / 3)
    eye, forward = mid + d * back, -back
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    half_v = np.radians(camera.FOV / 2)
    half_h = np.arctan(np.tan(half_v) * 4 / 3)
    rel = centers - eye
    depth = rel @ forward
    for axis, half in ((right, half_h), (up, half_v)):
        # signed distance of each centre to both side planes of the frustum
        margin = depth * np.sin(half) - np.abs(rel @ axis) * np.cos(half)
        assert np.all(margin >= radii - 1e-9)


def test_a_moving_target_is_animated_in_the_replay(tmp_path):
    """moving_target (T, 2): the target's box follows x*(t) (z = 0), frame by frame."""
    t, qs, x = point_mass_run()
    moving = np.stack([50.0 + 0.5 * t, 45.0 - 0.2 * t], axis=1)
    out = tmp_path / "replay.html"
    info = write_replay(out, point_masses(), NAMES, t, qs, x, R=R_SENSE, r=R_AVOID, edges=EDGES,
                        target=moving[-1], moving_target=moving, fps=30)
    keys = animation(commands(out.read_text()))[("/meshcat/target", ".position")]
    assert len(keys) == info["frames"]
    for k in (0, -1):
        np.testing.assert_allclose(keys[k]["value"], [*moving[k], 0.0], atol=1e-4)
    with pytest.raises(FleetError, match="moving_target"):
        write_replay(tmp_path / "bad.html", point_masses(), NAMES, t, qs, x, R=R_SENSE, r=R_AVOID, edges=EDGES,
                     target=moving[-1], moving_target=moving[:-1])


# ------------------------------------------------ replays over their cap: decimated meshes (issue 22)
def _icosphere(levels: int):
    """Unit icosphere: vertices (V, 3) on the sphere, faces (F, 3), F = 20·4^levels."""
    p = (1 + 5 ** 0.5) / 2
    v = [[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p], [0, -1, -p], [0, 1, -p],
         [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]]
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11],
         [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    verts = [np.array(x, float) / np.linalg.norm(x) for x in v]
    for _ in range(levels):
        mid: dict = {}

        def middle(a, b, mid=mid):
            key = (min(a, b), max(a, b))
            if key not in mid:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                mid[key] = len(verts) - 1
            return mid[key]

        f = [tri for a, b, c in f for tri in ((a, middle(a, b), middle(c, a)), (b, middle(b, c), middle(a, b)),
                                              (c, middle(c, a), middle(b, c)), (middle(a, b), middle(b, c),
                                                                                middle(c, a)))]
    return np.array(verts), np.array(f)


def test_decimation_keeps_the_share_of_triangles_and_the_surface():
    import meshcat.geometry as mg

    from fleet.viewer.geometry import MIN_TRIANGLES, decimated

    v, f = _icosphere(4)  # 5120 triangles on the unit sphere
    mesh = mg.TriangularMeshGeometry(v.astype(np.float32), f.astype(np.uint32))
    low = decimated(mesh, 0.1)
    n = len(low.faces)
    assert 0.08 * len(f) <= n <= 0.12 * len(f)
    radii = np.linalg.norm(np.asarray(low.vertices), axis=1)
    assert np.all(np.abs(radii - 1.0) < 0.02)  # the vertices stay on the sphere (quadric error)
    assert decimated(mesh, 1.0) is mesh
    small = mg.TriangularMeshGeometry(v[:12].astype(np.float32), np.zeros((MIN_TRIANGLES - 1, 3), np.uint32))
    assert decimated(small, 0.1) is small
    box = mg.Box([1.0, 1.0, 1.0])
    assert decimated(box, 0.1) is box


def test_replay_over_its_cap_decimates_the_meshes_and_says_so(tmp_path):
    from fleet.viewer.replay import MESH_SHARE, shrink_note

    robots = ur5_fleet()
    t, qs, tools = ur5_motion(robots, T=31)
    kw = {"R": 0.3, "r": 0.15, "edges": EDGES}
    full = write_replay(tmp_path / "full.html", robots, ["a", "b", "c"], t, qs, tools, **kw)
    assert full["mesh_detail"] == 1.0 and shrink_note(full) is None
    cap = int(full["static_bytes"][0] / MESH_SHARE * 0.7)  # the meshes alone need more than MESH_SHARE of it
    out = tmp_path / "small.html"
    info = write_replay(out, robots, ["a", "b", "c"], t, qs, tools, max_bytes=cap, **kw)
    assert info["bytes"] == out.stat().st_size <= cap
    assert info["mesh_detail"] < 1.0 and info["static_bytes"][1] <= MESH_SHARE * cap
    before, after = info["triangles"]
    assert before == full["triangles"][0] and after < before
    assert info["frames"] == full["frames"]  # the room saved goes to the frames
    note = shrink_note(info)
    assert f"{after:,} of their {before:,} triangles" in note
    # the page still draws every visual of every robot
    drawn = [p for p in objects(commands(out.read_text())) if "/robot/" in p]
    assert len(drawn) == len([p for p in objects(commands((tmp_path / "full.html").read_text())) if "/robot/" in p])


def test_obstacles_are_drawn_in_the_scene():
    """Every obstacle kind becomes one node under cell/ with its world placement."""
    from fleet.viewer.obstacles import draw_obstacles

    H = np.eye(4)
    H[:3, 3] = [0.1, 0.2, 0.3]
    specs = [{"name": "table", "kind": "box", "H": H.tolist(), "dim": [1.0, 1.0, 0.025]},
             {"name": "ball", "kind": "sphere", "H": H.tolist(), "dim": [0.1, 0.0, 0.0]},
             {"name": "post", "kind": "cylinder", "H": H.tolist(), "dim": [0.05, 0.2, 0.0]},
             {"name": "rail", "kind": "capsule", "H": H.tolist(), "dim": [0.05, 0.2, 0.0]},
             {"name": "floor", "kind": "halfspace", "H": np.eye(4).tolist(), "dim": [0.0, 0.0, 0.0]},
             {"name": "fix/hull", "kind": "mesh", "H": H.tolist(), "dim": [0.0, 0.0, 0.0],
              "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]}]
    vis, rec = recording_visualizer()
    draw_obstacles(vis, specs)
    msgs = [umsgpack.unpackb(c) for c in rec.commands]
    objects = {m["path"] for m in msgs if m.get("type") == "set_object"}
    assert objects == {f"/meshcat/cell/{n}" for n in ("table", "ball", "post", "rail", "floor", "fix_hull")}
    moved = {m["path"]: np.array(m["matrix"]).reshape(4, 4).T for m in msgs if m.get("type") == "set_transform"}
    np.testing.assert_allclose(moved["/meshcat/cell/table"][:3, 3], [0.1, 0.2, 0.3])


def test_a_moving_target_moves_its_box_in_the_live_scene():
    """LiveFeed → FleetScene.show(target=x*(t)): the target's box is sent where the target is now, and a
    sample without a target (a fixed one) leaves it where it was drawn."""
    from fleet.viewer.feed import LiveFeed

    vis, rec = recording_visualizer()
    scene = FleetScene(point_masses(), NAMES, R=R_SENSE, r=R_AVOID, edges=EDGES, vis=vis,
                       target=np.array([1.0, 2.0]))
    path = vis["target"].path.lower()

    def boxes():
        return [np.array(c["matrix"]).reshape(4, 4).T[:3, 3] for c in map(umsgpack.unpackb, rec.commands)
                if c["type"] == "set_transform" and c["path"] == path]

    np.testing.assert_allclose(boxes()[-1], [1.0, 2.0, 0.0])  # where the scene drew it
    pts = np.array([[0.0, 0.0], [50.0, 0.0], [0.0, 50.0]])
    feed = LiveFeed(scene, rate=1000.0)
    try:
        feed(0.5, list(pts), pts, np.array([4.0, -3.0]))
    finally:
        feed.close()  # draws the newest queued sample
    np.testing.assert_allclose(boxes()[-1], [4.0, -3.0, 0.0])
    n = len(boxes())
    scene.show(list(pts), pts, t=1.0, force=True)  # no target given: it stays
    assert len(boxes()) == n


def test_a_repeated_mesh_is_written_once_and_its_copy_is_the_command_patched():
    """static.command_lines: the second of two set_object commands with the same mesh bytes (other path,
    colour and uuids) becomes fleetCopy(first, patch); the patch applied to the first decoded command gives
    the second exactly. A different mesh, or a small command, is written in full."""
    import json as _json

    import meshcat.geometry as mg

    from fleet.viewer import static

    rng = np.random.default_rng(0)
    verts = rng.normal(size=(3000, 3)).astype(np.float32)  # ~36 kB of vertex data: above SHARE_MIN_BYTES
    vis, rec = recording_visualizer()
    for name, colour in (("a1", 0x1F77B4), ("a2", 0xFF7F0E)):
        vis[f"fleet/{name}/link"].set_object(mg.PointsGeometry(verts.T), mg.PointsMaterial(color=colour))
    vis["fleet/a3/link"].set_object(mg.PointsGeometry(verts.T[:, ::-1].copy()), mg.PointsMaterial())
    vis["fleet/a4/dot"].set_object(mg.Sphere(0.1), mg.MeshLambertMaterial(color=0x2CA02C))
    vis["fleet/a5/dot"].set_object(mg.Sphere(0.1), mg.MeshLambertMaterial(color=0xD62728))
    lines = static.command_lines(rec.commands)
    assert lines[0].startswith('fleetKeep("') and lines[0].endswith(", 0);\n")
    assert lines[1].startswith("fleetCopy(0, ")
    assert [line.split("(")[0] for line in lines[2:]] == ["fleetCommand"] * 3  # other mesh; small commands
    patch = _json.loads(lines[1][len("fleetCopy(0, "):-len(");\n")])
    copy = umsgpack.unpackb(rec.commands[0])
    for keys, value in patch:
        node = copy
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value
    assert copy == umsgpack.unpackb(rec.commands[1])
    assert len(lines[1]) < 0.05 * len(lines[0])
