"""A resumed sweep whose robot files changed is refused, naming them (issue 22); diverged runs
count against the collision-free rate, and the table says so. No cluster is started."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from fleet.cli.main import main
from fleet.sweep import SweepDir, SweepSpec
from fleet.sweep.command import format_report
from fleet.sweep.inputs import fleet_inputs, urdf_inputs
from fleet.sweep.runner import SweepReport

ROOT = Path(__file__).resolve().parents[1]
SHORT = ("simulation.duration=0.1", "simulation.record_dt=0.01")


def _scenario(tmp_path: Path) -> tuple[Path, Path]:
    urdf = tmp_path / "mass.urdf"
    urdf.write_text((ROOT / "robots" / "planar_point_mass.urdf").read_text())
    text = (ROOT / "demos" / "paper_simple_do.toml").read_text().replace('"planar_point_mass"', f'"{urdf}"')
    scen = tmp_path / "s.toml"
    scen.write_text(text)
    return scen, urdf


def _started(scen: Path, out: Path) -> SweepSpec:
    """A sweep directory as a first invocation leaves it (manifest written; rows do not matter here)."""
    spec = SweepSpec.create(str(scen), vary=("control.b=10,20",), seeds="0:2", overrides=SHORT).with_inputs()
    d = SweepDir.open(out, spec.definition())
    d.record_invocation(spec.definition(), {"runs": 4})
    return spec


def test_the_sweep_records_the_hash_of_every_urdf_and_mesh(tmp_path):
    scen, urdf = _scenario(tmp_path)
    spec = _started(scen, tmp_path / "sweep")
    files = spec.definition()["input_files"]
    assert str(urdf.resolve()) in files and len(files[str(urdf.resolve())]) == 64
    ur5 = fleet_inputs_for("ur5")
    assert sum(p.endswith(".urdf") for p in ur5) == 1
    assert sum(p.endswith((".dae", ".stl")) for p in ur5) >= 7  # its visual and collision meshes too
    assert urdf_inputs(next(p for p in ur5 if p.endswith(".urdf"))) == ur5


def fleet_inputs_for(robot: str) -> dict[str, str]:
    from fleet.io.build import build_system
    from fleet.io.scenario import load_scenario

    system, _ = build_system(load_scenario(ROOT / "demos" / "ur5_fleet.toml"))
    assert {a.robot.name for a in system.agents} == {robot}
    return fleet_inputs(system)


def test_a_resumed_sweep_after_the_urdf_changed_is_refused_naming_it(tmp_path, capsys):
    scen, urdf = _scenario(tmp_path)
    out = tmp_path / "sweep"
    _started(scen, out)
    urdf.write_text(urdf.read_text().replace('<mass value="1.0"/>', '<mass value="2.0"/>'))  # a mass doubled
    argv = ["sweep", str(scen), "--vary", "control.b=10,20", "--seeds", "0:2", "--out", str(out),
            *sum((["--set", s] for s in SHORT), [])]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "different sweep" in err[0], err
    assert f"'{urdf.resolve()}' (changed)" in err[0] and "mixed" in err[0]
    assert not (out / "results.jsonl").exists() or (out / "results.jsonl").read_text() == ""


def test_the_same_files_resume(tmp_path):
    scen, _ = _scenario(tmp_path)
    out = tmp_path / "sweep"
    spec = _started(scen, out)
    SweepDir.open(out, spec.with_inputs().definition())  # no error: the files are the same


def test_diverged_runs_count_as_not_collision_free(tmp_path):
    table = pd.DataFrame({
        "control.b": [5, 5, 5, 5, 10], "status": ["completed", "completed", "completed", "diverged", "completed"],
        "collision_free": [True, True, True, False, True], "min_distance": [11.0, 12.0, 10.5, float("nan"), 11.0],
        "observer_error_ratio": [0.5, 0.5, 0.5, float("nan"), 0.4], "run_key": list("abcde"),
    })
    report = SweepReport(tmp_path, 5, 0, {"completed": 4, "diverged": 1}, table=table)
    text = format_report(report, ("control.b",))
    line_b5 = next(ln for ln in text.splitlines() if ln.startswith("b=5"))
    assert " 3/4 " in line_b5  # 3 collision-free out of 3 completed + 1 diverged, not 3/3
    assert "1 diverged run(s) count as not collision-free" in text
