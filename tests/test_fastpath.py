"""The fast paths (fleet/law.py + fleet/kernels.py for the controller, fleet/plant.py for the
plant, PairSearch, DisturbanceBank) give the results of the per-agent oracle (tests/oracle.py).

1. Stored trajectories (tests/data/fastpath_reference.npz, see fleet/reference_capture.py):
   ``simulate`` on the demos and variants stays within 1e-9 of them.
2. ``FleetSystem.rates`` against ``oracle.rates`` (agent by agent) on random states of many
   kinds of fleets.
3. The structural facts the fast paths rely on, checked against Pinocchio.
"""

from __future__ import annotations

import itertools

import numpy as np
import oracle
import pinocchio as pin
import pytest
from helpers import REPO, point_mass_fleet, scenario

from fleet.bench import reference as capture
from fleet.controller.law import FleetLaw
from fleet.io.build import build_system
from fleet.loop.simulation import simulate
from fleet.mathematics import avoidance as av
from fleet.plant import disturbances as dist
from fleet.plant.aba import AbaBatch
from fleet.plant.disturbance_bank import DisturbanceBank
from fleet.robot.placement import Placement
from fleet.robot.robot import Robot

REFERENCE = np.load(REPO / "tests" / "data" / "fastpath_reference.npz")


def _rel_err(got, want) -> float:
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    assert got.shape == want.shape
    finite = np.isfinite(want)
    np.testing.assert_array_equal(np.isfinite(got), finite)
    if not finite.any():
        return 0.0
    scale = max(float(np.abs(want[finite]).max()), 1e-300)
    return float(np.abs(got[finite] - want[finite]).max()) / scale


# ------------------------------------------------------- 1. stored trajectories
#: Relative tolerance per case (default 1e-9: the controller now reads its nominal C q̇ + g
#: instead of the plant's, which changes rounding only).
TOLERANCE: dict[str, float] = {}
SLOW_CASES = {"paper_simple_do_sampled", "ur5_fleet_sampled"}  # over 5 s each


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in SLOW_CASES else n for n in capture.CASES]
)
def test_simulation_matches_trajectories_of_the_per_agent_code(name):
    result = simulate(capture.load(name, REPO))
    assert result.ok
    got = capture.record(result)
    keys = [k[len(name) + 1 :] for k in REFERENCE.files if k.startswith(name + "/")]
    assert {"arrays/t", "agent/q/0", "agent/d_hat/0"} <= set(keys)
    for key in keys:
        want = REFERENCE[f"{name}/{key}"]
        if key == "summary/saturated":
            np.testing.assert_array_equal(got[key], want)
            continue
        assert _rel_err(got[key], want) <= TOLERANCE.get(name, 1e-9), f"{name}: {key}"


# ------------------------------------------- 2. stacked vs per-agent evaluation
UR5_Q = [0.1, -1.7, 1.8, -1.5, -1.6, 0.2]


def _ur5_pair(observer: dict, **control) -> dict:
    """Two UR5s face to face in task space, tools 0.15 m apart (within R = 0.2), elbows tracked too."""
    agents = []
    for i, (x, yaw) in enumerate([(0.5, np.pi), (-0.5, 0.0)]):
        agents.append({"name": f"u{i}", "robot": "ur5", "frame": "tool0", "points": ["wrist_1_link"],
                       "q0": UR5_Q, "base": {"position": [x, 0.07 * i, 0.0], "rpy": [0.0, 0.0, yaw]}})
    return {
        "simulation": {"duration": 1.0, "dt": 1e-3},
        "formation": {"space": "task", "target": [0.1, 0.0, 0.3], "graph": "path",
                      "sensing_radius": 0.2, "avoidance_radius": 0.01, "avoidance_gain": 0.05},
        "control": {"b": 3.0, "k": 60.0, **control},
        "observer": observer,
        "disturbance": [{"type": "sine", "amplitude": 2.0, "frequency": 1.5}],
        "agents": agents,
    }


def _mixed_observers() -> dict:
    raw = point_mass_fleet([[0.0, 0.0], [12.0, 0.0], [6.0, 10.0], [30.0, 5.0]], R=15.0, r=10.0,
                           disturbance=[{"type": "constant", "value": [1.0, -2.0]}])
    raw["agents"][1]["observer"] = {"type": "advanced", "L": [[5.0, 1.0], [0.0, 3.0]]}
    raw["agents"][2]["observer"] = {"type": "none"}
    raw["agents"][3]["observer"] = {"type": "advanced", "L": 4.0, "r": "zero"}
    raw["control"]["boundary_layer"] = 0.1
    return raw


