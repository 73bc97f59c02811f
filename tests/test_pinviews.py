"""Pinocchio's Data read in place (fleet/pinviews.py, kernels.gather) against the public Robot methods."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest
from helpers import point_mass_fleet, scenario

from fleet import pinviews
from fleet.build import build_system
from fleet.placement import Placement
from fleet.robot import Robot

BASE = Placement.from_rpy([0.3, -0.2, 0.1], [0.2, 0.1, 2.0])


def _fleet(rng, names, frames_per_robot=2):
    """Robots on tilted bases with (q, v) buffers and the stacked outputs a MassFrameViews writes."""
    robots = [Robot.load(name, base=BASE) for name in names]
    n = max(r.nv for r in robots)
    qs = [r.random_configuration(rng) for r in robots]
    vs = [rng.normal(size=r.nv) for r in robots]
    frames = [[r.default_frame, r.frame_names[len(r.frame_names) // 2]][:frames_per_robot] for r in robots]
    P = sum(len(f) for f in frames)
    MK, Pb, J6 = np.zeros((len(robots), 2 * n, n)), np.full((P, 3), np.nan), np.full((P, 6, n), np.nan)
    views, p = pinviews.MassFrameViews(MK, Pb, J6), 0
    for i, r in enumerate(robots):
        pts = [(p + k, r.frame_id(f)) for k, f in enumerate(frames[i])]
        views.add(i, r, qs[i], vs[i], pts)
        p += len(pts)
    views.build()
    return robots, qs, vs, frames, views


@pytest.mark.parametrize("names", [["ur5", "ur5"], ["two_link_arm", "panda", "ur5"]])
def test_gathered_data_equals_the_robot_methods_as_the_state_moves(rng, names):
    robots, qs, vs, frames, views = _fleet(rng, names)
    assert views.works()
    for _ in range(3):
        for r, q, v in zip(robots, qs, vs, strict=True):  # the caller's buffers change in place
            q[...] = r.random_configuration(rng)
            v[...] = rng.normal(size=r.nv)
        for job in views.jobs:
            job()
        views.gather()
        n, p = views.MK.shape[2], 0
        for i, (r, q, v) in enumerate(zip(robots, qs, vs, strict=True)):
            k = r.nv
            np.testing.assert_allclose(views.MK[i, :k, :k], r.mass_matrix(q), atol=1e-12)
            np.testing.assert_allclose(views.MK[i, n : n + k, :k], r.mass_matrix_jacobian(q, v), atol=1e-12)
            np.testing.assert_array_equal(views.MK[i, k:n], 0.0)  # padding untouched
            for f in frames[i]:
                np.testing.assert_allclose(views.Pb[p], r.frame_position(q, f), atol=1e-13)
                np.testing.assert_allclose(views.J6[p, :3, :k], r.frame_jacobian(q, f), atol=1e-13)
                p += 1


def test_gathered_jacobian_is_zero_off_the_frames_branch(rng):
    # Panda's finger joints are on a branch of their own: a frame of the arm does not move with them
    r = Robot.load("panda", base=BASE)
    arm_frame = "panda_link4"
    _, qs, vs, _, views = _fleet(rng, ["panda"], frames_per_robot=1)
    fid = r.frame_id(arm_frame)
    views2 = pinviews.MassFrameViews(views.MK, views.Pb, views.J6)
    views2.add(0, r, qs[0], vs[0], [(0, fid)])
    views2.build()
    for job in views2.jobs:
        job()
    views2.gather()
    J = views2.J6[0]
    np.testing.assert_allclose(J[:3, : r.nv], r.frame_jacobian(qs[0], arm_frame), atol=1e-13)
    assert np.all(J[:, 4:] == 0.0)  # joints 5.. (and the fingers) do not support link 4
    assert np.abs(J[:, :4]).max() > 0.1


def test_check_fails_when_the_table_does_not_follow_the_data(rng):
    _, _, _, _, views = _fleet(rng, ["ur5"])
    assert views.works()
    # what bindings that return copies would give: memory that no later call writes
    table, frozen = views._table.copy(), []
    for k in range(len(table)):
        extent = int(table[k, 5])
        buf = np.ctypeslib.as_array((ctypes.c_double * extent).from_address(int(table[k, 0])))
        frozen.append(buf.copy())
        table[k, 0] = frozen[-1].__array_interface__["data"][0]
    views._table = table
    assert not views.works()


def test_fleets_read_the_data_in_place_and_fall_back_to_copies(monkeypatch, rng):
    raw = point_mass_fleet([[0.3, -0.5], [0.45, -0.37], [2.0, 1.2]], R=0.3, r=0.1, k=5.0, b=3.0,
                           observer={"type": "advanced", "L": 6.0},
                           disturbance=[{"type": "sine", "amplitude": [1.0, 0.5], "frequency": [1.0, 2.0]}])
    for a in raw["agents"]:
        a["robot"] = "two_link_arm"
    sc = scenario(raw)
    fast, _ = build_system(sc)
    assert fast.stacked._views is not None and len(fast.stacked._views.jobs) == 3
    monkeypatch.setattr(pinviews.MassFrameViews, "works", lambda self, rng=None: False)
    slow, _ = build_system(sc)
    assert slow.stacked._views is None
    y = fast.initial_state() + 0.1 * rng.normal(size=fast.initial_state().shape)
    a, b, ref = fast.rates(0.3, y)[0], slow.rates(0.3, y)[0], fast.rates_reference(0.3, y)[0]
    np.testing.assert_allclose(a, ref, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(b, ref, rtol=1e-11, atol=1e-11)
