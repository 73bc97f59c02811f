"""Adaptive reference integration with SciPy (``simulation.integrator = "scipy"``).

For accuracy checks of the fixed-step integrators: ``scipy.integrate.solve_ivp``
(DOP853 by default) with ``rtol``/``atol`` from the scenario, its step capped at
the pulse period so jumps are not skipped. Needs nq == nv for every robot
(the state is a plain vector). The smallest distance is checked at the saved
samples only.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.integrate import solve_ivp

from ..io.summary import make_summary
from .recording import Recorder, SimulationResult


def simulate_scipy(sc, system, extra, *, progress=None, on_sample=None):
    """Run the continuous closed loop with solve_ivp; returns a SimulationResult."""
    sim = sc.cfg.simulation
    if not system.euclidean:
        raise sc.error(
            "simulation.integrator",
            "the scipy integrator needs nq == nv for every robot (no continuous joints); use 'rk4'",
        )
    count = [0]

    def f(t, y):
        count[0] += 1
        return system.rates(t, y)[0]

    n = int(math.floor(sim.duration / sim.record_dt + 1e-9)) + 1
    t_eval = np.arange(n) * sim.record_dt
    max_step = min((a.disturbance.min_jump_interval() for a in system.agents), default=math.inf)
    wall0 = time.perf_counter()
    status, error = "completed", None
    try:
        sol = solve_ivp(
            f,
            (0.0, float(t_eval[-1])),
            system.initial_state(),
            method=sim.method,
            t_eval=t_eval,
            rtol=sim.rtol,
            atol=sim.atol,
            max_step=max_step if math.isfinite(max_step) else np.inf,
        )
        if not sol.success:
            status, error = "diverged", f"scipy integrator failed: {sol.message}"
        ts, ys = sol.t, sol.y.T
    except KeyboardInterrupt:
        status, error = "interrupted", "interrupted by the user"
        ts, ys = np.zeros(0), np.zeros((0, len(system.initial_state())))
    wall = time.perf_counter() - wall0
    rec = Recorder(system, len(ts))
    min_close = math.inf
    for t, y in zip(ts, ys, strict=True):
        _, dmin, info = system.rates(float(t), y, record=True)
        min_close = min(min_close, dmin)
        rec.add(float(t), y, info)
        if on_sample is not None:
            on_sample(float(t), system.split(y)[0], info["points"])
        if progress is not None:
            progress(float(t))
    arrays, agent = rec.arrays()
    summary = make_summary(
        sc, system, extra, arrays, agent, integrator=f"scipy-{sim.method}", dt=None,
        steps=len(ts), evaluations=count[0], sim_time=float(ts[-1]) if len(ts) else 0.0,
        wall_time=wall, min_close=min_close, status=status, error=error,
    )
    return SimulationResult(summary, arrays, agent, status=status, error=error)
