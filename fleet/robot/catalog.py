"""Where robots come from: the project's ``robots/`` folder, example-robot-data, or a path.

A robot source is resolved to a URDF file plus the package directories its
meshes are found in. Nothing is loaded here except file names, so listing is
cheap; :mod:`fleet.robot.robot` builds the Pinocchio models.

example-robot-data is read as its files are, not only as its ``ROBOTS`` table says
(:class:`ErdRobot`): a name the table maps to another robot's loader gets the
loader named after it when that one ships its URDF (``ur3``: 5.0.0 maps it to the
UR5's; fleet loads ``ur3_robot.urdf`` and says so in ``fleet robots``); names that
still share one URDF file are aliases of the one named like the file (listed, and
warned about when loaded); the loaders' ``free_flyer`` flag decides what is
floating, except for the arms :mod:`fleet.robot.kinds` knows to be fixed (SO-100/101).
"""

from __future__ import annotations

import difflib
import functools
import os
from dataclasses import dataclass, replace
from pathlib import Path

from ..errors import RobotError
from . import kinds


@dataclass(frozen=True)
class RobotSource:
    """A resolved robot: display name, URDF file and mesh package directories."""

    name: str
    urdf: Path
    package_dirs: tuple[str, ...]
    origin: str  # "fleet", "example-robot-data" or "file"
    alias_of: str | None = None  # an example-robot-data name sharing another robot's URDF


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


@dataclass(frozen=True)
class ErdRobot:
    """One example-robot-data robot as fleet reads it.

    ``note`` says where fleet departs from the package's own ``robots_loader``
    (a name it maps to another robot's URDF); ``alias_of`` names the robot whose
    URDF file this name shares, when it has none of its own.
    """

    name: str
    urdf: Path
    model_path: str
    free_flyer: bool
    kind: str
    note: str | None = None
    alias_of: str | None = None

    @property
    def floating(self) -> bool:
        """True when fleet refuses the robot for its floating base (:func:`fleet.robot.kinds.is_floating`)."""
        return kinds.is_floating(self.name, self.free_flyer)


def _erd_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("example-robot-data")
    except PackageNotFoundError:  # pragma: no cover - installed without metadata
        return "?"


def _own_loader(rl, name: str, loader):
    """The loader class named after ``name`` (``ur3`` -> ``UR3Loader``) when ``ROBOTS`` maps the
    name to another one and the named class ships its URDF file; else ``loader``."""
    want = name.replace("_", "").lower() + "loader"
    if loader.__name__.lower() == want:
        return loader
    for obj in vars(rl).values():
        if isinstance(obj, type) and obj.__name__.lower() == want and getattr(obj, "urdf_filename", None):
            if _urdf_of(obj)[0].is_file():
                return obj
    return loader


def _urdf_of(loader) -> tuple[Path, str]:
    """(URDF file, model directory) of a loader class, as example-robot-data finds them."""
    from example_robot_data.utils import getModelPath

    rel = os.path.join(loader.path, loader.urdf_subpath, loader.urdf_filename)
    try:
        model_path = loader.model_path or getModelPath(rel)
    except OSError:  # getModelPath: the file is not installed
        model_path = ""
    return Path(model_path) / rel, model_path


@functools.lru_cache(maxsize=1)
def _erd_robots() -> dict[str, ErdRobot]:
    """Every example-robot-data robot with a URDF, by name (floating ones included, flagged)."""
    import example_robot_data.robots_loader as rl

    out: dict[str, ErdRobot] = {}
    for name, given in rl.ROBOTS.items():
        if not getattr(given, "urdf_filename", None):
            continue
        loader, note = _own_loader(rl, name, given), None
        if loader is not given:
            note = (f"example-robot-data {_erd_version()} maps '{name}' to {given.__name__} "
                    f"({given.urdf_filename}); fleet loads {loader.__name__}'s {loader.urdf_filename}")
        urdf, model_path = _urdf_of(loader)
        free = bool(getattr(loader, "free_flyer", False))
        out[name] = ErdRobot(name, urdf, model_path, free, kinds.kind_of(name, free), note)
    return _with_aliases(out)


def _with_aliases(robots: dict[str, ErdRobot]) -> dict[str, ErdRobot]:
    """Mark names that share one URDF file: the one named like the file keeps it, the others are aliases."""
    by_file: dict[Path, list[str]] = {}
    for name, r in robots.items():
        if not r.floating:
            by_file.setdefault(r.urdf, []).append(name)
    out = dict(robots)
    for urdf, names in by_file.items():
        if len(names) < 2:
            continue
        stem = urdf.stem.removesuffix("_robot")
        owner = stem if stem in names else sorted(names)[0]
        for n in names:
            if n != owner:
                out[n] = replace(robots[n], alias_of=owner)
    return out


def erd_robot(name: str) -> ErdRobot | None:
    """The example-robot-data robot ``name`` (None when the package has no such name)."""
    return _erd_robots().get(name)


def example_robot_names() -> list[str]:
    """example-robot-data robots fleet can load (fixed base, URDF), sorted."""
    return sorted(n for n, r in _erd_robots().items() if not r.floating)


def _floating_erd_names() -> set[str]:
    return {n for n, r in _erd_robots().items() if r.floating}


def floating_robot_names() -> list[str]:
    """example-robot-data robots refused for their floating base (legged, humanoid, aerial), sorted."""
    return sorted(_floating_erd_names())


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
    erd = erd_robot(text) if "/" not in text else None
    if erd is not None and not erd.floating:
        return RobotSource(text, erd.urdf, (os.path.join(erd.model_path, "../.."), erd.model_path),
                           "example-robot-data", alias_of=erd.alias_of)
    if erd is not None and not text.endswith(".urdf"):
        raise RobotError(
            f"robot '{text}' ({erd.kind}) has a floating base, which fleet does not support "
            "(every joint must be actuated); pick a fixed-base arm such as ur5, panda or kinova "
            "(`fleet robots` lists them)"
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
