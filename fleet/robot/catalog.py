"""Where robots come from: the project's ``robots/`` folder, example-robot-data, or a path.

A robot source is resolved to a URDF file plus the package directories its
meshes are found in. Nothing is loaded here except file names, so listing is
cheap; :mod:`fleet.robot.robot` builds the Pinocchio models.
"""

from __future__ import annotations

import difflib
import functools
import os
from dataclasses import dataclass
from pathlib import Path

from ..errors import RobotError


@dataclass(frozen=True)
class RobotSource:
    """A resolved robot: display name, URDF file and mesh package directories."""

    name: str
    urdf: Path
    package_dirs: tuple[str, ...]
    origin: str  # "fleet", "example-robot-data" or "file"


def project_robots_dir() -> Path:
    """The folder of URDFs shipped with the project (``robots/`` in the repository)."""
    here = Path(__file__).resolve().parent
    repo = here.parent / "robots"
    if repo.is_dir():
        return repo
    try:  # installed without the repository: the same files ship as package data
        from importlib.resources import files

        return Path(str(files("fleet.robots_data")))
    except (ImportError, ModuleNotFoundError):  # pragma: no cover - broken install
        return repo


def project_robot_names() -> list[str]:
    """Names of the URDFs in ``robots/`` (file stem), sorted."""
    return sorted(p.stem for p in project_robots_dir().glob("*.urdf"))


@functools.lru_cache(maxsize=1)
def _erd_loaders() -> dict:
    import example_robot_data.robots_loader as rl

    out = {}
    for name, loader in rl.ROBOTS.items():
        if getattr(loader, "urdf_filename", None) and not getattr(loader, "free_flyer", False):
            out[name] = loader
    return out


def example_robot_names() -> list[str]:
    """Fixed-base example-robot-data robots with a URDF (floating bases are unsupported)."""
    return sorted(_erd_loaders())


def _floating_erd_names() -> set[str]:
    import example_robot_data.robots_loader as rl

    return {n for n, lo in rl.ROBOTS.items() if getattr(lo, "free_flyer", False)}


def known_robot_names() -> list[str]:
    """Every name :func:`resolve` accepts."""
    return project_robot_names() + [
        n for n in example_robot_names() if n not in project_robot_names()
    ]


def resolve(name_or_path: str | os.PathLike) -> RobotSource:
    """Resolve a robot name or URDF path.

    Order: a name of a URDF in ``robots/``; a fixed-base example-robot-data name;
    an existing file path ending in ``.urdf``.

    Raises:
        RobotError: unknown name (the message lists known names), missing file,
            or a floating-base robot.
    """
    text = str(name_or_path)
    if not text.strip():
        raise RobotError(
            "robot name is empty; give a name from `fleet robots` (e.g. two_link_arm, ur5) "
            "or a path to a .urdf file"
        )
    local = project_robots_dir() / f"{text}.urdf"
    if "/" not in text and local.is_file():
        return RobotSource(text, local, (str(local.parent),), "fleet")
    loaders = _erd_loaders()
    if text in loaders:
        from example_robot_data.utils import getModelPath

        lo = loaders[text]
        rel = os.path.join(lo.path, lo.urdf_subpath, lo.urdf_filename)
        model_path = lo.model_path or getModelPath(rel)
        urdf = Path(model_path) / rel
        return RobotSource(
            text, urdf, (os.path.join(model_path, "../.."), model_path), "example-robot-data"
        )
    if "/" not in text and not text.endswith(".urdf") and text in _floating_erd_names():
        raise RobotError(
            f"robot '{text}' has a floating base, which fleet does not support "
            "(every joint must be actuated); pick a fixed-base arm such as ur5, panda or kinova"
        )
    path = Path(text)
    if path.suffix.lower() == ".urdf" or path.exists() or "/" in text:
        if not path.exists():
            raise RobotError(f"URDF file '{text}' does not exist")
        if path.is_dir():
            raise RobotError(f"'{text}' is a directory, not a URDF file")
        return RobotSource(path.stem, path.resolve(), (str(path.resolve().parent),), "file")
    known = known_robot_names()
    close = difflib.get_close_matches(text, known, n=3)
    hint = f"did you mean {' or '.join(repr(c) for c in close)}? " if close else ""
    raise RobotError(
        f"unknown robot '{text}'; {hint}known robots: {', '.join(known)} "
        "(or give a path to a .urdf file)"
    )
