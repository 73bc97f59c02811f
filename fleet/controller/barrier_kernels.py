"""The kinematics copies, the cell's barriers and the law in one compiled call (:meth:`FleetLaw.evaluate`).

Imported only when a law's cell barriers are bound to its kinematics pass
(:meth:`fleet.bodies.cell.CellBarriers.bind_pass`): the same three kernels as their own calls, in order
— :func:`fleet.robot.world_kinematics.gather`, :func:`fleet.bodies.cell_kernel.cell_forces` (its forces
into the law's ``EXT``), :func:`fleet.controller.kernels.control` — with one dispatch instead of three.
Numba caches this call keyed on this file only: change it too when a kernel it inlines changes
(see :mod:`fleet.bodies.cell_kernel`).
"""

from __future__ import annotations

import numba

from ..bodies.cell_kernel import cell_forces
from ..robot.world_kinematics import gather
from .kernels import control_bound


@numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)
def measured_cell_control(kin, cell, b, pi, pj, saturated, which):  # pragma: no cover - compiled
    """``(closest pair distance, limits within their barrier)``: gather (``kin``), the cell (``cell``), the law
    (``b``, as :func:`fleet.controller.kernels.control_bound`), every argument bound in its structref."""
    gather(*kin.args)
    act = cell_forces(*cell.args)
    return control_bound(b, pi, pj, saturated, which), act
