"""FleetController on a plant it did not model: demos/mujoco_plant.py drives MuJoCo models of the URDFs."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from helpers import REPO

mujoco = pytest.importorskip("mujoco")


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
