"""The plant as the simulator knows it: the true robots, their disturbances and friction.

:class:`PlantSpec` is the other half of a scenario's fleet (the controller's half is
:class:`fleet.controller.spec.FleetSpec`): what the controller never sees. Built by
:func:`fleet.io.build.build_plant_spec`; :class:`fleet.plant.plant.Plant` is built from it and the
fleet's :class:`~fleet.controller.layout.Layout`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from ..robot.robot import Robot
from .disturbances import Disturbance

if TYPE_CHECKING:
    from .plant import Friction


@dataclass(frozen=True, eq=False)
class PlantSpec:
    """Per agent the plant's robot, disturbance and friction.

    Attributes:
        robots: the true robots at their bases (the nominal ones where there is no model error).
        disturbances: d_i(t), of dimension nv_i.
        friction: joint friction (:class:`fleet.plant.plant.Friction`) or None, per agent.
        nominal: the controller's nominal robots (for the lumped disturbance the observers estimate).
    """

    robots: tuple[Robot, ...]
    disturbances: tuple[Disturbance, ...]
    friction: tuple[Friction | None, ...]
    nominal: tuple[Robot, ...]

    def __post_init__(self) -> None:
        for key in ("robots", "disturbances", "friction", "nominal"):
            object.__setattr__(self, key, tuple(getattr(self, key)))

    @property
    def has_model_error(self) -> bool:
        """Whether some agent's true robot is not its nominal model."""
        return any(p is not n for p, n in zip(self.robots, self.nominal, strict=True))
