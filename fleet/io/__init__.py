"""Input and output: scenario files (schema, loading, limits), building a fleet, results and summaries.

- :mod:`~fleet.io.schema`, :mod:`~fleet.io.scenario`, :mod:`~fleet.io.toml_text`, :mod:`~fleet.io.input_files`,
  :mod:`~fleet.io.fleet_size`: reading and validating a scenario;
- :mod:`~fleet.io.fleet_spec`: a scenario → the controller's :class:`~fleet.controller.spec.FleetSpec` (no plant);
- :mod:`~fleet.io.build`: + the :class:`~fleet.plant.spec.PlantSpec` and the simulation → a
  :class:`~fleet.loop.system.FleetSystem`;
- :mod:`~fleet.io.results`, :mod:`~fleet.io.summary`, :mod:`~fleet.io.guarantees`: what a run writes and reports;
- :mod:`~fleet.io.atomic`, :mod:`~fleet.io.dirlock`: writing results safely.
"""
