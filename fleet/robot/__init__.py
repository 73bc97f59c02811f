"""Robots from URDFs via Pinocchio: dynamics, kinematics, where they stand, and how a plant differs.

- :mod:`~fleet.robot.robot`: :class:`Robot` (M(q), C(q, q̇), g(q), ∂(M w)/∂q, frames);
- :mod:`~fleet.robot.catalog`: names and URDF paths → files; :mod:`~fleet.robot.listing`: ``fleet robots``;
- :mod:`~fleet.robot.placement`: base placements; :mod:`~fleet.robot.model_error`: payloads, mass
  scaling, another URDF for the plant; :mod:`~fleet.robot.inertia_check`, :mod:`~fleet.robot.urdf_file`:
  what a URDF must satisfy.
"""

from .placement import Placement
from .robot import Robot

__all__ = ["Placement", "Robot"]
