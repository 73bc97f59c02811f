"""The cell's barriers (fleet.bodies.obstacles, self_collision, joint_limits, cell): gradients against finite
differences, the compiled obstacle and self paths against coal, the scenario tables and `fleet check`'s refusals.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from helpers import DEMOS

import fleet
from fleet.bodies import BodyAvoidance
from fleet.bodies.cell import CellBarriers
from fleet.bodies.joint_limits import JointLimitBarrier, bounded_joints
from fleet.bodies.obstacles import ObstacleAvoidance, make_obstacle
from fleet.bodies.self_collision import SelfAvoidance
from fleet.errors import ScenarioError
from fleet.io.build import build_system
from fleet.io.scenario import load_scenario

Q_UR5 = np.array([0.0, -1.9, 1.9, -1.57, -1.57, 0.0])


@pytest.fixture(scope="module")
def ur5_cell():
    rb = fleet.Robot.load("ur5")
    ba = BodyAvoidance([rb], ["a"], sensing_radius=0.05, avoidance_radius=0.01, inter_robot=False)
    common = dict(sensing_radius=0.3, avoidance_radius=0.005, gain=1.0)
    obs = [make_obstacle("table", "halfspace", position=[0, 0, -0.3], normal=[0.1, 0, 1], **common),
           make_obstacle("box", "box", position=[0.7, 0.2, 0.3], rpy=[0.1, 0.2, 0.3], size=[0.1, 0.2, 0.3], **common),
           make_obstacle("ball", "sphere", position=[0.1, 0.7, 0.4], radius=0.05, **common),
           make_obstacle("post", "cylinder", position=[-0.7, 0.1, 0.4], rpy=[0.5, 0, 0], radius=0.05, length=0.4,
                         **common),
           make_obstacle("rail", "capsule", position=[0.0, -0.7, 0.5], rpy=[0, 0.5, 0], radius=0.05, length=0.3,
                         **common)]
    return rb, ba, ObstacleAvoidance(ba, obs)


def _fd(fun, q, h=1e-6):
    return np.array([(fun(q + h * e) - fun(q - h * e)) / (2 * h) for e in np.eye(len(q))])


def _clear_configs(ba, term, rng, n, lo=0.005):
    out = []
    while len(out) < n:
        q = Q_UR5 + rng.uniform(-1.2, 1.2, 6)
        tau, info = term.forces(ba.joint_state([q]))
        if np.isfinite(tau).all() and info.active > 0 and info.min_distance > lo + 0.01:
            out.append(q)
    return out


def test_obstacle_gradient_is_the_derivative_of_the_potential(ur5_cell):
    """κ Σ ∂V/∂q of every obstacle kind against central differences of Σ κ V (seeded UR5 configurations)."""
    _, ba, oa = ur5_cell
    rng = np.random.default_rng(0)
    kinds = set()
    for q in _clear_configs(ba, oa, rng, 8):
        tau, info = oa.forces(ba.joint_state([q]))
        kinds.add(info.closest[2])
        fd = _fd(lambda x: oa.forces(ba.joint_state([x]))[1].potential, q)
        np.testing.assert_allclose(tau, fd, rtol=1e-6, atol=1e-8 * max(1.0, np.abs(fd).max()))
    assert len(kinds) >= 2


def test_compiled_obstacle_path_matches_coal(ur5_cell):
    """The kernel's distances, forces and potential equal coal's for every kind (box, cylinder: golden section).

    Forces to 2e-4: coal's GJK on a cylinder's curved side stops ~1e-5 (relative) short in the witness
    points; the kernel agrees with central differences of its potential to ~1e-9 there (the test above)."""
    _, ba, oa = ur5_cell
    rng = np.random.default_rng(1)
    seen = set()
    for q in _clear_configs(ba, oa, rng, 12):
        st = ba.joint_state([q])
        t1, i1 = oa.forces(st)
        t2, i2 = oa.forces_coal(st)
        assert i1.candidates == i2.candidates and i1.active == i2.active
        assert i1.min_distance == pytest.approx(i2.min_distance, abs=1e-9)
        assert i1.potential == pytest.approx(i2.potential, rel=1e-6)
        np.testing.assert_allclose(t1, t2, rtol=2e-4, atol=1e-9)
        seen.add(i1.closest[2])
    dist = oa.distances([Q_UR5])  # the independent path agrees with the kernel on the close pairs
    d_kernel = oa._dist.reshape(len(oa.moving), len(oa.obstacles))
    oa.forces(ba.joint_state([Q_UR5]))
    close = np.isfinite(d_kernel)
    np.testing.assert_allclose(d_kernel[close], dist[close], atol=1e-9)
    assert len(seen) >= 2


def test_halfspace_distance_is_the_lowest_capsule_point():
    """A horizontal halfspace: d = min over the bodies' capsule ends of z − radius − z_plane."""
    rb = fleet.Robot.load("ur5")
    ba = BodyAvoidance([rb], ["a"], sensing_radius=0.05, avoidance_radius=0.01, inter_robot=False)
    oa = ObstacleAvoidance(ba, [make_obstacle("floor", "halfspace", position=[0, 0, -0.2], normal=[0, 0, 1],
                                              sensing_radius=0.05, avoidance_radius=0.01)])
    cp = ba.compiled
    H = ba.kinematics[0].placements(Q_UR5)
    d = oa.distances([Q_UR5])[:, 0]
    for m, b in enumerate(oa.moving):
        ends = H[b, :3, :3] @ cp.ends[b].T  # ends are in the joint frame: place them through the body frame
        z = [(ba.world_placements(ba.joint_state([Q_UR5]), np.array([b]))[0] @ np.linalg.inv(ba.local[b])
              @ np.r_[e, 1.0])[2] for e in cp.ends[b]]
        assert d[m] == pytest.approx(min(z) - cp.rad[b] + 0.2, abs=1e-9), ends


