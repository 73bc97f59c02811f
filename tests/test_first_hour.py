"""A student's first hour (issue 15): any URDF by path, consistent reports, the README
as written, nothing written into the source tree, readable figures, helpful messages,
a fast start-up."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fleet.cli.main import build_parser, main

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text(encoding="utf-8")


def _ur5_urdf() -> Path:
    from fleet.robot.catalog import resolve

    return resolve("ur5").urdf.parent / "ur5_robot.urdf"


def _stiff(tmp_path: Path, record_dt: float = 0.002) -> Path:
    """Two three-link arms with a formation spring k = 1e4 too stiff for dt = 1 ms: the run diverges after a
    few samples. (A stiff observer or damping would be refused before the run instead.)"""
    p = tmp_path / "stiff.toml"
    p.write_text(f"""
name = "stiff"
[simulation]
duration = 0.5
dt = 0.001
record_dt = {record_dt}
[formation]
space = "joint"
sensing_radius = 2.0
avoidance_radius = 0.5
[control]
b = 1.0
k = 1.0e4
[observer]
type = "simple"
s = 5.0
[[agents]]
name = "a"
robot = "three_link_arm"
q0 = [0.0, 0.0, 0.0]
[[agents]]
name = "b"
robot = "three_link_arm"
q0 = [1.5, 0.0, 0.0]
""")
    return p


# ------------------------------------------------------------------ any URDF by path
@pytest.mark.slow
def test_package_urdf_by_path_simulates_and_writes_a_replay(tmp_path, capsys):
    urdf = _ur5_urdf()
    assert "package://" in urdf.read_text()
    text = (REPO / "demos" / "ur5_fleet.toml").read_text().replace('robot = "ur5"', f'robot = "{urdf}"')
    text = text.replace("duration = 8.0", "duration = 0.05")
    scenario = tmp_path / "ur5_by_path.toml"
    scenario.write_text(text)
    out = tmp_path / "run"
    assert main(["run", str(scenario), "--out", str(out), "--replay", "--no-plots", "--quiet"]) == 0
    html = (out / "replay.html").read_text()
    assert html.count("fleetCommand(") > 20 and 'id="fleet-legend"' in html
    assert all(f">{name}" in html for name in ("a1", "a2", "a3"))
    capsys.readouterr()
    # `fleet replay` right after --replay says why it stops, then --force rewrites
    assert main(["replay", str(out)]) == 2
    err = capsys.readouterr().err
    assert "written by 'fleet run --replay'" in err and "--force" in err and "--out FILE" in err
    assert main(["replay", str(out), "--force"]) == 0


MESH = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.1 0 0\nvertex 0 0.1 0\nendloop\nendfacet\n" \
       "endsolid t\n"


def _mesh_package(tmp_path: Path) -> Path:
    """pkg/urdf/arm.urdf: one good package:// mesh, one of a missing package, one absolute
    file:// outside the package, one ../ path out of it."""
    (tmp_path / "pkg" / "meshes").mkdir(parents=True)
    (tmp_path / "pkg" / "urdf").mkdir()
    (tmp_path / "secret").mkdir()
    (tmp_path / "pkg" / "meshes" / "ok.stl").write_text(MESH)
    (tmp_path / "secret" / "s.stl").write_text(MESH)
    text = (REPO / "robots" / "two_link_arm.urdf").read_text()
    swaps = [
        '<box size="0.12 0.12 0.1"/>',
        '<cylinder radius="0.03" length="0.5"/>',
        '<cylinder radius="0.03" length="0.4"/>',
        '<sphere radius="0.04"/>',
    ]
    meshes = [
        "package://pkg/meshes/ok.stl",
        "package://nopkg/meshes/x.stl",
        f"file://{tmp_path / 'secret' / 's.stl'}",
        "../../secret/s.stl",
    ]
    for old, uri in zip(swaps, meshes, strict=True):
        assert old in text
        text = text.replace(old, f'<mesh filename="{uri}"/>', 1)
    urdf = tmp_path / "pkg" / "urdf" / "arm.urdf"
    urdf.write_text(text)
    return urdf


