"""The replay really renders in a browser: headless Chromium screenshots of a UR5 fleet.

Two browsers load the same replay.html and run it for different virtual times;
the screenshots must show the robots (many foreground pixels, several
colours, each agent's hue, away from the image border) and differ where the
robots moved. Set FLEET_SCREENSHOT_DIR to keep the two PNGs (the docs use them).
"""

from __future__ import annotations

import numpy as np
import pytest
from browser import colour_count, foreground, green_mask, keep, orange_mask, read_png, screenshots

from fleet.robot.placement import Placement
from fleet.robot.robot import Robot
from fleet.viewer import write_replay

pytestmark = [pytest.mark.browser, pytest.mark.slow]

PERIOD = 6.0  # [s] of the synthetic joint motion
BUDGETS = (1500, 3000)  # [ms] of virtual time: half a period apart (pan +1 rad vs 0 rad)


def ur5_fleet_around_table(radius: float = 0.8):
    """Three UR5s on a circle of ``radius`` [m], each facing the table centre."""
    robots = []
    for k in range(3):
        a = 2 * np.pi * k / 3
        base = Placement.from_rpy((radius * np.cos(a), radius * np.sin(a), 0.0), (0, 0, a + np.pi))
        robots.append(Robot.load("ur5", base=base))
    return robots


def synthetic_motion(robots, t):
    """Joint trajectories (T, 6) with the tools moving by tens of centimetres."""
    qs = []
    for k, _ in enumerate(robots):
        w = 2 * np.pi * t / PERIOD
        q = np.zeros((len(t), 6))
        q[:, 0] = np.sin(w + 0.3 * k)  # shoulder pan [rad]
        q[:, 1] = -1.6 + 0.6 * np.sin(w)  # shoulder lift
        q[:, 2] = 1.5 + 0.4 * np.cos(w)  # elbow
        q[:, 3], q[:, 4] = -1.5, -1.57
        qs.append(q)
    tools = np.array(
        [[rb.frame_position(qk, "tool0") for qk in q] for rb, q in zip(robots, qs, strict=True)]
    )
    return qs, tools.transpose(1, 0, 2)  # (T, N, 3)


def test_replay_of_ur5_fleet_renders_and_moves(tmp_path):
    robots = ur5_fleet_around_table()
    t = np.linspace(0.0, 2 * PERIOD, 361)
    qs, tools = synthetic_motion(robots, t)
    assert np.linalg.norm(tools[45] - tools[90], axis=1).min() > 0.2  # tools move noticeably
    html = tmp_path / "replay.html"
    info = write_replay(
        html,
        robots,
        ["ur5_a", "ur5_b", "ur5_c"],
        t,
        qs,
        tools,
        R=0.3,
        r=0.15,
        edges=[(0, 1), (1, 2)],
        target=(0.0, 0.0, 0.6),
    )
    assert info["bytes"] < 20_000_000
    pngs = [tmp_path / "replay_ur5_1.png", tmp_path / "replay_ur5_2.png"]
    screenshots(html, list(zip(pngs, BUDGETS, strict=True)))
    keep(pngs)
    first, second = (read_png(p) for p in pngs)
    h, w = first.shape[:2]
    for img in (first, second):
        fg = foreground(img)
        assert fg.mean() > 0.05, "screenshot is (nearly) blank"
        assert colour_count(img, fg) > 40, "screenshot has too few colours"
        for mask in (orange_mask(img), green_mask(img)):
            assert mask.sum() > 400, "an agent's robot is not visible"
            rows, cols = np.nonzero(mask)
            margin = 2
            assert rows.min() > margin and cols.min() > margin, "a robot touches the border"
            assert rows.max() < h - margin and cols.max() < w - margin, "a robot is cut off"
    moved = np.abs(first - second).max(axis=2) > 40
    assert moved.mean() > 0.005, "the robots did not move between the screenshots"
    rows, cols = np.nonzero(moved)
    assert np.ptp(cols) > 0.15 * w and np.ptp(rows) > 0.1 * h, "the change is too local"