def test_self_collision_gradient_and_coal(ur5_cell):
    """Self pairs: κ Σ ∂V/∂q against central differences, and the compiled path against coal."""
    rb, ba, _ = ur5_cell
    sa = SelfAvoidance(ba, [rb], sensing_radius=0.25, avoidance_radius=0.005, srdf="auto")
    assert len(sa.I) > 0 and "ur5.srdf" in sa.description[0]
    rng = np.random.default_rng(2)
    for q in _clear_configs(ba, sa, rng, 6):
        st = ba.joint_state([q])
        tau, info = sa.forces(st)
        t2, i2 = sa.forces_coal(st)
        np.testing.assert_allclose(tau, t2, rtol=1e-6, atol=1e-9)
        assert info.potential == pytest.approx(i2.potential, rel=1e-8)
        fd = _fd(lambda x: sa.forces(ba.joint_state([x]))[1].potential, q)
        np.testing.assert_allclose(tau, fd, rtol=2e-4, atol=1e-6 * max(1.0, np.abs(fd).max()))


def test_self_pairs_leave_out_adjacent_and_srdf_pairs(ur5_cell):
    rb, ba, _ = ur5_cell
    with_srdf = SelfAvoidance(ba, [rb], sensing_radius=0.05, avoidance_radius=0.01, srdf="auto")
    without = SelfAvoidance(ba, [rb], sensing_radius=0.05, avoidance_radius=0.01, srdf="none")
    names = {frozenset(with_srdf.pair_name(a, b)[1:]) for a, b in zip(with_srdf.I, with_srdf.J, strict=True)}
    all_names = {frozenset(without.pair_name(a, b)[1:]) for a, b in zip(without.I, without.J, strict=True)}
    assert names < all_names  # the SRDF disables some non-adjacent pairs (forearm-wrist_2, ...)
    assert frozenset(("forearm_link_0", "wrist_2_link_0")) in all_names - names
    assert frozenset(("upper_arm_link_0", "forearm_link_0")) not in all_names  # adjacent
    assert frozenset(("upper_arm_link_0", "wrist_1_link_0")) in names  # the wrist against its own upper arm


