"""fleet: cooperative collision-free control of Lagrangian multi-agent formations.

Main entry points::

    fleet.Robot.load("ur5")                    # Pinocchio dynamics of one robot
    fleet.load_scenario("demos/ur5_fleet.toml")
    fleet.simulate(scenario)                   # -> SimulationResult (arrays + summary)
    fleet.FleetController.from_scenario(path)  # the controller alone

The names are imported on first use (module ``__getattr__``, PEP 562): ``import
fleet`` and the command line's ``fleet check`` / ``fleet robots`` do not pay for
Numba, matplotlib, Dask or Meshcat.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from .errors import FleetError, RobotError, ScenarioError, SimulationError
from .kernel_cache import configure as _configure_kernel_cache

_configure_kernel_cache()  # Numba's cache, one directory per version of the kernels' sources (kernel_cache)

_LAZY = {
    "FleetController": "controller",
    "Placement": "robot",
    "Robot": "robot",
    "Scenario": "io.scenario",
    "load_scenario": "io.scenario",
    "SimulationResult": "loop.recording",
    "simulate": "loop.simulation",
}

if TYPE_CHECKING:  # pragma: no cover - for type checkers and IDEs only
    from .controller import FleetController
    from .io.scenario import Scenario, load_scenario
    from .loop.recording import SimulationResult
    from .loop.simulation import simulate
    from .robot import Placement, Robot


def __getattr__(name: str):
    """Import ``fleet.<module>`` the first time one of its public names is used."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'fleet' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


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
