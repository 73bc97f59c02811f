r"""Mathematics of :class:`fleet.Robot`: closed forms, finite differences, identities.

Oracles: the textbook two-link arm (Spong, Hutchinson & Vidyasagar, Sec. 7.3),
the point masses (M = I, C = 0), central finite differences along tangent
directions :math:`q \oplus \epsilon e_k`, and the identities

.. math::  \dot M - 2C \text{ skew},\quad C(q, v) v = \mathrm{nle}(q, v) - g(q),
           \quad M \ddot q + C \dot q + g = \tau .
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
import pytest

from fleet import Placement, Robot, RobotError

G0 = 9.81  # [m/s^2]
PLANAR_ARMS = ("two_link_arm", "three_link_arm")
URDF_ARMS = ("ur5", "panda", "kinova")  # kinova: continuous joints, nq = 9 != nv = 6
ARMS = PLANAR_ARMS + URDF_ARMS
N_STATES = 3  # random states per robot and test: enough to catch errors, fast
TILTED = Placement.from_rpy(position=(0.3, -1.2, 0.5), rpy=(0.4, -0.7, 1.1))


@functools.cache
def robot(name: str, **kwargs) -> Robot:
    return Robot.load(name, **kwargs)


def random_state(r: Robot, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q, v, w): a configuration in the limits and two velocity-sized vectors."""
    return r.random_configuration(rng), rng.standard_normal(r.nv), rng.standard_normal(r.nv)


