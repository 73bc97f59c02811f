"""Parameter sweeps and Monte Carlo runs on Dask (``fleet sweep``).

A sweep is the cartesian product of ``--vary`` values times a range of seeds
(:mod:`fleet.sweep.plan`); each seed sets ``simulation.seed`` and, unless
randomisation is off, draws random initial configurations outside Ω
(:mod:`fleet.sweep.initial`). The runs go to Dask workers (a local cluster
or any scheduler, :mod:`fleet.sweep.runner`), every summary becomes one row
of a results table that is appended as rows arrive and resumed on rerun
(:mod:`fleet.sweep.table`), and a summary figure shows the collision-free
rate, the smallest distances and the observer errors against their bounds
(:mod:`fleet.sweep.figures`). See ``docs/sweeps.md``.
"""

from .command import sweep_command
from .initial import random_initial_configurations
from .plan import Param, RunJob, SweepSpec, parse_seeds, parse_vary
from .runner import SweepReport, dask_client, run_sweep
from .table import SweepDir
from .worker import run_one

__all__ = [
    "Param",
    "RunJob",
    "SweepDir",
    "SweepReport",
    "SweepSpec",
    "dask_client",
    "parse_seeds",
    "parse_vary",
    "random_initial_configurations",
    "run_one",
    "run_sweep",
    "sweep_command",
]
