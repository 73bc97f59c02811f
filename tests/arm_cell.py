"""Two copies of one robot facing each other, task space, bodies on: the cell a researcher tries first.

:func:`arm_cell` builds the raw scenario table (as read from TOML) from the robot
alone: its default frame, a start inside its joint limits, a base distance that
keeps every link apart, radii scaled to its reach. :func:`with_stiffness_fix`
applies the fix ``fleet check``'s stiffness message suggests (the armature of
each agent it names), exactly as a user would paste it.
"""

from __future__ import annotations

import re

import numpy as np

from fleet import Robot
from fleet.errors import ScenarioError
from fleet.io.joint_limits import limited_coordinates

#: Joints a cell locks because the robot is refused with them (M(q) singular: they move no inertia).
LOCKED = {"bravo7_gripper": ["bravo_finger1_joint", "bravo_finger2_joint"]}
#: Tracked frames other than the default (Baxter's default is the sonar ring on its head).
FRAMES = {"baxter": "right_gripper"}


def start_configuration(robot: Robot) -> np.ndarray:
    """The neutral configuration, (nq,), each limited coordinate at least 10 % of its range inside
    its limits (outside: the midpoint; within 10 % of a limit: 10 % inside it)."""
    q = robot.neutral()
    for _, k, lo, hi in limited_coordinates(robot):
        margin = 0.1 * (hi - lo)
        if not lo <= q[k] <= hi:
            q[k] = 0.5 * (lo + hi)
        q[k] = min(max(q[k], lo + margin), hi - margin)
    return q


def _frame_positions(robot: Robot, q: np.ndarray) -> np.ndarray:
    """Base-frame positions of every frame at q, shape (nframes, 3) [m] (the robot at the identity)."""
    return np.array([robot.frame_position(q, f) for f in robot.frame_names])


def arm_cell(name: str, *, duration: float = 0.3, dt: float = 1e-3, widen: float = 0.0) -> dict:
    """The raw scenario of two ``name`` robots facing each other along x, tools pulled together.

    Geometry [m]: reach ρ = the farthest frame from the base at the start; the bases are
    D = 2 max_x + max(0.3 ρ, 0.1) + ``widen`` ρ apart (max_x: the farthest frame towards the
    other robot), so the frames start apart (:func:`cell_that_builds` widens it until the
    links do too); r = 0.1 ρ,
    R = 0.2 ρ; the master's target is the midpoint of the two tools, the offsets ∓r/2 along x,
    so the formation pulls the tools to r apart and the barrier holds them off.
    """
    locked = LOCKED.get(name, [])
    robot = Robot.load(name, locked_joints=locked)
    q0 = start_configuration(robot)
    frames = _frame_positions(robot, q0)
    reach = float(np.max(np.linalg.norm(frames, axis=1)))
    D = 2.0 * float(max(frames[:, 0].max(), 0.0)) + max(0.3 * reach, 0.1) + widen * reach
    frame = FRAMES.get(name, robot.default_frame)
    tool = robot.frame_position(q0, frame)
    # tools in the world: a1 at (-D/2 + x, y, z), a2 (yaw π) at (D/2 - x, -y, z)
    target = [0.0, 0.0, float(tool[2])]
    r = 0.1 * reach
    agents = []
    for k, (x, yaw) in enumerate(((-D / 2, 0.0), (D / 2, np.pi))):
        agents.append({
            "name": f"a{k + 1}", "robot": name, "q0": [float(v) for v in q0],
            "base": {"position": [x, 0.0, 0.0], "rpy": [0.0, 0.0, yaw]},
            "offset": [(-0.5 if k == 0 else 0.5) * r, 0.0, 0.0], "frame": frame,
            **({"locked_joints": locked} if locked else {}),
        })
    return {
        "name": f"two_{name}",
        "simulation": {"duration": duration, "dt": dt, "record_dt": 0.01},
        "formation": {"space": "task", "target": target, "graph": "complete",
                      "sensing_radius": 2 * r, "avoidance_radius": r, "avoidance_gain": 0.05},
        "control": {"b": 3.0, "k": 60.0},
        "observer": {"type": "advanced", "L": 20.0, "r": "zero"},
        "bodies": {"sensing_radius": 0.05, "avoidance_radius": 0.01, "gain": 1.0},
        "agents": agents,
    }


ARMATURE_FIX = re.compile(r"armature >= ([0-9.e+-]+) on agents\[(\d+)\]\.armature")


def cell_that_builds(name: str, build, **kw) -> tuple[dict, dict[int, float]]:
    """:func:`arm_cell` widened (by 0.25 ρ at a time) until every body pair starts beyond its
    R_body (no body force at t = 0; ``fleet check`` only needs r_body), then given the stiffness
    fix (:func:`with_stiffness_fix`). ``build`` returns what :func:`fleet.io.build.build_system` does."""
    for step in range(16):
        raw = arm_cell(name, widen=0.25 * step, **kw)
        try:
            raw, armature = with_stiffness_fix(raw, build)
        except ScenarioError as exc:
            if "at t = 0, within r_body" not in str(exc):
                raise
            continue
        system, extra = build(raw)
        d, _ = extra["bodies"].closest(system.split(system.initial_state())[0])
        if d > raw["bodies"]["sensing_radius"]:
            return raw, armature
    raise AssertionError(f"two {name} never start with their links apart")


def with_stiffness_fix(raw: dict, build) -> tuple[dict, dict[int, float]]:
    """``raw`` with the armature ``fleet check``'s stiffness message asks for (each agent it names).

    ``build`` validates and builds a raw table (raising ScenarioError). Returns the table that
    builds and the armature given per agent index (empty when none was needed).
    """
    given: dict[int, float] = {}
    for _ in range(3):  # control.b first, then (if also too stiff) the observer's s
        try:
            build(raw)
            return raw, given
        except ScenarioError as exc:
            fixes = ARMATURE_FIX.findall(str(exc))
            if "too stiff" not in str(exc) or not fixes:
                raise
            for value, i in fixes:
                k = int(i)
                given[k] = max(given.get(k, 0.0), float(value))
                raw["agents"][k]["armature"] = given[k]
    build(raw)
    return raw, given
