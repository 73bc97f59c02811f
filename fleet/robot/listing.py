"""``fleet robots``: every loadable robot with nq, nv, its number of frames and its default frame."""

from __future__ import annotations

import contextlib
import os

import pinocchio as pin

from . import catalog


@contextlib.contextmanager
def _quiet_stderr():
    """Silence urdfdom's own console warnings while parsing (file descriptor 2)."""
    fd = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(fd, 2)
        os.close(fd)


def default_frame(frame_names) -> str:
    """The frame tracked when a scenario names none (as :attr:`fleet.robot.robot.Robot.default_frame`)."""
    from .robot import END_EFFECTOR_CANDIDATES

    for cand in END_EFFECTOR_CANDIDATES:
        if cand in frame_names:
            return cand
    return frame_names[-1]


def list_robots() -> list[dict]:
    """Rows {name, nq, nv, frames, origin, default_frame} for robots/ and fixed-base example-robot-data arms."""
    rows = []
    names = catalog.project_robot_names() + [
        n for n in catalog.example_robot_names() if n not in catalog.project_robot_names()
    ]
    for name in names:
        src = catalog.resolve(name)
        try:
            with _quiet_stderr():
                model = pin.buildModelFromUrdf(str(src.urdf))
        except (RuntimeError, ValueError, OSError):
            continue  # a broken file in a dependency: not loadable, not listed
        rows.append({"name": name, "nq": model.nq, "nv": model.nv, "frames": model.nframes, "origin": src.origin,
                     "default_frame": default_frame([f.name for f in model.frames])})
    return rows
