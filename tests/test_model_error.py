"""Model error (fleet/model_error.py, fleet/plant.py): the plant differs from the controller's model.

Closed forms for a payload and scaled masses, the lumped disturbance that the run records,
the observers converging to the model error actually acting, and bad input."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from helpers import point_mass_fleet, scenario, write_scenario

from fleet.io.build import build_system
from fleet.loop.simulation import simulate
from fleet.robot.model_error import add_payload, scale_masses
from fleet.robot.placement import Placement
from fleet.robot.robot import GRAVITY_WORLD, Robot


def _arms(observer: dict, plant: dict | None, disturbance=None, duration=3.0) -> dict:
    raw = point_mass_fleet([[0.3, -0.5], [2.0, 1.2]], R=0.3, r=0.1, k=5.0, b=3.0, observer=observer,
                           disturbance=disturbance or [], duration=duration, dt=1e-3, record_dt=0.01)
    for a in raw["agents"]:
        a["robot"] = "two_link_arm"
        if plant is not None:
            a["plant"] = plant
    return raw


PAYLOAD = {"payload": {"frame": "ee", "mass": 0.4, "com": [0.02, 0.0, 0.0], "inertia": [1e-4, 1e-4, 1e-4]},
           "friction": {"viscous": 0.2, "coulomb": 0.0}}


def test_point_payload_adds_its_jacobian_quadratic_form_to_M_and_its_weight_to_g(rng):
    """A point mass m at the frame: M_p − M = m Jᵀ J and g_p − g = −m Jᵀ g_world (J of the frame origin)."""
    base = Placement.from_rpy([0.2, 0.0, 0.3], [0.0, 0.3, 0.5])
    nominal = Robot.load("ur5", base=base)
    model = nominal.model.copy()
    add_payload(model, "tool0", 1.7, [0.0, 0.0, 0.0], np.zeros((3, 3)), "ur5")
    plant = Robot(model, nominal.source, base)
    for _ in range(3):
        q = nominal.random_configuration(rng)
        J = nominal.frame_jacobian(q, "tool0")
        np.testing.assert_allclose(plant.mass_matrix(q) - nominal.mass_matrix(q), 1.7 * J.T @ J, atol=1e-12)
        np.testing.assert_allclose(plant.gravity(q) - nominal.gravity(q), -1.7 * J.T @ GRAVITY_WORLD, atol=1e-11)


def test_scaling_every_link_scales_M_and_g(rng):
    nominal = Robot.load("panda", locked_joints=["panda_finger_joint1", "panda_finger_joint2"])
    model = nominal.model.copy()
    scale_masses(model, 1.3, "panda")
    plant = Robot(model, nominal.source, nominal.base, nominal.locked_joints)
    q = nominal.random_configuration(rng)
    np.testing.assert_allclose(plant.mass_matrix(q), 1.3 * nominal.mass_matrix(q), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(plant.gravity(q), 1.3 * nominal.gravity(q), rtol=1e-12, atol=1e-12)


def test_recorded_lumped_disturbance_is_the_nominal_models_residual(rng):
    """d_lumped = d − f(q̇) + (M − M_p) q̈ + (h − h_p) with q̈ the plant's, h = C q̇ + g: independent closed form."""
    sine = [{"type": "sine", "amplitude": [1.0, 0.5], "frequency": [1.0, 2.0]}]
    system, _ = build_system(scenario(_arms({"type": "advanced", "L": 6.0}, PAYLOAD, sine)))
    assert system.has_model_error
    y = system.initial_state()
    nq, nv = system.nq_total, system.nv_total
    y[nq : nq + nv] = rng.normal(size=nv)
    dy, _, info = system.rates(0.4, y, record=True)
    qs, vs, _ = system.split(y)
    for i, a in enumerate(system.agents):
        q, v, acc = qs[i], vs[i], dy[nv:][system.v_slices[i]]
        nom, pl = a.robot, a.plant_robot
        f = 0.2 * v
        want = (a.disturbance(0.4) - f + (nom.mass_matrix(q) - pl.mass_matrix(q)) @ acc
                + nom.nonlinear_effects(q, v) - pl.nonlinear_effects(q, v))
        np.testing.assert_allclose(info["d_lumped"][i], want, rtol=1e-10, atol=1e-10)
        # and the plant obeys its own dynamics: M_p q̈ + h_p = τ + d − f
        np.testing.assert_allclose(pl.mass_matrix(q) @ acc + pl.nonlinear_effects(q, v),
                                   info["tau"][i] + a.disturbance(0.4) - f, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(info["e_norm"][i], np.linalg.norm(want - info["d_hat"][i]), rtol=1e-9)


@pytest.mark.parametrize("observer", [{"type": "simple", "s": 10.0}, {"type": "advanced", "L": 10.0}])
def test_observers_converge_to_the_model_error_acting(observer):
    """No external disturbance, a payload and viscous friction: d̂ tracks the lumped disturbance.

    Advanced: limsup ||e|| ≤ c sup||ḋ_lumped|| (c = 1/10), with ḋ_lumped from the recorded samples.
    Simple: the lumped disturbance settles as the arms do, and e → 0 with it."""
    res = simulate(scenario(_arms(observer, PAYLOAD, duration=4.0)))
    assert res.ok
    t, e = res.t, res.arrays["e_norm"]
    late = t >= 2.0
    for i in range(2):
        lumped = res.agent_arrays["d_lumped"][i]
        assert np.linalg.norm(lumped[-1]) > 0.5  # the model error is not negligible
        if observer["type"] == "advanced":
            rate = np.linalg.norm(np.gradient(lumped, t, axis=0), axis=1)
            bound = 0.1 * rate[t >= 1.0].max()
            assert e[late, i].max() <= 1.2 * bound + 1e-3
        else:
            assert e[-1, i] <= 0.02 * np.linalg.norm(lumped[-1])
    # without an observer the same fleet settles further from its formation
    none = simulate(scenario(_arms({"type": "none"}, PAYLOAD, duration=4.0)))
    assert none.summary["formation_error_final"] > 2.0 * res.summary["formation_error_final"]


def test_no_model_error_records_d_as_the_lumped_disturbance():
    res = simulate(scenario(_arms({"type": "simple", "s": 10.0}, None,
                                  [{"type": "constant", "value": [1.0, -0.5]}], duration=0.2)))
    for d, dl in zip(res.agent_arrays["d"], res.agent_arrays["d_lumped"], strict=True):
        np.testing.assert_array_equal(d, dl)


@pytest.mark.parametrize(
    ("plant", "key", "words"),
    [
        ({"robot": "three_link_arm"}, "agents[0].plant.robot", "same order"),
        ({"payload": {"frame": "no_such_frame", "mass": 1.0}}, "agents[0].plant.payload", "no frame 'no_such_frame'"),
        ({"friction": {"viscous": -0.5}}, "agents[0].plant.friction.viscous", "must be finite, >= 0"),
        ({"mass_scale": {"nope": 1.2}}, "agents[0].plant.mass_scale", "no link 'nope'"),
    ],
)
def test_bad_model_error_is_refused_with_the_key(tmp_path, plant, key, words):
    raw = _arms({"type": "simple"}, None)
    raw["agents"][0]["plant"] = plant
    path = write_scenario(tmp_path, raw)
    out = subprocess.run([sys.executable, "-m", "fleet", "check", str(path)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2, out.stderr
    assert key in out.stderr and words in out.stderr, out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_model_error_is_reported_as_a_failed_guarantee_condition():
    res = simulate(scenario(_arms({"type": "simple", "s": 10.0}, PAYLOAD, duration=0.2)))
    cond = {c["name"]: c for c in res.summary["theory"]["conditions"]}["plant_is_nominal"]
    assert cond["holds"] is False and "a1" in cond["reason"] and "cover d only" in cond["reason"]
    assert res.summary["guarantees_hold"] is False
