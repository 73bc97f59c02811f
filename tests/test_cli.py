"""The command line: exit codes, one-line error messages, what `fleet run` writes."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from helpers import FLEET_CMD, PAPER_SIMPLE, REPO, to_toml

from fleet.cli.main import main
from fleet.io.scenario import read_toml

SPEC_SUMMARY_KEYS = {
    "collision_free", "min_distance", "avoidance_radius", "sensing_radius", "observer_error_final",
    "observer_error_late_max", "observer_error_bound", "formation_error_final", "integrator", "dt",
    "steps", "evaluations", "sim_time_s", "wall_time_s", "real_time_factor", "agents",
}  # fmt: skip
SHORT = [
    "--set",
    "simulation.duration=0.5",
    "--set",
    "simulation.dt=0.002",
    "--set",
    "simulation.record_dt=0.01",
]
DIVERGE = [
    "--set",
    "control.k=1e6",  # the formation spring at √(k/m)·dt = 10: far past RK4's stability limit
    "--set",
    "simulation.dt=0.01",
    "--set",
    "simulation.duration=2.0",
]


def _raw():
    return read_toml(PAPER_SIMPLE)


def _write(tmp_path, raw, name="bad.toml"):
    path = tmp_path / name
    path.write_text(to_toml(raw))
    return path


def _one_line_error(capsys, argv, rc=2):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code == rc, err
    assert "Traceback" not in err and "Traceback" not in out
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("fleet: error: ")
    return lines[0]


def _edit(section, **kw):
    def f(raw):
        raw[section].update(kw)

    return f


def _agent(i, **kw):
    def f(raw):
        raw["agents"][i].update(kw)

    return f


def _rename(section, old, new):
    def f(raw):
        raw[section][new] = raw[section].pop(old)

    return f


BAD_SCENARIOS = {
    # name: (edit of the demo, key, fragments: value and what would be valid)
    "typo_required": (_rename("formation", "sensing_radius", "sensing_radiu"),
                      "formation.sensing_radiu",
                      ["unknown key 'sensing_radiu'", "did you mean 'sensing_radius'?",
                       "Valid keys here"]),
    "typo_optional": (_edit("control", boundary_layr=0.1), "control.boundary_layr",
                      ["unknown key 'boundary_layr'", "did you mean 'boundary_layer'?"]),
    "wrong_type": (_edit("control", b="ten"), "control.b", ["'ten'", "valid number"]),
    "wrong_shape": (_agent(1, q0=[50.0, -50.0, 3.0]), "agents[1].q0",
                    ["[50.0, -50.0, 3.0]", "must have 2 entries"]),
    "R_not_above_r": (_edit("formation", sensing_radius=8.0), "formation.sensing_radius",
                      ["R = 8.0", "must be larger than avoidance_radius r = 10.0"]),
    "negative_gain": (_edit("control", b=-1.0), "control.b", ["-1.0", "greater than 0"]),
    "zero_gain": (_edit("control", k=0.0), "control.k", ["got 0", "greater than 0"]),
    "zero_observer_gain": (_edit("observer", s=0.0), "observer.s", ["got 0", "greater than 0"]),
    "too_close": (_agent(1, q0=[-45.0, -50.0]), "agents",
                  ["agents 'a1' and 'a2' start 5 apart", "r = 10", "start them more than r apart"]),
    "disconnected": (_edit("formation", edges=[["a1", "a2"], ["a3", "a4"]]), "formation.edges",
                     ["components {a1, a2} | {a3, a4}", "add an edge joining them"]),
    "unknown_robot": (_agent(0, robot="planar_pointmass"), "agents[0].robot",
                      ["'planar_pointmass'", "did you mean 'planar_point_mass'", "known robots: "]),
    "nan": (_edit("control", b=float("nan")), "control.b", ["nan", "finite number"]),
    "unknown_disturbance": (lambda r: r["disturbance"][0].update(type="pulse"), "disturbance[0]",
                            ["'pulse'", "must be one of 'constant', 'pulses', 'sine'"]),
    "unknown_topology": (_edit("formation", graph="tree"), "formation.graph",
                         ["'tree'", "'path'", "'ring'"]),
    # two pulse trains of different periods: jumps come arbitrarily close, no η exists
    "no_eta_exists": (lambda r: r["disturbance"].append(
                          {"type": "pulses", "low": -1.0, "high": 1.0, "period": 0.7}),
                      "observer.eta", ["arbitrarily close", "give eta as a number"]),
}  # fmt: skip


@pytest.mark.parametrize("case", list(BAD_SCENARIOS))
@pytest.mark.parametrize("command", ["check", "run"])
def test_bad_scenario_gets_exit_2_and_one_line(tmp_path, capsys, case, command):
    edit, key, fragments = BAD_SCENARIOS[case]
    raw = _raw()
    edit(raw)
    path = _write(tmp_path, raw)
    out = tmp_path / "out"
    argv = [command, path] + (["--out", out] if command == "run" else [])
    line = _one_line_error(capsys, argv)
    assert line.startswith(f"fleet: error: {path}: {key}: "), line
    for frag in fragments:
        assert frag in line, (frag, line)
    assert not out.exists()  # validated before touching the output directory


def test_unknown_frame_lists_known_frames(tmp_path, capsys):
    raw = _raw()
    raw["formation"].update(space="task", target=[0.0, 0.0, 0.0])
    raw["agents"][1]["frame"] = "eex"
    line = _one_line_error(capsys, ["check", _write(tmp_path, raw)])
    assert (
        "agents[1].frame: " in line
        and "no frame 'eex'" in line
        and "frames: " in line
        and "ee" in line
    )


def test_joints_with_nq_ne_nv_in_joint_space(tmp_path, capsys):
    raw = _raw()
    for a in raw["agents"]:
        a["robot"] = "double_pendulum_continuous"
    for a, q in zip(
        raw["agents"], ([0, 1, 0, 1], [1, 0, 1, 0], [0, -1, 0, -1], [-1, 0, -1, 0]), strict=True
    ):
        a["q0"] = [float(c) for c in q]
    line = _one_line_error(capsys, ["check", _write(tmp_path, raw)])
    assert (
        "agents[0].robot: " in line
        and "nq == nv" in line
        and "nq=4, nv=2" in line
        and "space = 'task'" in line
    )


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        (b"[formation\nx = 1\n", "invalid TOML: "),
        (b"", "file is empty"),
        (b"\x00\x01\x02\x03\x89PNG", "is a binary file, not a TOML scenario"),
        (b"\xff\xfe\xfa[control]\n", "is not UTF-8 text"),
    ],
)
def test_unreadable_scenario_files(tmp_path, capsys, content, fragment):
    path = tmp_path / "s.toml"
    path.write_bytes(content)
    line = _one_line_error(capsys, ["check", path])
    assert line.startswith(f"fleet: error: {path}: ") and fragment in line


def test_directory_and_missing_file(tmp_path, capsys):
    line = _one_line_error(capsys, ["check", tmp_path])
    assert f"{tmp_path}: is a directory" in line
    line = _one_line_error(capsys, ["run", tmp_path / "missing.toml", "--out", tmp_path / "o"])
    assert f"{tmp_path / 'missing.toml'}: file does not exist" in line


@pytest.mark.parametrize(
    ("sets", "fragments"),
    [
        (["control.bb=3"], ["control.bb: unknown key 'bb'", "did you mean 'b'?"]),
        (["control.b=abc"], ["control.b: ", "'abc'", "valid number"]),
        (["agents[0].q0=[1.0, 2.0, 3.0]"], ["agents[0].q0: ", "must have 2 entries"]),
        (["agents[7].q0=[1.0, 2.0]"], ["agents[7]: ", "out of range"]),
        (["control.b"], ["--set needs key=value"]),
    ],
)
def test_bad_set_overrides(capsys, sets, fragments):
    argv = ["check", PAPER_SIMPLE]
    for s in sets:
        argv += ["--set", s]
    line = _one_line_error(capsys, argv)
    assert str(PAPER_SIMPLE) in line
    for frag in fragments:
        assert frag in line


def test_argument_errors_exit_2(capsys):
    assert main(["run", str(PAPER_SIMPLE)]) == 2  # --out missing
    err = capsys.readouterr().err
    assert "--out" in err and "Traceback" not in err
    assert main(["frobnicate"]) == 2
    assert "Traceback" not in capsys.readouterr().err


def test_check_ok(capsys):
    assert main(["check", str(PAPER_SIMPLE)]) == 0
    out = capsys.readouterr().out
    assert "ok: 4 agents" in out and "joint space" in out


def test_robots_lists_the_project_robots(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    for name in ("planar_point_mass", "two_link_arm", "ur5"):
        assert name in out


def _subprocess(*args):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    return subprocess.run(
        [str(a) for a in args], capture_output=True, text=True, cwd=REPO, env=env, timeout=120
    )


def test_console_script_reports_bad_scenario_without_traceback(tmp_path):
    raw = _raw()
    raw["control"]["b"] = -3.0
    path = _write(tmp_path, raw)
    proc = _subprocess(*FLEET_CMD, "check", path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]
    assert f"{path}: control.b: " in proc.stderr
    proc = _subprocess(*FLEET_CMD, "check", tmp_path / "nope.toml")
    assert (
        proc.returncode == 2 and "Traceback" not in proc.stderr and "does not exist" in proc.stderr
    )


def test_python_dash_m_fleet_runs_check():
    proc = _subprocess(sys.executable, "-m", "fleet", "check", PAPER_SIMPLE)
    assert proc.returncode == 0, proc.stderr
    assert "ok" in proc.stdout


# ------------------------------------------------------------------ fleet run
@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "out"
    assert main(["run", str(PAPER_SIMPLE), "--out", str(out), "--quiet", *SHORT]) == 0
    return out


def test_run_writes_summary_with_every_spec_key(run_dir):
    s = json.loads((run_dir / "summary.json").read_text())
    assert SPEC_SUMMARY_KEYS <= s.keys()
    assert s["collision_free"] is True and s["min_distance"] > s["avoidance_radius"] == 10.0
    assert s["sensing_radius"] == 15.0
    for key in ("observer_error_final", "observer_error_late_max", "observer_error_bound"):
        assert len(s[key]) == 4 and all(isinstance(x, float) for x in s[key])
    assert s["integrator"] == "rk4" and s["dt"] == 0.002 and s["steps"] == 250
    assert s["evaluations"] == 4 * 250 + 1
    assert s["sim_time_s"] == pytest.approx(0.5)
    assert s["wall_time_s"] > 0 and s["real_time_factor"] == pytest.approx(0.5 / s["wall_time_s"])
    assert isinstance(s["formation_error_final"], float)
    assert [(a["name"], a["robot"], a["nv"]) for a in s["agents"]] == [
        (f"a{i}", "planar_point_mass", 2) for i in range(1, 5)
    ]


def test_run_writes_trajectory_with_spec_shapes(run_dir):
    with np.load(run_dir / "trajectory.npz", allow_pickle=False) as z:
        T = z["t"].shape[0]
        assert z["t"].shape == (T,) and T == 51
        for key in ("q", "v", "x", "d", "d_hat", "tau"):
            assert z[key].shape == (T, 4, 2), key
            assert np.all(np.isfinite(z[key])), key
        np.testing.assert_array_equal(z["x"], z["q"])
        e = np.linalg.norm(z["d"] - z["d_hat"], axis=2)
        np.testing.assert_allclose(z["e_norm"], e, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(z["q"][0], [[-50, -50], [50, -50], [50, 50], [-50, 50]])


def test_run_refuses_non_empty_out_without_force(run_dir, capsys):
    before = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    line = _one_line_error(capsys, ["run", PAPER_SIMPLE, "--out", run_dir, "--quiet", *SHORT])
    assert str(run_dir) in line and "not empty" in line and "--force" in line
    after = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.is_file()}
    assert after == before


def test_run_with_force_overwrites(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("old")
    (out / "notes.txt").write_text("mine")
    assert (
        main(
            [
                "run",
                str(PAPER_SIMPLE),
                "--out",
                str(out),
                "--force",
                "--quiet",
                "--no-plots",
                *SHORT,
            ]
        )
        == 0
    )
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"
    assert (out / "notes.txt").read_text() == "mine"  # only the run's own files are replaced
    capsys.readouterr()


def test_run_out_that_is_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    line = _one_line_error(capsys, ["run", PAPER_SIMPLE, "--out", f, "--quiet", *SHORT])
    assert "is a file" in line and f.read_text() == "x"


def test_run_writes_figures(run_dir):
    figures = sorted((run_dir / "figures").glob("*.png"))
    assert figures and all(p.stat().st_size > 1000 for p in figures)


def test_diverging_run_exits_1_names_time_and_agent_and_saves_partial_results(tmp_path, capsys):
    out = tmp_path / "div"
    code = main(["run", str(PAPER_SIMPLE), "--out", str(out), "--quiet", "--no-plots", *DIVERGE])
    _, err = capsys.readouterr()
    assert code == 1
    assert "Traceback" not in err and "Warning" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1
    m = re.search(r"diverged at t = ([0-9.]+) s: agent '(a[1-4])'", lines[0])
    assert m, lines[0]
    t_div = float(m.group(1))
    assert f"partial results saved in {out}" in lines[0]
    s = json.loads((out / "summary.json").read_text())
    assert (
        s["status"] == "diverged"
        and f"t = {m.group(1)} s" in s["error"]
        and f"'{m.group(2)}'" in s["error"]
    )
    assert (
        0 < t_div < 2.0
        and s["steps"] == round(t_div / 0.01)
        and s["sim_time_s"] == pytest.approx(t_div)
    )
    with np.load(out / "trajectory.npz") as z:
        assert 0 < z["t"].shape[0] < 201 and z["q"].shape[1:] == (4, 2)
        assert z["t"][-1] <= t_div + 1e-12
        assert np.all(np.isfinite(z["q"][:5]))


def test_console_script_diverging_run_prints_one_line(tmp_path):
    """Numpy overflow warnings of the blow-up must not bury the one error line."""
    out = tmp_path / "div"
    proc = _subprocess(
        *FLEET_CMD, "run", PAPER_SIMPLE, "--out", out, "--quiet", "--no-plots", *DIVERGE
    )
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "diverged at t = " in lines[0] and "partial results saved" in lines[0]
    assert (out / "summary.json").is_file() and (out / "trajectory.npz").is_file()
