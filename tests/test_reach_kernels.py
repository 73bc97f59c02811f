"""The reach certificate's compiled distances (fleet/controller/reach_kernels.py, reach_distances.py) against
the readable Pinocchio/coal path they replace (tests/oracle.py, ``ReachDistances``), on the recorded ticks of
sampled runs, and its own forward kinematics against Pinocchio's.

Tolerance 1e-12 m: both paths compute the same distances (a capsule pair's is its axes' distance minus the
radii; a capsule against a box is exact in both; coal's GJK runs to 1e-10 on both sides; the broad phase keeps
the spheres' gap in both) in different operation orders on coordinates of about 1 m, so they differ by
rounding (measured ≤ 5e-16); 1e-12 is far below any margin the certificate reports (millimetres).

One exception, coal's: for two nearly parallel capsules (the UR5's ee_link capsules, 1 cm long, both
vertical) coal's capsule-capsule distance is up to 4.4e-6 m *above* the exact one (it takes a fixed end
where the axes are almost parallel: an error of about the angle times the length). There the compiled
distance must be the smaller one and equal an independent numeric minimisation to 1e-12
(:func:`_segment_distance`)."""

from __future__ import annotations

import functools
from types import SimpleNamespace

import coal
import numpy as np
import pinocchio as pin
import pytest
from helpers import DEMOS
from oracle import ReachDistances as OracleDistances

import fleet
import fleet.io.sampled as sampled_io
from fleet.controller.reach_distances import joint_table
from fleet.controller.reach_kernels import joint_placements
from fleet.robot import Robot

TOL = 1e-12  # [m] (module docstring)
WALL = 'obstacles=[{name="wall", shape="box", size=[0.1, 2.0, 2.0], position=[1.5, 0.0, 0.0], ' \
       'sensing_radius=0.05, avoidance_radius=0.01}]'
RUNS = {
    "ur5_fleet": ("ur5_fleet", 1000.0, []),  # as shipped: 192 body pairs, the table
    "two_link_self_wall": ("two_link_fleet", 500.0, ["self_collision={enabled=true}", WALL]),
    # boxes and cylinders for bodies (coal), two agents without bodies: their points against the wall
    "two_link_convex": ("two_link_fleet", 500.0, ["bodies.shape='convex'", "bodies.agents=['a1','a2']",
                                                  "self_collision={enabled=true}", WALL]),
    "two_link_joint_space": ("two_link_fleet", 500.0, None),  # x_i = q_i: the points are the agents' q
}


def _joint_space_two_link(rate: float):
    """two_link_fleet in joint space (x_i = q_i), the agents 0.36 rad apart, recorded at every tick."""
    from fleet.io.scenario import read_toml, validate

    raw = read_toml(DEMOS / "two_link_fleet.toml")
    raw["formation"].update(space="joint", target=[0.3, 0.2], avoidance_radius=0.05, sensing_radius=0.1)
    for k, a in enumerate(raw["agents"]):
        a.update(offset=[0.3 * k, -0.2 * k], q0=[0.3 * k, 0.5 - 0.2 * k])
        a.pop("points", None)
    raw["simulation"].update(control_rate=rate, duration=0.1, record_dt=1.0 / rate)
    return validate(raw, "two_link_fleet in joint space (test)")


@functools.cache
def _run(key: str):
    """(result, certificate) of a 0.1 s sampled run recorded at every tick."""
    demo, rate, extra = RUNS[key]
    made, orig = [], sampled_io.run_certificate

    def capture(*args):
        made.append(orig(*args))
        return made[-1]

    sampled_io.run_certificate = capture
    try:
        res = fleet.simulate(_joint_space_two_link(rate) if extra is None else fleet.load_scenario(
            DEMOS / f"{demo}.toml", [f"simulation.control_rate={rate}", "simulation.duration=0.1",
                                     f"simulation.record_dt={1.0 / rate}", *extra]))
    finally:
        sampled_io.run_certificate = orig
    return res, made[0]


def _floors(cert, dists, delta, B):
    """Per class the reach floors d − δ_a − δ_b (joint space: the points' reach is ‖B_i‖₂ of the travel B, as
    the tick takes it)."""
    out = []
    for c, d in zip(cert.classes, dists, strict=True):
        if c.name == "points" and cert.spec.joint_space:
            dq = np.array([np.linalg.norm(B[cert._voff[i]: cert._voff[i + 1]]) for i in range(cert.spec.N)])
            out.append(d - dq[c.a] - dq[c.b])
        else:
            out.append(d - delta[c.a] - delta[c.b])
    return out


