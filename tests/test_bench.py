"""``fleet bench``: cases, generated fleets, the fixed floor, the JSON report, and a
regression guard on the overhead ratio (ratios measured in one run, never absolute times)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from fleet.bench import simulation as bench
from fleet.cli.main import main
from fleet.errors import FleetError
from fleet.io.build import build_system
from fleet.mathematics.avoidance import min_pair_distance

#: the guard of the UR5 fleets' overhead ratio (CPU time, a short run)
UR5_RATIO_GUARD = 3.0  # a regression guard (1.5 × issue 6's target 2.0), not issue 21's target (fleet bench)


def test_cases_file_lists_every_case_of_the_issue():
    cases = {c.name: c for c in bench.load_cases()}
    assert set(cases) == {"paper_simple", "paper_advanced", "ur5_4", "ur5_16", "pm_4", "pm_64", "pm_256", "pm_1024"}
    for c in cases.values():
        assert c.integrators == ("rk4", "semi_implicit_euler") and c.dt == 0.001
    assert cases["paper_advanced"].duration == 20.0 and cases["pm_1024"].duration == 10.0
    runs = bench.select(list(cases.values()), ["ur5_4", "pm_4/sie"])
    assert [(c.name, i) for c, i in runs] == [
        ("ur5_4", "rk4"), ("ur5_4", "semi_implicit_euler"), ("pm_4", "semi_implicit_euler")
    ]


def test_unknown_case_is_refused_with_the_valid_names():
    with pytest.raises(FleetError, match="unknown benchmark case 'ur5_5'.*ur5_4/sie"):
        bench.select(bench.load_cases(), ["ur5_5"])


@pytest.mark.parametrize(("fleet", "n"), [("ur5_circle", 16), ("point_mass_grid", 64)])
def test_generated_fleets_start_in_formation_and_apart(fleet, n):
    case = bench.BenchCase(name="x", duration=1.0, quick_duration=0.01, dt=0.001, record_dt=0.01,
                           integrators=("rk4",), fleet=fleet, agents=n)
    sc = case.scenario_for("rk4", quick=True)
    system, _ = build_system(sc)
    assert system.N == n and sc.cfg.simulation.duration == 0.01
    points, _ = system.kinematics(system.split(system.initial_state())[0])
    dmin, _, _ = min_pair_distance(points, owner=system.point_owner)
    assert dmin > system.R  # no pair within the sensing radius at the start (grid spacing > R)
    X = system.tracked(points)
    np.testing.assert_allclose(X - X[0], system.offsets, atol=1e-12)  # the offsets are the start


def test_floor_counts_the_fixed_calls_per_agent():
    case = [c for c in bench.load_cases() if c.name == "ur5_4"][0]
    system, _ = build_system(case.scenario_for("rk4", quick=True))
    floor = bench.floor_per_evaluation(system, system.initial_state(), n=200)
    assert set(floor["calls"]) == {"ur5:aba", "ur5:computeRNEADerivatives", "ur5:computeFrameJacobian"}
    per_agent = sum(floor["calls"].values()) * 1e-6
    assert floor["wall"] == pytest.approx(4 * per_agent, rel=1e-9)
    paper = [c for c in bench.load_cases() if c.name == "paper_simple"][0]
    system, _ = build_system(paper.scenario_for("rk4", quick=True))
    assert set(bench.floor_per_evaluation(system, system.initial_state(), n=50)["calls"]) == {
        "planar_point_mass:aba"
    }


def test_bench_cli_prints_a_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--case", "pm_4/sie", "--case", "paper_advanced/rk4", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "us/agent-step" in text and "pm_4/sie" in text and f"wrote {out}" in text
    report = json.loads(out.read_text())
    assert report["quick"] is True and report["machine"]["nproc"] >= 1
    rows = {r["name"]: r for r in report["cases"]}
    assert set(rows) == {"pm_4/sie", "paper_advanced/rk4"}
    adv = rows["paper_advanced/rk4"]
    assert adv["steps"] == 50 and adv["evaluations"] == 4 * 50 + 1
    assert adv["sim_time_s"] == pytest.approx(0.05)
    assert adv["real_time_factor"] == pytest.approx(adv["sim_time_s"] / adv["wall_time_s"])
    assert adv["us_per_agent_step"] == pytest.approx(1e6 * adv["wall_time_s"] / (50 * 4))
    assert adv["floor_s"] == pytest.approx(adv["floor_us_per_evaluation"] * 1e-6 * adv["evaluations"])
    assert adv["overhead_ratio"] == pytest.approx(adv["wall_time_s"] / adv["floor_s"])
    for r in rows.values():
        assert r["status"] == "completed" and r["collision_free"]
        assert math.isfinite(r["cpu_overhead_ratio"]) and r["cpu_overhead_ratio"] > 0


def test_targets_are_checked_only_where_measured():
    rows = [
        {"case": "ur5_4", "name": "ur5_4/rk4", "integrator": "rk4", "overhead_ratio": 1.5, "sim_time_s": 0.05,
         "wall_time_s": 0.01},
        {"case": "paper_advanced", "name": "paper_advanced/sie", "integrator": "semi_implicit_euler",
         "overhead_ratio": 3.0, "sim_time_s": 20.0, "wall_time_s": 0.7},
    ]
    assert bench.check_targets(rows, quick=True) == []  # the smoke test's short runs measure no target
    full = bench.check_targets(rows, quick=False)
    assert [t["met"] for t in full] == [True, False]


def test_ur5_overhead_ratio_regression_guard():
    """4 UR5s, task space, advanced observer, RK4: loop time / floor <= 1.5 x the target (3.0).

    Both times come from this process: the loop's CPU time and the floor's Pinocchio
    calls in a tight loop (CPU time too, which other processes on the machine disturb
    least). One retry absorbs a burst of load; a real regression fails both times.
    """
    case = [c for c in bench.load_cases() if c.name == "ur5_4"][0]
    case = bench.BenchCase(**{**case.__dict__, "quick_duration": 0.5})
    warm = bench.BenchCase(**{**case.__dict__, "quick_duration": 0.05})
    bench.run_case(warm, "rk4", quick=True)  # first-run costs (imports, caches) are not overhead
    ratios = []
    for _ in range(2):
        row = bench.run_case(case, "rk4", quick=True)
        assert row["status"] == "completed" and row["evaluations"] == 2001
        ratios.append(row["cpu_overhead_ratio"])
        if ratios[-1] <= UR5_RATIO_GUARD:
            break
    assert min(ratios) <= UR5_RATIO_GUARD, f"UR5 overhead ratio {ratios} above {UR5_RATIO_GUARD}"


def test_bench_help_lists_every_case():
    from fleet.bench.bodies import BODY_CASES
    from fleet.bench.reach import REACH_CASES
    from fleet.bench.ticks import TICK_CASES
    from fleet.bench.tracking import TRACKING_CASES
    from fleet.cli.main import _bench_help

    text = _bench_help()
    for name in [c.name for c in bench.load_cases()] + [*TICK_CASES, *BODY_CASES, *TRACKING_CASES, *REACH_CASES]:
        assert name in text, name


@pytest.mark.slow  # the whole smoke test, ~13 s
def test_quick_is_a_smoke_test_with_its_own_report(tmp_path, monkeypatch, capsys):
    """``fleet bench --quick`` runs one case of each kind and never writes the full bench's report."""
    from fleet.bench.command import QUICK_CASES, QUICK_REPORT, REPORT

    monkeypatch.chdir(tmp_path)
    assert main(["bench", "--quick"]) == 0
    assert (tmp_path / QUICK_REPORT).is_file() and not (tmp_path / REPORT).exists()
    report = json.loads((tmp_path / QUICK_REPORT).read_text())
    assert report["quick"] is True
    assert [r["name"] for r in report["cases"]] == [c for c in QUICK_CASES if "/" in c]
    assert [r["case"] for r in report["controller_ticks"]] == ["tick_ur5_fleet"]
    assert all(r["sim_time_s"] == pytest.approx(0.05) for r in report["cases"])
    assert f"wrote {QUICK_REPORT}" in capsys.readouterr().out
