r"""The measurement and actuation chain of a sampled run: how the controller sees and drives the arms.

Between the plant's true state and :class:`~fleet.controller.controller.FleetController` a real
cell has encoders, noise, velocity estimation and delays. Per agent and per control tick k
(period h [s]), for every joint coordinate θ (a joint's position; for a continuous joint, whose
q holds (cos θ, sin θ), the angle θ = atan2(sin, cos)):

1. noise and resolution: θ_m = Δ · round((θ + w) / Δ) with w ~ N(0, σ_p²) (``position_noise``)
   and the encoder quantum Δ = 2π / 2^bits [rad] (``encoder_bits``; 0 = exact). For a prismatic
   joint Δ = (upper − lower) / 2^bits [m]: a linear encoder of that many bits over the joint's
   travel (1 m of travel when the URDF gives no finite limits). A continuous joint's angle is
   quantised, not its (cos, sin) pair; the controller gets (cos θ_m, sin θ_m).
2. velocity (``velocity``): ``"measured"``, u = q̇ + n, or ``"difference"``,
   u = (θ_m,k − θ_m,k−1) / h + n (a continuous joint's difference wrapped into (−π, π]);
   n ~ N(0, σ_v²) (``velocity_noise``). Then a first-order low-pass at f_c [Hz]
   (``velocity_filter_hz``; 0 = none), the exact discretisation of v̇_f = 2π f_c (u − v_f):
   v_f,k = v_f,k−1 + α (u_k − v_f,k−1), α = 1 − exp(−2π f_c h).
3. delay: the controller receives at tick k the measurement made at tick k − ``delay_ticks``;
   the drives apply at tick k the torque commanded at tick k − ``torque_delay_ticks``.

At :meth:`SensingChain.reset` the chain starts from the initial state: the delay line holds the
first measurement, the differences start from the first quantised position and the filter from
the initial velocity; until the first command comes through the torque delay, the drives apply
the first command (as if the controller had been running before t = 0).
Agent i draws its noise from ``numpy.random.default_rng((seed, i))``: the same scenario gives
the same noise. With the defaults (:attr:`SensingSpec.ideal`) the chain is the identity and the
sampled loop bypasses it, so every result without ``[sensing]`` is unchanged.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..robot.joint_coordinates import joint_coordinates


@dataclass(frozen=True)
class SensingSpec:
    """One agent's measurement and actuation chain (the ``[sensing]`` keys, docs/scenarios.md)."""

    encoder_bits: int = 0
    position_noise: float = 0.0  # [rad or m]
    velocity: str = "measured"  # "measured" | "difference"
    velocity_filter_hz: float = 0.0  # [Hz]
    velocity_noise: float = 0.0  # [rad/s or m/s]
    delay_ticks: int = 0
    torque_delay_ticks: int = 0
    seed: int = 0

    @property
    def ideal(self) -> bool:
        """True when the chain is the identity: exact, fresh measurements and torques applied at once."""
        return (self.encoder_bits == 0 and self.position_noise == 0 and self.velocity == "measured"
                and self.velocity_filter_hz == 0 and self.velocity_noise == 0 and self.delay_ticks == 0
                and self.torque_delay_ticks == 0)

    def filter_alpha(self, h: float) -> float:
        """α = 1 − exp(−2π f_c h) of the velocity filter at tick h [s] (1: no filter)."""
        return 1.0 - math.exp(-2 * math.pi * self.velocity_filter_hz * h) if self.velocity_filter_hz > 0 else 1.0

    def latency(self, h: float) -> float:
        r"""The loop latency [s] this chain adds to a controller ticking every h [s].

        T = (delay_ticks + torque_delay_ticks) h + h/2 (the zero-order hold) + h/2 (a backward
        difference estimates q̇ at the middle of the tick, ``velocity = "difference"`` only);
        the filter's lag 1/(2π f_c) is kept apart (:func:`fleet.controller.latency.phase_margin`
        treats it as the first-order lag it is).
        """
        diff = 0.5 * h if self.velocity == "difference" else 0.0
        return (self.delay_ticks + self.torque_delay_ticks) * h + 0.5 * h + diff

    def describe(self) -> str:
        """One line for messages and the summary."""
        parts = [f"{self.encoder_bits}-bit encoders" if self.encoder_bits else "exact positions"]
        if self.position_noise:
            parts.append(f"position noise {self.position_noise:g}")
        vel = "velocity from differences" if self.velocity == "difference" else "measured velocity"
        if self.velocity_filter_hz:
            vel += f" filtered at {self.velocity_filter_hz:g} Hz"
        parts.append(vel)
        if self.velocity_noise:
            parts.append(f"velocity noise {self.velocity_noise:g}")
        parts.append(f"delays {self.delay_ticks} + {self.torque_delay_ticks} ticks (measurement + torque)")
        return ", ".join(parts)


