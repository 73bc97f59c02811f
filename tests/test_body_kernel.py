"""The compiled capsule path of body avoidance (fleet.bodies.capsule_kernel) against its coal oracle.

Seeded random UR5-Panda-Kinova configurations with bases close enough that many body pairs are
within R_body: distances, witness points, normals, per-agent forces and the potential of the
compiled path agree with the coal path (``generalized_forces_coal``) to ~1e-10 (relative).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from fleet.bodies import BodyAvoidance
from fleet.bodies.capsule_kernel import segment_closest
from fleet.robot.placement import Placement
from fleet.robot.robot import Robot

FINGERS = ["panda_finger_joint1", "panda_finger_joint2"]


@pytest.fixture(scope="module")
def cell():
    robots = [
        Robot.load("ur5", base=Placement.from_rpy([0.35, 0.0, 0.0], [0.0, 0.0, np.pi])),
        Robot.load("panda", base=Placement.from_rpy([-0.2, 0.3, 0.0], [0.0, 0.0, -1.0]), locked_joints=FINGERS),
        Robot.load("kinova", base=Placement.from_rpy([-0.2, -0.3, 0.0], [0.0, 0.0, 1.0])),
    ]
    ba = BodyAvoidance(robots, ["ur5", "panda", "kinova"], sensing_radius=0.3, avoidance_radius=0.005)
    return robots, ba


def _random_qs(robots, rng):
    """Random configurations within the joint limits (clipped to ±3 rad), continuous joints on the circle."""
    out = []
    for rb in robots:
        m = rb.model
        q = pin.randomConfiguration(m, np.maximum(m.lowerPositionLimit, -3.0), np.minimum(m.upperPositionLimit, 3.0))
        out.append(np.asarray(q))
    return out


def test_compiled_path_is_used_for_capsules(cell):
    _, ba = cell
    assert ba.compiled is not None


def test_segment_closest_against_brute_force():
    rng = np.random.default_rng(3)
    out = np.empty((2, 3))
    grid = np.linspace(0.0, 1.0, 401)
    for _ in range(30):
        p1, q1, p2, q2 = rng.normal(size=(4, 3))
        segment_closest(p1, q1, p2, q2, out)
        A = p1 + grid[:, None] * (q1 - p1)
        B = p2 + grid[:, None] * (q2 - p2)
        brute = np.sqrt(((A[:, None] - B[None]) ** 2).sum(-1)).min()
        d = np.linalg.norm(out[0] - out[1])
        assert d <= brute + 1e-12
        assert d == pytest.approx(brute, abs=2e-4 * np.abs(np.concatenate([q1 - p1, q2 - p2])).max())


def test_kernel_matches_coal_on_random_cells(cell):
    robots, ba = cell
    rng = np.random.default_rng(12)
    seen_active = 0
    for _ in range(25):
        qs = _random_qs(robots, rng)
        ba.generalized_forces(qs)  # the compiled path on the body avoidance's own kinematics pass
        c = ba.compiled
        dist, wit, (A, B) = c.dist.copy(), c.witnesses.copy(), c.pairs
        passed = np.isfinite(dist)
        if passed.any():
            R, t, _ = ba._frames(qs)
            d, pa, pb, n = ba._narrow(R, t, A[passed], B[passed])
            ok = d > 1e-6  # overlapping pairs: coal's EPA depth and normal are not the closed form's
            np.testing.assert_allclose(dist[passed][ok], d[ok], rtol=0, atol=1e-10)
            np.testing.assert_allclose(wit[passed, 0][ok], pa[ok], rtol=0, atol=1e-10)
            np.testing.assert_allclose(wit[passed, 1][ok], pb[ok], rtol=0, atol=1e-10)
            np.testing.assert_allclose(wit[passed, 2][ok], n[ok], rtol=0, atol=1e-8)
        # every pair the kernel dropped is beyond R_body (checked on the independent all-pairs path)
        full = ba.distances(qs)
        lookup = {(a, b): x for a, b, x in zip(full.first.tolist(), full.second.tolist(), full.distance, strict=True)}
        for a, b in zip(A[~passed].tolist(), B[~passed].tolist(), strict=True):
            assert lookup[(a, b)] >= ba.pairs.R[a, b]
        f1, i1 = ba.generalized_forces(qs)
        f2, i2 = ba.generalized_forces_coal(qs)
        if not np.isfinite(i2.potential):
            continue
        seen_active += i1.active
        scale = max(1.0, max(float(np.abs(f).max()) for f in f2))
        for x, y in zip(f1, f2, strict=True):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-10 * scale)
        assert i1.potential == pytest.approx(i2.potential, rel=1e-10, abs=1e-12)
        assert (i1.candidates, i1.active, i1.closest) == (i2.candidates, i2.active, i2.closest)
        assert i1.min_distance == pytest.approx(i2.min_distance, abs=1e-10)
    assert seen_active > 20  # the comparison saw real forces


def test_gradient_of_potential_against_finite_differences(cell):
    """Σ κ ∂V/∂q of the compiled path is the gradient of its potential (central differences)."""
    robots, ba = cell
    rng = np.random.default_rng(5)
    while True:  # a random cell with body pairs within R_body and none within r_body
        qs = _random_qs(robots, rng)
        forces, info = ba.generalized_forces(qs)
        if info.active > 0 and np.isfinite(info.potential) and info.min_distance > 0.02:
            break
    i, h = 0, 1e-6
    for k in rng.choice(robots[i].nv, 3, replace=False):
        e = np.zeros(robots[i].nv)
        e[k] = h
        up = [robots[i].integrate(qs[i], e)] + qs[1:]
        dn = [robots[i].integrate(qs[i], -e)] + qs[1:]
        fd = (ba.potential(up) - ba.potential(dn)) / (2 * h)
        assert forces[i][k] == pytest.approx(fd, rel=1e-5, abs=1e-6 * max(1.0, abs(fd)))
