r"""The controller's supervisor: refuse what an arm cannot be, and hold the arms safely when it trips.

:class:`~fleet.controller.controller.FleetController` asks it at every tick, before the law sees a
measurement and after the law computed a torque. Per agent i with nominal robot i, tick period
h = t − t_good [s] since the last good measurement (q_good, q̇_good):

**Bad measurement** (not the arm's fault: a glitch, a dropped packet) when an entry of q or q̇
is not finite, or above :data:`MAX_ABS` in magnitude (no arm moves at 10⁶ rad/s), or a
continuous joint's (cos θ, sin θ) has a norm off 1 by more than :data:`UNIT_TOLERANCE` (nearer
pairs are normalised), or a joint coordinate jumps farther than the arm can move in one period,

.. math::  |\theta_j - \theta_{j,\mathrm{good}}| > \bar v_j\, h + \Delta_{\mathrm{jump}},

with v̄_j the URDF velocity limit (or ``max_velocity``; no jump check without either) and the
margin Δ_jump = ``jump_margin`` [rad or m], or a velocity |q̇_j| > :data:`VELOCITY_FACTOR` · v̄_j
(v = 10²⁰⁰ is finite, and would command 10²⁰¹ N·m of damping). That tick returns the safe torque at the last good
measurement; the observers are not advanced from it (they step from the last good tick to the
next good one), so one bad tick does not poison the next: the next good tick resumes the law.

**Fault** (the arm or the law): a torque of the law that is not finite, or a joint beyond its URDF
position limits by more than ``limit_margin`` [rad or m]. The supervisor latches: every later tick
returns the safe torque until :meth:`~fleet.controller.controller.FleetController.reset`.

**Safe torque**, per agent, always finite:

.. math::  \tau_\mathrm{safe} = \mathrm{clip}\big(g(q_\mathrm{good}) - b\,\dot q_\mathrm{good},\; \pm\tau_\max\big)

(gravity compensation with the law's damping b, at the last good measurement, clipped to the URDF
effort limits τ_max where they are finite). Each episode (a run of bad ticks, or a latch) is said
once: one :class:`Fault` in ``faults``, and one ``logging`` warning on the ``fleet.controller``
logger per agent and kind of trip until the next ``reset``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from ..errors import FleetError
from ..robot.joint_coordinates import joint_coordinates

LOG = logging.getLogger("fleet.controller")
MAX_ABS = 1e6  # |q|, |q̇| entries above this are not measurements
UNIT_TOLERANCE = 0.1  # a continuous joint's (cos, sin) pair must have a norm within 1 ± this
VELOCITY_FACTOR = 2.0  # |q̇_j| above this many times the velocity limit is not a measurement
JUMP_MARGIN = 0.05  # [rad or m] Δ_jump of the jump test (quantisation and noise stay far below)
LIMIT_MARGIN = 0.1  # [rad or m] how far beyond its URDF limits a joint may be before the latch
MAX_FAULTS = 1000  # faults kept in ``Supervisor.faults``


@dataclass(frozen=True)
class Fault:
    """One supervisor trip: when [s], which agent, why, and whether it latched."""

    time: float
    agent: str
    reason: str
    latched: bool

    def as_dict(self) -> dict:
        return {"time": self.time, "agent": self.agent, "reason": self.reason, "latched": self.latched}


class _AgentLimits:
    """What the supervisor knows of one agent's robot (joint layout, limits, gravity)."""

    def __init__(self, name: str, robot, max_velocity, limit_margin: float):
        self.name, self.robot, self.nq, self.nv = name, robot, robot.nq, robot.nv
        self.qi: np.ndarray | None = None  # None: multi-dof joints, finite and magnitude checks only
        self.cont = np.zeros(0, dtype=bool)
        try:
            self.qi, self.cont, _ = joint_coordinates(robot.model)
        except ValueError:
            pass
        vel = np.asarray(robot.velocity_limit, float) if max_velocity is None else np.broadcast_to(
            np.asarray(max_velocity, float), (robot.nv,))
        self.vmax = np.where(np.isfinite(vel) & (vel > 0), vel, np.inf)
        eff = np.asarray(robot.effort_limit, float)
        self.tmax = np.where(np.isfinite(eff) & (eff > 0), eff, np.inf)
        lo, hi = np.asarray(robot.lower_position_limit, float), np.asarray(robot.upper_position_limit, float)
        self.lo: np.ndarray | None = None
        self.hi: np.ndarray | None = None
        if self.qi is not None and len(lo) == self.nq:
            lo, hi = lo[self.qi], hi[self.qi]
            ok = np.isfinite(lo) & np.isfinite(hi) & (hi > lo) & ~self.cont
            self.lo, self.hi = np.where(ok, lo - limit_margin, -np.inf), np.where(ok, hi + limit_margin, np.inf)

    def angles(self, q: np.ndarray) -> np.ndarray:
        if self.qi is None:
            raise ValueError("no joint coordinates for multi-dof joints")
        th = q[self.qi].astype(float)
        c = self.cont
        if c.any():
            th[c] = np.arctan2(q[self.qi[c] + 1], q[self.qi[c]])
        return th


