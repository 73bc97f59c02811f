"""``fleet check`` and ``fleet run`` agree on every input (issue 22, "bad numbers").

Every numeric key of a small scenario (two planar point masses, a simple
observer, a constant and a sine disturbance, body avoidance off) gets huge,
tiny, negative and overflowing values; whatever the run refuses (exit 2),
check refuses first with the same key; neither ever prints a traceback.
The run is short (0.02 s) and in-process.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fleet.cli.main import main

SCENARIO = """\
name = "agree"
[simulation]
duration = 0.02
dt = 0.001
record_dt = 0.01
[formation]
space = "joint"
target = [0.0, 0.0]
graph = "path"
sensing_radius = 15.0
avoidance_radius = 10.0
avoidance_gain = 1.0
[control]
b = 10.0
k = 10.0
boundary_layer = 0.01
[observer]
type = "simple"
s = 20.0
[[disturbance]]
type = "constant"
value = [1.0, 1.0]
[[disturbance]]
type = "sine"
amplitude = [1.0, 1.0]
frequency = [1.0, 2.0]
phase = [0.0, 0.0]
[[agents]]
name = "a1"
robot = "planar_point_mass"
q0 = [-20.0, 0.0]
v0 = [0.0, 0.0]
offset = [-10.0, 0.0]
d_hat0 = [0.0, 0.0]
[[agents]]
name = "a2"
robot = "planar_point_mass"
q0 = [20.0, 0.0]
offset = [10.0, 0.0]
"""

#: (key, how --set writes a value into it); every number of SCENARIO that a user could change
KEYS = [
    ("simulation.duration", "{}"), ("simulation.dt", "{}"), ("simulation.record_dt", "{}"),
    ("formation.target", "[{}, 0.0]"), ("formation.sensing_radius", "{}"), ("formation.avoidance_radius", "{}"),
    ("formation.avoidance_gain", "{}"), ("control.b", "{}"), ("control.k", "{}"),
    ("control.boundary_layer", "{}"), ("observer.s", "{}"), ("disturbance[0].value", "[{}, 0.0]"),
    ("disturbance[1].amplitude", "[{}, 1.0]"), ("disturbance[1].frequency", "[{}, 1.0]"),
    ("disturbance[1].phase", "[{}, 0.0]"), ("agents[0].q0", "[{}, 0.0]"), ("agents[0].v0", "[{}, 0.0]"),
    ("agents[0].offset", "[{}, 0.0]"), ("agents[0].d_hat0", "[{}, 0.0]"),
    ("observer.eta", "{}"), ("observer.robust_gain", "{}"),
    # model error of agent a1 (the plant): each table with the one number under test
    ("agents[0].plant", "{{ mass_scale = {} }}"),
    ("agents[0].plant", "{{ friction = {{ viscous = {} }} }}"),
    ("agents[0].plant", "{{ friction = {{ coulomb = {}, smoothing = 0.01 }} }}"),
    ("agents[0].plant", "{{ payload = {{ frame = 'ee', mass = {} }} }}"),
    ("agents[0].plant", "{{ payload = {{ frame = 'ee', mass = 1.0, com = [{}, 0.0, 0.0] }} }}"),
    ("agents[0].plant", "{{ payload = {{ frame = 'ee', mass = 1.0, inertia = [{}, 1.0, 1.0] }} }}"),
    ("agents[0].armature", "{}"),
]
#: the advanced observer's keys, with observer.type = "advanced" and a smooth disturbance only
ADVANCED = ("observer.type='advanced'", "disturbance=[{type='sine', amplitude=[1.0, 1.0], frequency=[1.0, 2.0]}]")
ADVANCED_KEYS = [("observer.L", "{}"), ("observer.omega", "{}"), ("observer.robust_gain", "{}"),
                 ("agents[1].observer", "{{ L = {} }}")]
VALUES = ["1e308", "-1e308", "1e200", "1e154", "1e100", "1e-300", "-1e-300", "inf", "-inf", "nan", "0.0", "-1.0"]


def _cli(capsys, argv: list[str]) -> tuple[int, str]:
    rc = main(argv)
    err = capsys.readouterr().err
    return rc, err


def _agree(tmp_path: Path, capsys, key: str, value: str, extra: tuple[str, ...] = ()) -> None:
    path = tmp_path / "agree.toml"
    path.write_text(SCENARIO)
    override = [*sum((["--set", e] for e in extra), []), "--set", f"{key}={value}"]
    rc_check, err_check = _cli(capsys, ["check", str(path), *override])
    out = tmp_path / f"run_{abs(hash((key, value)))}"
    rc_run, err_run = _cli(capsys, ["run", str(path), "--out", str(out), "--no-plots", "--quiet", *override])
    for err in (err_check, err_run):
        assert "Traceback" not in err, err
    assert rc_check in (0, 2), err_check
    assert rc_run in (0, 1, 2), err_run
    if rc_run == 2:  # what the run refuses, check refuses first, naming the same key
        assert rc_check == 2, f"check passed {key}={value} but the run refused it: {err_run}"
        assert err_run.strip() == err_check.strip()
    if rc_check == 2:
        lines = [ln for ln in err_check.splitlines() if ln.startswith("fleet: error:")]
        assert len(lines) == 1 and len(err_check.strip().splitlines()) == 1, err_check
        assert str(path) in lines[0] and re.search(r"[\w\]]+: ", lines[0]), lines[0]
        assert rc_run == 2


@pytest.mark.parametrize("value", ["1e308", "1e200", "1e-300", "inf"])
@pytest.mark.parametrize(("key", "fmt"), KEYS, ids=[f"{k}:{f}" for k, f in KEYS])
def test_check_and_run_agree_on_extreme_values(tmp_path, capsys, key, fmt, value):
    _agree(tmp_path, capsys, key, fmt.format(value))


@pytest.mark.parametrize("value", ["1e308", "1e200", "1e-300"])
@pytest.mark.parametrize("key", [k for k, _ in ADVANCED_KEYS])
def test_check_and_run_agree_on_the_advanced_observer(tmp_path, capsys, key, value):
    _agree(tmp_path, capsys, key, dict(ADVANCED_KEYS)[key].format(value), ADVANCED)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(k=st.sampled_from(KEYS), v=st.sampled_from(VALUES))
def test_check_and_run_agree_property(tmp_path_factory, capsys, k, v):
    _agree(tmp_path_factory.mktemp("agree"), capsys, k[0], k[1].format(v))


# -------------------------------------------------------------- the issue's own cases, on the UR5 payload demo
UR5 = Path(__file__).resolve().parents[1] / "demos" / "ur5_payload.toml"


@pytest.mark.parametrize(("override", "key"), [
    ("agents[0].plant.mass_scale=1e308", "agents[0].plant.mass_scale"),
    ("agents[0].plant.payload.mass=1e308", "agents[0].plant.payload"),
    ("agents[0].plant.payload.inertia=[1e308, 1e308, 1e308]", "agents[0].plant.payload"),
    ("bodies.sensing_radius=1e200", "bodies.sensing_radius"),
    ("formation.target=[1e308, 0, 0.4]", "formation.target"),
    ("formation.sensing_radius=1e200", "formation.sensing_radius"),
])
def test_issue_cases_refused_by_check_with_their_key(capsys, override, key):
    rc, err = _cli(capsys, ["check", str(UR5), "--set", override])
    assert rc == 2 and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1, err
    assert f"{key}:" in err and str(UR5) in err


DEMO = Path(__file__).resolve().parents[1] / "demos"


@pytest.mark.parametrize(("demo", "override", "key"), [
    ("paper_simple_do", "observer.robust_gain=1e308", "observer.robust_gain"),
    ("ur5_square_path", "formation.path.waypoints=[[0.0, 0.1, 0.0, 0.3], [3.0, 1e200, 0.0, 0.3]]",
     "formation.path.waypoints"),
    ("cell_fixture", "obstacles[0].size=[1e200, 2.0, 0.05]", "obstacles[0]"),
    ("cell_fixture", "obstacles[0].sensing_radius=1e300", "obstacles[0].sensing_radius"),  # was blamed on [bodies]
    ("cell_fixture", "self_collision.sensing_radius=1e100", "self_collision.sensing_radius"),
    ("cell_fixture", "self_collision.gain=1e300", "self_collision.gain"),
])
def test_overflowing_values_are_refused_by_check_and_run_on_their_key(tmp_path, capsys, demo, override, key):
    """Values that once diverged (exit 1) or were blamed on another key: exit 2 from both commands, one line."""
    path = str(DEMO / f"{demo}.toml")
    rc, err = _cli(capsys, ["check", path, "--set", override])
    assert rc == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert f"{key}:" in err and path in err
    rc_run, err_run = _cli(capsys, ["run", path, "--out", str(tmp_path / "r"), "--no-plots", "--quiet",
                                    "--set", override])
    assert rc_run == 2 and err_run.strip() == err.strip()


def test_plant_joint_of_another_type_is_refused(tmp_path, capsys):
    """A plant URDF whose joint has the nominal's name but is prismatic where the nominal is revolute."""
    src = Path(__file__).resolve().parents[1] / "robots" / "two_link_arm.urdf"
    text = src.read_text()
    bad = tmp_path / "two_link_prismatic.urdf"
    bad.write_text(text.replace('type="revolute"', 'type="prismatic"', 1))
    scen = tmp_path / "s.toml"
    scen.write_text(f"""
[formation]
space = "joint"
sensing_radius = 0.2
avoidance_radius = 0.1
[control]
b = 5.0
k = 5.0
[[agents]]
name = "a"
robot = "{src}"
q0 = [0.0, 0.5]
[agents.plant]
robot = "{bad}"
[[agents]]
name = "b"
robot = "{src}"
q0 = [1.0, 0.5]
""")
    rc, err = _cli(capsys, ["check", str(scen)])
    assert rc == 2, err
    assert "agents[0].plant.robot" in err and "type" in err and "Traceback" not in err


