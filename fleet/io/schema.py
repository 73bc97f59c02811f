"""The scenario file schema: frozen pydantic models, one per TOML table.

Every key is documented in ``docs/scenarios.md``. Unknown keys, wrong types,
non-finite or out-of-range numbers are rejected when a scenario is built
(``extra="forbid"``, ``strict=True``, ``allow_inf_nan=False``); nothing in a
scenario is ever evaluated as code.
"""

from __future__ import annotations

import re
from typing import Annotated, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    model_validator,
)

from .cell_schema import JointLimitsCfg, ObstacleCfg, SelfCollisionCfg

Number = float  # strict mode still accepts TOML integers for floats
Vector = list[float]

#: Agent names (docs/scenarios.md): they become Meshcat paths, figure legends, table
#: columns and parts of messages, so '/', spaces, '$' and control characters are out.
AGENT_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")


def _agent_name(name: str) -> str:
    if not AGENT_NAME.fullmatch(name):
        raise ValueError(
            "an agent name is 1 to 64 ASCII letters, digits, '_', '-' or '.', "
            "starting with a letter, a digit or '_' (e.g. a1, ur5_left)"
        )
    return name


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class SimulationCfg(Section):
    duration: PositiveFloat = 20.0  # [s]
    dt: PositiveFloat = 1e-3  # [s] integration step
    integrator: Literal["rk4", "semi_implicit_euler", "scipy"] = "rk4"
    record_dt: PositiveFloat = 0.01  # [s] spacing of the saved samples
    control_rate: NonNegativeFloat = 0.0  # [Hz]; 0: continuous-time controller
    divergence_limit: PositiveFloat = 1e6  # a run whose |q|, |q̇| or |δ| exceeds this has diverged
    seed: NonNegativeInt = 0  # seeds pulse disturbances without their own seed
    rtol: PositiveFloat = 1e-8  # scipy integrator only
    atol: PositiveFloat = 1e-8  # scipy integrator only
    method: Literal["DOP853", "RK45", "Radau", "LSODA"] = "DOP853"  # scipy integrator only
    engine: Literal["pinocchio", "mujoco"] = "pinocchio"  # who integrates the plant (mujoco: fleet[mujoco])


class PathCfg(Section):
    """A moving master target (``[formation.path]``, fleet/controller/target.py)."""

    waypoints: list[Vector] = Field(min_length=2)  # [[t, x1..xm], ...]: t [s] strictly increasing
    interpolation: Literal["linear", "cubic"] = "linear"
    feedforward: bool = True  # add the feedforward of the target's velocity and acceleration


class FormationCfg(Section):
    space: Literal["joint", "task"] = "joint"
    target: Vector | None = None  # master target x*; default: zeros
    graph: Literal["path", "ring", "star", "complete"] = "path"
    edges: list[list[str]] | None = None  # replaces `graph` when given
    sensing_radius: PositiveFloat  # R
    avoidance_radius: PositiveFloat  # r
    avoid: Literal["all", "neighbors"] = "all"
    avoidance_gain: PositiveFloat = 1.0  # κ scaling every V_ij (1 = the paper)
    r_bar: PositiveFloat | None = None  # r̄ of bound (22); default d_V (fleet/theory.py distance_floor)
    path: PathCfg | None = None  # the master target moves along waypoints (replaces `target`)


class ControlCfg(Section):
    b: PositiveFloat  # damping
    k: PositiveFloat  # formation stiffness
    gravity_compensation: bool = True
    boundary_layer: NonNegativeFloat = 0.0  # ε of the robust term; 0 = the paper
    torque_limits: bool = False  # saturate at the URDF effort limits


Auto = Literal["auto"]


class ObserverCfg(Section):
    type: Literal["simple", "advanced", "none"] = "simple"
    s: PositiveFloat = 20.0  # simple observer gain
    L: Number | Vector | list[Vector] = 7.0  # advanced gain: scalar, diagonal, or matrix
    r: Literal["identity", "zero"] = "identity"  # advanced design function r(q)
    eta: PositiveFloat | Auto = "auto"  # simple: bound on ||e||
    omega: NonNegativeFloat | Auto = "auto"  # advanced: bound on ||ḋ||
    robust_gain: NonNegativeFloat | Auto = "auto"  # ρ of (14)
    filter_hz: NonNegativeFloat = 0.0  # [Hz] first-order low-pass on the applied d̂ (sampled runs); 0 = none


