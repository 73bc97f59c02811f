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
(a finite 10⁵ rad/s would command 3·10⁵ N·m of damping). That tick returns the safe torque at the last
good measurement; the observers are not advanced from it (they step from the last good tick to the
next good one), so one bad tick does not poison the next: the next good tick resumes the law.

**Fault** (the arm or the law): a torque of the law that is not finite, or a joint beyond its URDF
position limits by more than ``limit_margin`` [rad or m]. The supervisor latches: every later tick
returns the safe torque until :meth:`~fleet.controller.controller.FleetController.reset`.

The whole fleet is screened at once by one compiled kernel (:func:`screen_kernel`); the per-agent
tests run only after a failure, to name the agent and the reason.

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

import numba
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
OK, BAD, BEYOND = 0, 1, 2  # screen_kernel's verdicts

_jit = numba.njit(cache=True, nogil=True, error_model="numpy", boundscheck=False)


@_jit
def screen_kernel(QV, nq, qi, cont, vlim, vmax, theta_good, has_good, h, margin, max_abs, tol, lo, hi, theta):
    """The whole fleet's measurement QV = [q; q̇] (Σ nq + Σ nv,) against the tests of :class:`Supervisor`:
    BAD (a test failed: the caller looks up which), BEYOND (plausible, a joint beyond its limits ± the margin)
    or OK. Normalises continuous joints' (cos, sin) pairs in QV and writes θ (Σ nv,) into ``theta``."""
    for i in range(QV.shape[0]):
        if not abs(QV[i]) <= max_abs:  # NaN fails every comparison
            return BAD
    beyond = False
    for j in range(qi.shape[0]):
        k = qi[j]
        if cont[j]:
            c, s = QV[k], QV[k + 1]
            n = math.sqrt(c * c + s * s)
            if not abs(n - 1.0) <= tol:
                return BAD
            QV[k], QV[k + 1] = c / n, s / n
            th = math.atan2(s, c)
        else:
            th = QV[k]
        theta[j] = th
        if not abs(QV[nq + j]) <= vlim[j]:
            return BAD
        if has_good and vmax[j] < math.inf:
            d = th - theta_good[j]
            if cont[j]:
                d = (d + math.pi) % (2 * math.pi) - math.pi
            if abs(d) > vmax[j] * max(h, 0.0) + margin:
                return BAD
        if th < lo[j] or th > hi[j]:
            beyond = True
    return BEYOND if beyond else OK