def test_meshes_missing_or_outside_the_package_are_reported_and_drawn_as_spheres(tmp_path, capsys):
    import coal

    from fleet import Robot
    from fleet.robot.meshes import MeshWarning, drawable_urdf, mesh_problems

    urdf = _mesh_package(tmp_path)
    problems = mesh_problems(urdf)
    assert len(problems) == 3
    assert "package 'nopkg'" in problems[0] and "ROS_PACKAGE_PATH" in problems[0]
    assert all("outside the robot's package directories" in p for p in problems[1:])
    text, _ = drawable_urdf(urdf)
    assert "secret" not in text and str(tmp_path / "pkg" / "meshes" / "ok.stl") in text

    with pytest.warns(MeshWarning, match="3 mesh"):
        visuals = Robot.load(str(urdf)).visual_model()
    kinds = [type(g.geometry) for g in visuals.geometryObjects]
    assert sum(issubclass(k, coal.BVHModelBase) for k in kinds) == 1  # only the package's own mesh
    assert sum(k is coal.Sphere for k in kinds) == 3

    scenario = tmp_path / "arm.toml"
    scenario.write_text(f"""
[simulation]
duration = 0.02
[formation]
sensing_radius = 0.3
avoidance_radius = 0.1
[control]
b = 2.0
k = 5.0
[[agents]]
name = "a"
robot = "{urdf}"
q0 = [0.0, 0.5]
""")
    assert main(["check", str(scenario)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all("agents[0].robot" in e and "draw a sphere" in e for e in err)
    assert main(["run", str(scenario), "--out", str(tmp_path / "r"), "--replay", "--no-plots", "--quiet"]) == 0
    assert (tmp_path / "r" / "replay.html").is_file()
    assert "Traceback" not in capsys.readouterr().err


# ---------------------------------------------------------- a diverged run's report
def test_a_diverged_run_says_what_it_wrote_and_draws_the_partial_run(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(_stiff(tmp_path)), "--out", str(out), "--replay"]) == 1
    table = capsys.readouterr().out
    assert "not certified" in table and "not judged: run diverged" in table
    assert not re.search(r"\s ok$", table, re.M)  # no "ok" next to a diverged run
    assert "partial" in table and "replay" in table
    from fleet.plots import FIGURES

    assert (out / "replay.html").is_file()
    assert sorted(p.stem for p in (out / "figures").glob("*.png")) == sorted(FIGURES)


def test_a_run_diverged_before_two_samples_says_nothing_could_be_drawn(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(_stiff(tmp_path, record_dt=0.1)), "--out", str(out), "--replay"]) == 1
    table = capsys.readouterr().out
    assert "figures       not written" in table and "replay        not written" in table
    assert not (out / "replay.html").exists()


# ----------------------------------------------------------- the README as written
def _block(after: str, lang: str) -> str:
    start = README.index(after)
    m = re.compile(rf"```{lang}\n(.*?)```", re.S).search(README, start)
    assert m is not None
    return m.group(1)


def test_readme_python_example_runs_as_written(monkeypatch, capsys):
    code = _block("From Python", "python")
    monkeypatch.chdir(REPO)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)  # noqa: S102 - the README's own example
    taus = namespace["tau_list"]
    assert len(taus) == 3 and all(tau.shape == (6,) and np.all(np.isfinite(tau)) for tau in taus)
    assert namespace["K"].shape == (6, 6)


def test_readme_commands_work_in_a_fresh_shell(capsys):
    lines = [ln.split("#")[0].strip() for ln in _block("## What you can do", "bash").splitlines()]
    lines = [ln for ln in lines if ln]
    assert lines[0] == "source .venv/bin/activate"
    parser = build_parser()
    checked = 0
    for line in lines[1:]:
        argv = shlex.split(line)
        assert argv[0] == "fleet"
        args = parser.parse_args(argv[1:])  # every option exists
        if args.command in ("run", "check"):  # the scenario and its --set are valid
            assert main(["check", args.scenario, *sum((["--set", o] for o in args.overrides), [])]) == 0
            checked += 1
    assert checked >= 5


# --------------------------------------------------- nothing written into the tree
def test_results_default_under_runs_and_no_bench_json_tracked():
    from fleet.bench.command import QUICK_REPORT, REPORT

    assert build_parser().parse_args(["bench"]).json is None  # then REPORT, or QUICK_REPORT with --quick
    assert REPORT == "runs/bench.json" and QUICK_REPORT == "runs/bench_quick.json"
    tracked = subprocess.run(["git", "ls-files", "bench.json"], cwd=REPO, capture_output=True, text=True)
    if tracked.returncode == 0:
        assert tracked.stdout.strip() == ""
    for doc in ("README.md", "docs/sweeps.md"):
        text = (REPO / doc).read_text()
        assert not re.search(r"--out sweeps/", text), doc
    assert "lab_runs" not in (REPO / "demos" / "coursework.ipynb").read_text()


