"""``fleet bench``: the simulator's and the controller's speed against the bare Pinocchio cost.

- :mod:`~fleet.bench.simulation`: the simulation cases (``benchmarks/cases.toml``) and the command;
- :mod:`~fleet.bench.ticks`: controller-tick latency; :mod:`~fleet.bench.bodies`: body-avoidance cost;
- :mod:`~fleet.bench.reference`: the stored demo trajectories of ``tests/test_fastpath.py``.
"""