def tangent_fd(r: Robot, f, q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Central differences of f along each tangent direction: columns (f(q+) - f(q-)) / 2 eps."""
    cols = []
    for k in range(r.nv):
        e = np.zeros(r.nv)
        e[k] = eps
        cols.append((f(r.integrate(q, e)) - f(r.integrate(q, -e))) / (2 * eps))
    return np.stack(cols, axis=-1)


def assert_rel(actual: np.ndarray, expected: np.ndarray, rtol: float) -> None:
    """‖actual − expected‖ ≤ rtol · max(‖expected‖, 1) (Frobenius norms)."""
    err = np.linalg.norm(actual - expected)
    scale = max(np.linalg.norm(expected), 1.0)
    assert err <= rtol * scale, f"relative error {err / scale:.3g} > {rtol:g}"


def mass_matrix_rate(r: Robot, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    r"""Ṁ(q, v): column j is :math:`\partial (M e_j)/\partial q \cdot v`, shape (nv, nv)."""
    eye = np.eye(r.nv)
    return np.stack([r.mass_matrix_jacobian(q, eye[j]) @ v for j in range(r.nv)], axis=1)


# ------------------------------------------------------------ closed forms
# two_link_arm.urdf: uniform rods, centre of mass at mid-length, rotation about -y.
M1, L1, LC1 = 2.0, 0.5, 0.25
M2, L2, LC2 = 1.5, 0.4, 0.2
I1_URDF = M1 * L1**2 / 12  # the URDF's iyy, written to full precision
I2 = M2 * L2**2 / 12


def spong_two_link(q, v, i1=I1_URDF, i2=I2):
    """Textbook M, C, g of the two-link arm with gravity g0 along world -z."""
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    m11 = M1 * LC1**2 + M2 * (L1**2 + LC2**2 + 2 * L1 * LC2 * c2) + i1 + i2
    m12 = M2 * (LC2**2 + L1 * LC2 * c2) + i2
    m22 = M2 * LC2**2 + i2
    h = -M2 * L1 * LC2 * s2
    C = np.array([[h * v[1], h * (v[0] + v[1])], [-h * v[0], 0.0]])
    g1 = (M1 * LC1 + M2 * L1) * G0 * np.cos(q[0]) + M2 * LC2 * G0 * np.cos(q[0] + q[1])
    g2 = M2 * LC2 * G0 * np.cos(q[0] + q[1])
    return np.array([[m11, m12], [m12, m22]]), C, np.array([g1, g2])


def test_two_link_urdf_inertia_is_a_uniform_rod():
    inertias = robot("two_link_arm").model.inertias  # about the centre of mass
    assert inertias[1].inertia[1, 1] == pytest.approx(I1_URDF, rel=1e-15)
    assert inertias[1].mass == M1
    assert inertias[2].inertia[1, 1] == pytest.approx(I2, rel=1e-15) and inertias[2].mass == M2
    np.testing.assert_array_equal(inertias[1].lever, [LC1, 0, 0])
    np.testing.assert_array_equal(inertias[2].lever, [LC2, 0, 0])


def test_two_link_arm_matches_textbook_closed_form(rng):
    r = robot("two_link_arm")
    for _ in range(8):
        q, v, _ = random_state(r, rng)
        M, C, g = spong_two_link(q, v)
        np.testing.assert_allclose(r.mass_matrix(q), M, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(r.coriolis_matrix(q, v), C, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(r.gravity(q), g, rtol=1e-12, atol=1e-12)


def test_two_link_arm_at_rest_pose_points_along_x_and_lifts_with_positive_angle():
    r = robot("two_link_arm")
    np.testing.assert_allclose(r.frame_position([0.0, 0.0], "ee"), [L1 + L2, 0, 0], atol=1e-15)
    np.testing.assert_allclose(
        r.frame_position([np.pi / 2, 0.0], "ee"), [0, 0, L1 + L2], atol=1e-15
    )


def test_two_link_arm_armature_adds_to_the_diagonal(rng):
    a = np.array([0.05, 0.02])  # [kg m^2]
    r = robot("two_link_arm", armature=tuple(a))
    np.testing.assert_array_equal(r.armature, a)
    for _ in range(N_STATES):
        q, v, _ = random_state(r, rng)
        M, C, g = spong_two_link(q, v)
        np.testing.assert_allclose(r.mass_matrix(q), M + np.diag(a), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(r.coriolis_matrix(q, v), C, rtol=1e-12, atol=1e-13)
        tau = rng.standard_normal(2)
        qdd = np.linalg.solve(M + np.diag(a), tau - C @ v - g)
        np.testing.assert_allclose(r.forward_dynamics(q, v, tau), qdd, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(
    ("name", "g_expected"),
    [("planar_point_mass", [0.0, 0.0]), ("point_mass_3d", [0.0, 0.0, G0])],
)
def test_point_masses_have_identity_mass_and_no_coriolis(name, g_expected, rng):
    r = robot(name)
    for _ in range(N_STATES):
        q, v, _ = random_state(r, rng)
        q = q * 0.01  # limits are +-1000 m: stay at a moderate scale
        np.testing.assert_allclose(r.mass_matrix(q), np.eye(r.nv), atol=1e-14)
        np.testing.assert_allclose(r.coriolis_matrix(q, v), np.zeros((r.nv, r.nv)), atol=1e-14)
        np.testing.assert_allclose(r.gravity(q), g_expected, atol=1e-12)
        np.testing.assert_allclose(r.mass_matrix_jacobian(q, v), np.zeros((r.nv, r.nv)), atol=1e-14)


# --------------------------------------------------- derivatives and identities
@pytest.mark.parametrize("name", ARMS)
def test_mass_matrix_jacobian_matches_finite_differences(name, rng):
    r = robot(name)
    for _ in range(N_STATES):
        q, _, w = random_state(r, rng)
        fd = tangent_fd(r, lambda qq, w=w: r.mass_matrix(qq) @ w, q)
        assert_rel(r.mass_matrix_jacobian(q, w), fd, 1e-6)


@pytest.mark.parametrize("name", ARMS)
def test_mass_matrix_rate_minus_twice_coriolis_is_skew(name, rng):
    r = robot(name)
    for _ in range(N_STATES):
        q, v, _ = random_state(r, rng)
        mdot = mass_matrix_rate(r, q, v)
        # Ṁ itself against differences along the flow q(t) = q ⊕ t v
        eps = 1e-6
        fd = (r.mass_matrix(r.integrate(q, eps * v)) - r.mass_matrix(r.integrate(q, -eps * v))) / (
            2 * eps
        )
        assert_rel(mdot, fd, 1e-6)
        n = mdot - 2 * r.coriolis_matrix(q, v)
        assert np.abs(n + n.T).max() <= 1e-10 * max(np.abs(mdot).max(), 1.0)


@pytest.mark.parametrize("name", ARMS)
def test_coriolis_terms_are_consistent(name, rng):
    r = robot(name)
    for _ in range(N_STATES):
        q, v, _ = random_state(r, rng)
        cv = r.coriolis_matrix(q, v) @ v
        scale = max(np.abs(r.nonlinear_effects(q, v)).max(), 1.0)
        np.testing.assert_allclose(cv, r.nonlinear_effects(q, v) - r.gravity(q), atol=1e-10 * scale)
        np.testing.assert_allclose(r.coriolis_vector(q, v), cv, atol=1e-10 * scale)
        np.testing.assert_allclose(r.coriolis_vector(q, np.zeros(r.nv)), 0.0, atol=1e-14)


@pytest.mark.parametrize("name", ARMS)
def test_mass_matrix_is_symmetric_positive_definite(name, rng):
    r = robot(name)
    for _ in range(N_STATES):
        M = r.mass_matrix(r.random_configuration(rng))
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


@pytest.mark.parametrize("armature", [None, 0.1])
@pytest.mark.parametrize("name", ARMS)
def test_forward_dynamics_inverts_the_equation_of_motion(name, armature, rng):
    r = robot(name, armature=armature)
    for _ in range(N_STATES):
        q, v, tau = random_state(r, rng)
        qdd = r.forward_dynamics(q, v, tau)
        lhs = r.mass_matrix(q) @ qdd + r.coriolis_matrix(q, v) @ v + r.gravity(q)
        assert_rel(lhs, tau, 1e-10)


@pytest.mark.parametrize("name", ["panda", "kinova", "three_link_arm"])
def test_armature_shifts_only_the_diagonal_of_m(name, rng):
    plain, heavy = robot(name), robot(name, armature=0.25)
    np.testing.assert_array_equal(heavy.armature, np.full(plain.nv, 0.25))
    np.testing.assert_array_equal(plain.armature, np.zeros(plain.nv))
    for _ in range(N_STATES):
        q, v, w = random_state(plain, rng)
        np.testing.assert_allclose(
            heavy.mass_matrix(q), plain.mass_matrix(q) + 0.25 * np.eye(plain.nv), atol=1e-12
        )
        np.testing.assert_allclose(
            heavy.mass_matrix_jacobian(q, w), plain.mass_matrix_jacobian(q, w)
        )
        np.testing.assert_allclose(heavy.coriolis_matrix(q, v), plain.coriolis_matrix(q, v))
        M, dMv, Mv = heavy._mass_terms(q, v)  # the simulator's fast path
        np.testing.assert_allclose(M, heavy.mass_matrix(q), atol=1e-12)
        np.testing.assert_allclose(Mv, M @ v, atol=1e-12)
        np.testing.assert_allclose(dMv, heavy.mass_matrix_jacobian(q, v), atol=1e-12)


def test_with_base_keeps_armature_and_locked_joints():
    r = robot("panda", locked_joints=("panda_finger_joint1", "panda_finger_joint2"), armature=0.3)
    moved = r.with_base(TILTED)
    assert moved.base == TILTED and r.base == Placement()
    assert moved.nv == 7 and moved.locked_joints == r.locked_joints
    np.testing.assert_array_equal(moved.armature, np.full(7, 0.3))
    q = r.neutral()
    np.testing.assert_allclose(moved.mass_matrix(q), r.mass_matrix(q), atol=1e-12)


def test_armature_property_is_a_read_only_copy():
    r = robot("two_link_arm", armature=0.5)
    a = r.armature
    with pytest.raises(ValueError):
        a[0] = 10.0
    assert not np.shares_memory(a, r.armature)
    np.testing.assert_array_equal(r.armature, [0.5, 0.5])


# ------------------------------------------------------- frames and base placement
@pytest.mark.parametrize("name", ("point_mass_3d",) + ARMS)
def test_frame_jacobian_matches_finite_differences_with_tilted_base(name, rng):
    r = robot(name).with_base(TILTED)
    frame = r.default_frame
    for _ in range(N_STATES):
        q = r.random_configuration(rng)
        if name == "point_mass_3d":
            q = q * 0.01
        fd = tangent_fd(r, lambda qq: r.frame_position(qq, frame), q)
        J = r.frame_jacobian(q, frame)
        assert J.shape == (3, r.nv)
        assert_rel(J, fd, 1e-6)


@pytest.mark.parametrize("name", ("two_link_arm", "ur5", "kinova"))
def test_base_placement_maps_positions_and_jacobians(name, rng):
    here, there = robot(name), robot(name).with_base(TILTED)
    R, t = TILTED.rotation, TILTED.position
    for _ in range(N_STATES):
        q = here.random_configuration(rng)
        for frame in (here.default_frame, here.joint_names[-1]):
            p = here.frame_position(q, frame)
            np.testing.assert_allclose(there.frame_position(q, frame), R @ p + t, atol=1e-12)
            np.testing.assert_allclose(TILTED.apply(p), R @ p + t, atol=1e-15)
            np.testing.assert_allclose(
                there.frame_jacobian(q, frame), R @ here.frame_jacobian(q, frame), atol=1e-12
            )
        # dynamics do not depend on where the base is, gravity does
        np.testing.assert_allclose(there.mass_matrix(q), here.mass_matrix(q), atol=1e-12)


def test_vertical_planar_point_mass_feels_gravity():
    # base y -> world z: the second joint now lifts the mass against gravity
    upright = robot("planar_point_mass").with_base(Placement.from_rpy(rpy=(np.pi / 2, 0, 0)))
    np.testing.assert_allclose(upright.gravity([0.3, -0.2]), [0.0, G0], atol=1e-12)
    assert np.linalg.norm(robot("planar_point_mass").gravity([0.3, -0.2])) == 0.0


def test_point_mass_3d_gravity_is_world_minus_z_in_base_coordinates():
    r = robot("point_mass_3d").with_base(TILTED)
    np.testing.assert_allclose(r.gravity(np.zeros(3)), TILTED.rotation.T @ [0, 0, G0], atol=1e-12)


@pytest.mark.parametrize("name", ("two_link_arm", "three_link_arm", "ur5", "kinova"))
def test_gravity_is_the_gradient_of_world_potential_energy(name, rng):
    r = robot(name).with_base(TILTED)
    model, data = r.model, r.model.createData()

    def potential(q):  # m g0 z_com of the moving bodies, z along the world's vertical
        com = pin.centerOfMass(model, data, q)  # base frame; data.mass[0]: their total mass
        return data.mass[0] * G0 * TILTED.apply(com)[2]

    for _ in range(N_STATES):
        q = r.random_configuration(rng)
        assert_rel(r.gravity(q), tangent_fd(r, potential, q), 1e-6)


# ----------------------------------------------------------- configurations
@pytest.mark.parametrize("name", ("planar_point_mass", "two_link_arm", "ur5", "panda", "kinova"))
def test_random_configuration_respects_finite_limits(name, rng):
    r = robot(name)
    lo, hi = r.lower_position_limit, r.upper_position_limit
    for _ in range(50):
        q = r.random_configuration(rng)
        assert q.shape == (r.nq,) and np.all(np.isfinite(q))
        assert np.all(q >= lo) and np.all(q <= hi)


def test_random_configuration_is_reproducible():
    r = robot("panda")
    a = r.random_configuration(np.random.default_rng(7))
    b = r.random_configuration(np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)


def test_random_configuration_with_empty_limits_samples_the_circle(rng):
    r = robot("double_pendulum")
    np.testing.assert_array_equal(r.lower_position_limit, r.upper_position_limit)
    qs = np.array([r.random_configuration(rng) for _ in range(200)])
    assert np.all(np.abs(qs) <= np.pi)
    assert qs.std(axis=0).min() > 1.0  # spread over [-pi, pi], not stuck at the limit 0


def test_random_configuration_of_continuous_joints_is_unit_cos_sin(rng):
    r = robot("kinova")
    pairs = [(j.idx_q, j.idx_q + 1) for j in r.model.joints[1:] if j.nq == 2 and j.nv == 1]
    assert len(pairs) == 3  # nq = 9 = 6 + 3
    angles = []
    for _ in range(200):
        q = r.random_configuration(rng)
        for c, s in pairs:
            assert q[c] ** 2 + q[s] ** 2 == pytest.approx(1.0, abs=1e-14)
            angles.append(np.arctan2(q[s], q[c]))
    # the whole circle is sampled, not just the (cos, sin) box limits [-1.01, 1.01]
    assert np.abs(angles).max() > 3.0 and np.abs(angles).min() < 0.1


def test_integrate_and_difference_are_inverse(rng):
    r = robot("kinova")
    for _ in range(N_STATES):
        q, v, _ = random_state(r, rng)
        np.testing.assert_allclose(r.difference(q, r.integrate(q, v)), v, atol=1e-12)


# --------------------------------------------------------------- locked joints
def test_locked_panda_fingers_leave_seven_joints():
    r = robot("panda", locked_joints=("panda_finger_joint1", "panda_finger_joint2"))
    assert (r.nq, r.nv) == (7, 7)
    assert len(r.joint_names) == 7 and not any("finger" in n for n in r.joint_names)
    assert r.mass_matrix(r.neutral()).shape == (7, 7)
    assert robot("panda").nv == 9


# ------------------------------------------------------------------- aliasing
def _outputs(r: Robot, q, v, w):
    f = r.default_frame
    fid = r.frame_id(f)
    return [
        r.mass_matrix(q),
        r.coriolis_matrix(q, v),
        r.gravity(q),
        r.nonlinear_effects(q, v),
        r.coriolis_vector(q, v),
        r.mass_matrix_jacobian(q, w),
        r.forward_dynamics(q, v, w),
        r.frame_position(q, f),
        r.frame_jacobian(q, f),
        r.integrate(q, v),
        r.difference(q, r.integrate(q, v)),
        r._aba(q, v, w),
        r._nle(q, v),
        *r._mass_terms(q, v),
        r._points(q, [fid]),
        *r.point_jacobian(q, fid),
    ]


@pytest.mark.parametrize("name", ("two_link_arm", "kinova"))
def test_returned_arrays_never_alias_pinocchio_data(name, rng):
    r = robot(name).with_base(TILTED)
    first_state, second_state = random_state(r, rng), random_state(r, rng)
    first = _outputs(r, *first_state)
    saved = [a.copy() for a in first]
    second = _outputs(r, *second_state)
    for k, (a, b, keep) in enumerate(zip(first, second, saved, strict=True)):
        np.testing.assert_array_equal(a, keep, err_msg=f"output {k} changed by a later call")
        assert not np.shares_memory(a, b), f"output {k} shares memory across calls"
        assert not np.array_equal(a, b), f"output {k} did not depend on the state"


# ------------------------------------------------------------------ bad input
def test_unknown_robot_lists_known_names():
    with pytest.raises(RobotError, match="unknown robot 'ur55'") as info:
        Robot.load("ur55")
    msg = str(info.value)
    assert "'ur5'" in msg and "two_link_arm" in msg and "panda" in msg and ".urdf" in msg


def test_floating_base_robot_is_refused_with_a_reason():
    with pytest.raises(RobotError, match="floating base") as info:
        Robot.load("solo12")
    assert "solo12" in str(info.value) and "ur5" in str(info.value)


def test_missing_urdf_path(tmp_path):
    path = tmp_path / "nowhere" / "arm.urdf"
    with pytest.raises(RobotError, match="does not exist") as info:
        Robot.load(path)
    assert str(path) in str(info.value)


def test_directory_is_not_a_urdf(tmp_path):
    with pytest.raises(RobotError, match="is a directory"):
        Robot.load(tmp_path)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("garbage <<< not xml", "not valid XML"),
        ("", "not valid XML"),
        ("<sdf version='1.6'><model name='m'/></sdf>", "root element <sdf>, expected <robot>"),
        (
            '<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="revolute">'
            '<parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint></robot>',
            "does not specify limits",
        ),
    ],
)
def test_malformed_urdf_names_file_and_reason(tmp_path, text, expected, capfd):
    path = tmp_path / "broken.urdf"
    path.write_text(text)
    with pytest.raises(RobotError, match="broken.urdf") as info:
        Robot.load(path)
    assert expected in str(info.value)
    assert "Error" not in capfd.readouterr().err  # urdfdom's own noise is folded in


def test_urdf_without_movable_joints(tmp_path):
    path = tmp_path / "statue.urdf"
    path.write_text('<robot name="statue"><link name="a"/></robot>')
    with pytest.raises(RobotError, match="no movable joint"):
        Robot.load(path)


def test_unknown_frame_lists_frames():
    r = robot("two_link_arm")
    with pytest.raises(RobotError, match="no frame 'tip'") as info:
        r.frame_position([0.0, 0.0], "tip")
    assert "ee" in str(info.value) and "link2" in str(info.value)
    with pytest.raises(RobotError, match="frames:"):
        r.frame_jacobian([0.0, 0.0], "tip")


def test_wrong_array_shapes_name_the_expected_shape():
    arm, kin = robot("two_link_arm"), robot("kinova")
    q2, v2 = np.zeros(2), np.zeros(2)
    calls = [
        (lambda: arm.mass_matrix(np.zeros(3)), r"q .* shape \(2,\), got \(3,\)"),
        (lambda: arm.mass_matrix(np.zeros((2, 1))), r"shape \(2,\), got \(2, 1\)"),
        (lambda: arm.coriolis_matrix(q2, np.zeros(3)), r"v .* shape \(2,\)"),
        (lambda: arm.mass_matrix_jacobian(q2, 1.0), r"w .* shape \(2,\), got \(\)"),
        (lambda: arm.forward_dynamics(q2, v2, np.zeros(1)), r"tau .* shape \(2,\)"),
        (lambda: arm.frame_jacobian(np.zeros(1), "ee"), r"q .* shape \(2,\)"),
        (lambda: kin.gravity(np.zeros(6)), r"q .* shape \(9,\), got \(6,\)"),  # nv instead of nq
        (lambda: kin.integrate(kin.neutral(), np.zeros(9)), r"v .* shape \(6,\), got \(9,\)"),
        (lambda: arm.gravity(["a", "b"]), r"q .* must be 2 numbers"),
    ]
    for call, pattern in calls:
        with pytest.raises(RobotError, match=pattern):
            call()


@pytest.mark.parametrize("rotation", [2.0 * np.eye(3), np.diag([1.0, 1.0, -1.0]), np.ones((3, 3))])
def test_non_rotation_base_is_refused(rotation):
    with pytest.raises(RobotError, match="not a rotation matrix"):
        Robot.load("two_link_arm", base=Placement(rotation=rotation))


def test_base_must_be_a_placement():
    with pytest.raises(RobotError, match="fleet.Placement"):
        Robot.load("two_link_arm", base=np.eye(4))


@pytest.mark.parametrize("quaternion", [(0, 0, 0, 2), (0, 0, 1), (np.nan, 0, 0, 1)])
def test_bad_quaternion_is_refused(quaternion):
    with pytest.raises(RobotError, match="unit norm"):
        Placement.from_quaternion(quaternion=quaternion)


@pytest.mark.parametrize(
    ("armature", "pattern"),
    [
        ((0.1, 0.2, 0.3), r"one number or 2 numbers \(one per joint: joint1, joint2\)"),
        (np.eye(2), r"got shape \(2, 2\)"),
        ((0.1, -0.2), r"finite and >= 0"),
        ((0.1, np.nan), r"finite and >= 0"),
        (np.inf, r"finite and >= 0"),
        ("heavy", r"must be numbers"),
    ],
)
def test_bad_armature_is_refused(armature, pattern):
    with pytest.raises(RobotError, match=pattern):
        Robot.load("two_link_arm", armature=armature)


def test_bad_locked_joints_are_refused():
    with pytest.raises(RobotError, match="no joint 'finger' to lock") as info:
        Robot.load("panda", locked_joints=["finger"])
    assert "panda_finger_joint1" in str(info.value)
    with pytest.raises(RobotError, match="list of joint names"):
        Robot.load("panda", locked_joints="panda_finger_joint1")
    with pytest.raises(RobotError, match="no movable joint once joint1, joint2 are locked"):
        Robot.load("two_link_arm", locked_joints=["joint1", "joint2"])


def test_base_is_read_only():
    r = robot("two_link_arm").with_base(TILTED)
    with pytest.raises(AttributeError):
        r.base = Placement()