class ObserverOverride(Section):
    """Per-agent observer keys; unset keys come from the top-level [observer]."""

    type: Literal["simple", "advanced", "none"] | None = None
    s: PositiveFloat | None = None
    L: Number | Vector | list[Vector] | None = None
    r: Literal["identity", "zero"] | None = None
    eta: PositiveFloat | Auto | None = None
    omega: NonNegativeFloat | Auto | None = None
    robust_gain: NonNegativeFloat | Auto | None = None
    filter_hz: NonNegativeFloat | None = None


class SensingCfg(Section):
    """How the controller measures and drives the arms (``[sensing]``, sampled runs; docs/scenarios.md).

    The defaults are ideal: exact, fresh measurements and torques applied at once.
    """

    encoder_bits: NonNegativeInt = Field(default=0, le=64)  # q quantised to 2π/2^bits; 0 = exact
    position_noise: NonNegativeFloat = 0.0  # [rad or m] Gaussian σ on every measured joint position
    velocity: Literal["measured", "difference"] = "measured"  # q̇ from a sensor, or from position differences
    velocity_filter_hz: NonNegativeFloat = 0.0  # [Hz] first-order low-pass on the velocity; 0 = none
    velocity_noise: NonNegativeFloat = 0.0  # [rad/s or m/s] Gaussian σ on every measured joint velocity
    delay_ticks: NonNegativeInt = Field(default=0, le=100_000)  # measurements reach the controller this late
    torque_delay_ticks: NonNegativeInt = Field(default=0, le=100_000)  # torques reach the drives this late
    seed: NonNegativeInt = 0  # seeds the noise (agent i draws from the stream (seed, i))


class SensingOverride(Section):
    """Per-agent ``[agents.sensing]`` keys; unset keys come from the top-level ``[sensing]``."""

    encoder_bits: NonNegativeInt | None = Field(default=None, le=64)
    position_noise: NonNegativeFloat | None = None
    velocity: Literal["measured", "difference"] | None = None
    velocity_filter_hz: NonNegativeFloat | None = None
    velocity_noise: NonNegativeFloat | None = None
    delay_ticks: NonNegativeInt | None = Field(default=None, le=100_000)
    torque_delay_ticks: NonNegativeInt | None = Field(default=None, le=100_000)
    seed: NonNegativeInt | None = None


class SupervisorCfg(Section):
    """The sampled controller's supervisor (``[supervisor]``; docs/controller.md, docs/scenarios.md)."""

    max_velocity: PositiveFloat | None = None  # [rad/s or m/s] every joint; default: the URDF velocity limits
    jump_margin: NonNegativeFloat | None = None  # [rad or m] Δ_jump of the jump test; default 0.05
    limit_margin: NonNegativeFloat | None = None  # [rad or m] beyond its URDF limits a joint latches; default 0.1


class SupervisorOverride(Section):
    """Per-agent ``[agents.supervisor]``: this agent's velocity bound (a number, or one per joint)."""

    max_velocity: PositiveFloat | Vector | None = None


class ConstantCfg(Section):
    type: Literal["constant"]
    value: Number | Vector


class PulsesCfg(Section):
    type: Literal["pulses"]
    low: Number
    high: Number
    period: PositiveFloat  # [s]
    seed: NonNegativeInt | None = None  # default: simulation.seed (same seed => the same signal)
    start: NonNegativeFloat = 0.0


class SineCfg(Section):
    type: Literal["sine"]
    amplitude: Number | Vector
    frequency: Number | Vector  # [rad/s]
    phase: Number | Vector = 0.0  # [rad]


DisturbanceTerm = Annotated[ConstantCfg | PulsesCfg | SineCfg, Field(discriminator="type")]


class BaseCfg(Section):
    position: Vector = [0.0, 0.0, 0.0]  # [m]
    rpy: Vector | None = None  # [rad]
    quaternion: Vector | None = None  # (x, y, z, w)
    rotation: list[Vector] | None = None  # 3x3 matrix

    @model_validator(mode="after")
    def _one_orientation(self):
        given = [k for k in ("rpy", "quaternion", "rotation") if getattr(self, k) is not None]
        if len(given) > 1:
            raise ValueError(f"give at most one of rpy, quaternion, rotation (got {', '.join(given)})")
        return self


