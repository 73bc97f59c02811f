"""``fleet bench`` case ``reach_ur5_fleet``: the reach certificate's cost per control tick on ``demos/ur5_fleet.toml``.

The demo at 1 kHz (3 UR5s, 192 body pairs, the table; docs/guarantees.md, "The reach certificate") is run
once, recorded at every tick. A fresh :class:`~fleet.controller.FleetController` is then driven through the
recorded measurements (its torques are the run's: the same measurements, the same law), and a fresh
certificate of the run (:func:`fleet.io.sampled.run_certificate`) checks every tick's window, each
:meth:`~fleet.controller.reach_certificate.ReachCertificate.tick` timed on its own
(``time.perf_counter_ns``), :data:`PASSES` passes over the ticks: the **median**, the 99th percentile and
the maximum. Beside it, the whole run's loop wall time (``wall_time_s``) with the certificate and without it
(the same run with :func:`~fleet.io.sampled.run_certificate` answering "none"), interleaved, twice each,
the faster of each kept. Targets: median tick ≤ :data:`REACH_TICK_TARGET_S`, loop wall time with ≤
:data:`REACH_WALL_TARGET` × without. ``--quick``: 0.2 s of the run, one pass, no wall-time ratio.
"""

from __future__ import annotations

from unittest import mock

import numpy as np

REACH_CASES = ("reach_ur5_fleet",)
REACH_TICK_TARGET_S = 50e-6  # [s] median certificate tick
REACH_WALL_TARGET = 1.5  # loop wall time with the certificate / without
PASSES = 5
RATE = 1000.0  # [Hz]


def _scenario(repository, duration: float | None):
    from ..io.scenario import load_scenario

    sets = [f"simulation.control_rate={RATE}", f"simulation.record_dt={1.0 / RATE}"]
    if duration is not None:
        sets.append(f"simulation.duration={duration}")
    return load_scenario(repository() / "demos" / "ur5_fleet.toml", sets)


def tick_latencies(repository, duration: float, passes: int) -> np.ndarray:
    """Latencies [s] of every certificate tick of ``passes`` passes over the recorded run (module docstring)."""
    import time

    from ..controller.controller import FleetController
    from ..io.build import build_system
    from ..io.sampled import run_certificate
    from ..loop.simulation import simulate

    sc = _scenario(repository, duration)
    res = simulate(sc)
    t, qs, vs = res.arrays["t"], res.agent_arrays["q"], res.agent_arrays["v"]
    cert = run_certificate(sc, build_system(sc)[0], 1.0 / RATE)
    if isinstance(cert, str):
        raise RuntimeError(f"no reach certificate for the bench's run: {cert}")
    ctrl = FleetController.from_scenario(sc)
    meas = [([q[k] for q in qs], [v[k] for v in vs]) for k in range(len(t))]
    ctrl.reset(*meas[0])
    taus = [np.array(ctrl(float(tk), *m)) for tk, m in zip(t, meas, strict=True)]
    g = np.zeros_like(taus[0])
    clock, lat = time.perf_counter_ns, []
    for _ in range(passes):
        cert.start(*meas[0])
        for tk, (q, v), tau in zip(t, meas, taus, strict=True):
            t0 = clock()
            cert.tick(float(tk), q, v, tau, g)
            lat.append(clock() - t0)
        if cert.first_failure is not None:
            raise RuntimeError(f"the bench's run is not certified: {cert.first_failure}")
    return 1e-9 * np.array(lat)


def wall_times(repository, repeats: int = 2) -> tuple[float, float]:
    """(loop wall time with the certificate, without) [s] of the full 1 kHz run, interleaved, the faster of each."""
    import fleet.io.sampled as sampled

    from ..loop.simulation import simulate

    sc = _scenario(repository, None)
    on, off = [], []
    for _ in range(repeats):
        on.append(simulate(sc).summary["wall_time_s"])
        with mock.patch.object(sampled, "run_certificate", lambda *a: "off for the benchmark's comparison"):
            off.append(simulate(sc).summary["wall_time_s"])
    return min(on), min(off)


def run_reach_cases(names, repository, quick: bool, targets: list) -> dict:
    """Run the named :data:`REACH_CASES`, print them, append the targets; the JSON entries."""
    if "reach_ur5_fleet" not in names:
        return {}
    import os

    lat = tick_latencies(repository, 0.2 if quick else 8.0, 1 if quick else PASSES)
    med, p99, worst = (float(x) for x in np.percentile(lat, [50.0, 99.0, 100.0]))
    row = {"case": "reach_ur5_fleet", "ticks": len(lat), "tick_us": 1e6 * med, "tick_p99_us": 1e6 * p99,
           "tick_max_us": 1e6 * worst, "load_average": os.getloadavg()[0]}
    print(f"reach certificate (ur5_fleet at {RATE:g} Hz): {len(lat)} ticks, median {row['tick_us']:.1f} µs, "
          f"p99 {row['tick_p99_us']:.1f} µs, max {row['tick_max_us']:.1f} µs", flush=True)
    if not quick:
        on, off = wall_times(repository)
        row.update(wall_with_s=on, wall_without_s=off, wall_ratio=on / off)
        print(f"  loop wall time of the 8 s run: {on:.3f} s with the certificate, {off:.3f} s without "
              f"(x{on / off:.2f})", flush=True)
        targets.append({"target": f"reach_ur5_fleet: median certificate tick <= {1e6 * REACH_TICK_TARGET_S:g} µs",
                        "value": med, "met": med <= REACH_TICK_TARGET_S})
        targets.append({"target": f"reach_ur5_fleet: loop wall time with the certificate <= {REACH_WALL_TARGET:g} x "
                                  "without", "value": on / off, "met": on / off <= REACH_WALL_TARGET})
    return {"reach_ur5_fleet": row}
