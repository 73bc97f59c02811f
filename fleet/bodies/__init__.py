"""Avoidance between the bodies of different robots (collision geometry from their URDFs), and the cell.

Modules: :mod:`~fleet.bodies.shapes` (stand-in capsules and convex hulls),
:mod:`~fleet.bodies.robot_bodies` (a robot's bodies), :mod:`~fleet.bodies.kinematics`
(world placements, point Jacobians), :mod:`~fleet.bodies.distance` (pair distance,
witness points, gradient), :mod:`~fleet.bodies.pairs` (per-pair parameters, broad
phase), :mod:`~fleet.bodies.avoidance` (the paper's V on body distances),
:mod:`~fleet.bodies.checks` (independent distances over a trajectory),
:mod:`~fleet.bodies.config` (the ``[bodies]`` scenario table). See ``docs/bodies.md``.

The cell (``docs/cell.md``): :mod:`~fleet.bodies.obstacles` and :mod:`~fleet.bodies.obstacle_kernel`
(static obstacles), :mod:`~fleet.bodies.point_obstacles` (points of agents without bodies),
:mod:`~fleet.bodies.self_collision` (a robot's own links), :mod:`~fleet.bodies.joint_limits`,
:mod:`~fleet.bodies.cell` (every barrier composed into the law's term),
:mod:`~fleet.bodies.cell_config` (the scenario tables), :mod:`~fleet.bodies.cell_checks` (the reports).
"""

from .avoidance import BodyAvoidance, BodyDistances, BodyInfo
from .checks import min_body_distance
from .distance import Witness, body_distance
from .kinematics import BodyKinematics
from .pairs import PairOverride
from .robot_bodies import Body, BodySet, robot_bodies

__all__ = [
    "Body",
    "BodyAvoidance",
    "BodyDistances",
    "BodyInfo",
    "BodyKinematics",
    "BodySet",
    "PairOverride",
    "Witness",
    "body_distance",
    "min_body_distance",
    "robot_bodies",
]