@pytest.mark.parametrize("key", list(RUNS))
def test_the_compiled_floors_equal_the_oracles_on_every_recorded_tick(key):
    """Every tick's floors at its own travel bound B (as the run certified them), and at 30 × and 300 × B so that
    many more pairs pass the broad phase: equal to the oracle's; a pair the broad phase leaves out keeps the
    spheres' gap, a lower bound whose floor stays ≥ R."""
    res, cert = _run(key)
    assert res.summary["theory"]["sampled"]["run_certificate"]["holds"]
    oracle = OracleDistances(cert)
    t, qs = res.arrays["t"], res.agent_arrays["q"]
    assert len(cert.times) == len(t) and np.allclose(cert.times, t, atol=1e-12)
    skipped = narrow = coal_only = 0
    worst = 0.0
    for k, B in enumerate(cert.travel):
        q = [x[k] for x in qs]
        for scale in (1.0, 30.0, 300.0):
            delta = np.append(cert._lever @ (scale * B), 0.0)
            fast = _floors(cert, cert._distances(q, delta), delta, scale * B)
            slow = _floors(cert, oracle(q, delta), delta, scale * B)
            for c, f, s in zip(cert.classes, fast, slow, strict=True):
                assert f.shape == s.shape, c.name
                off = np.flatnonzero(np.abs(f - s) > TOL)
                for w in off:  # coal's near-parallel capsules only (module docstring)
                    coal_only += 1
                    assert c.name in ("bodies", "self") and f[w] < s[w], (c.name, cert._name(c, w))
                    assert abs(f[w] - _exact_pair_floor(cert, c.name, w, delta)) <= TOL
                worst = max(worst, float(np.max(np.abs(np.delete(f, off) - np.delete(s, off)), initial=0.0)))
                if c.name in oracle.skipped:
                    out = oracle.skipped[c.name]
                    R = _sensing_radii(cert, c.name)
                    assert np.all(f[out] >= R[out]), c.name  # the gap's floor: still a lower bound, ≥ R
                    skipped += int(out.sum())
                    narrow += int((~out).sum())
            if scale == 1.0:  # the run's own record of this tick: the smallest floor of each class
                mins = [float(f.min()) if len(f) else np.inf for f in fast]
                assert np.allclose(mins, cert.tick_floors[k][: len(mins)], rtol=0.0, atol=TOL)
    assert worst <= TOL, worst
    assert skipped > 0 and narrow > 0  # both branches of the broad phase were compared
    assert coal_only <= 10  # a handful of near-parallel pairs, not a systematic difference


def _segment_distance(p1, q1, p2, q2) -> float:
    """min ‖P(s) − Q(t)‖ over the segments [p1, q1], [p2, q2] (3,): golden section on s of the convex
    f(s) = dist(P(s), segment 2) (its closed-form projection); independent of Ericson's closed form."""
    d2 = q2 - p2

    def f(s):
        x = p1 + s * (q1 - p1)
        t = np.clip((x - p2) @ d2 / (d2 @ d2), 0.0, 1.0)
        return float(np.linalg.norm(x - p2 - t * d2))

    lo, hi, g = 0.0, 1.0, (np.sqrt(5.0) - 1.0) / 2.0
    for _ in range(200):
        a, b = hi - g * (hi - lo), lo + g * (hi - lo)
        lo, hi = (lo, b) if f(a) <= f(b) else (a, hi)
    return min(f(0.5 * (lo + hi)), f(0.0), f(1.0))


def _exact_pair_floor(cert, name: str, w: int, delta) -> float:
    """The floor of capsule pair w of class ``name`` from :func:`_segment_distance` on the compiled pass's
    world axis ends (the placements are checked against Pinocchio's elsewhere)."""
    reach = cert._reach
    pairs = cert._bodies.pairs if name == "bodies" else cert._self
    a, b = int(pairs.I[w]), int(pairs.J[w])
    W = reach.W
    rad = [float(reach.shapes[x].radius) for x in (a, b)]
    c = next(c for c in cert.classes if c.name == name)
    return _segment_distance(W[a, 0], W[a, 1], W[b, 0], W[b, 1]) - rad[0] - rad[1] - delta[c.a[w]] - delta[c.b[w]]


def _sensing_radii(cert, name: str) -> np.ndarray:
    if name == "bodies":
        p = cert._bodies.pairs
        return p.R[p.I, p.J]
    return np.full(len(cert._self.I), cert._self.R)


def test_shapes_the_kernel_does_not_handle_go_through_coal_and_points_meet_the_obstacles():
    """Box and cylinder bodies: their pairs (bodies, own links, the wall) are left to coal at some tick, and
    the agents without bodies put their points against the wall (the kernel's point rows)."""
    res, cert = _run("two_link_convex")
    reach = cert._reach
    assert not all(isinstance(s, (coal.Capsule, coal.Sphere)) for s in reach.shapes)
    assert np.any(reach.orow[:, 0] == 1) and np.any(reach.orow[:, 0] == 0)
    left = 0
    oracle = OracleDistances(cert)
    qs = res.agent_arrays["q"]
    for k in range(0, len(cert.travel), 10):
        q = [x[k] for x in qs]
        delta = np.append(cert._lever @ (300.0 * cert.travel[k]), 0.0)
        fast = cert._distances(q, delta)
        left += int(reach.n_todo[0])
        for f, s in zip(fast, oracle(q, delta), strict=True):
            assert np.allclose(f, s, rtol=0.0, atol=TOL)
    assert left > 0


