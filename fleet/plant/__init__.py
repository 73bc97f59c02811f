"""The plant: robots as they really are, the disturbances acting on them, joint friction.

- :mod:`~fleet.plant.spec`: :class:`~fleet.plant.spec.PlantSpec` (true robots, disturbances, friction);
- :mod:`~fleet.plant.plant`: :class:`Plant` (its own state, q̈ of the true dynamics), :class:`Friction`, the lumped
  disturbance;
- :mod:`~fleet.plant.disturbances`, :mod:`~fleet.plant.disturbance_bank`: d_i(t) (constants, sines, pulses);
- :mod:`~fleet.plant.aba`: the forward-dynamics calls (batched for agents sharing a model).
"""
