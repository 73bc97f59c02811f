"""fleet: cooperative collision-free control of Lagrangian multi-agent formations.

Main entry points::

    fleet.Robot.load("ur5")                    # Pinocchio dynamics of one robot
    fleet.load_scenario("demos/ur5_fleet.toml")
    fleet.simulate(scenario)                   # -> SimulationResult (arrays + summary)
    fleet.FleetController.from_scenario(path)  # the controller alone
"""

from .controller import FleetController
from .errors import FleetError, RobotError, ScenarioError, SimulationError
from .io.scenario import Scenario, load_scenario
from .loop.recording import SimulationResult
from .loop.simulation import simulate
from .robot import Robot
from .robot.placement import Placement

__all__ = [
    "FleetController",
    "FleetError",
    "Placement",
    "Robot",
    "RobotError",
    "Scenario",
    "ScenarioError",
    "SimulationError",
    "SimulationResult",
    "load_scenario",
    "simulate",
]
__version__ = "0.1.0"
