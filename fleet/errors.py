"""One exception tree for the whole project.

Every error a user can cause derives from :class:`FleetError`; the command line
turns it into one line on stderr and exit code 2 (or 1 for a failed run).
Messages name the offending value, what would be valid, and how to fix it.
"""

from __future__ import annotations


class FleetError(Exception):
    """Base class of every error raised on purpose by ``fleet``."""

    exit_code = 2


class RobotError(FleetError):
    """A robot, URDF, frame or array shape that cannot be used."""


class ScenarioError(FleetError):
    """An invalid scenario file or value.

    Args:
        message: what is wrong and what would be valid.
        source: the file the value came from (or ``None``).
        key: dotted key path inside the scenario, e.g. ``agents[2].q0``.
    """

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None):
        self.source = source
        self.key = key
        self.detail = message
        where = ""
        if source:
            where += f"{source}: "
        if key:
            where += f"{key}: "
        super().__init__(where + message)


class GraphError(FleetError):
    """A communication graph that is not undirected and connected."""


class SimulationError(FleetError):
    """A run that failed (diverged, non-finite torque). Exit code 1."""

    exit_code = 1

    def __init__(self, message: str, *, time: float | None = None, agent: str | None = None):
        self.time = time
        self.agent = agent
        super().__init__(message)


class RunDirectoryError(FleetError):
    """An output or run directory that cannot be used (exists, holds no run)."""


class OutputWriteError(FleetError):
    """A result file that could not be written (disk full, I/O error). Exit code 1.

    Nothing partial is left under the file's name (see :mod:`fleet.io.atomic`).
    """

    exit_code = 1


class ClusterError(FleetError):
    """The Dask scheduler of a sweep was lost mid-sweep. Exit code 1; a rerun resumes."""

    exit_code = 1