def _synthetic_robot():
    """A chain of every joint kind the kernel takes: unbounded revolute (cos, sin), revolute about a skew axis,
    prismatic along x and along a skew axis, revolute about y; on a rotated, shifted base."""
    model = pin.Model()
    rng = np.random.default_rng(5)
    axis = rng.normal(size=3)
    joints = [pin.JointModelRUBZ(), pin.JointModelRevoluteUnaligned(*(axis / np.linalg.norm(axis))),
              pin.JointModelPX(), pin.JointModelPrismaticUnaligned(*(axis[::-1] / np.linalg.norm(axis))),
              pin.JointModelRY()]
    parent = 0
    for k, jm in enumerate(joints):
        place = pin.SE3(pin.rpy.rpyToMatrix(*rng.uniform(-1, 1, 3)), rng.uniform(-0.3, 0.3, 3))
        parent = model.addJoint(parent, jm, place, f"j{k}")
    base = SimpleNamespace(rotation=pin.rpy.rpyToMatrix(0.1, -0.2, 0.7), position=np.array([0.4, -0.1, 0.2]))
    return SimpleNamespace(model=model, base=base)


@pytest.mark.parametrize("name", ["ur5", "two_link_arm", "synthetic"])
def test_the_certificates_own_forward_kinematics_is_pinocchios(name):
    robot = _synthetic_robot() if name == "synthetic" else Robot.load(name)
    robots = [robot, robot]  # two agents stacked: the second's slots and q entries are offset
    parent, kind, axis, qi, R0, p0, slot0 = joint_table(robots)
    S = len(parent)
    Rot, Tr = np.zeros((S + 1, 3, 3)), np.zeros((S + 1, 3))
    Rot[S] = np.eye(3)
    model, data = robot.model, robot.model.createData()
    base = pin.SE3(np.asarray(robot.base.rotation, dtype=float), np.asarray(robot.base.position, dtype=float))
    rng = np.random.default_rng(6)
    for _ in range(20):  # integrate from neutral: (cos, sin) pairs stay on the circle
        qs = [pin.integrate(model, pin.neutral(model), rng.uniform(-np.pi, np.pi, model.nv)) for _ in robots]
        joint_placements(np.concatenate(qs), parent, kind, axis, qi, R0, p0, Rot, Tr)
        for i, q in enumerate(qs):
            pin.forwardKinematics(model, data, q)
            for j in range(1, model.njoints):
                M = base * data.oMi[j]
                s = slot0[i] + j - 1
                assert np.allclose(Rot[s], M.rotation, atol=1e-12) and np.allclose(Tr[s], M.translation, atol=1e-12)


def test_the_compiled_travel_bound_is_the_numpy_one():
    """Random windows (1 to 3 holds, M SPD, both branches of min(Σ|F_k|√γ_k, ‖F‖/√σ)) and one without a bound
    (L_g T²/σ ≥ 1): the same E*, B and Q to 1e-12 relative (the same sums in another order)."""
    from oracle import joint_travel as oracle_travel

    from fleet.mathematics.reach_bound import ArmConstants, joint_travel

    rng = np.random.default_rng(7)
    for k in range(200):
        nv = int(rng.integers(1, 8))
        A = rng.normal(size=(nv, nv))
        M = A @ A.T + 0.1 * np.eye(nv)
        c = ArmConstants(sigma=float(rng.uniform(0.05, 2.0)), gamma=rng.uniform(0.1, 50.0, nv),
                         L_g=float(rng.uniform(0.0, 200.0)), d_sup=float(rng.uniform(0.0, 5.0)))
        T = 10.0 if k == 0 else float(rng.choice([1e-3, 2e-3, 5e-3]))
        v, F = rng.normal(scale=2.0, size=nv), rng.normal(scale=10.0, size=(int(rng.integers(1, 4)), nv))
        fast, (E, B, Q) = joint_travel(c, M, v, F, T), oracle_travel(c, M, v, F, T)
        if k == 0:
            assert E == fast.energy == np.inf and np.all(fast.B == np.inf) and fast.Q == np.inf
            continue
        assert np.isclose(fast.energy, E, rtol=1e-12, atol=0.0) and np.isclose(fast.Q, Q, rtol=1e-12, atol=0.0)
        assert np.allclose(fast.B, B, rtol=1e-12, atol=0.0)
