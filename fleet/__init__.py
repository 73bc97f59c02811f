"""fleet: cooperative collision-free control of Lagrangian multi-agent formations."""

from .errors import FleetError, RobotError, ScenarioError, SimulationError
from .placement import Placement
from .robot import Robot

__all__ = ["FleetError", "Placement", "Robot", "RobotError", "ScenarioError", "SimulationError"]
__version__ = "0.1.0"
