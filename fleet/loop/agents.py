"""One member of a fleet: its robot, tracked frame, initial state, disturbance, observer."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..arrays import readonly
from ..mathematics.observers import Observer
from ..plant.disturbances import Disturbance
from ..robot.robot import Robot

if TYPE_CHECKING:
    from ..plant.plant import Friction


@dataclass(frozen=True, eq=False)
class Agent:
    """A fleet member.

    Attributes:
        name: unique agent name.
        robot: the robot (with its base placement).
        frame: tracked frame (task space); ignored in joint space.
        extra_frames: further frames kept at least r from other agents' points.
        q0: initial configuration, shape (nq,).
        v0: initial velocity, shape (nv,).
        offset: formation offset c_i, shape (m,).
        disturbance: d_i(t), of dimension nv.
        observer: the agent's disturbance observer.
        robust_gain: ρ_i of (14) (η_i or c_i ω_i, or as given).
        error_bound: the theory's bound on ||e_i|| after the transient (None if unknown).
        d_hat0: initial estimate, shape (nv,) (the paper: 0).
        plant: the robot as it really is (the plant), joints as ``robot``; None: ``robot``
            itself (no model error). Read it as :attr:`plant_robot`.
        friction: the plant's joint friction (:class:`fleet.plant.plant.Friction`) or None.
    """

    name: str
    robot: Robot
    frame: str
    extra_frames: tuple[str, ...]
    q0: np.ndarray
    v0: np.ndarray
    offset: np.ndarray
    disturbance: Disturbance
    observer: Observer
    robust_gain: float
    error_bound: float | None
    d_hat0: np.ndarray
    plant: Robot | None = None
    friction: Friction | None = None

    def __post_init__(self) -> None:
        for key in ("q0", "v0", "offset", "d_hat0"):
            object.__setattr__(self, key, readonly(getattr(self, key)))

    @property
    def plant_robot(self) -> Robot:
        """The plant's robot: :attr:`plant`, or the nominal :attr:`robot` without model error."""
        return self.plant if self.plant is not None else self.robot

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
