"""simulation.engine = "mujoco" (fleet/plant/mujoco_plant.py): MuJoCo's dynamics equal Pinocchio's, the two engines
run the same scenario to the same result, refusals name their key, and MuJoCo leaves no file in the cwd."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest
from helpers import REPO

from fleet.errors import ScenarioError, SimulationError
from fleet.io.build import build_system
from fleet.io.scenario import load_scenario
from fleet.loop.simulation import simulate
from fleet.plant import disturbances as dist
from fleet.robot.placement import Placement
from fleet.robot.robot import Robot

mujoco = pytest.importorskip("mujoco")
from fleet.plant.mujoco_plant import MuJoCoPlant  # noqa: E402

SHORT = ["simulation.duration=0.5", "simulation.control_rate=1000.0"]


def _plant(rb: Robot, friction) -> MuJoCoPlant:
    """A one-agent MuJoCo plant of robot rb (no disturbance), at dt = 1 ms."""
    from fleet.controller.layout import Layout
    from fleet.plant.spec import PlantSpec

    spec = PlantSpec((rb,), (dist.Zero(rb.nv),), (friction,), (rb,))
    return MuJoCoPlant(spec, Layout.build([rb.nq], [rb.nv], [1]), 1e-3)


@pytest.mark.parametrize(("name", "locked"), [("ur5", ()), ("two_link_arm", ()),
                                              ("panda", ("panda_finger_joint1", "panda_finger_joint2"))])
def test_mujoco_dynamics_equal_pinocchios(name, locked):
    """M(q) and q̈ under τ at a random state, with a rotated base, armature and locked joints (to ~1e-12)."""
    rb = Robot.load(name, base=Placement.from_rpy([0.5, 0.1, 0.0], [0.3, 0.2, 2.0]), locked_joints=locked,
                    armature=0.05)
    plant = _plant(rb, None)
    rng = np.random.default_rng(2)
    q, v, tau = rb.random_configuration(rng), rng.normal(size=rb.nv), rng.normal(size=rb.nv)
    plant.reset([q], [v])
    qs, vs = plant.state()
    np.testing.assert_allclose(qs[0], q, atol=1e-12)
    np.testing.assert_allclose(vs[0], v, atol=0)
    acc = plant.acceleration(0.0, [tau])[0]
    ref = rb.forward_dynamics(q, v, tau)
    np.testing.assert_allclose(acc, ref, atol=1e-10 * max(1.0, np.abs(ref).max()))


@pytest.mark.parametrize("demo", ["two_link_fleet", "ur5_fleet",
                                  pytest.param("mixed_fleet", marks=pytest.mark.slow)])  # mixed: nq != nv, locked
def test_the_two_engines_agree_on_the_arm_demos(demo, tmp_path, monkeypatch):
    """The same scenario and controller, 0.5 s sampled at 1 kHz: tracked points within 3 mm, and no MUJOCO_LOG.TXT."""
    monkeypatch.chdir(tmp_path)
    path = REPO / "demos" / f"{demo}.toml"
    pin_run = simulate(load_scenario(path, SHORT))
    mj_run = simulate(load_scenario(path, [*SHORT, "simulation.engine=mujoco"]))
    assert pin_run.ok and mj_run.ok
    assert mj_run.summary["engine"] == "mujoco" and pin_run.summary["engine"] == "pinocchio"
    x_pin, x_mj = pin_run.arrays["x"], mj_run.arrays["x"]
    assert x_pin.shape == x_mj.shape
    moved = float(np.linalg.norm(x_pin[-1] - x_pin[0], axis=1).max())
    assert moved > 0.05  # the tools really moved [m]
    gap = float(np.linalg.norm(x_pin - x_mj, axis=2).max())
    assert gap < 3e-3, gap
    for key in ("tau", "d", "d_hat"):  # the same result arrays, filled
        assert all(np.all(np.isfinite(a)) for a in mj_run.agent_arrays[key])
    assert list(tmp_path.iterdir()) == []  # MuJoCo wrote nothing into the working directory


def test_a_diverging_mujoco_step_stops_the_run_and_leaves_no_log(tmp_path, monkeypatch, capsys):
    """A huge torque: MuJoCo's bad-QACC warning becomes a SimulationError, a line on stderr and an entry of
    plant.warnings; no file, and the previous (no) handler is back."""
    monkeypatch.chdir(tmp_path)
    rb = Robot.load("two_link_arm")
    plant = _plant(rb, None)
    plant.reset([rb.neutral()], [np.zeros(rb.nv)])
    with pytest.raises(SimulationError, match="MuJoCo found a non-finite"):
        plant.step(0.0, [np.full(rb.nv, 1e300)])
    assert len(plant.warnings) == 1 and "unstable" in plant.warnings[0]
    assert "mujoco: warning:" in capsys.readouterr().err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert list(tmp_path.iterdir()) == []
    assert mujoco.get_mju_user_warning() is None


def test_mujoco_warnings_nest():
    """An enclosing mujoco_warnings block sees the warnings of an inner one (the plant's inside a caller's)."""
    from fleet.plant.mujoco_plant import mujoco_warnings

    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><joint type="hinge"/><geom size=".1"/></body></worldbody></mujoco>')
    data = mujoco.MjData(model)
    data.qpos[0] = np.nan
    with mujoco_warnings() as outer:
        with mujoco_warnings() as inner:
            mujoco.mj_step(model, data)
    assert len(inner) == 1 and outer == inner
    assert mujoco.get_mju_user_warning() is None


def test_viscous_friction_is_mujocos_joint_damping():
    """plant.friction.viscous: q̈ = M⁻¹(τ − F_v q̇ − C q̇ − g), as the Pinocchio plant has it."""
    from fleet.plant.plant import Friction

    rb = Robot.load("two_link_arm")
    fv = np.array([0.7, 0.3])
    plant = _plant(rb, Friction(fv, np.zeros(2)))
    q, v, tau = np.array([0.4, -0.3]), np.array([1.0, -2.0]), np.array([0.1, 0.2])
    plant.reset([q], [v])
    # MuJoCo's damping is a passive force: in qfrc_passive, and in the acceleration
    np.testing.assert_allclose(plant.acceleration(0.0, [tau])[0], rb.forward_dynamics(q, v, tau - fv * v),
                               atol=1e-10)


@pytest.mark.parametrize(("override", "key"), [
    ("agents[0].plant={friction={coulomb=0.2}}", "agents[0].plant.friction.coulomb"),
    ("simulation.integrator=scipy", "simulation.integrator"),
])
def test_what_mujoco_cannot_express_is_refused_by_key(override, key):
    sc = load_scenario(REPO / "demos" / "two_link_fleet.toml", ["simulation.engine=mujoco", override])
    with pytest.raises(ScenarioError) as info:
        build_system(sc)
    assert info.value.key == key
    assert "mujoco" in str(info.value)


def test_check_without_mujoco_installed_exits_2_with_the_fix(tmp_path):
    """A python in which `import mujoco` fails: `fleet check` says how to install the extra, exit 2, no traceback."""
    shim = tmp_path / "shim"
    shim.mkdir()
    (shim / "mujoco.py").write_text("raise ImportError('No module named mujoco (test shim)')\n")
    env = {"PYTHONPATH": f"{shim}:{REPO}", "PATH": "/usr/bin:/bin"}
    proc = subprocess.run([sys.executable, "-m", "fleet", "check", str(REPO / "demos" / "two_link_fleet.toml"),
                           "--set", "simulation.engine=mujoco"], capture_output=True, text=True, env=env,
                          timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "simulation.engine" in proc.stderr and "pip install 'fleet[mujoco]'" in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_fleet_run_on_mujoco_writes_the_same_files(tmp_path):
    """`fleet run --set simulation.engine=mujoco`: summary, trajectory and every figure, as on Pinocchio."""
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "fleet", "run", str(REPO / "demos" / "two_link_fleet.toml"),
                           "--out", str(out), "--set", "simulation.engine=mujoco", "--set", "simulation.duration=0.3"],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300,
                          env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["engine"] == "mujoco" and summary["collision_free"]
    assert (out / "trajectory.npz").exists() and len(list((out / "figures").glob("*.png"))) >= 7
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_moving_target_on_mujoco_as_on_pinocchio(tmp_path, monkeypatch):
    """[formation.path] with the feedforward: the same target record and tracking on both engines."""
    from test_target import MASTER, PATH

    monkeypatch.chdir(tmp_path)
    path = tmp_path / "master.toml"
    wp = "[[0.0, 0.3, -0.4], [0.1, 0.3, -0.4], [0.9, 0.6, -0.1]]"
    path.write_text(MASTER.format(formation="") + PATH.format(interp="cubic", wp=wp))
    runs = [simulate(load_scenario(path, ["simulation.control_rate=1000.0", f"simulation.engine={e}"]))
            for e in ("pinocchio", "mujoco")]
    np.testing.assert_array_equal(runs[0].arrays["target"], runs[1].arrays["target"])
    assert np.abs(runs[0].arrays["x"] - runs[1].arrays["x"]).max() < 1e-6
    assert runs[1].summary["tracking"]["error_final"] < 5e-3
    assert list(tmp_path.iterdir()) == [path]


def test_a_payload_and_scaled_masses_are_mujocos_too():
    """The plant robot's Pinocchio inertias (payload on the hand, a heavier link 3) copied into MuJoCo's bodies:
    M(q) and q̈ of the plant, not of the nominal robot, to ~1e-12."""
    from fleet.robot.model_error import add_payload, scale_masses

    nominal = Robot.load("panda", locked_joints=("panda_finger_joint1", "panda_finger_joint2"),
                         base=Placement.from_rpy([0.2, 0.0, 0.0], [0.0, 0.3, 0.5]))
    model = nominal.model.copy()
    add_payload(model, "panda_hand", 1.2, [0.01, 0.02, 0.05], [0.01, 0.02, 0.03], "panda")
    scale_masses(model, {"panda_link3": 1.3}, "panda")
    rb = Robot(model, nominal.source, nominal.base, nominal.locked_joints)
    plant = _plant(rb, None)
    rng = np.random.default_rng(5)
    q, v, tau = rb.random_configuration(rng), rng.normal(size=rb.nv), rng.normal(size=rb.nv)
    plant.reset([q], [v])
    acc = plant.acceleration(0.0, [tau])[0]
    np.testing.assert_allclose(acc, rb.forward_dynamics(q, v, tau), atol=1e-10)
    assert np.abs(acc - nominal.forward_dynamics(q, v, tau)).max() > 1e-2  # the model error is in it


def test_another_urdf_as_the_plant_is_what_mujoco_integrates(tmp_path):
    """[agents.plant] robot = a heavier copy of the URDF: both engines integrate it (not the nominal arm), so
    they agree with each other and differ from a run without the model error."""
    heavy = tmp_path / "heavy_two_link.urdf"
    heavy.write_text((REPO / "robots" / "two_link_arm.urdf").read_text()
                     .replace('<mass value="1.5"/>', '<mass value="2.5"/>'))
    path = REPO / "demos" / "two_link_fleet.toml"
    over = [*SHORT, f'agents[0].plant={{robot="{heavy}", friction={{viscous=0.2}}, payload={{frame="ee", mass=0.3}}}}']
    pin_run = simulate(load_scenario(path, over))
    mj_run = simulate(load_scenario(path, [*over, "simulation.engine=mujoco"]))
    nominal = simulate(load_scenario(path, SHORT))
    gap = float(np.abs(pin_run.arrays["x"] - mj_run.arrays["x"]).max())
    effect = float(np.abs(pin_run.arrays["x"] - nominal.arrays["x"]).max())
    assert gap < 1e-6 < 1e-3 < effect, (gap, effect)


def _demo():
    spec = importlib.util.spec_from_file_location("mujoco_plant", REPO / "demos" / "mujoco_plant.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_mujoco_plant_follows_fleets_own_run_within_millimetres(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # whatever MuJoCo writes into its working directory lands here
    text = (REPO / "demos" / "ur5_fleet.toml").read_text().replace("duration = 8.0", "duration = 1.0")
    path = tmp_path / "ur5_short.toml"
    path.write_text(text)
    out = _demo().run(str(path), 1000.0)
    assert out["mujoco"].shape == out["fleet"].shape
    moved = float(np.linalg.norm(out["fleet"][-1] - out["fleet"][0], axis=1).max())
    assert moved > 0.05  # the tools really moved [m]
    assert out["gap"] < 3e-3, out["gap"]  # MuJoCo's dynamics and fleet's agree to a few mm
    assert out["warnings"] == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ur5_short.toml"]


def test_mujoco_warnings_are_reported_not_logged_to_the_working_directory(tmp_path, monkeypatch, capsys):
    """An unstable step makes MuJoCo warn; the demo's handler prints it and no MUJOCO_LOG.TXT appears."""
    monkeypatch.chdir(tmp_path)
    demo = _demo()
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><joint type="hinge"/><geom size=".1"/></body></worldbody></mujoco>'
    )
    data = mujoco.MjData(model)
    data.qpos[0] = np.nan
    with demo.mujoco_warnings() as seen:
        mujoco.mj_step(model, data)
    assert len(seen) == 1 and "unstable" in seen[0]
    assert "mujoco: warning:" in capsys.readouterr().err
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists() and list(tmp_path.iterdir()) == []
    assert mujoco.get_mju_user_warning() is None  # the previous handler (none) is back