class Supervisor:
    """Checks of one fleet's measurements and torques, and its safe torque (module docstring).

    Args:
        names: agent names.
        robots: the controller's nominal robots (the supervisor reads no plant).
        b: the law's joint damping [N m s/rad].
        max_velocity: per agent None (the URDF velocity limits) or a bound [rad/s or m/s] (scalar or (nv,)).
        jump_margin: Δ_jump [rad or m]. limit_margin: [rad or m].
    """

    def __init__(self, names, robots, b: float, max_velocity=None, jump_margin: float = JUMP_MARGIN,
                 limit_margin: float = LIMIT_MARGIN):
        mv = list(max_velocity) if isinstance(max_velocity, list | tuple) else [max_velocity] * len(robots)
        self.agents = [_AgentLimits(n, rb, v, limit_margin) for n, rb, v in zip(names, robots, mv, strict=True)]
        self.b, self.jump_margin = float(b), float(jump_margin)
        self.faults: list[Fault] = []
        self.trips = 0  # episodes, also those beyond MAX_FAULTS
        self._said: set = set()
        self.latched: Fault | None = None
        self._episode = False  # inside a run of bad ticks (said once)
        self.good: tuple[list[np.ndarray], list[np.ndarray]] | None = None
        self.t_good = math.nan

    # -------------------------------------------------------------- interface
    def start(self, t: float, qs, vs) -> None:
        """A new start (``reset``): clears the latch and takes (qs, vs) as the last good measurement."""
        self.latched, self._episode = None, False
        self._said = set()
        self.good, self.t_good = ([np.array(q, float) for q in qs], [np.array(v, float) for v in vs]), float(t)

    def screen(self, t: float, qs, vs) -> tuple[str, str] | None:
        """(agent, reason) when the measurement is bad (module docstring), else None; normalises
        near-unit (cos, sin) pairs of qs in place (qs: list of float arrays the caller owns)."""
        h = t - self.t_good
        for k, (a, q, v) in enumerate(zip(self.agents, qs, vs, strict=True)):
            why = self._bad(a, q, v, k, h)
            if why is not None:
                return a.name, why
        return None

    def accept(self, t: float, qs, vs) -> None:
        """A good tick: remember it, end a bad-tick episode."""
        self.good, self.t_good = ([np.array(q, float) for q in qs], [np.array(v, float) for v in vs]), float(t)
        self._episode = False

    def check_state(self, qs) -> tuple[str, str] | None:
        """(agent, reason) of a joint beyond its limits by more than the margin, else None."""
        for a, q in zip(self.agents, qs, strict=True):
            if a.lo is None or a.hi is None:
                continue
            th = a.angles(q)
            out = np.flatnonzero((th < a.lo) | (th > a.hi))
            if out.size:
                j = int(out[0])
                name = a.robot.joint_names[j]
                return a.name, (f"joint '{name}' at {th[j]:.4g} is beyond its limits "
                                f"[{a.lo[j]:.4g}, {a.hi[j]:.4g}] (URDF limits ± the margin)")
        return None

    def check_torques(self, taus) -> tuple[str, str] | None:
        for a, tau in zip(self.agents, taus, strict=True):
            if not np.all(np.isfinite(tau)):
                return a.name, "the law's torque is not finite"
        return None

    def trip(self, t: float, agent: str, reason: str, latch: bool) -> None:
        """Record a trip; say it once per episode (a latch, or a run of bad ticks)."""
        fault = Fault(float(t), agent, reason, latch)
        new = latch or not self._episode
        if latch:
            self.latched = fault
        else:
            self._episode = True
        if new:
            self.trips += 1
            if len(self.faults) < MAX_FAULTS:
                self.faults.append(fault)
            kind = (agent, reason.split(" at ")[0].split(" measured")[0].split(" jumped")[0], latch)
            if kind not in self._said:  # one log line per agent and kind of trip, until reset
                self._said.add(kind)
                what = "holding the safe torque until reset()" if latch else "the safe torque while it lasts"
                LOG.warning("controller supervisor at t = %.6g s, agent '%s': %s; %s", t, agent, reason, what)

    def safe_torques(self) -> list[np.ndarray]:
        """τ_safe of every agent at the last good measurement (module docstring); finite always."""
        if self.good is None:
            raise FleetError("call controller.reset(q, v) before the first tick")
        out = []
        for a, q, v in zip(self.agents, *self.good, strict=True):
            g = np.asarray(a.robot.gravity(q), float)
            tau = np.clip(g - self.b * v, -a.tmax, a.tmax)
            out.append(np.where(np.isfinite(tau), tau, 0.0))
        return out

    # --------------------------------------------------------------- internals
    def _bad(self, a: _AgentLimits, q: np.ndarray, v: np.ndarray, k: int, h: float) -> str | None:
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            return "a measurement is not finite (NaN or inf)"
        if np.max(np.abs(q), initial=0.0) > MAX_ABS or np.max(np.abs(v), initial=0.0) > MAX_ABS:
            return f"a measurement is above {MAX_ABS:g} in magnitude"
        if a.qi is None:
            return None
        c = a.cont
        if c.any():
            i = a.qi[c]
            norm = np.hypot(q[i], q[i + 1])
            if np.any(np.abs(norm - 1.0) > UNIT_TOLERANCE):
                return f"a continuous joint's (cos, sin) has norm {norm[np.argmax(np.abs(norm - 1))]:.4g}, not 1"
            q[i], q[i + 1] = q[i] / norm, q[i + 1] / norm
        fast = np.flatnonzero(np.abs(v) > VELOCITY_FACTOR * a.vmax)
        if fast.size:
            j = int(fast[0])
            return (f"joint '{a.robot.joint_names[j]}' measured at {v[j]:.4g} /s, above {VELOCITY_FACTOR:g}x "
                    f"its velocity limit {a.vmax[j]:.4g}")
        if self.good is None or not math.isfinite(h):
            return None
        d = a.angles(q) - a.angles(self.good[0][k])
        if c.any():
            d[c] = (d[c] + math.pi) % (2 * math.pi) - math.pi
        reach = a.vmax * max(h, 0.0) + self.jump_margin
        jump = np.flatnonzero(np.abs(d) > reach)
        if jump.size:
            j = int(jump[0])
            return (f"joint '{a.robot.joint_names[j]}' jumped {d[j]:.4g} in {h:.4g} s, farther than it can move "
                    f"(velocity limit {a.vmax[j]:.4g} x {h:.4g} s + margin {self.jump_margin:g})")
        return None
