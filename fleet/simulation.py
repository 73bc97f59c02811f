"""Closed-loop simulation of a fleet: integrate, record, detect divergence, summarise.

``simulate(scenario)`` runs the continuous-time closed loop (plant and
observers integrated together) or, with ``simulation.control_rate > 0``, the
sampled loop in which :class:`~fleet.controller.FleetController` computes the
torques at every tick and holds them (zero-order hold) while the plant is
integrated. Ctrl-C and divergence stop the run and keep what was recorded.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .build import build_system
from .errors import SimulationError
from .integrators import EVALS_PER_STEP, STEPPERS
from .results import RunData
from .scenario import Scenario, load_scenario
from .summary import make_summary
from .system import FleetSystem


@dataclass
class SimulationResult(RunData):
    """A finished (or stopped) run: arrays, summary, and why it stopped."""

    status: str = "completed"  # "completed" | "diverged" | "interrupted"
    error: str | None = None
    cpu_time_s: float = math.nan  # CPU time of the simulating thread: not inflated by other threads or processes

    @property
    def ok(self) -> bool:
        return self.status == "completed"


class _Recorder:
    """Preallocated storage for the recorded samples."""

    def __init__(self, system: FleetSystem, n: int):
        self.system, self.n, self.k = system, n, 0
        P, m, N = len(system.point_owner), system.m, system.N
        self.t = np.full(n, np.nan)
        self.y = np.full((n, system.nq_total + 2 * system.nv_total), np.nan)
        self.points = np.full((n, P, m), np.nan)
        self.tau = np.full((n, system.nv_total), np.nan)
        self.d = np.full((n, system.nv_total), np.nan)
        self.d_hat = np.full((n, system.nv_total), np.nan)
        self.d_lumped = np.full((n, system.nv_total), np.nan)
        self.e_norm = np.full((n, N), np.nan)

    def add(self, t: float, y: np.ndarray, info: dict) -> None:
        if self.k >= self.n:
            return
        k = self.k
        self.t[k] = t
        self.y[k] = y
        self.points[k] = info["points"]
        flat = info.get("_flat")  # the evaluator's (τ, d, d̂, d_lumped) already concatenated
        if flat is None:
            flat = [np.concatenate(info[key]) for key in ("tau", "d", "d_hat")]
            flat.append(np.concatenate(info["d_lumped"]) if "d_lumped" in info else flat[1])
        self.tau[k], self.d[k], self.d_hat[k], self.d_lumped[k] = flat
        e = info.get("e_norm")
        if e is None:
            lumped = info.get("d_lumped", info["d"])
            e = [float(np.linalg.norm(a - b)) for a, b in zip(lumped, info["d_hat"], strict=True)]
        self.e_norm[k] = e
        self.k += 1

    def arrays(self) -> tuple[dict, dict]:
        s, k = self.system, self.k
        nq, nv = s.nq_total, s.nv_total
        q, v = self.y[:k, :nq], self.y[:k, nq : nq + nv]
        agent = {
            "q": [q[:, sl] for sl in s.q_slices],
            "v": [v[:, sl] for sl in s.v_slices],
            "tau": [self.tau[:k, sl] for sl in s.v_slices],
            "d": [self.d[:k, sl] for sl in s.v_slices],
            "d_hat": [self.d_hat[:k, sl] for sl in s.v_slices],
            "d_lumped": [self.d_lumped[:k, sl] for sl in s.v_slices],
        }
        pts = self.points[:k]
        x = pts[:, s.point_index[:-1]]
        V = np.array([s.lyapunov(self.y[j]) for j in range(k)])
        form = np.array([s.formation_error(pts[j]) for j in range(k)])
        dmin = np.array([s.min_distance(pts[j]) for j in range(k)]) if s.N > 1 else np.full(k, np.inf)
        arrays = {
            "t": self.t[:k],
            "x": x,
            "points": pts,
            "point_owner": s.point_owner.copy(),
            "e_norm": self.e_norm[:k],
            "V_col": V,
            "formation_error": form,
            "min_distance": dmin,
            "target": s.target.copy(),
            "offsets": s.offsets.copy(),
            "edges": np.array(s.edges, dtype=int).reshape(-1, 2),
        }
        return arrays, agent


@np.errstate(over="ignore", invalid="ignore")  # a diverging run is reported once, not by warnings
def simulate(
    scenario: Scenario | str,
    *,
    progress: Callable[[float], None] | None = None,
    on_sample: Callable[[float, list, np.ndarray], None] | None = None,
) -> SimulationResult:
    """Run a scenario.

    Args:
        scenario: a :class:`Scenario` or a path to a scenario file.
        progress: called with the simulated time [s] now and then.
        on_sample: called at every recorded sample with (t, q list, points (P, m)),
            e.g. to update a live viewer.

    Returns:
        The result; ``result.status`` says whether it completed, diverged or
        was interrupted (Ctrl-C), the arrays hold everything recorded until then.
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    system, extra = build_system(sc)
    sim = sc.cfg.simulation
    if sim.integrator == "scipy":
        from .reference import simulate_scipy

        return simulate_scipy(sc, system, extra, progress=progress, on_sample=on_sample)
    dt = sim.dt
    steps = int(round(sim.duration / dt))
    every = max(1, int(round(sim.record_dt / dt)))
    rec = _Recorder(system, steps // every + 1)
    step = STEPPERS[sim.integrator]
    sampled = sim.control_rate > 0
    ctrl_every = max(1, int(round(1.0 / (sim.control_rate * dt)))) if sampled else 0
    y = system.initial_state()
    system.prepare()  # build the evaluator (compile, check its batched calls) before the clock starts
    zeros = np.zeros(3 * system.nv_total)  # k1 @ zeros is 0 when k1 is finite, NaN otherwise
    min_close = math.inf
    status, error = "completed", None
    evaluations = 0
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    done = 0
    plant = None
    if sampled:
        from .controller import FleetController
        from .sampled import SampledPlant

        ctrl = FleetController(system)
        qs, vs, _ = system.split(y)
        ctrl.reset(qs, vs)
        plant = SampledPlant(system, ctrl)
    target = plant or system  # what the integrator steps
    rates, more_evals = target.rates, EVALS_PER_STEP[sim.integrator] - 1
    if plant is None:
        rates = system.prepare()  # the evaluator behind system.rates, without the wrapper's call
    limit = sim.divergence_limit
    try:
        for n in range(steps + 1):
            t = n * dt
            record = n % every == 0
            if plant is not None and n % ctrl_every == 0:
                plant.tick(t, y)
            k1, dmin, *info = rates(t, y, record)
            evaluations += 1
            if dmin < min_close:
                min_close = dmin
            if not math.isfinite(k1 @ zeros):  # NaN or inf anywhere in k1 (and only then)
                raise _diverged(system, t, y, k1)
            if record:
                if np.max(np.abs(y)) > limit:  # a blow-up that is still finite
                    raise _blew_up(system, t, y, limit)
                rec.add(t, y, info[0])
                if on_sample is not None:
                    on_sample(t, system.split(y)[0], info[0]["points"])
                if progress is not None:
                    progress(t)
            if n == steps:
                break
            y = step(target, t, y, dt, k1)
            evaluations += more_evals
            done = n + 1
    except SimulationError as exc:
        status, error = "diverged", str(exc)
        if min_close <= 1.01 * system.r:
            error += (
                f"; two avoidance points had come within {min_close:.4g} (r = {system.r:g}): near r the "
                "avoidance barrier is stiff, and a fixed step can jump into it — use a smaller simulation.dt"
            )
    except KeyboardInterrupt:
        status, error = "interrupted", f"interrupted by the user at t = {done * dt:.4g} s"
    wall, cpu = time.perf_counter() - wall0, time.thread_time() - cpu0
    if plant is not None:  # the torques were the sampled controller's: its clipped evaluations count
        system.law.saturated += ctrl.law.saturated
    arrays, agent = rec.arrays()
    summary = make_summary(
        sc,
        system,
        extra,
        arrays,
        agent,
        integrator=sim.integrator,
        dt=dt,
        steps=done,
        evaluations=evaluations,
        sim_time=done * dt,
        wall_time=wall,
        min_close=min_close,
        status=status,
        error=error,
    )
    return SimulationResult(summary, arrays, agent, status=status, error=error, cpu_time_s=cpu)


def _blew_up(system: FleetSystem, t: float, y: np.ndarray, limit: float) -> SimulationError:
    """Name the first agent whose |q|, |q̇| or |δ| exceeds ``simulation.divergence_limit`` (and its
    observer when only δ, the observer state, does)."""
    nq, nv = system.nq_total, system.nv_total
    for i, a in enumerate(system.agents):
        mech = (y[system.q_slices[i]], y[nq:][system.v_slices[i]])
        delta = y[nq + nv :][system.v_slices[i]]
        if any(np.max(np.abs(p)) > limit for p in mech):
            what = f"agent '{a.name}' has a state entry above"
        elif np.max(np.abs(delta)) > limit:
            what = f"the {a.observer.kind} observer of agent '{a.name}' diverged: its state δ is above"
        else:
            continue
        return SimulationError(
            f"the run diverged at t = {t:.6g} s: {what} simulation.divergence_limit = {limit:g} "
            "(try a smaller simulation.dt or smaller gains; a stiff observer needs a smaller gain or armature)",
            time=t,
            agent=a.name,
        )
    return SimulationError(f"the run diverged at t = {t:.6g} s (above simulation.divergence_limit = {limit:g})",
                           time=t)


def _diverged(system: FleetSystem, t: float, y: np.ndarray, dy: np.ndarray) -> SimulationError:
    """Name the first agent whose state or rate is not finite, and its observer when δ is what blew up."""
    nq, nv = system.nq_total, system.nv_total
    for i, a in enumerate(system.agents):
        sl = system.v_slices[i]
        mech = [y[system.q_slices[i]], y[nq:][sl], dy[nv:][sl]]
        obs = [y[nq + nv :][sl], dy[2 * nv :][sl]]
        mech_ok, obs_ok = all(np.all(np.isfinite(p)) for p in mech), all(np.all(np.isfinite(p)) for p in obs)
        if mech_ok and obs_ok:
            continue
        if mech_ok or np.max(np.abs(obs[0])) > 1e3 * max(1.0, float(np.max(np.abs(mech[1])))):
            what = (f"the {a.observer.kind} observer of agent '{a.name}' diverged (its state δ is not finite "
                    "or far larger than the motion): its gain is too stiff for simulation.dt — lower "
                    "observer.s / observer.L or dt, or add armature")
        else:
            what = (f"agent '{a.name}' has a non-finite state or torque (try a smaller simulation.dt, smaller "
                    "gains, or enable control.boundary_layer)")
        return SimulationError(f"the run diverged at t = {t:.6g} s: {what}", time=t, agent=a.name)
    return SimulationError(f"the run diverged at t = {t:.6g} s", time=t)
