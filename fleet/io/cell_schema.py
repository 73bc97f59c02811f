"""Scenario tables of the cell around the arms: ``[[obstacles]]``, ``[self_collision]``, ``[joint_limits]``.

Frozen pydantic models like the rest of :mod:`fleet.io.schema` (unknown keys, wrong
types and non-finite numbers are refused). Which size keys a shape needs is checked
here; everything that needs the robots (a start inside an obstacle's avoidance radius,
an SRDF path, a cell URDF) is checked in :mod:`fleet.bodies.cell_config`.
Every key is documented in ``docs/scenarios.md`` and ``docs/cell.md``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, model_validator

Vector = list[float]


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

#: Obstacle shapes (``obstacles[k].shape``) and the size keys each one needs.
OBSTACLE_SIZES: dict[str, tuple[str, ...]] = {
    "box": ("size",),
    "sphere": ("radius",),
    "cylinder": ("radius", "length"),
    "capsule": ("radius", "length"),
    "halfspace": ("normal",),
    "mesh": ("mesh",),
}
_SIZE_KEYS = ("size", "radius", "length", "normal", "mesh", "urdf")
#: Largest |length| [m] an obstacle's size, radius, length or position may have: a cell is metres across,
#: and the distance and barrier computations square lengths (1e200 m overflowed there).
MAX_LENGTH = 1e6


class ObstacleCfg(Section):
    """One static obstacle of the cell (``[[obstacles]]``); unset radii and gain come from ``[bodies]``."""

    name: str = Field(min_length=1, max_length=64)
    shape: Literal["box", "sphere", "cylinder", "capsule", "halfspace", "mesh"] | None = None  # or urdf
    size: list[PositiveFloat] | None = Field(default=None, min_length=3, max_length=3)  # box [lx, ly, lz] [m]
    radius: PositiveFloat | None = None  # sphere, cylinder, capsule [m]
    length: PositiveFloat | None = None  # cylinder, capsule: along the local z [m]
    normal: Vector | None = Field(default=None, min_length=3, max_length=3)  # halfspace: outward normal
    mesh: str | None = Field(default=None, min_length=1)  # a mesh file; its convex hull is the obstacle
    urdf: str | None = Field(default=None, min_length=1)  # a cell URDF: its fixed links' collision geometry
    position: Vector = Field(default=[0.0, 0.0, 0.0], min_length=3, max_length=3)  # [m] world
    rpy: Vector = Field(default=[0.0, 0.0, 0.0], min_length=3, max_length=3)  # [rad] world
    sensing_radius: PositiveFloat | None = None  # R_obs [m]; default bodies.sensing_radius
    avoidance_radius: PositiveFloat | None = None  # r_obs [m]; default bodies.avoidance_radius
    gain: PositiveFloat | None = None  # κ_obs; default bodies.gain

    @model_validator(mode="after")
    def _sizes(self):
        if (self.shape is None) == (self.urdf is None):
            raise ValueError("give either shape (box, sphere, cylinder, capsule, halfspace, mesh) or urdf")
        need = OBSTACLE_SIZES[self.shape] if self.shape is not None else ("urdf",)
        shape = self.shape or "cell URDF"
        missing = [k for k in need if getattr(self, k) is None]
        if missing:
            raise ValueError(f"a {shape} needs {' and '.join(need)} (missing: {', '.join(missing)})")
        extra = [k for k in _SIZE_KEYS if k not in need and getattr(self, k) is not None]
        if extra:
            raise ValueError(f"a {shape} takes only {', '.join(need)}, not {', '.join(extra)}")
        for key in ("size", "radius", "length", "position"):
            v = getattr(self, key)
            if v is not None and max(map(abs, v if isinstance(v, list) else [v])) > MAX_LENGTH:
                raise ValueError(f"{key} = {v} [m] is out of range: an obstacle's size, radius, length and position "
                                 f"lie within ±{MAX_LENGTH:g} m (a cell is metres across; a halfspace is a floor)")
        if self.normal is not None and sum(x * x for x in self.normal) <= 0.0:
            raise ValueError("a halfspace normal must be a non-zero vector")
        return self


class SelfCollisionCfg(Section):
    """Avoidance between the bodies of one robot (``[self_collision]``); unset keys come from ``[bodies]``."""

    enabled: bool = True
    sensing_radius: PositiveFloat | None = None  # R_self [m]
    avoidance_radius: PositiveFloat | None = None  # r_self [m]
    gain: PositiveFloat | None = None  # κ_self
    srdf: str = Field(default="auto", min_length=1)  # "auto" | "none" | a path to an SRDF file


class JointLimitsCfg(Section):
    """Barriers keeping every bounded joint inside its URDF limits (``[joint_limits]``)."""

    enabled: bool = True
    margin: PositiveFloat = 0.2  # [rad or m] the barrier acts within clearance + margin of a limit
    clearance: PositiveFloat = 0.05  # [rad or m] the closest a joint may come to its limit
    gain: PositiveFloat = 1.0  # κ_lim [N·m or N per unit of V]
