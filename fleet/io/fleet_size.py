r"""The largest fleet ``fleet`` accepts, refused before any expensive work.

The closed loop holds dense N x N arrays (the adjacency and Laplacian of the
communication graph, the Laplacian with the master term that the stacked
dynamics build, temporaries): about :data:`DENSE_MATRICES` of them, each
:math:`8 N^2` bytes. Validation loads a robot and samples M(q) for σ̄ per agent
(measured: about :data:`SECONDS_PER_AGENT` s per point-mass agent on a 2-core
machine; arms cost more). At N = 100 000 that is about 400 GB and 800 s, so a
fleet of more than :data:`MAX_AGENTS` agents is refused right after the TOML
is parsed, with these estimates, before the schema, any robot or any graph
(``fleet check`` of a 100 000-agent file answers in the time ``tomllib``
takes to read it, about 4 s for 7.7 MB).

Each agent also owns its robot's Pinocchio data, about
:data:`~fleet.robot.urdf_file.DATA_BYTES_PER_DOF3` nv³ bytes per copy and
:data:`DATA_COPIES` copies (measured: TIAGo dual, nv = 101, 46 MB per copy):
negligible for arms (UR5: 14 kB) but 100 TIAGo duals would take about 13 GB.
:func:`check_robot_memory` estimates it from the URDFs' joints before any
model is built and refuses fleets over :data:`MAX_ROBOT_BYTES`.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections import Counter

from ..errors import FleetError, ScenarioError
from ..robot import catalog
from ..robot.urdf_file import DATA_BYTES_PER_DOF3, read_urdf

MAX_AGENTS = 2000  # 5 dense 2000 x 2000 arrays: 160 MB; validation about 16 s
DENSE_MATRICES = 5  # N x N float64 arrays alive at once while a fleet is built
SECONDS_PER_AGENT = 0.008  # [s] validation per agent, measured (3000 point masses: 24 s)
MAX_ROBOT_BYTES = 4e9  # refuse fleets whose Pinocchio data would take more [bytes]
DATA_COPIES = 2  # pinocchio.Data per agent (the model's and its zero-gravity copy's)
_JOINT_NV = {"revolute": 1, "continuous": 1, "prismatic": 1, "planar": 3, "floating": 6}


def estimate(n_agents: int) -> tuple[float, float]:
    """(bytes of the dense N x N arrays, seconds of validation) for a fleet of ``n_agents``."""
    return DENSE_MATRICES * 8.0 * n_agents**2, SECONDS_PER_AGENT * n_agents


def check_fleet_size(raw, source: str | None) -> None:
    """Refuse a raw scenario table with more than :data:`MAX_AGENTS` ``[[agents]]``.

    Raises:
        ScenarioError: at key ``agents``, with the memory and time estimates.
    """
    agents = raw.get("agents") if isinstance(raw, dict) else None
    if not isinstance(agents, list) or len(agents) <= MAX_AGENTS:
        return
    n = len(agents)
    memory, seconds = estimate(n)
    raise ScenarioError(
        f"{n} agents are more than fleet supports (at most {MAX_AGENTS}): the fleet's dense N x N "
        f"graph arrays alone would take about {memory / 1e9:.3g} GB and validating it about "
        f"{seconds:.0f} s; use at most {MAX_AGENTS} agents",
        source=source,
        key="agents",
    )


def urdf_dof(root: ET.Element, locked=()) -> int:
    """Degrees of freedom of a parsed URDF, from its ``<joint type>``, without the ``locked`` joints."""
    locked = set(locked)
    return sum(_JOINT_NV.get(j.get("type", ""), 0) for j in root.findall("joint") if j.get("name") not in locked)


def check_robot_memory(sc) -> None:
    """Refuse a scenario whose agents' Pinocchio data would exceed :data:`MAX_ROBOT_BYTES`.

    Reads each distinct URDF once (a robot that cannot be resolved or read is
    skipped here: loading it reports the problem with its key path).

    Raises:
        ScenarioError: at key ``agents``, naming the robot, its nv and the estimate.
    """
    kinds = Counter((a.robot, tuple(a.locked_joints)) for a in sc.cfg.agents)
    total, worst = 0.0, None
    for (robot, locked), count in kinds.items():
        try:
            root, _ = read_urdf(catalog.resolve(robot).urdf)
        except FleetError:
            continue
        nv = urdf_dof(root, locked)
        need = count * DATA_COPIES * DATA_BYTES_PER_DOF3 * float(nv) ** 3
        total += need
        if worst is None or need > worst[0]:
            worst = (need, robot, nv, count)
    if total > MAX_ROBOT_BYTES and worst is not None:
        _, robot, nv, count = worst
        raise sc.error(
            "agents",
            f"the fleet's robot models would take about {total / 1e9:.3g} GB (limit {MAX_ROBOT_BYTES / 1e9:.0f} GB), "
            f"mostly {count} agents of robot '{robot}' with nv = {nv} (about {DATA_COPIES} x "
            f"{DATA_BYTES_PER_DOF3} nv^3 bytes each); use fewer agents, lock joints or a smaller robot",
        )