class AgentChain:
    """One agent's chain (see the module docstring). ``robot``: the plant's robot (its joint structure)."""

    def __init__(self, spec: SensingSpec, robot, h: float, index: int):
        self.spec, self.h, self.robot = spec, float(h), robot
        self.qi, self.cont, prism = joint_coordinates(robot.model)
        self.nq, self.nv = robot.nq, robot.nv
        self.quantum = np.zeros(self.nv)
        if spec.encoder_bits:
            travel = np.asarray(robot.upper_position_limit, float) - np.asarray(robot.lower_position_limit, float)
            travel = travel[self.qi] if len(travel) == self.nq else np.ones(self.nv)
            travel = np.where(np.isfinite(travel) & (travel > 0), travel, 1.0)
            self.quantum = np.where(prism, travel, 2 * math.pi) / 2.0**spec.encoder_bits
        self.alpha = spec.filter_alpha(h)
        self.rng = np.random.default_rng((spec.seed, index))
        self.prev = np.zeros(self.nv)
        self.vf = np.zeros(self.nv)
        self.queue: deque = deque(maxlen=spec.delay_ticks + 1)
        self.torques: deque = deque(maxlen=spec.torque_delay_ticks + 1)

    def angles(self, q: np.ndarray) -> np.ndarray:
        """θ (nv,) of a configuration q (nq,) (:meth:`fleet.robot.robot.Robot.angles_from_q`)."""
        return self.robot.angles_from_q(q)

    def configuration(self, th: np.ndarray) -> np.ndarray:
        """q (nq,) of joint coordinates θ (nv,) (:meth:`fleet.robot.robot.Robot.q_from_angles`)."""
        return self.robot.q_from_angles(th)

    def read_positions(self, q: np.ndarray) -> np.ndarray:
        """θ_m: noisy, quantised joint coordinates (nv,)."""
        th = self.angles(q)
        if self.spec.position_noise:
            th = th + self.spec.position_noise * self.rng.standard_normal(self.nv)
        dq = self.quantum
        if self.spec.encoder_bits:
            th = np.round(th / dq) * dq
        return th

    def reset(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = self.read_positions(q)
        self.prev, self.vf = th, np.array(v, dtype=float)
        first = (self.configuration(th), self.vf.copy())
        self.queue.clear()
        self.queue.extend([first] * (self.spec.delay_ticks + 1))
        self.torques.clear()
        return first

    def measure(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the controller receives this tick (delayed), from the true q (nq,), q̇ (nv,)."""
        spec = self.spec
        th = self.read_positions(q)
        if spec.velocity == "difference":
            d = th - self.prev
            c = self.cont
            if c.any():
                d[c] = (d[c] + math.pi) % (2 * math.pi) - math.pi
            u = d / self.h
        else:
            u = np.array(v, dtype=float)
        self.prev = th
        if spec.velocity_noise:
            u = u + spec.velocity_noise * self.rng.standard_normal(self.nv)
        self.vf = self.vf + self.alpha * (u - self.vf)
        self.queue.append((self.configuration(th), self.vf.copy()))
        return self.queue[0]

    def actuate(self, tau: np.ndarray) -> np.ndarray:
        """The torque the drives apply this tick, given the one commanded now (nv,)."""
        if not self.torques:
            self.torques.extend([np.array(tau, dtype=float)] * (self.spec.torque_delay_ticks + 1))
        else:
            self.torques.append(np.array(tau, dtype=float))
        return self.torques[0]


class SensingChain:
    """The chains of a fleet: ``reset``, then per tick ``measure`` and ``actuate`` (lists per agent)."""

    def __init__(self, specs: Sequence[SensingSpec], robots: Sequence, h: float):
        self.specs = tuple(specs)
        self.agents = [AgentChain(s, rb, h, i) for i, (s, rb) in enumerate(zip(specs, robots, strict=True))]

    @property
    def ideal(self) -> bool:
        return all(s.ideal for s in self.specs)

    def reset(self, qs, vs) -> tuple[list[np.ndarray], list[np.ndarray]]:
        out = [c.reset(np.asarray(q), np.asarray(v)) for c, q, v in zip(self.agents, qs, vs, strict=True)]
        return [o[0] for o in out], [o[1] for o in out]

    def measure(self, qs, vs) -> tuple[list[np.ndarray], list[np.ndarray]]:
        out = [c.measure(np.asarray(q), np.asarray(v)) for c, q, v in zip(self.agents, qs, vs, strict=True)]
        return [o[0] for o in out], [o[1] for o in out]

    def actuate(self, taus) -> list[np.ndarray]:
        return [c.actuate(t) for c, t in zip(self.agents, taus, strict=True)]

