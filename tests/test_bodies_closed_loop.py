"""Body avoidance in closed loop (issue 12): arms that never touch.

- every arm demo: no body of one robot within r_body of another's, at every recorded
  sample, by the independent all-pairs call (:meth:`BodyAvoidance.distances`, Pinocchio's
  GeometryModel placements, coal on every pair), shortened runs here and full ones (slow);
- the overlap of issue 12: ``mixed_fleet`` without body avoidance has the UR5's forearm
  inside the Panda's hand around t ≈ 1.2 s; with it, they stay apart;
- seeded random arm cells (two-link arms, UR5s; bases close enough that links meet,
  random initial configurations with the bodies apart): no contact;
- (18)-(19): V_col, which includes Σ κ_b V(d_body), never increases on the UR5 demo with the
  simple observer, a constant disturbance and no boundary layer (up to integration error).
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from helpers import DEMOS, shipped_demo_run

from fleet.bench.reference import CELL_OFF
from fleet.bodies.checks import body_distance_series, body_summary
from fleet.io.build import build_system
from fleet.io.scenario import load_scenario, validate
from fleet.loop.simulation import simulate

ARM_DEMOS = ["two_link_fleet", "ur5_fleet", "mixed_fleet", "ur5_payload"]
SHORT = {"two_link_fleet": 1.0, "ur5_fleet": 1.0, "mixed_fleet": 1.5, "ur5_payload": 1.0}  # [s]: bodies closest


def _check_bodies_apart(sc, res):
    """Independent check at every recorded sample: every enabled pair farther than its r_body."""
    _, extra = build_system(sc)
    bodies = extra["bodies"]
    assert bodies is not None
    d, margin, _ = body_distance_series(bodies, res.agent_arrays["q"])
    assert len(d) == len(res.t) and np.all(np.isfinite(margin))
    assert margin.min() > 0.0, (sc.name, float(d.min()))
    s = res.summary
    assert s["collision_free"] is True
    entry = s["min_body_distance"]
    assert entry["value"] == pytest.approx(float(d.min()), abs=1e-12)
    assert entry["value"] > entry["avoidance_radius"]
    assert entry["samples"] == len(res.t)
    return d


@pytest.fixture(scope="module")
def short_runs():
    cache = {}

    def run(name, extra=()):
        key = (name, tuple(extra))
        if key not in cache:
            sc = load_scenario(DEMOS / f"{name}.toml", [f"simulation.duration={SHORT[name]!r}", *extra])
            cache[key] = sc, simulate(sc)
        return cache[key]

    return run


@pytest.mark.parametrize("name", ARM_DEMOS)
def test_arm_demo_bodies_never_within_r_body(name, short_runs):
    sc, res = short_runs(name)
    assert res.ok, res.summary["error"]
    d = _check_bodies_apart(sc, res)
    assert d.min() < sc.cfg.bodies.sensing_radius  # bodies came within R_body: the avoidance acted, not idle


@pytest.mark.slow
@pytest.mark.parametrize("name", ARM_DEMOS)
def test_arm_demo_full_run_bodies_never_within_r_body(name):
    sc, res = shipped_demo_run(name)
    assert res.ok, res.summary["error"]
    _check_bodies_apart(sc, res)


def test_mixed_fleet_overlap_of_issue_12(short_runs):
    """Without body avoidance the UR5 forearm and the Panda hand overlap around t ≈ 1.2 s; with it they don't.

    The demo of issue 12, before its cell tables (issue 19: ``CELL_OFF``)."""
    sc_on, on = short_runs("mixed_fleet", tuple(CELL_OFF))
    sc_off, off = short_runs("mixed_fleet", (*CELL_OFF, "bodies.enabled=false"))
    assert off.summary["min_body_distance"] is None  # no body avoidance: no body report ...
    _, extra = build_system(sc_on)
    d_off, _, pair = body_distance_series(extra["bodies"], off.agent_arrays["q"])  # ... but we measure anyway
    k = int(np.argmin(d_off))
    (ia, na), (ib, nb) = (extra["bodies"].pairs.name(int(x)) for x in pair[k])
    assert d_off[k] < -0.05  # centimetres deep: the bodies pass through each other
    assert 0.9 < off.t[k] < 1.5
    assert {(ia, na), (ib, nb)} == {(0, "forearm_link_0"), (1, "panda_hand_0")}
    assert off.summary["collision_free"] is True  # the point avoidance alone is satisfied (the issue's complaint)
    _check_bodies_apart(sc_on, on)
    # the report of that trajectory, had body avoidance been on: not collision-free, the pair named
    entry, arrays, clear = body_summary(extra["bodies"], off.t, off.agent_arrays["q"])
    series, witnesses = arrays["min_body_distance"], arrays["closest_bodies"]
    assert clear is False
    assert entry["value"] == pytest.approx(float(d_off[k]), abs=1e-12) and entry["time"] == pytest.approx(off.t[k])
    assert entry["agents"] == ["ur5", "panda"] and entry["bodies"] == ["forearm_link_0", "panda_hand_0"]
    np.testing.assert_array_equal(series, d_off)
    # witness points: for overlapping bodies coal's deepest points, |p_a - p_b| = the depth
    np.testing.assert_allclose(np.linalg.norm(witnesses[:, 0] - witnesses[:, 1], axis=1), np.abs(d_off), atol=1e-6)


# ------------------------------------------------------------- random cells
def _random_cell(demo: str, rng: np.random.Generator, duration: float) -> dict:
    """Two arms of a demo, bases jittered towards each other, random q0, tools sent to one point.

    Bases stand on a circle of random radius (0.75-1.0 of the demo's), at random angles
    90-180° apart, facing the centre; q0 = the demo's plus N(0, 0.25²) rad; the two tools'
    formation offsets are ±(0.06 m) along a random horizontal direction, so the point
    avoidance (r = 0.1 m) keeps the tools apart while the links sweep towards each other.
    """
    with open(DEMOS / f"{demo}.toml", "rb") as f:
        raw = tomllib.load(f)
    raw["simulation"].update(duration=duration)
    raw["formation"]["graph"] = "path"
    agents = raw["agents"][:2]
    for a in agents:
        a.pop("disturbance", None)
    p0 = np.array(agents[0]["base"]["position"])
    rho = float(np.hypot(p0[0], p0[1])) * rng.uniform(0.75, 1.0)
    angles = [0.0, float(rng.uniform(0.5, 1.0) * math.pi)]
    u = rng.normal(size=2)
    u = 0.06 * u / np.linalg.norm(u)
    centre = np.array(raw["formation"]["target"]) - np.array(agents[0]["offset"])
    for a, ang, sign in zip(agents, angles, (1.0, -1.0), strict=True):
        a["base"] = {"position": [rho * math.cos(ang), rho * math.sin(ang), 0.0], "rpy": [0.0, 0.0, ang + math.pi]}
        a["q0"] = (np.array(a["q0"]) + rng.normal(0.0, 0.25, len(a["q0"]))).tolist()
        a["offset"] = [sign * u[0], sign * u[1], 0.0]
    raw["formation"]["target"] = (centre + np.array(agents[0]["offset"])).tolist()
    raw["agents"] = agents
    return raw


def _cell_scenario(demo, seed, duration):
    """A random cell whose start passes the build's checks (bodies apart, q0 valid); None after 20 tries."""
    rng = np.random.default_rng(seed)
    for _ in range(20):
        raw = _random_cell(demo, rng, duration)
        try:
            sc = validate(raw, f"<random {demo} cell, seed {seed}>")
            _, extra = build_system(sc)
        except Exception:  # a draw that starts in contact (or outside Ω): draw again
            continue
        d0 = extra["bodies"].distances([a.q0 for a in build_system(sc)[0].agents]).distance
        if d0.min() > sc.cfg.bodies.avoidance_radius + 0.02:
            return sc
    return None


def _cell_property(demo, seed, duration):
    sc = _cell_scenario(demo, seed, duration)
    assert sc is not None
    res = simulate(sc)
    assert res.ok, res.summary["error"]
    d = _check_bodies_apart(sc, res)
    assert d.min() < sc.cfg.bodies.sensing_radius  # links came within R_body: the body avoidance acted
    return d


@pytest.mark.parametrize(("demo", "seed"), [("two_link_fleet", 0), ("two_link_fleet", 1), ("ur5_fleet", 2)])
def test_random_arm_cell_no_contact(demo, seed):
    d = _cell_property(demo, seed, 1.0)
    assert np.isfinite(d).all()


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(3, 11))
def test_random_arm_cells_no_contact_more_seeds(seed):
    _cell_property("ur5_fleet" if seed % 2 else "two_link_fleet", seed, 2.0)


