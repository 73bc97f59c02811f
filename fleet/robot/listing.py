"""``fleet robots``: every loadable robot with its kind, nq, nv, number of frames and default frame.

Each robot is loaded as a scenario would load it (:meth:`fleet.robot.robot.Robot.load`:
URDF limits, inertia checks, M(q) positive definite), so a robot listed here is one
``fleet check`` accepts; those that fail are listed apart with the reason
(:func:`refused_robots`), and the floating-base ones of example-robot-data by name
(:func:`fleet.robot.catalog.floating_robot_names`).
"""

from __future__ import annotations

import contextlib
import functools
import os

from ..errors import RobotError
from . import catalog, kinds


@contextlib.contextmanager
def _quiet_stderr():
    """Silence urdfdom's own console warnings and fleet's inertia warnings while loading (fd 2)."""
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


def _kind(name: str) -> str:
    erd = catalog.erd_robot(name) if name not in catalog.project_robot_names() else None
    return "project robot" if erd is None else erd.kind


@functools.lru_cache(maxsize=1)
def _survey() -> tuple[tuple[dict, ...], tuple[dict, ...]]:
    """(loadable rows, refused rows), each robot loaded once per process."""
    from .robot import Robot

    ok, refused = [], []
    for name in catalog.known_robot_names():
        src = catalog.resolve(name)
        erd = catalog.erd_robot(name) if src.origin == "example-robot-data" else None
        try:
            with _quiet_stderr():
                robot = Robot.load(name)
        except RobotError as exc:
            reason = str(exc).replace(f" ({src.urdf})", "")  # the file is the package's own
            refused.append({"name": name, "kind": _kind(name), "reason": reason})
            continue
        ok.append({"name": name, "kind": _kind(name), "nq": robot.nq, "nv": robot.nv,
                   "frames": len(robot.frame_names), "origin": src.origin,
                   "default_frame": robot.default_frame,
                   "alias_of": src.alias_of, "note": None if erd is None else erd.note})
    return tuple(ok), tuple(refused)


def list_robots() -> list[dict]:
    """Rows {name, kind, nq, nv, frames, origin, default_frame, alias_of, note} of the robots that load."""
    return [dict(r) for r in _survey()[0]]


def refused_robots() -> list[dict]:
    """Rows {name, kind, reason} of fixed-base robots whose model fleet refuses (e.g. M(q) singular)."""
    return [dict(r) for r in _survey()[1]]


def arm_names() -> list[str]:
    """example-robot-data's loadable fixed-base arms (kind :data:`fleet.robot.kinds.ARM` or dual-arm)."""
    return [r["name"] for r in list_robots() if r["kind"] in (kinds.ARM, kinds.DUAL_ARM)]


def listing_lines() -> list[str]:
    """The text of ``fleet robots``: the table, then notes, refused robots and floating ones."""
    rows = list_robots()
    w = max(len(r["name"]) for r in rows)
    k = max(len("kind"), *(len(r["kind"]) for r in rows))
    f = max(len("default frame"), *(len(r["default_frame"]) for r in rows))
    lines = [f"{'name':<{w}}  {'kind':<{k}}  {'nq':>3} {'nv':>3} {'frames':>6}  {'default frame':<{f}}  source"]
    for r in rows:
        lines.append(f"{r['name']:<{w}}  {r['kind']:<{k}}  {r['nq']:>3} {r['nv']:>3} {r['frames']:>6}  "
                     f"{r['default_frame']:<{f}}  {r['origin']}")
    notes = [f"  {r['name']}: {r['note']}" for r in rows if r["note"]]
    notes += [f"  {r['name']}: an alias of '{r['alias_of']}' (the same URDF file)" for r in rows if r["alias_of"]]
    present = {r["kind"] for r in rows}
    notes += [f"  {kind}: {text}" for kind, text in kinds.NOTES.items() if kind in present]
    if notes:
        lines += ["", "notes:", *notes]
    refused = refused_robots()
    if refused:
        lines += ["", "not loadable (`fleet check` refuses them as they are):"]
        lines += [f"  {r['name']} ({r['kind']}): {r['reason']}" for r in refused]
    floating = catalog.floating_robot_names()
    if floating:
        lines += ["", f"not listed: {len(floating)} floating-base robots of example-robot-data (legged, "
                      f"humanoid, aerial; fleet needs a fixed base): {', '.join(floating)}"]
    return lines