@_jit
def all_finite(A):
    """True when every entry of the 2-D array A is finite."""
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            if not abs(A[i, j]) < math.inf:
                return False
    return True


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
        """θ (nv,) of q (nq,): :meth:`fleet.robot.robot.Robot.angles_from_q` (:func:`screen_kernel` compiles it)."""
        return self.robot.angles_from_q(q)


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
        self._good_qv: np.ndarray | None = None  # the last good [q; q̇] of the fleet (Σ nq + Σ nv,)
        self.t_good = math.nan
        self._flat_layout()
        nv = sum(a.nv for a in self.agents)
        self._theta_good, self._theta_buf = np.zeros(nv), np.zeros(nv)  # θ of the last good tick; work buffer
        self._pending: tuple | None = None  # ([q; q̇], beyond limits) of the last screened measurement, if good

    def _flat_layout(self) -> None:
        """Index arrays of the whole fleet's flat q (Σ nq,) and q̇ (Σ nv,), for the vectorised screen."""
        ags = self.agents
        qo = np.cumsum([0, *[a.nq for a in ags]])
        vo = np.cumsum([0, *[a.nv for a in ags]])
        self._qs = [slice(int(qo[k]), int(qo[k + 1])) for k in range(len(ags))]
        self._vs = [slice(int(vo[k]), int(vo[k + 1])) for k in range(len(ags))]
        self._nq = int(qo[-1])
        self._flat = all(a.qi is not None for a in ags)
        if not self._flat:
            return
        self._qi = np.concatenate([a.qi + qo[k] for k, a in enumerate(ags)]).astype(np.int64)
        self._cont = np.concatenate([a.cont for a in ags]).astype(bool)
        self._cont_agents = [k for k, a in enumerate(ags) if a.cont.any()]
        self._vmax = np.concatenate([a.vmax for a in ags])
        self._vlim = VELOCITY_FACTOR * self._vmax
        inf = [np.full(a.nv, np.inf) for a in ags]
        self._lo = np.concatenate([a.lo if a.lo is not None else -i for a, i in zip(ags, inf, strict=True)])
        self._hi = np.concatenate([a.hi if a.hi is not None else i for a, i in zip(ags, inf, strict=True)])

    # -------------------------------------------------------------- interface
    def start(self, t: float, qs, vs) -> None:
        """A new start (``reset``): clears the latch and takes (qs, vs) as the last good measurement."""
        self.latched, self._episode = None, False
        self._said = set()
        self.accept(t, qs, vs)

    def screen(self, t: float, qs: list, vs: list) -> tuple[str, str] | None:
        """(agent, reason) when the measurement is bad (module docstring), else None.

        ``qs``, ``vs``: lists the caller owns (their arrays are not written): an agent whose
        (cos, sin) pairs are off unit norm within the tolerance gets a normalised copy in ``qs``.
        The whole fleet is tested at once; the agent and the reason are looked up only on a failure.
        """
        self._pending = None
        if self._flat:
            QV = np.concatenate(qs + vs)
            th = self._theta_buf
            code = screen_kernel(QV, self._nq, self._qi, self._cont, self._vlim, self._vmax, self._theta_good,
                                 self._good_qv is not None, t - self.t_good, self.jump_margin, MAX_ABS, UNIT_TOLERANCE,
                                 self._lo, self._hi, th)
            if code != BAD:
                for k in self._cont_agents:  # the normalised (cos, sin) pairs, on the supervisor's copy
                    qs[k] = QV[self._qs[k]]
                self._pending = (QV, code == BEYOND)
                return None
        h = t - self.t_good
        for k, a in enumerate(self.agents):
            if a.cont.any():  # normalised on a copy
                qs[k] = np.array(qs[k], dtype=float)
            why = self._bad(a, qs[k], vs[k], k, h)
            if why is not None:
                return a.name, why
        return None if not self._flat else ("?", "a measurement is not plausible")

    def accept(self, t: float, qs, vs) -> None:
        """A good tick: remember it (copies), end a bad-tick episode."""
        if self._pending is not None:  # screened: θ is in the work buffer
            QV = self._pending[0]
            self._theta_good, self._theta_buf = self._theta_buf, self._theta_good
        else:
            QV = np.concatenate([np.asarray(x, float) for x in [*qs, *vs]])
            if self._flat:
                Q = QV[: self._nq]
                self._theta_good[:] = np.concatenate([a.angles(Q[s]) for a, s in zip(self.agents, self._qs,
                                                                                       strict=True)])
        self._good_qv, self.t_good = QV, float(t)
        self._episode, self._pending = False, None

    @property
    def good(self) -> tuple[list[np.ndarray], list[np.ndarray]] | None:
        """The last good measurement (per-agent q, q̇), or None before the first."""
        QV = self._good_qv
        if QV is None:
            return None
        Q, V = QV[: self._nq], QV[self._nq :]
        return [Q[s] for s in self._qs], [V[s] for s in self._vs]

    def forget(self) -> None:
        """No last good measurement (a new reset is being screened)."""
        self._good_qv = None

    def check_state(self, qs) -> tuple[str, str] | None:
        """(agent, reason) of a joint beyond its limits by more than the margin, else None."""
        if self._flat and self._pending is not None and not self._pending[1]:
            return None  # the screen found every joint within its limits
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

    def check_torques(self, TAU: np.ndarray) -> tuple[str, str] | None:
        """(agent, reason) when a row of the law's torques (N, n) is not finite, else None."""
        if all_finite(TAU):
            return None
        k = int(np.flatnonzero(~np.all(np.isfinite(TAU), axis=1))[0])
        return self.agents[k].name, "the law's torque is not finite"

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