# -------------------------------------------------------------- Lyapunov
def test_lyapunov_with_body_potential_never_increases():
    """(19) with the body terms: the UR5 demo, simple observer, constant disturbance, no boundary layer.

    With a constant disturbance the simple observer's estimate error enters Ẇ with a
    sign that lets V_col only decrease (SPEC (19)); the body forces are the exact
    gradient of Σ κ_b V(d_body) (capsule distances are differentiable wherever their
    witness points are unique), so V_col including that potential is non-increasing.
    Tolerance: RK4 at dt = 1 ms, a rise of at most 1e-6 of V_col(0) between samples.
    """
    sc = load_scenario(DEMOS / "ur5_fleet.toml", [
        "simulation.duration=1.0", 'observer.type="simple"', "observer.s=20.0", "control.boundary_layer=0.0",
        'disturbance=[{type = "constant", value = 1.0}]',
    ])
    res = simulate(sc)
    assert res.ok, res.summary["error"]
    V = res.arrays["V_col"]
    assert np.all(np.isfinite(V))
    assert np.diff(V).max() <= 1e-6 * V[0], np.diff(V).max()
    system, extra = build_system(sc)
    qs = res.agent_arrays["q"]
    body = np.array([extra["bodies"].potential([q[k] for q in qs]) for k in range(len(res.t))])
    assert body.max() > 0.0  # the body potential took part


