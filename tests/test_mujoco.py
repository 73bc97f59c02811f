"""FleetController on a plant it did not model: demos/mujoco_plant.py drives MuJoCo models of the URDFs."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from helpers import REPO

pytest.importorskip("mujoco")


def _demo():
    spec = importlib.util.spec_from_file_location("mujoco_plant", REPO / "demos" / "mujoco_plant.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_mujoco_plant_follows_fleets_own_run_within_millimetres(tmp_path):
    text = (REPO / "demos" / "ur5_fleet.toml").read_text().replace("duration = 8.0", "duration = 1.0")
    path = tmp_path / "ur5_short.toml"
    path.write_text(text)
    out = _demo().run(str(path), 1000.0)
    assert out["mujoco"].shape == out["fleet"].shape
    moved = float(np.linalg.norm(out["fleet"][-1] - out["fleet"][0], axis=1).max())
    assert moved > 0.05  # the tools really moved [m]
    assert out["gap"] < 3e-3, out["gap"]  # MuJoCo's dynamics and fleet's agree to a few mm