class PayloadCfg(Section):
    """A rigid payload at a frame of the plant (unknown to the controller)."""

    frame: str = Field(min_length=1)
    mass: PositiveFloat  # [kg]
    com: Vector = [0.0, 0.0, 0.0]  # [m] centre of mass in the frame's axes
    inertia: Vector | list[Vector] = [0.0, 0.0, 0.0]  # [kg m^2] about the com: diagonal or 3x3


class FrictionCfg(Section):
    """Joint friction of the plant: viscous q̇ + coulomb tanh(q̇ / smoothing)."""

    viscous: Number | Vector = 0.0  # [N m s/rad], >= 0: one for all joints or one per joint
    coulomb: Number | Vector = 0.0  # [N m], >= 0 (checked with the robot's nv in fleet.robot.model_error)
    smoothing: PositiveFloat = 0.01  # [rad/s]


class PlantCfg(Section):
    """Model error: how the plant differs from the controller's nominal robot (docs/scenarios.md)."""

    robot: str | None = Field(default=None, min_length=1)  # another URDF/name, same joints
    payload: PayloadCfg | None = None
    mass_scale: PositiveFloat | dict[str, PositiveFloat] | None = None  # all links, or per link
    armature: NonNegativeFloat | Vector | None = None  # the plant's own armature
    friction: FrictionCfg | None = None


class AgentCfg(Section):
    name: Annotated[str, AfterValidator(_agent_name)]
    robot: str = Field(min_length=1)
    q0: Vector | None = None  # default: the robot's neutral configuration
    v0: Vector | None = None  # default: zeros
    offset: Vector | None = None  # formation offset c_i; default zeros
    frame: str | None = None  # tracked frame (task space); default the end effector
    points: list[str] = []  # extra avoidance frames (task space)
    base: BaseCfg | None = None
    locked_joints: list[str] = []
    armature: NonNegativeFloat | Vector | None = None
    disturbance: list[DisturbanceTerm] | None = None  # replaces the top-level list
    observer: ObserverOverride | None = None
    d_hat0: Vector | None = None
    plant: PlantCfg | None = None  # model error of this agent's plant (default: the nominal robot)
    sensing: SensingOverride | None = None  # this agent's measurement chain (default: [sensing])
    supervisor: SupervisorOverride | None = None  # this agent's velocity bound (default: [supervisor])


class BodyPairCfg(Section):
    """Per-pair body avoidance keys (``[[bodies.pairs]]``); unset keys come from ``[bodies]``."""

    agents: list[str] = Field(min_length=2, max_length=2)  # two agent names
    bodies: list[str] | None = Field(default=None, min_length=2, max_length=2)  # one body of each; default all
    sensing_radius: PositiveFloat | None = None  # R_body [m]
    avoidance_radius: PositiveFloat | None = None  # r_body [m]
    gain: PositiveFloat | None = None  # κ_body
    enabled: bool = True  # false: the pair neither avoids nor is checked


class BodiesCfg(Section):
    """Avoidance between the robots' bodies (``[bodies]``, docs/bodies.md)."""

    enabled: bool = True
    sensing_radius: PositiveFloat  # R_body [m]
    avoidance_radius: PositiveFloat  # r_body [m], < R_body
    gain: PositiveFloat = 1.0  # κ_body scaling every body V_ab
    shape: Literal["capsule", "convex"] = "capsule"  # stand-ins for the URDF bodies
    link_radius: PositiveFloat = 0.05  # [m] capsules on link segments of a URDF without geometry
    agents: list[str] | None = None  # agents whose bodies take part; default every agent
    pairs: list[BodyPairCfg] = []


class ScenarioCfg(Section):
    name: str | None = None
    description: str = ""
    length_unit: str = "m"
    simulation: SimulationCfg = SimulationCfg()
    formation: FormationCfg
    control: ControlCfg
    observer: ObserverCfg = ObserverCfg()
    disturbance: list[DisturbanceTerm] = []  # default for every agent (terms add up)
    agents: list[AgentCfg] = Field(min_length=1)
    bodies: BodiesCfg | None = None  # body avoidance; default off
    obstacles: list[ObstacleCfg] = []  # static obstacles of the cell (docs/cell.md)
    self_collision: SelfCollisionCfg | None = None  # each robot's own links; default off
    joint_limits: JointLimitsCfg | None = None  # joint-limit barriers; default off
    sensing: SensingCfg | None = None  # measurement and actuation chain (sampled runs); default ideal
    supervisor: SupervisorCfg | None = None  # the sampled controller's supervisor; default its constants