def _big_grid(n: int = 40) -> dict:
    """40 point masses 12 apart (r = 10 < 12 < R = 15): the Verlet-list pair search, many pairs."""
    side = 7
    pos = [[12.0 * (i % side), 12.0 * (i // side)] for i in range(n)]
    raw = point_mass_fleet(pos, R=15.0, r=10.0, observer={"type": "advanced", "L": 7.0},
                           disturbance=[{"type": "pulses", "low": -3.0, "high": 3.0, "period": 0.5}])
    raw["formation"]["graph"] = "ring"
    return raw


def _arms(observer: dict, **control) -> dict:
    raw = point_mass_fleet([[0.3, -0.5], [0.45, -0.37], [2.0, 1.2]], R=0.3, r=0.1, k=5.0, b=3.0,
                           observer=observer,
                           disturbance=[{"type": "sine", "amplitude": [1.0, 0.5], "frequency": [1.0, 2.0]}])
    for a in raw["agents"]:
        a["robot"] = "two_link_arm"
    raw["control"].update(control)
    return raw


def _scenarios():
    yield "paper_simple", scenario(point_mass_fleet([[-50.0, -50], [50, -50], [50, 50], [-50, 50]]))
    yield "paper_close_pairs", scenario(point_mass_fleet([[0.0, 0.0], [12.0, 0.0], [6.0, 10.5], [-8.0, 9.0]]))
    yield "neighbors", scenario({**point_mass_fleet([[0.0, 0.0], [12.0, 0.0], [6.0, 10.5]]),
                                 "formation": {"space": "joint", "target": [1.0, 2.0], "graph": "path",
                                               "sensing_radius": 15.0, "avoidance_radius": 10.0,
                                               "avoid": "neighbors"}})
    yield "mixed_observers", scenario(_mixed_observers())
    yield "grid_verlet", scenario(_big_grid())
    yield "arms_simple", scenario(_arms({"type": "simple", "s": 8.0}))
    yield "arms_advanced", scenario(_arms({"type": "advanced", "L": [[6.0, 1.0], [0.0, 4.0]]}))
    yield "arms_no_gravity_comp", scenario(_arms({"type": "advanced", "L": 6.0}, gravity_compensation=False))
    yield "ur5_advanced", scenario(_ur5_pair({"type": "advanced", "L": 20.0}))
    yield "ur5_simple_limits", scenario(_ur5_pair({"type": "simple", "s": 10.0}, torque_limits=True))
    from fleet.io.scenario import load_scenario

    # the oracle has no body or cell barriers: the demos as before their cell tables (fleet.bench.reference.CELL_OFF)
    yield "mixed_fleet", load_scenario(REPO / "demos" / "mixed_fleet.toml", capture.CELL_OFF)
    yield "ur5_fleet", load_scenario(REPO / "demos" / "ur5_fleet.toml", capture.CELL_OFF)


SCENARIOS = dict(_scenarios())


def _random_state(system, rng, scale: float):
    y = system.initial_state()
    nq, nv = system.nq_total, system.nv_total
    for i, a in enumerate(system.agents):  # small moves of q (on the manifold), random v and δ
        sl = system.q_slices[i]
        y[sl] = a.robot.integrate(y[sl], 0.02 * scale * rng.normal(size=a.nv))
    y[nq : nq + nv] = scale * rng.normal(size=nv)
    y[nq + nv :] = rng.normal(size=nv)
    return y


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_fast_rates_equal_the_per_agent_oracle(rng, name):
    system, _ = build_system(SCENARIOS[name])
    for trial in range(4):
        y = _random_state(system, rng, scale=1.0 if trial else 0.0)  # trial 0: at rest (robust term 0)
        if name == "ur5_simple_limits" and trial == 3:
            y[system.nq_total : system.nq_total + system.nv_total] *= 50.0  # saturate the torques
        t = 0.37 * trial
        before = system.saturated.copy()
        dy, dmin, info = system.rates(t, y, record=True)
        fast_sat = system.saturated - before
        ref_sat = np.zeros_like(before)
        dy_ref, dmin_ref, ref = oracle.rates(system, t, y, record=True)
        oracle.torques(system, *system.split(y)[:2], ref["d_hat"], *oracle.kinematics(
            system, system.split(y)[0]), saturated=ref_sat)
        assert _rel_err(dy, dy_ref) <= 1e-11, name
        assert dmin == pytest.approx(dmin_ref, rel=1e-13) or (dmin == dmin_ref == np.inf)
        for key in ("tau", "d", "d_hat"):
            assert len(info[key]) == system.N
            for got, want in zip(info[key], ref[key], strict=True):
                assert got.shape == want.shape
                assert _rel_err(got, want) <= 1e-11, (name, key)
        e_ref = [np.linalg.norm(d - dh) for d, dh in zip(ref["d"], ref["d_hat"], strict=True)]
        np.testing.assert_allclose(info["e_norm"], e_ref, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(info["points"], ref["points"], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(fast_sat, ref_sat)
    if name == "ur5_simple_limits":
        assert system.saturated.sum() > 0  # the clipped branch was exercised


def test_collided_pair_is_clamped_like_the_per_agent_code():
    system, _ = build_system(scenario(point_mass_fleet([[0.0, 0.0], [30.0, 0.0]])))
    y = system.initial_state()
    y[2:4] = [9.0, 0.0]  # closer than r = 10
    dy, dmin, _ = system.rates(0.0, y, record=True)
    dy_ref, dmin_ref, _ = oracle.rates(system, 0.0, y, record=True)
    assert dmin == pytest.approx(9.0) and dmin_ref == pytest.approx(9.0)
    assert np.all(np.isfinite(dy)) and _rel_err(dy, dy_ref) <= 1e-12


def test_sampled_plant_rates_are_the_held_torques_dynamics(rng):
    from fleet.controller.controller import FleetController
    from fleet.loop.sampled import SampledPlant

    system, _ = build_system(SCENARIOS["mixed_fleet"])
    y = _random_state(system, rng, 0.5)
    ctrl = FleetController(system.spec)
    qs, vs, _ = system.split(y)
    ctrl.reset(qs, vs)
    plant = SampledPlant(system, ctrl)
    plant.tick(0.0, y)
    dy, _, info = plant.rates(0.1, y, record=True)
    nv = system.nv_total
    for i, a in enumerate(system.agents):
        sl = system.v_slices[i]
        want = a.robot.forward_dynamics(qs[i], vs[i], plant.held[i, : a.nv] + a.disturbance(0.1))
        np.testing.assert_allclose(dy[nv:][sl], want, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(info["d"][i], a.disturbance(0.1), rtol=1e-15)
    np.testing.assert_array_equal(dy[2 * nv :], 0.0)


# ------------------------------------------------------ 3. structural facts
TILTED = Placement.from_rpy([0.0, 0.0, 0.0], [0.4, 0.0, 0.0])


@pytest.mark.parametrize(
    ("name", "base", "free", "constant"),
    [
        ("planar_point_mass", None, True, True),
        ("planar_point_mass", TILTED, False, True),  # the plane tilted: gravity acts along y
        ("point_mass_3d", None, False, True),
        ("two_link_arm", None, False, False),
        ("ur5", None, False, False),
    ],
)
def test_structural_gravity_and_mass_claims_hold(rng, name, base, free, constant):
    r = Robot.load(name, base=base, armature=0.2)
    assert r._gravity_free() is free
    assert r._constant_mass() is constant
    qs = [r.random_configuration(rng) * 50.0 if constant else r.random_configuration(rng) for _ in range(6)]
    g = [r.gravity(q) for q in qs]
    if free:
        np.testing.assert_array_equal(np.array(g), 0.0)
    else:
        assert max(np.abs(x).max() for x in g) > 1e-3
    M0 = r.mass_matrix(qs[0])
    K = [r.mass_matrix_jacobian(q, rng.normal(size=r.nv)) for q in qs]
    if constant:
        for q in qs:
            np.testing.assert_allclose(r.mass_matrix(q), M0, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(np.array(K), 0.0, atol=1e-13)
    else:
        assert max(np.abs(k).max() for k in K) > 1e-3


@pytest.mark.parametrize("name", ["planar_point_mass", "two_link_arm", "ur5"])
def test_batched_aba_equals_one_call_per_robot(rng, name):
    r = Robot.load(name, base=TILTED)
    n = 5
    Q = np.array([r.random_configuration(rng) for _ in range(n)])
    V, T, A = rng.normal(size=(n, r.nv)), rng.normal(size=(n, r.nv)), np.zeros((n, r.nv))
    AbaBatch(r.model, Q, V, T, A)()
    for i in range(n):
        np.testing.assert_allclose(A[i], r.forward_dynamics(Q[i], V[i], T[i]), rtol=1e-12, atol=1e-12)
    assert AbaBatch.works(r.model, n)


@pytest.mark.parametrize("name", ["two_link_arm", "ur5", "kinova"])
@pytest.mark.parametrize("observer", ["advanced", "simple"])
def test_law_measurements_equal_the_public_methods(rng, name, observer):
    """What FleetLaw.measure copies out of Pinocchio equals the public Robot methods, on tilted bases."""
    raw = {
        "formation": {"space": "task", "sensing_radius": 0.2, "avoidance_radius": 0.05},
        "control": {"b": 3.0, "k": 10.0},
        "observer": {"type": observer, "L": 5.0, "r": "zero"},
        "agents": [{"name": f"a{i}", "robot": name, "base": {"position": [2.0 * i, 0.3, -0.2], "rpy": [0.2, 0.1, 2.0]},
                    "points": [Robot.load(name).frame_names[-2]], "armature": 0.1,
                    # a start inside the joint limits (the Kinova's neutral configuration is outside them)
                    "q0": Robot.load(name).random_configuration(np.random.default_rng(i)).tolist()}
                   for i in range(2)],
    }
    system, _ = build_system(scenario(raw))
    law = FleetLaw(system.spec)
    qs = [a.robot.random_configuration(rng) for a in system.agents]
    vs = [rng.normal(size=a.nv) for a in system.agents]
    law.load_agents(qs, vs)
    law.measure()
    terms = law.terms()
    law.torques()  # forms C q̇ + g of the advanced observer from K and g (Christoffel identity)
    for i, a in enumerate(system.agents):
        r, k, q, v = a.robot, a.nv, qs[i], vs[i]
        np.testing.assert_allclose(terms["M"][i, :k, :k], r.mass_matrix(q), atol=1e-12)
        if observer == "advanced":
            np.testing.assert_allclose(terms["K"][i, :k, :k], r.mass_matrix_jacobian(q, v), atol=1e-12)
        np.testing.assert_allclose(terms["g"][i, :k], r.gravity(q), atol=1e-12)
        np.testing.assert_allclose(terms["nle"][i, :k], r.nonlinear_effects(q, v), atol=1e-12)
        for p, f in zip(range(system.point_index[i], system.point_index[i + 1]),
                        (a.frame, *a.extra_frames), strict=True):
            np.testing.assert_allclose(terms["positions"][p], r.frame_position(q, f), atol=1e-13)
            np.testing.assert_allclose(terms["jacobians"][p, :3, :k], r.frame_jacobian(q, f), atol=1e-13)
    # the buffers are the law's own, filled with copies: later Pinocchio calls on the robots'
    # Data (another state) change them only through measure(), never through Pinocchio's buffers
    saved = [terms[k].copy() for k in ("M", "K", "g", "nle", "jacobians")]
    for a in system.agents:
        q2 = a.robot.random_configuration(rng)
        pin.computeRNEADerivatives(a.robot.model, a.robot._data, q2, q2[: a.nv] * 0 + 1, q2[: a.nv] * 0 + 1)
        a.robot.mass_matrix(q2)
        a.robot.frame_jacobian(q2, a.frame)
    for x, y in zip((terms[k] for k in ("M", "K", "g", "nle", "jacobians")), saved, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("method", ["brute", "kdtree"])
def test_pair_search_finds_every_pair_within_R_as_points_move(rng, method):
    P, R = 60, 15.0
    owner = np.arange(P) // 2  # two points per agent
    allowed = rng.random((P // 2, P // 2)) < 0.7
    allowed = allowed | allowed.T
    search = av.PairSearch(owner, R, allowed=allowed, method=method)
    pts = rng.uniform(0.0, 80.0, size=(P, 2))
    for step in range(40):
        pts = pts + (rng.normal(scale=0.3, size=pts.shape) if step != 20 else 30.0)  # one jump
        diff, d2 = search.find(pts)
        pi, _ = av.close_pairs(pts, R, owner=owner, allowed=allowed, method="brute")
        assert int(np.sum(d2 < R * R)) == len(pi)
        f = rng.normal(size=diff.shape) * (d2 < R * R)[:, None]
        F = search.scatter(f)
        np.testing.assert_allclose(F.sum(axis=0), 0.0, atol=1e-9)  # Newton's third law
        assert F.shape == pts.shape
    if method == "kdtree":
        assert 1 < search.rebuilds < 40


def test_pair_search_verlet_list_matches_avoidance_forces(rng):
    pts = rng.uniform(0.0, 60.0, size=(50, 3))
    search = av.PairSearch(np.arange(50), 15.0)
    assert search.method == "kdtree"
    diff, d2 = search.find(pts)
    close = d2 < 15.0**2
    assert close.sum() > 20 and (~close).sum() > 0  # the list holds pairs beyond R too
    f = np.zeros_like(diff)
    f[close] = av.pair_gradient_coefficient(d2[close], 15.0, 2.0)[:, None] * diff[close]
    np.testing.assert_allclose(search.scatter(f), av.avoidance_forces(pts, 15.0, 2.0), rtol=1e-12, atol=1e-12)


def test_disturbance_bank_sines_are_the_bank_values():
    sines = [dist.Sine([3.0, 2.0], [1.0, 2.0], [0.1, 0.0]), dist.Sine([1.0, 1.0], [0.5, 0.7])]
    bank = DisturbanceBank(sines)
    freq, phase, amp = bank.sines()
    for t in (0.0, 0.3, 7.25):
        want = np.concatenate([s(t) for s in sines])
        np.testing.assert_array_equal(bank(t), want)
        np.testing.assert_array_equal(amp * np.sin(freq * t + phase), want)
    assert DisturbanceBank([sines[0], dist.Constant([1.0, 2.0])]).sines() is None


def test_point_mass_fleets_make_no_per_agent_pinocchio_call():
    """Homogeneous point masses: the plant's forward dynamics is one matrix product for the whole fleet
    (constant M, C = 0, constant g), the controller makes no Pinocchio call per agent."""
    from fleet.plant.plant import _ConstantMassBatch

    for sc in (scenario(_big_grid()), SCENARIOS["paper_simple"]):
        system, _ = build_system(sc)
        law, plant = system.law, system.plant
        assert law.uniform and not law.makes_pinocchio_calls
        assert len(plant._aba) == 1 and isinstance(plant._aba[0], _ConstantMassBatch)


@pytest.mark.parametrize("base", [None, TILTED])
def test_constant_mass_batch_is_pinocchios_aba(rng, base):
    """q̈ = (τ − g) M⁻ᵀ for all-prismatic robots equals aba, also on a tilted base (g ≠ 0, constant)."""
    from fleet.plant.plant import _ConstantMassBatch

    r = Robot.load("point_mass_3d", base=base, armature=0.3)
    n = 5
    Q, V, T = rng.normal(size=(n, r.nv)), rng.normal(size=(n, r.nv)), rng.normal(size=(n, r.nv))
    A = np.zeros((n, r.nv))
    _ConstantMassBatch(r, T, A)()
    for i in range(n):
        np.testing.assert_allclose(A[i], r.forward_dynamics(Q[i], V[i], T[i]), rtol=1e-12, atol=1e-12)


def test_initial_state_and_advance_unchanged_by_the_fast_paths(rng):
    system, _ = build_system(SCENARIOS["mixed_fleet"])
    y = _random_state(system, rng, 1.0)
    dy = system.rates(0.0, y)[0]
    for h in (1e-3, -0.5):
        out = system.advance(y, dy, h)
        for i, a in enumerate(system.agents):
            qs = system.q_slices[i]
            np.testing.assert_allclose(out[qs], a.robot.integrate(y[qs], h * dy[system.v_slices[i]]), atol=1e-14)
    nq = system.nq_total
    np.testing.assert_array_equal(system.advance(y, dy, 0.1)[nq:], y[nq:] + 0.1 * dy[system.nv_total :])


def test_pairs_of_points_of_one_agent_are_never_candidates():
    owner = np.repeat(np.arange(5), 3)
    search = av.PairSearch(owner, 1.0, method="brute")
    for i, j in itertools.combinations(range(15), 2):
        row = (search.incidence[:, i] == 1) & (search.incidence[:, j] == -1)
        assert row.any() == (owner[i] != owner[j])
