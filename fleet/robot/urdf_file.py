"""Reading a URDF file with bounded cost, before Pinocchio parses it.

Limits (documented in ``docs/scenarios.md``), each refused with a
:class:`~fleet.errors.RobotError` naming the file:

- a regular file of at most :data:`MAX_URDF_BYTES` bytes (a FIFO, ``/dev/zero``
  or a huge file would hang or fill the memory; see :mod:`fleet.io.input_files`);
- well-formed XML with a ``<robot>`` root (expat refuses entity-expansion bombs);
- at most :data:`MAX_URDF_LINKS` ``<link>`` and as many ``<joint>`` elements.
  Pinocchio's URDF parser looks frames up by name in a list, so its time grows
  as the square of the number of links (measured: 4000 links 0.5 s, 16 000
  links 4.8 s), and a chain of about 4000 links overflows its recursion (a
  segmentation fault). Every robot of example-robot-data has fewer than 300;
- at most :data:`MAX_DOF` degrees of freedom, checked on the parsed model
  before any ``pinocchio.Data`` exists: a Data takes about 64 nv^3 bytes
  (measured: nv = 100: 68 MB, nv = 300: 1.7 GB, nv = 500: 7.8 GB) and fleet
  keeps up to three per agent. The largest example-robot-data model, TIAGo
  dual, has nv = 101.

The model is built from the XML that was checked (``ET.tostring`` of the
parsed tree), never by reopening the path.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pinocchio as pin

from ..errors import RobotError
from ..io.input_files import read_regular_file

MAX_URDF_BYTES = 10_000_000  # [bytes]
MAX_URDF_LINKS = 1000
MAX_DOF = 128
DATA_BYTES_PER_DOF3 = 64  # a pinocchio.Data takes about this many bytes times nv^3


def read_urdf(path: str | Path) -> tuple[ET.Element, str]:
    """The parsed ``<robot>`` element of a URDF file and its XML text for Pinocchio.

    Raises:
        RobotError: not a regular file, too large, not XML, no ``<robot>`` root,
            or more than :data:`MAX_URDF_LINKS` links or joints.
    """
    data = read_regular_file(
        path,
        max_bytes=MAX_URDF_BYTES,
        what="a URDF",
        error=lambda msg: RobotError(f"URDF file '{path}': {msg}"),
    )
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise RobotError(f"URDF file '{path}' is not valid XML: {exc}") from None
    if root.tag != "robot":
        raise RobotError(f"URDF file '{path}' has root element <{root.tag}>, expected <robot>")
    for tag in ("link", "joint"):
        n = len(root.findall(tag))
        if n > MAX_URDF_LINKS:
            raise RobotError(
                f"URDF file '{path}' has {n} <{tag}> elements; at most {MAX_URDF_LINKS} are supported "
                "(Pinocchio's parse time grows as their square)"
            )
    return root, ET.tostring(root, encoding="unicode")


def check_dof(model: pin.Model, path: str | Path) -> None:
    """Refuse a model with more than :data:`MAX_DOF` degrees of freedom, with the memory it would take."""
    if model.nv > MAX_DOF:
        gb = DATA_BYTES_PER_DOF3 * model.nv**3 / 1e9
        raise RobotError(
            f"URDF file '{path}' has {model.nv} degrees of freedom; at most {MAX_DOF} are supported "
            f"(Pinocchio's data for it would take about {gb:.3g} GB per copy); use a smaller model"
        )