@pytest.mark.parametrize("name", ["ur5", "panda", "kinova"])
def test_joint_limit_gradient(name):
    """κ Σ ∂V/∂q of the joint-limit barrier against differences along pin.integrate (nq ≠ nv: the Kinova)."""
    rb = fleet.Robot.load(name)
    jl = JointLimitBarrier([rb], ["a"], margin=0.3, clearance=0.002, gain=2.0)
    lims = bounded_joints([rb])
    assert lims and all(rb.model.joints[rb.model.getJointId(b.joint)].nq == 1 for b in lims)
    rng = np.random.default_rng(3)
    q = pin.neutral(rb.model)
    for lo, hi in zip(lims[::2], lims[1::2], strict=True):  # near the lower limit: inside the barrier's reach
        q[lo.q_index] = lo.limit + min(0.1, 0.3 * (hi.limit - lo.limit)) * (1 + 0.5 * rng.random())
    tau, info = jl.forces_flat(q)
    assert info.active >= len(lims) // 2 and info.potential > 0
    h = 1e-6
    fd = np.array([(jl.forces_flat(pin.integrate(rb.model, q, h * e))[1].potential
                    - jl.forces_flat(pin.integrate(rb.model, q, -h * e))[1].potential) / (2 * h)
                   for e in np.eye(rb.nv)])
    np.testing.assert_allclose(tau, fd, rtol=1e-5, atol=1e-8)


def test_kinova_bounded_joints_take_part_its_continuous_ones_do_not():
    rb = fleet.Robot.load("kinova")
    joints = {b.joint for b in bounded_joints([rb])}
    assert joints == {"j2s6s200_joint_2", "j2s6s200_joint_3", "j2s6s200_joint_5"}


