"""Closed-loop simulation of a fleet: integrate, record, detect divergence, summarise.

``simulate(scenario)`` runs the continuous-time closed loop (plant and
observers integrated together) or, with ``simulation.control_rate > 0``, the
sampled loop in which :class:`~fleet.controller.controller.FleetController` computes the
torques at every tick and holds them (zero-order hold) while the plant is
integrated. Ctrl-C and divergence stop the run and keep what was recorded.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from ..controller.kernels import all_finite, any_beyond
from ..errors import SimulationError
from ..io.build import build_system
from ..io.scenario import Scenario, load_scenario
from ..io.summary import make_summary
from .integrators import EVALS_PER_STEP, STEPPERS
from .recording import Recorder, SimulationResult
from .system import FleetSystem

if TYPE_CHECKING:
    from .mujoco_loop import MuJoCoSampledPlant
    from .sampled import SampledPlant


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
        from .scipy_reference import simulate_scipy

        return simulate_scipy(sc, system, extra, progress=progress, on_sample=on_sample)
    dt = sim.dt
    steps = int(round(sim.duration / dt))
    every = max(1, int(round(sim.record_dt / dt)))
    rec = Recorder(system, steps // every + 1)
    step = STEPPERS[sim.integrator]
    mujoco = sim.engine == "mujoco"  # MuJoCo integrates the plant: always sampled (every step at rate 0)
    sampled = sim.control_rate > 0 or mujoco
    ctrl_every = max(1, int(round(1.0 / (sim.control_rate * dt)))) if sim.control_rate > 0 else 1
    ctrl = None
    if sampled:  # the loop closes through the controller's own law: no second FleetLaw
        from ..controller.controller import FleetController
        from ..io.observer_filter import observer_filters
        from ..io.supervisor_config import supervisor_options

        filters = observer_filters(sc)
        ctrl = FleetController(system.spec, filters=filters, **supervisor_options(sc, system.spec.robots))
        system.close_through(ctrl.law)
    y = system.initial_state()
    system.prepare()  # build the evaluator (compile, check its batched calls) before the clock starts
    all_finite(y), any_beyond(y, sim.divergence_limit)  # compile (or load) the checks before the clock starts
    min_close = math.inf
    status, error = "completed", None
    evaluations = 0
    done = 0
    plant: SampledPlant | MuJoCoSampledPlant | None = None
    if ctrl is not None:
        from ..io.sensing_config import sensing_specs
        from .sensing import SensingChain

        qs, vs, _ = system.split(y)
        specs = sensing_specs(sc)
        chain = None if all(s.ideal for s in specs) else SensingChain(specs, [a.plant_robot for a in system.agents],
                                                                        ctrl_every * dt)
        from ..io.sampled import run_certificate

        cert = run_certificate(sc, system, ctrl_every * dt)  # checked tick by tick on the controller side
        if not isinstance(cert, str):
            ctrl.certificate = cert
        ctrl.reset(*(chain.reset(qs, vs) if chain is not None else (qs, vs)))
        if mujoco:
            from .mujoco_loop import MuJoCoSampledPlant

            plant = MuJoCoSampledPlant(system, ctrl, dt, sim.integrator, chain)
            step = plant.step  # type: ignore[assignment]  # MuJoCo steps itself (same signature)
        else:
            from .sampled import SampledPlant

            plant = SampledPlant(system, ctrl, chain)
    target = plant or system  # what the integrator steps
    rates, more_evals = target.rates, EVALS_PER_STEP[sim.integrator] - 1
    fused = None  # semi-implicit Euler with ẏ never assembled (FleetSystem.sie_stepper): the same steps
    if plant is None:
        rates = system.prepare()  # the evaluator behind system.rates, without the wrapper's call
        if sim.integrator == "semi_implicit_euler":
            fused = system.sie_stepper()
    limit = sim.divergence_limit
    wall0, cpu0 = time.perf_counter(), time.thread_time()  # the loop alone: set-up and compilation are before it
    try:
        for n in range(steps + 1):
            t = n * dt
            record = n % every == 0
            if plant is not None and n % ctrl_every == 0:
                plant.tick(t, y)
            if fused is not None:
                y_next, dmin, *info = fused(t, y, dt, record)
            else:
                k1, dmin, *info = rates(t, y, record)
            evaluations += 1
            if dmin < min_close:
                min_close = dmin
            if fused is not None:
                if y_next is None:  # NaN or inf in ẏ: the same evaluation again, for the report
                    raise _diverged(system, t, y, rates(t, y)[0])
            elif not all_finite(k1):  # NaN or inf anywhere in k1 (and only then)
                raise _diverged(system, t, y, k1)
            if record:
                if any_beyond(y, limit):  # a blow-up that is still finite
                    raise _blew_up(system, t, y, limit)
                rec.add(t, y, info[0])
                if on_sample is not None:
                    on_sample(t, system.split(y)[0], info[0]["points"])
                if progress is not None:
                    progress(t)
            if n == steps:
                break
            y = y_next if fused is not None else step(target, t, y, dt, k1)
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
    if ctrl is not None:  # the sampled controller's supervisor and sensing chain, for the summary
        sup = ctrl.supervisor
        extra = {**extra, "supervisor": {"trips": sup.trips, "faults": ctrl.faults[:20]},
                 "sensing": (specs, filters, ctrl_every * dt),
                 "run_certificate": cert.report() if not isinstance(cert, str) else {"holds": False, "reason": cert}}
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