# ------------------------------------------------------------- figures and replay
def test_figures_have_units_circles_in_view_and_a_zero_offset_note(tmp_path):
    from fleet.io.results import RunData
    from fleet.plots.common import _Context
    from fleet.plots.energy import _formation_error, _lyapunov
    from fleet.plots.motion import _trajectories

    out = tmp_path / "run"
    main(["run", str(_stiff(tmp_path)), "--out", str(out), "--no-plots", "--quiet"])
    ctx = _Context(RunData.load(out))
    assert ctx.energy_u == "J" and "units" not in ctx.force_u
    assert _lyapunov(ctx).axes[0].get_ylabel() == "V_col [J]"
    fig = _formation_error(ctx)
    assert any("cannot reach 0" in t.get_text() for t in fig.axes[0].texts)
    ax = _trajectories(ctx, 3).axes[0]
    circles = ax.collections
    final, earlier = circles[-1], circles[:-1]
    assert earlier and all(c.get_zorder() > final.get_zorder() for c in earlier)
    assert all(c.get_linestyle()[0][1] is not None for c in earlier)  # dashed
    assert final.get_linestyle()[0][1] is None  # solid


def test_paper_units_are_named_not_units_in_brackets():
    from types import SimpleNamespace

    from fleet.plots.common import _Context

    run = SimpleNamespace(summary={"length_unit": "units", "agents": []}, t=np.zeros(1), names=[])
    ctx = _Context(run)
    assert ctx.force_u == "mass·units/s²" and ctx.energy_u == "energy, mass·units²/s²"


def test_sweep_figure_counts_free_runs_like_the_table():
    from matplotlib.figure import Figure

    from fleet.sweep.figures import _outcomes

    ax = Figure().subplots()
    outcome = ["collision-free"] * 16 + ["diverged"] * 4
    _outcomes(ax, np.array([0.0]), [np.arange(20)], outcome)
    assert [t.get_text() for t in ax.texts] == ["16/16 free\n+4 not completed"]


# ------------------------------------------------------------- help and messages
@pytest.mark.parametrize(
    "command, must, must_not",
    [
        ("run", ["Simulate SCENARIO", "fleet run demos/", "--replay-max-mb", "--view-rate"],
         ["fleet sweep", "fleet bench"]),
        ("check", ["Validate SCENARIO", "fleet check demos/", "exit code 2"], []),
        ("bench", ["paper_simple", "pm_1024", "runs/bench.json", "fleet bench --quick"], []),
        ("sweep", ["fleet sweep demos/", "--vary", "resumes"], []),
        ("replay", ["--max-mb", "fleet replay runs/ur5"], []),
    ],
)
def test_each_command_help_says_what_it_does(capsys, command, must, must_not):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    for m in must:
        assert m in text, m
    for m in must_not:
        assert m not in text, m


