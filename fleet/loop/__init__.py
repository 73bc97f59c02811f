"""The closed loop and its simulation: the controller and the plant joined by a measurement step, runs.

- :mod:`~fleet.loop.system`: :class:`~fleet.loop.system.FleetSystem` (FleetSpec + PlantSpec; state layout, ẏ, V_col);
- :mod:`~fleet.loop.agents`: one fleet member; :mod:`~fleet.loop.sampled`: the plant under held torques;
- :mod:`~fleet.loop.integrators`: RK4, semi-implicit Euler; :mod:`~fleet.loop.simulation`: ``simulate``;
- :mod:`~fleet.loop.recording`: what a run records; :mod:`~fleet.loop.scipy_reference`: adaptive reference runs.
"""