def test_cell_potential_is_the_sum_of_its_terms(ur5_cell):
    rb, ba, oa = ur5_cell
    sa = SelfAvoidance(ba, [rb], sensing_radius=0.25, avoidance_radius=0.005)
    jl = JointLimitBarrier([rb], ["a"], margin=1.0, clearance=0.02)
    cell = CellBarriers(ba, obstacles=oa, self_collision=sa, joint_limits=jl, inter_robot=False)
    q = _clear_configs(ba, oa, np.random.default_rng(4), 1)[0]
    forces, info = cell.generalized_forces([q])
    st = ba.joint_state([q])
    parts = [oa.forces(st), sa.forces(st), jl.forces_flat(q)]
    assert info.potential == pytest.approx(sum(p[1].potential for p in parts), rel=1e-12)
    np.testing.assert_allclose(forces[0], sum(p[0] for p in parts), rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------- scenarios and fleet check
TABLE = ('obstacles=[{name = "table", shape = "box", size = [2.0, 2.0, 0.05], position = [0.0, 0.0, -0.055], '
         'sensing_radius = 0.05, avoidance_radius = 0.01}]')


def test_fleet_check_refuses_a_start_inside_an_obstacle():
    bad = TABLE.replace("-0.055", "0.3")
    with pytest.raises(ScenarioError) as exc:
        build_system(load_scenario(DEMOS / "ur5_fleet.toml", [bad]))
    msg = str(exc.value)
    assert "obstacles[0]" in msg and "obstacle 'table'" in msg and "body '" in msg and "agent 'a" in msg


def test_fleet_check_refuses_a_joint_start_within_clearance():
    with pytest.raises(ScenarioError) as exc:
        q0 = "agents[1].q0=[0.0, -0.6162, 0.0, -0.1, 0.0, 1.3961, 0.8]"  # panda_joint4 0.03 below its upper -0.07
        build_system(load_scenario(DEMOS / "mixed_fleet.toml", ["joint_limits={clearance = 0.05}", q0]))
    msg = str(exc.value)
    assert "agents[1].q0" in msg and "panda_joint4" in msg and "clearance" in msg


@pytest.mark.parametrize(("entry", "needle"), [
    ('{name = "b", shape = "box", position = [0, 0, 1]}', "needs size"),
    ('{name = "b", shape = "sphere", radius = 0.1, size = [1, 1, 1]}', "takes only radius"),
    ('{name = "b", shape = "halfspace", normal = [0, 0, 0]}', "non-zero"),
    ('{name = "b", shape = "cone", radius = 0.1}', "shape"),
    ('{name = "b", shape = "sphere", radius = 0.1, sensing_radius = 0.01, avoidance_radius = 0.02}', "smaller"),
    ('{name = "b", shape = "mesh", mesh = "nope.stl"}', "does not exist"),
    ('{name = "b", urdf = "nope.urdf"}', "could not be loaded"),
    ('{name = "b", shape = "box", urdf = "cell/fixture.urdf", size = [1, 1, 1]}', "either shape"),
    ('{name = "b", shape = "sphere", radius = 0.1, position = [3, 3, 3]}, {name = "b", shape = "sphere", '
     'radius = 0.1, position = [4, 4, 4]}', "unique"),
])
def test_bad_obstacles_are_refused(entry, needle):
    with pytest.raises(ScenarioError) as exc:
        build_system(load_scenario(DEMOS / "ur5_fleet.toml", [f"obstacles=[{entry}]"]))
    assert needle in str(exc.value) and "obstacles" in str(exc.value)


def test_point_obstacle_gradient():
    """Tracked points of agents without bodies: κ Σ ∂V/∂q against central differences, every obstacle kind."""
    from fleet.bodies.point_obstacles import PointObstacleAvoidance

    rb = fleet.Robot.load("point_mass_3d")
    common = dict(sensing_radius=1.0, avoidance_radius=0.05)
    obs = [make_obstacle("floor", "halfspace", position=[0, 0, -0.5], normal=[0.2, 0, 1], **common),
           make_obstacle("box", "box", position=[0.8, 0.0, 0.0], rpy=[0.3, 0.2, 0.1], size=[0.3, 0.4, 0.5], **common),
           make_obstacle("ball", "sphere", position=[-0.7, 0.3, 0.1], radius=0.2, **common),
           make_obstacle("post", "cylinder", position=[0.0, 0.9, 0.0], rpy=[0.4, 0, 0], radius=0.1, length=0.6,
                         **common)]
    pa = PointObstacleAvoidance([rb], ["a"], [[rb.default_frame]], obs)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = rng.uniform(-0.3, 0.3, rb.nq)
        tau, info = pa.forces([q])
        assert info.active >= 3 and np.isfinite(tau).all()
        fd = _fd(lambda x: pa.forces([x])[1].potential, q)
        np.testing.assert_allclose(tau, fd, rtol=1e-5, atol=1e-9 * max(1.0, np.abs(fd).max()))


def test_agents_without_bodies_avoid_obstacles_with_their_points():
    """Paper-like point masses left out of [bodies] keep their tracked points beyond r_obs of a pillar."""
    from helpers import point_mass_fleet, scenario

    from fleet.loop.simulation import simulate

    raw = point_mass_fleet([[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]])
    raw["simulation"]["duration"] = 3.0
    raw["bodies"] = {"sensing_radius": 2.0, "avoidance_radius": 1.0, "agents": ["a1"]}
    raw["obstacles"] = [{"name": "pillar", "shape": "cylinder", "radius": 8.0, "length": 10.0,
                         "position": [20.0, -30.0, 0.0], "sensing_radius": 15.0, "avoidance_radius": 3.0}]
    sc = scenario(raw)
    system, extra = build_system(sc)
    oa = extra["cell"].obstacles
    assert oa.points is not None and [i for i, _ in oa.points.points] == [1, 2, 3]
    res = simulate(sc)
    assert res.ok, res.summary["error"]
    D = np.array([oa.distances([q[k] for q in res.agent_arrays["q"]]) for k in range(len(res.t))])
    assert D.min() > 3.0 and D[:, 1:].min() < 15.0  # a point entered the sensing ring and stayed beyond r_obs
    assert res.summary["min_obstacle_distance"]["value"] == pytest.approx(float(D.min()), abs=1e-9)


def test_fleet_check_lists_the_pairs_that_take_part(capsys):
    from fleet.cli.main import main

    assert main(["check", str(DEMOS / "cell_fixture.toml")]) == 0
    out = capsys.readouterr().out
    assert "cell: obstacle 'fixture/block_0': box" in out and "cell: obstacle 'fixture/post_0': cylinder" in out
    assert "obstacle pairs of 'a1': 7 moving bodies (shoulder_link_0," in out  # base_link_0 does not move
    assert "base_link_0," not in out.split("obstacle pairs of 'a1'")[1].splitlines()[0]
    line = next(s for s in out.splitlines() if "self-collision pairs of 'a1'" in s)
    assert "upper_arm_link_0-wrist_1_link_0" in line and "forearm_link_0-wrist_2_link_0" not in line  # SRDF
    assert "joint limits of 'a2': 6 bounded joints" in out


def test_mesh_obstacle_is_its_convex_hull_and_its_gradient_holds(ur5_cell):
    """A mesh obstacle (a UR5 wrist mesh as a fixture): coal on its convex hull, inside the compiled evaluation."""
    import example_robot_data

    rb, ba, _ = ur5_cell
    mesh = (example_robot_data.getModelPath("ur_description/urdf/ur5_robot.urdf")
            + "/ur_description/meshes/ur5/collision/wrist1.stl")
    ob = make_obstacle("guard", "mesh", mesh=mesh, position=[0.45, 0.1, 0.35], rpy=[0.3, 0.0, 0.2],
                       sensing_radius=0.3, avoidance_radius=0.005)
    assert ob.kind == "mesh" and len(ob.spec()["vertices"]) >= 4
    oa = ObstacleAvoidance(ba, [ob])
    rng = np.random.default_rng(6)
    for q in _clear_configs(ba, oa, rng, 4):
        tau, info = oa.forces(ba.joint_state([q]))
        assert info.closest[2] == "guard"
        fd = _fd(lambda x: oa.forces(ba.joint_state([x]))[1].potential, q)
        np.testing.assert_allclose(tau, fd, rtol=1e-4, atol=1e-7 * max(1.0, np.abs(fd).max()))


def test_fused_cell_call_equals_the_terms_one_by_one():
    """Two UR5s with inter-robot, obstacle, self and joint-limit barriers: the one compiled call
    (fleet.bodies.cell_kernel) gives the sum of the terms evaluated separately, and the same infos."""
    from fleet.robot.placement import Placement

    rbs = [fleet.Robot.load("ur5", base=Placement.from_rpy([0.4, 0.0, 0.0], [0.0, 0.0, np.pi])),
           fleet.Robot.load("ur5", base=Placement.from_rpy([-0.4, 0.0, 0.0], [0.0, 0.0, 0.0]))]
    ba = BodyAvoidance(rbs, ["a", "b"], sensing_radius=0.3, avoidance_radius=0.005)
    oa = ObstacleAvoidance(ba, [make_obstacle("table", "box", position=[0, 0, -0.3], size=[2, 2, 0.1],
                                              sensing_radius=0.4, avoidance_radius=0.005)])
    sa = SelfAvoidance(ba, rbs, sensing_radius=0.25, avoidance_radius=0.005)
    jl = JointLimitBarrier(rbs, ["a", "b"], margin=3.0, clearance=0.02)
    cell = CellBarriers(ba, obstacles=oa, self_collision=sa, joint_limits=jl)
    assert cell._fused is not None
    rng = np.random.default_rng(7)
    done = 0
    while done < 4:
        qs = [Q_UR5 + rng.uniform(-0.8, 0.8, 6) for _ in rbs]
        forces, info = cell.generalized_forces(qs)
        if not all(np.isfinite(f).all() for f in forces) or not info.potential < np.inf:
            continue
        done += 1
        st = ba.joint_state(qs)
        fb, ib = ba.compiled.generalized_forces(qs, st)
        to, io = oa.forces(st)
        ts, is_ = sa.forces(st)
        tj, ij = jl.forces_flat(np.concatenate(qs))
        want = np.concatenate(fb) + to + ts + tj
        np.testing.assert_allclose(np.concatenate(forces), want, rtol=1e-12, atol=1e-12)
        assert info.potential == pytest.approx(ib.potential + io.potential + is_.potential + ij.potential, rel=1e-12)
        last = cell.last
        assert last["bodies"] == ib and last["self"].closest == is_.closest and last["obstacles"].active == io.active
        assert last["joint_limits"].min_distance == ij.min_distance and last["joint_limits"].active == ij.active


def test_self_pairs_in_contact_at_the_start_are_left_out():
    """The Panda with its fingers free: finger capsules overlap at q0 and are left out (listed), every
    remaining pair starts beyond r_self."""
    from fleet.bodies.cell_config import _leave_out_initial_contacts

    rb = fleet.Robot.load("panda")
    ba = BodyAvoidance([rb], ["p"], sensing_radius=0.05, avoidance_radius=0.01, inter_robot=False)
    sa = SelfAvoidance(ba, [rb], sensing_radius=0.05, avoidance_radius=0.01)
    q0 = pin.neutral(rb.model)
    before = len(sa.I)
    d0 = sa.distances([q0])
    _leave_out_initial_contacts(sa, [q0])
    assert len(sa.left_out) == int((d0 <= sa.r).sum()) > 0 and len(sa.I) == before - len(sa.left_out)
    assert sa.distances([q0]).min() > sa.r
    assert all(i == 0 for i, _, _ in sa.left_out)


def test_missing_srdf_is_refused():
    with pytest.raises(ScenarioError) as exc:
        build_system(load_scenario(DEMOS / "cell_fixture.toml", ['self_collision.srdf="nope.srdf"']))
    assert "self_collision.srdf" in str(exc.value) and "does not exist" in str(exc.value)


def test_joint_limits_without_a_bodies_table_build_and_keep_the_start_potential_finite():
    """[joint_limits] alone (no [bodies]): fleet check's start checks read the cell's potential."""
    sc = load_scenario(DEMOS / "paper_simple_do.toml", ["joint_limits={clearance = 0.05, margin = 0.5}"])
    system, _ = build_system(sc)
    q0 = [np.asarray(a.q0) for a in system.agents]
    pot = float(system.bodies.potential(q0))
    assert np.isfinite(pot) and pot == 0.0  # the corners of the square (±50) are far inside ±100


@pytest.mark.parametrize("demo", ["ur5_fleet", "mixed_fleet"])
def test_the_law_binds_the_cell_to_its_kinematics_pass(demo):
    """The controller's one compiled call of the cell's barriers on its own kinematics pass
    (CellBarriers.bind_pass) gives the torques and the info of the barriers' unbound path, at seeded states
    (uniform rows: forces straight into the law's buffer, fused with the gather and the law in
    FleetLaw.evaluate; the mixed fleet's padded rows: copied)."""
    sc = load_scenario(DEMOS / f"{demo}.toml", ["self_collision={enabled = true}", "simulation.duration=0.01"])
    system, _ = build_system(sc)
    law = system.law
    assert law._cell_run is not None and (law._fused_cell is not None) == (demo == "ur5_fleet")
    y0 = system.initial_state()
    rng = np.random.default_rng(3)
    for _ in range(3):
        y = y0.copy()
        y[: system.nq_total] += rng.uniform(-0.3, 0.3, system.nq_total)
        system.load(y)
        law.evaluate(count=False)  # uniform rows: the pass's copies, the cell and the law in one compiled call
        tau, info = law.tau.copy(), law.body_info
        run, law._cell_run = law._cell_run, None  # the unbound path: JointState copies and generalized_forces
        fused, law._fused_cell = law._fused_cell, None
        try:
            law.measure()
            law.torques(count=False)
            assert np.allclose(law.tau, tau, rtol=0.0, atol=1e-12 * (1.0 + np.abs(tau).max()))
            assert law.body_info.potential == pytest.approx(info.potential, rel=1e-12, abs=1e-300)
            assert law.body_info.min_distance == info.min_distance
        finally:
            law._cell_run, law._fused_cell = run, fused
