"""One member of a fleet: its robot, tracked frame, initial state, disturbance, observer."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..controller.spec import AgentSpec
from ..plant.disturbances import Disturbance
from ..robot.robot import Robot

if TYPE_CHECKING:
    from ..plant.plant import Friction


@dataclass(frozen=True, eq=False)
class Agent(AgentSpec):
    """A fleet member in the simulator: the controller's :class:`~fleet.controller.spec.AgentSpec`
    plus the plant's parts.

    Attributes (besides those of AgentSpec):
        disturbance: d_i(t), of dimension nv.
        plant: the robot as it really is (the plant), joints as ``robot``; None: ``robot``
            itself (no model error). Read it as :attr:`plant_robot`.
        friction: the plant's joint friction (:class:`fleet.plant.plant.Friction`) or None.
    """

    disturbance: Disturbance | None = None
    plant: Robot | None = None
    friction: Friction | None = None

    @classmethod
    def of(cls, spec: AgentSpec, disturbance: Disturbance, plant: Robot | None, friction) -> Agent:
        """The simulator's agent of a controller's AgentSpec (``plant`` None: no model error)."""
        fields = {f.name: getattr(spec, f.name) for f in dataclasses.fields(AgentSpec)}
        return cls(**fields, disturbance=disturbance, plant=plant, friction=friction)

    @property
    def plant_robot(self) -> Robot:
        """The plant's robot: :attr:`plant`, or the nominal :attr:`robot` without model error."""
        return self.plant if self.plant is not None else self.robot