# ---------------------------------------------------------------- replay
def test_replay_highlights_the_closest_body_pair(tmp_path):
    """write_replay(closest_bodies=...) draws one rod from witness to witness, key frame by key frame."""
    import base64
    import re

    import umsgpack

    from fleet.robot.robot import Robot
    from fleet.viewer import write_replay

    T = 31
    t = np.linspace(0.0, 1.0, T)
    x = np.stack([np.stack([t * 10.0, np.zeros(T)], 1), np.stack([40.0 - t * 10.0, np.zeros(T)], 1)], axis=1)
    qs = [x[:, 0].copy(), x[:, 1].copy()]
    w = np.zeros((T, 2, 3))
    w[:, 0, 0], w[:, 1, 0], w[:, :, 2] = 5.0 + t * 10.0, 30.0 - t * 10.0, 1.0
    w[3] = np.nan  # a sample without a pair: the rod parks, nothing breaks
    out = tmp_path / "replay.html"
    write_replay(out, [Robot.load("planar_point_mass") for _ in range(2)], ["p0", "p1"], t, qs, x, R=15.0,
                 r=10.0, edges=[(0, 1)], closest_bodies=w)
    found = re.findall(r'fleetCommand\("([A-Za-z0-9+/=]+)"\)', out.read_text())
    cmds = [umsgpack.unpackb(base64.b64decode(c)) for c in found]
    assert "/meshcat/bodies/closest" in {c["path"] for c in cmds if c["type"] == "set_object"}
    anim = next(c for c in cmds if c["type"] == "set_animation")
    clip = next(a for a in anim["animations"] if a["path"] == "/meshcat/bodies/closest")["clip"]
    keys = {tr["name"]: tr["keys"] for tr in clip["tracks"]}
    assert len(keys[".position"]) == T
    for k in (0, 10, 30):
        np.testing.assert_allclose(keys[".position"][k]["value"], w[k].mean(axis=0), atol=1e-4)
        assert keys[".scale"][k]["value"][1] == pytest.approx(abs(w[k, 1, 0] - w[k, 0, 0]), abs=1e-4)
