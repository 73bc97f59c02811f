"""Text from the user into figures (issue 22): mathtext in a scenario's name or length unit is drawn
literally, and a figure that fails never leaves figures/ short without saying so."""

from __future__ import annotations

from pathlib import Path

import pytest

import fleet.plots
from fleet.cli.main import main
from fleet.plots import figure_names
from fleet.plots.common import plain

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--set", "simulation.duration=0.5", "--set", "simulation.record_dt=0.01"]


def _hostile(tmp_path: Path) -> Path:
    text = (ROOT / "demos" / "paper_simple_do.toml").read_text()
    text = text.replace('name = "paper_simple_do"', "name = '$\\frac{$'", 1)
    text = text.replace('length_unit = "units"', "length_unit = '$\\frac{$ u'", 1)
    assert "\\frac" in text
    path = tmp_path / "frac.toml"
    path.write_text(text)
    return path


def test_mathtext_in_name_and_length_unit_is_drawn_literally(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(_hostile(tmp_path)), "--out", str(out), "--quiet", *SHORT]) == 0
    assert "Traceback" not in capsys.readouterr().err
    assert sorted(p.stem for p in (out / "figures").glob("*.png")) == sorted(figure_names())


def test_plain_escapes_every_dollar():
    import matplotlib.figure

    for text in ["$\\frac{$", "$$", "a$b$c", "\\$x$", "$\\sqrt{"]:
        fig = matplotlib.figure.Figure()
        fig.suptitle(plain(text))
        fig.canvas.draw()  # raises on a mathtext error
        assert plain(text).count("\\$") == text.count("$")


def test_a_figure_that_fails_is_named_and_the_others_written(tmp_path, capsys, monkeypatch):
    def broken(ctx):
        raise ValueError("mathtext exploded")

    monkeypatch.setattr(fleet.plots, "_torques", broken)
    out = tmp_path / "run"
    scenario = ROOT / "demos" / "paper_simple_do.toml"
    assert main(["run", str(scenario), "--out", str(out), "--quiet", *SHORT]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("fleet: error: 1 of 7 figures could not be drawn"), err
    assert "torques (ValueError: mathtext exploded)" in err[0] and "the run itself is saved" in err[0]
    assert (out / "summary.json").is_file()
    assert sorted(p.stem for p in (out / "figures").glob("*.png")) == sorted(set(figure_names()) - {"torques"})
    assert main(["plot", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "torques" in err[0]


@pytest.mark.parametrize("value", ["'$\\frac{$'", "'$x'"])
def test_a_sweep_value_with_dollars_is_drawn_literally(value):
    import pandas as pd

    from fleet.sweep.figures import plot_sweep

    table = pd.DataFrame({"name": [value.strip("'")] * 2, "status": ["completed", "diverged"],
                          "collision_free": [True, False], "min_distance": [1.0, float("nan")],
                          "avoidance_radius": [0.5, 0.5], "observer_error_ratio": [0.5, float("nan")]})
    fig = plot_sweep(table, ["name"])
    fig.canvas.draw()


def test_a_sweep_figure_that_fails_is_a_warning_and_the_tables_stay(tmp_path, monkeypatch):
    import pandas as pd

    import fleet.sweep.figures as figures
    from fleet.sweep import SweepDir
    from fleet.sweep.runner import _figure

    def broken(table, keys):
        raise ValueError("mathtext exploded")

    monkeypatch.setattr(figures, "plot_sweep", broken)
    d = SweepDir.open(tmp_path / "s", {"fleet_sweep": 1})
    table = pd.DataFrame({"status": ["completed"], "collision_free": [True], "min_distance": [1.0],
                          "avoidance_radius": [0.5], "observer_error_ratio": [0.5]})
    with pytest.warns(UserWarning, match="summary.png could not be drawn .*mathtext exploded.*tables are saved"):
        assert _figure(d, table, ()) is None


def test_an_obstacle_name_with_mathtext_is_drawn_literally(tmp_path, capsys):
    import shutil

    shutil.copytree(ROOT / "demos" / "cell", tmp_path / "cell")
    text = (ROOT / "demos" / "cell_fixture.toml").read_text().replace('name = "table"', "name = '$\\frac{$'", 1)
    assert "\\frac" in text
    scen = tmp_path / "cell.toml"
    scen.write_text(text)
    out = tmp_path / "run"
    assert main(["run", str(scen), "--out", str(out), "--quiet", "--set", "simulation.duration=0.3"]) == 0
    assert "Traceback" not in capsys.readouterr().err
    assert sorted(p.stem for p in (out / "figures").glob("*.png")) == sorted(figure_names())
