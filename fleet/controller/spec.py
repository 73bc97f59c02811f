r"""The fleet as the controller knows it: a frozen, validated description built from a scenario.

:class:`FleetSpec` holds what a controller on a real cell is given and nothing of the plant:
per agent (:class:`AgentSpec`) the *nominal* robot at its base (frames, locked joints,
armature), the tracked frame and extra avoidance frames, the initial state it is reset to,
the formation offset, the observer and its initial estimate d̂_0, the robust gain ρ_i; for
the fleet the communication graph, the gains of (14), the formation (:class:`FormationSpec`),
the body avoidance, and one :class:`~fleet.controller.layout.Layout` computed once.
The true robots, disturbances and friction are the plant's (:class:`fleet.plant.spec.PlantSpec`).

Built by :func:`fleet.io.fleet_spec.build_fleet_spec`; read by :class:`~fleet.controller.law.FleetLaw`
and :class:`~fleet.controller.controller.FleetController`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..arrays import readonly
from ..mathematics.graph import CommunicationGraph
from ..mathematics.observers import Observer
from ..robot.robot import Robot
from .gains import ControlGains
from .layout import Layout

if TYPE_CHECKING:
    from ..bodies.avoidance import BodyAvoidance
    from ..bodies.cell import CellBarriers
    from .target import TargetPath


@dataclass(frozen=True)
class FormationSpec:
    """Where the formation lives and how agents avoid each other.

    Attributes:
        space: ``"joint"`` (x_i = q_i) or ``"task"`` (x_i = world frame position).
        target: master target x*, shape (m,).
        sensing_radius: R [m], > r.
        avoidance_radius: r [m], > 0.
        avoid: ``"all"`` pairs (default; what (18) needs) or ``"neighbors"`` ((14) literally).
        avoidance_gain: κ > 0 multiplying every V_ij (1 in the paper). Scaling the
            potential keeps (18)-(19) intact and lets task-space fleets in metres
            balance repulsion against the formation stiffness.
        path: the master's moving target (:class:`fleet.controller.target.TargetPath`: x*(t), ẋ*, ẍ*), or
            None for the fixed ``target`` (with a path, ``target`` is where it starts).
        feedforward: with a path, add the feedforward of the target's motion (:mod:`fleet.controller.target`).
    """

    space: str
    target: np.ndarray
    sensing_radius: float
    avoidance_radius: float
    avoid: str = "all"
    avoidance_gain: float = 1.0
    path: TargetPath | None = None
    feedforward: bool = True


@dataclass(frozen=True, eq=False)
class AgentSpec:
    """One fleet member as the controller knows it.

    Attributes:
        name: unique agent name.
        robot: the nominal robot (with its base placement, locked joints, armature).
        frame: tracked frame (task space); ignored in joint space.
        extra_frames: further frames kept at least r from other agents' points.
        q0: initial configuration, shape (nq,).
        v0: initial velocity, shape (nv,).
        offset: formation offset c_i, shape (m,).
        observer: the agent's disturbance observer.
        robust_gain: ρ_i of (14) (η_i or c_i ω_i, or as given).
        error_bound: the theory's bound on ||e_i|| after the transient (None if unknown).
        d_hat0: initial estimate, shape (nv,) (the paper: 0).
    """

    name: str
    robot: Robot
    frame: str
    extra_frames: tuple[str, ...]
    q0: np.ndarray
    v0: np.ndarray
    offset: np.ndarray
    observer: Observer
    robust_gain: float
    error_bound: float | None
    d_hat0: np.ndarray

    def __post_init__(self) -> None:
        for key in ("q0", "v0", "offset", "d_hat0"):
            object.__setattr__(self, key, readonly(getattr(self, key)))

    @property
    def nq(self) -> int:
        return self.robot.nq

    @property
    def nv(self) -> int:
        return self.robot.nv

    @property
    def frame_ids(self) -> tuple[int, ...]:
        """Frame ids of the tracked frame followed by the extra frames."""
        return tuple(self.robot.frame_id(f) for f in (self.frame, *self.extra_frames))


@dataclass(frozen=True, eq=False)
class FleetSpec:
    """The fleet as the controller knows it (module docstring).

    Attributes:
        agents: the agents' :class:`AgentSpec`.
        graph: the communication graph.
        gains: the gains of (14).
        formation: the formation and avoidance radii.
        bodies: body avoidance (:class:`fleet.bodies.BodyAvoidance`), the cell's barriers composed with it
            (:class:`fleet.bodies.cell.CellBarriers`: obstacles, own links, joint limits), or None.
        layout: the agents' :class:`~fleet.controller.layout.Layout` (computed here, once).
        laplacian: graph Laplacian 𝓛, (N, N), read-only.
        allowed: (N, N) bool mask of the pairs that avoid each other (``avoid = "neighbors"``), or None.
    """

    agents: tuple[AgentSpec, ...]
    graph: CommunicationGraph
    gains: ControlGains
    formation: FormationSpec
    bodies: BodyAvoidance | CellBarriers | None = None
    layout: Layout = field(init=False)
    laplacian: np.ndarray = field(init=False)
    allowed: np.ndarray | None = field(init=False)

    def __post_init__(self) -> None:
        agents = tuple(self.agents)
        object.__setattr__(self, "agents", agents)
        joint = self.joint_space
        points = [1 if joint else 1 + len(a.extra_frames) for a in agents]
        object.__setattr__(self, "layout", Layout.build([a.nq for a in agents], [a.nv for a in agents], points))
        object.__setattr__(self, "laplacian", readonly(self.graph.laplacian()))
        mask = None
        if self.formation.avoid == "neighbors":
            mask = np.array(self.graph.pair_mask(), dtype=bool)
            mask.setflags(write=False)
        object.__setattr__(self, "allowed", mask)

    @property
    def N(self) -> int:
        return len(self.agents)

    @property
    def joint_space(self) -> bool:
        return self.formation.space == "joint"

    @property
    def robots(self) -> tuple[Robot, ...]:
        """The nominal robots, one per agent."""
        return tuple(a.robot for a in self.agents)

    @property
    def offsets(self) -> np.ndarray:
        """Formation offsets c_i, (N, m)."""
        return np.array([a.offset for a in self.agents], dtype=float)
