"""The live viewer: a :class:`~fleet.viewer.scene.FleetScene` on a local server."""

from __future__ import annotations

from collections.abc import Sequence

import meshcat

from ..errors import FleetError
from ..robot import Robot
from .scene import FleetScene
from .server import connect, disconnect


def scene_for_system(system, vis: meshcat.Visualizer | None = None, **options) -> FleetScene:
    """A scene for a :class:`fleet.loop.system.FleetSystem` (the simulator's closed loop).

    In task space, or in joint space with x of size 2 or 3 (point masses), the
    points given to :meth:`FleetScene.show` are the simulator's avoidance
    points (P, m) with ``system.point_owner``. Otherwise (joint-space arms) the
    tracked frames are drawn, without radii and target: x is not a place.
    """
    robots, names, kwargs = scene_arguments(system)
    kwargs.update(vis=vis, **options)
    return FleetScene(robots, names, **kwargs)


def scene_arguments(system) -> tuple[list[Robot], list[str], dict]:
    """(robots, names, keyword arguments) of :class:`FleetScene` for a ``FleetSystem``
    (see :func:`scene_for_system`); the keyword arguments are plain numbers and lists."""
    agents = system.agents
    robots = [a.robot for a in agents]
    names = [a.name for a in agents]
    world = (not system.joint_space) or system.m in (2, 3)
    kwargs: dict = dict(R=float(system.R), r=float(system.r), edges=[(int(i), int(j)) for i, j in system.edges])
    if world:
        kwargs.update(target=system.target.tolist(), owners=[int(o) for o in system.point_owner],
                      planar=system.m == 2)
    else:
        kwargs.update(frames=[a.frame for a in agents], show_radii=False)
    kwargs["obstacles"] = obstacle_specs(system)
    return robots, names, kwargs


def obstacle_specs(system) -> list[dict]:
    """The cell's obstacles of a ``FleetSystem`` as plain dicts (empty without ``[[obstacles]]``)."""
    from ..bodies.cell import CellBarriers  # numpy only: no coal import here

    cell = system.bodies
    if not isinstance(cell, CellBarriers) or cell.obstacles is None:
        return []
    return [o.spec() for o in cell.obstacles.obstacles]


def serve(
    fleet,
    names: Sequence[str] | None = None,
    *,
    R: float | None = None,
    r: float | None = None,
    edges: Sequence[tuple[int, int]] | None = None,
    target=None,
    zmq_url: str | None = None,
    **options,
) -> FleetScene:
    """Start the live viewer and return its scene, at once and silently.

    Call it with a ``FleetSystem`` (``serve(system)``) or with robots and the
    scene's arguments (``serve(robots, names, R=..., r=..., edges=..., target=...)``).
    A new Meshcat server is started on 127.0.0.1 (web port 7000 or the next
    free one); with ``zmq_url`` the scene draws into a running
    ``meshcat-server`` instead. It never waits for a browser and prints
    nothing: the caller prints ``scene.url``, calls ``scene.show(qs, points, t)``
    as the run goes, and ``scene.close()`` at the end (which stops the server).
    ``options`` go to :class:`FleetScene`.
    """
    vis = connect(zmq_url) if zmq_url is not None else None
    try:
        if hasattr(fleet, "agents"):
            scene = scene_for_system(fleet, vis, **options)
        else:
            missing = [k for k, v in dict(names=names, R=R, r=r, edges=edges).items() if v is None]
            if missing:
                raise FleetError(f"serve(robots, ...) also needs {', '.join(missing)}")
            assert names is not None and R is not None and r is not None and edges is not None
            robots: list[Robot] = list(fleet)
            scene = FleetScene(
                robots, names, R=R, r=r, edges=edges, target=target, vis=vis, **options
            )
    except BaseException:
        if vis is not None:
            disconnect(vis)
        raise
    scene._owns_vis = True
    return scene