def test_running_the_demo_in_the_checkout_leaves_it_clean():
    """A MuJoCo warning while the demo runs with the checkout as working directory writes nothing there."""
    import subprocess
    import sys

    from test_notebook import checkout_state

    before = checkout_state()
    if before is None:
        pytest.skip("not a git checkout")
    code = ("import importlib.util, numpy as np, mujoco\n"
            "spec = importlib.util.spec_from_file_location('d', 'demos/mujoco_plant.py')\n"
            "d = importlib.util.module_from_spec(spec); spec.loader.exec_module(d)\n"
            "m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><joint type=\"hinge\"/>"
            "<geom size=\".1\"/></body></worldbody></mujoco>')\n"
            "data = mujoco.MjData(m); data.qpos[0] = np.nan\n"
            "with d.mujoco_warnings() as seen:\n    mujoco.mj_step(m, data)\n"
            "assert seen, 'no warning raised'\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "mujoco: warning:" in done.stderr
    assert not (REPO / "MUJOCO_LOG.TXT").exists()
    assert checkout_state() == before


def test_the_sensing_chain_acts_on_mujoco_as_on_pinocchio():
    """A [sensing] chain (19-bit encoders, differenced velocity, one tick of delay each way, seeded noise)
    between MuJoCo and the controller: the controller gets what it gets on the Pinocchio plant (the two
    engines agree to 1e-6 under it), the chain changes the run, and what it measured is recorded."""
    path = REPO / "demos" / "two_link_fleet.toml"
    chain = ["sensing.encoder_bits=19", 'sensing.velocity="difference"', "sensing.delay_ticks=1",
             "sensing.torque_delay_ticks=1", "sensing.position_noise=1e-5", "sensing.seed=3"]
    pin_run, mj_run = (simulate(load_scenario(path, [*SHORT, *chain, f"simulation.engine={e}"]))
                       for e in ("pinocchio", "mujoco"))
    ideal = simulate(load_scenario(path, [*SHORT, "simulation.engine=mujoco"]))
    gap = float(np.abs(pin_run.arrays["x"] - mj_run.arrays["x"]).max())
    effect = float(np.abs(mj_run.arrays["x"] - ideal.arrays["x"]).max())
    assert gap < 1e-6 < 1e-5 < effect, (gap, effect)
    for qm_mj, qm_pin, q in zip(mj_run.agent_arrays["q_measured"], pin_run.agent_arrays["q_measured"],
                                mj_run.agent_arrays["q"], strict=True):
        np.testing.assert_allclose(qm_mj, qm_pin, atol=1e-6)
        assert np.abs(qm_mj[1:] - q[1:]).max() > 1e-6  # measured late and noisy, not the true q
    cond = {c["name"]: c for c in mj_run.summary["theory"]["conditions"]}
    assert not cond["sensing_is_ideal"]["holds"] and not mj_run.summary["sensing"]["ideal"]
