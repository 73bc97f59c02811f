"""The files a sweep's runs read besides the scenario: robot URDFs and their meshes, hashed.

A sweep resumed after a robot's URDF changed (a link mass doubled) would keep
the old rows beside the new ones: one table, two models. The sweep's
definition (:meth:`fleet.sweep.plan.SweepSpec.definition`) therefore records
the SHA-256 of the bytes of every URDF its fleet loads (nominal and plant
robots) and of every collision and visual mesh those URDFs name; a rerun whose
files hash differently is refused, naming the files (:mod:`fleet.sweep.table`).

The fleet is the one the scenario with its ``--set`` items builds; a
``--vary`` value that names a URDF file is hashed too, with its meshes.
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from pathlib import Path

from ..errors import FleetError
from ..io.input_files import read_regular_file
from ..robot.mesh_files import MAX_MESH_BYTES

MAX_URDF_BYTES = 50_000_000  # [bytes] as the robot loader allows at most


def _sha256(path: Path, cap: int) -> str:
    """The SHA-256 of a file's bytes, or ``"unreadable"`` (a missing mesh is a state too)."""
    try:
        data = read_regular_file(path, max_bytes=cap, what="an input", error=FleetError)
    except FleetError:
        return "unreadable"
    return hashlib.sha256(data).hexdigest()


def urdf_inputs(urdf: str | Path) -> dict[str, str]:
    """{path: sha256} of a URDF and every mesh it names (visual and collision, resolved)."""
    from ..robot.meshes import mesh_refs

    urdf = Path(urdf).resolve()
    out = {str(urdf): _sha256(urdf, MAX_URDF_BYTES)}
    for element in ("visual", "collision"):
        try:
            refs = mesh_refs(urdf, element=element)
        except (OSError, ET.ParseError):
            continue
        for m in refs:
            if m.path is not None:
                out[str(m.path.resolve())] = _sha256(m.path.resolve(), MAX_MESH_BYTES)
    return out


def fleet_inputs(system, extra_values=()) -> dict[str, str]:
    """{path: sha256} of every robot file of ``system``'s agents (nominal and plant) and of every
    ``extra_values`` item that names an existing ``.urdf`` file; sorted by path."""
    urdfs = {str(a.robot.source.urdf) for a in system.agents}
    urdfs |= {str(a.plant.source.urdf) for a in system.agents if a.plant is not None}
    for v in extra_values:
        if isinstance(v, str) and v.endswith(".urdf") and Path(v).is_file():
            urdfs.add(v)
    out: dict[str, str] = {}
    for u in sorted(urdfs):
        out.update(urdf_inputs(u))
    return dict(sorted(out.items()))