def test_robots_shows_each_default_frame(capsys):
    assert main(["robots"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "default frame" in lines[0]
    ur5 = next(ln for ln in lines if ln.split()[0] == "ur5")
    assert "tool0" in ur5.split()


def _error(capsys, *argv) -> str:
    assert main(["check", str(REPO / "demos" / "paper_simple_do.toml"), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    return err[0]


def test_set_errors_name_the_set_argument(capsys):
    err = _error(capsys, "--set", "control.b=-1")
    assert "--set 'control.b=-1': control.b:" in err
    err = _error(capsys, "--set", "agents[0].q0=[1, 2, 3]")
    assert "--set 'agents[0].q0=[1, 2, 3]': agents[0].q0:" in err


def test_every_validation_problem_is_shown(capsys):
    err = _error(capsys, "--set", "control.b=-1", "--set", "control.k=-2", "--set", "simulation.dt=0")
    assert "also 2 more problems" in err
    assert "control.b:" in err and "control.k:" in err and "simulation.dt:" in err


def test_near_miss_values_get_a_suggestion(capsys):
    assert "did you mean 'pulses'?" in _error(capsys, "--set", "disturbance[0].type=pulse")
    assert "did you mean 'task'?" in _error(capsys, "--set", "formation.space=tsk")


def test_locked_joint_error_is_keyed_to_locked_joints(capsys):
    err = _error(capsys, "--set", 'agents[1].locked_joints=["nope"]')
    assert "agents[1].locked_joints:" in err and "no joint 'nope'" in err


# ---------------------------------------------------------------------- start-up
def test_import_and_check_do_not_load_plots_dask_or_the_viewer():
    code = (
        "import sys, fleet\n"
        "heavy = ('numba', 'matplotlib', 'dask', 'distributed', 'meshcat', 'scipy.integrate')\n"
        "print(sorted(m for m in heavy if m in sys.modules))\n"
        "from fleet.cli.main import main\n"
        "main(['check', 'demos/paper_simple_do.toml'])\n"
        "print(sorted(m for m in heavy[1:5] if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    lines = done.stdout.strip().splitlines()
    assert lines[0] == "[]"  # import fleet: nothing heavy
    assert lines[-1] == "[]"  # fleet check: no matplotlib, Dask or Meshcat
    assert ": ok:" in lines[1]


# ------------------------------------------------------------------- live feed
class _Recorder:
    """A stand-in scene: counts what a LiveFeed gives it."""

    trace, trace_window = 8, 2.0  # ghosts every 0.25 s of run time

    def __init__(self):
        self.samples, self.forced = [], []

    def show(self, qs, points=None, t=None, *, force=False, target=None):
        (self.forced if force else self.samples).append(t)


def test_live_feed_sends_at_most_its_rate_and_feeds_every_sample_to_the_traces():
    from fleet.viewer.feed import LiveFeed

    scene = _Recorder()
    rate = 10.0
    start = time.monotonic()
    feed = LiveFeed(scene, rate=rate)
    for k in range(500):
        feed(0.01 * k, [np.zeros(2)], np.zeros((1, 2)))
    feed.close()
    elapsed = time.monotonic() - start
    fed = np.array(scene.samples + scene.forced)
    assert scene.forced[-1] == pytest.approx(4.99)  # the last state is drawn
    assert np.all(np.diff(np.sort(fed)) > 0)  # each sample at most once
    # the traces get a sample every half ghost spacing (0.125 s of run time), no more
    assert np.all(np.diff(scene.samples) >= 0.125 - 1e-9)
    assert len(fed) >= 4.99 / 0.125 / 2
    assert len(scene.forced) <= elapsed * rate + 2  # never more frames than the rate allows


def test_a_corrupt_mesh_is_reported_by_check_and_drawn_as_a_sphere(tmp_path, capsys):
    import coal

    from fleet import Robot
    from fleet.robot.meshes import MeshWarning

    urdf = _mesh_package(tmp_path)
    (tmp_path / "pkg" / "meshes" / "ok.stl").write_text("not a mesh at all\n")
    # refused by its first bytes (fleet.robot.mesh_files), before any loader sees it
    with pytest.warns(MeshWarning, match="4 mesh.*ok.stl.*it is not an STL file"):
        visuals = Robot.load(str(urdf)).visual_model()
    assert all(type(g.geometry) is not coal.BVHModelOBBRSS for g in visuals.geometryObjects)
    scenario = tmp_path / "arm.toml"
    scenario.write_text(f"""
[formation]
sensing_radius = 0.3
avoidance_radius = 0.1
[control]
b = 2.0
k = 5.0
[[agents]]
name = "a"
robot = "{urdf}"
q0 = [0.0, 0.5]
""")
    assert main(["check", str(scenario)]) == 0
    err = capsys.readouterr().err
    assert "ok.stl': " in err and "it is not an STL file" in err


def test_packages_are_found_in_example_robot_data_and_ros_package_path(tmp_path, monkeypatch):
    from fleet.robot.meshes import mesh_problems, mesh_refs

    copy = tmp_path / "elsewhere" / "ur5.urdf"  # far from example-robot-data's folders
    copy.parent.mkdir()
    copy.write_text(_ur5_urdf().read_text())
    assert mesh_problems(copy) == [] and len(mesh_refs(copy)) >= 6

    urdf = _mesh_package(tmp_path)
    ros = tmp_path / "ros_ws" / "src"
    (ros / "nopkg" / "meshes").mkdir(parents=True)
    (ros / "nopkg" / "meshes" / "x.stl").write_text(MESH)
    assert any("nopkg" in p for p in mesh_problems(urdf))
    monkeypatch.setenv("ROS_PACKAGE_PATH", f"/does/not/exist:{ros}")
    found = {m.uri: m for m in mesh_refs(urdf)}["package://nopkg/meshes/x.stl"]
    assert found.problem is None and found.path == ros / "nopkg" / "meshes" / "x.stl"


def test_the_terminal_shows_every_distance_class_beside_its_radius(tmp_path, capsys):
    """Points against r and bodies against r_body (issue 22: the body distance was in summary.json only)."""
    import json

    out = tmp_path / "ur5"
    assert main(["run", str(REPO / "demos" / "ur5_fleet.toml"), "--out", str(out), "--no-plots",
                 "--set", "simulation.duration=0.2"]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("collision-free"))
    s = json.loads((out / "summary.json").read_text())
    body = s["min_body_distance"]
    assert f"points {s['min_distance']:.4g} m vs r = 0.1" in line
    assert f"bodies {body['value']:.4g} m vs r_body = 0.01" in line
    assert all(name in line for name in (*body["agents"], *body["bodies"]))
    obstacle, limit = s.get("min_obstacle_distance"), s.get("min_joint_limit_margin")
    if obstacle and obstacle.get("agent"):  # the demo's table (a cell obstacle)
        assert f"obstacles {obstacle['value']:.4g} m vs r = {obstacle['avoidance_radius']:g}" in line
        assert obstacle["obstacle"] in line
    if limit and limit.get("agent"):
        assert f"joint limits {limit['value']:.4g} from a limit" in line and limit["joint"] in line