# -------------------------------------------------------------- body avoidance keys, on the two-link demo
TWO_LINK = Path(__file__).resolve().parents[1] / "demos" / "two_link_fleet.toml"
BODY_KEYS = ["bodies.sensing_radius", "bodies.avoidance_radius", "bodies.gain", "bodies.link_radius"]


@pytest.mark.parametrize("value", ["1e308", "1e200", "1e-300"])
@pytest.mark.parametrize("key", BODY_KEYS)
def test_check_and_run_agree_on_body_keys(tmp_path, capsys, key, value):
    short = ["--set", "simulation.duration=0.01", "--set", "simulation.record_dt=0.01"]
    override = [*short, "--set", f"{key}={value}"]
    rc_check, err_check = _cli(capsys, ["check", str(TWO_LINK), *override])
    rc_run, err_run = _cli(capsys, ["run", str(TWO_LINK), "--out", str(tmp_path / "r"), "--no-plots", "--quiet",
                                    *override])
    assert "Traceback" not in err_check + err_run
    assert rc_check in (0, 2) and rc_run in (0, 1, 2)
    if rc_run == 2 or rc_check == 2:
        assert rc_check == rc_run == 2, (err_check, err_run)
        assert err_check.strip().splitlines()[-1] == err_run.strip().splitlines()[-1]
