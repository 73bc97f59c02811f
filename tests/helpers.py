"""Small shared helpers for the closed-loop tests: scenario tables, TOML text, oracles.

The oracles here are written from the paper / SPEC formulas, independently of
``fleet``'s own implementation, so tests can compare the two.
"""

from __future__ import annotations

import functools
import json
import math
import sys
import sysconfig
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEMOS = REPO / "demos"
# The `fleet` console script installed with this interpreter (wherever its environment
# lives), else `python -m fleet`: never a path guessed from the checkout.
_SCRIPT = Path(sysconfig.get_path("scripts")) / "fleet"
FLEET_CMD = (str(_SCRIPT),) if _SCRIPT.is_file() else (sys.executable, "-m", "fleet")
PAPER_SIMPLE = DEMOS / "paper_simple_do.toml"
PAPER_ADVANCED = DEMOS / "paper_advanced_do.toml"


@functools.cache
def shipped_demo_run(name: str):
    """(scenario, result) of ``demos/<name>.toml`` run in full as shipped, once per test session.

    Several test files check different claims on the same full demo run (minutes of CPU
    between them); they share this one. Treat the result as read-only.
    """
    from fleet.io.scenario import load_scenario
    from fleet.loop.simulation import simulate

    sc = load_scenario(DEMOS / f"{name}.toml")
    return sc, simulate(sc)


# ------------------------------------------------------------------ scenarios
def point_mass_fleet(
    positions,
    *,
    edges=None,
    graph: str = "path",
    b: float = 10.0,
    k: float = 10.0,
    R: float = 15.0,
    r: float = 10.0,
    observer: dict | None = None,
    disturbance: list | None = None,
    agent_disturbances: dict | None = None,
    duration: float = 2.0,
    dt: float = 2e-3,
    record_dt: float | None = None,
    seed: int = 0,
    target=None,
    robot: str = "planar_point_mass",
    control: dict | None = None,
    simulation: dict | None = None,
) -> dict:
    """A raw scenario table (as read from TOML) of point masses at ``positions`` (N, m)."""
    positions = np.asarray(positions, dtype=float)
    names = [f"a{i + 1}" for i in range(len(positions))]
    agents = []
    for i, (name, q0) in enumerate(zip(names, positions, strict=True)):
        ag = {"name": name, "robot": robot, "q0": [float(c) for c in q0]}
        if agent_disturbances and i in agent_disturbances:
            ag["disturbance"] = agent_disturbances[i]
        agents.append(ag)
    formation = {
        "space": "joint",
        "target": [0.0] * positions.shape[1] if target is None else [float(c) for c in target],
        "sensing_radius": float(R),
        "avoidance_radius": float(r),
    }
    if edges is not None:
        formation["edges"] = [[names[i], names[j]] for i, j in edges]
    else:
        formation["graph"] = graph
    sim = {
        "duration": float(duration),
        "dt": float(dt),
        "record_dt": float(dt if record_dt is None else record_dt),
        "seed": int(seed),
    }
    sim.update(simulation or {})
    ctrl = {"b": float(b), "k": float(k)}
    ctrl.update(control or {})
    raw = {
        "name": "test_fleet",
        "simulation": sim,
        "formation": formation,
        "control": ctrl,
        "observer": observer or {"type": "simple", "s": 20.0},
        "agents": agents,
    }
    if disturbance is not None:
        raw["disturbance"] = disturbance
    return raw


def scenario(raw: dict, source: str = "test.toml"):
    """Validate a raw table into a :class:`fleet.io.scenario.Scenario` (no file needed)."""
    from fleet.io.scenario import validate

    return validate(raw, source)


# ------------------------------------------------------------------ TOML text
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        return repr(f)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list | tuple | np.ndarray):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def to_toml(raw: dict) -> str:
    """TOML text of a scenario table: scalars first, then [tables], then [[arrays of tables]]."""
    lines = []
    scalars = {k: v for k, v in raw.items() if not isinstance(v, dict) and not _is_table_list(v)}
    for k, v in scalars.items():
        lines.append(f"{k} = {_toml_value(v)}")
    for k, v in raw.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    for k, v in raw.items():
        if _is_table_list(v):
            for item in v:
                lines += ["", f"[[{k}]]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"


def _is_table_list(v) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def write_scenario(directory: Path, raw: dict, name: str = "scenario.toml") -> Path:
    """Write ``raw`` as a TOML file in ``directory``; returns its path."""
    path = Path(directory) / name
    path.write_text(to_toml(raw))
    return path


# -------------------------------------------------------------------- oracles
def avoidance_value(d: float, R: float, r: float) -> float:
    """V_ij of the paper's eq. (2) at distance d (inf for d <= r)."""
    if d <= r:
        return math.inf
    return min(0.0, (d * d - R * R) / (d * d - r * r)) ** 2


def avoidance_gradient(xi: np.ndarray, xj: np.ndarray, R: float, r: float) -> np.ndarray:
    """∂V_ij/∂x_i of SPEC section 2 (zero beyond R)."""
    diff = np.asarray(xi, float) - np.asarray(xj, float)
    d2 = float(diff @ diff)
    if d2 >= R * R:
        return np.zeros_like(diff)
    return 4.0 * (R * R - r * r) * (d2 - R * R) / (d2 - r * r) ** 3 * diff


def random_spd(rng: np.random.Generator, n: int, low: float = 0.5) -> np.ndarray:
    """A random symmetric positive-definite matrix with eigenvalues >= low."""
    A = rng.normal(size=(n, n))
    return A @ A.T + low * np.eye(n)


def random_connected_edges(
    rng: np.random.Generator, n: int, extra: float = 0.3
) -> list[tuple[int, int]]:
    """A random spanning tree over 0..n-1 plus each other pair with probability ``extra``."""
    order = rng.permutation(n)
    edges = {tuple(sorted((int(order[k]), int(order[rng.integers(k)])))) for k in range(1, n)}
    for i in range(n):
        for j in range(i + 1, n):
            if rng.random() < extra:
                edges.add((i, j))
    return sorted(edges)


def stacked(result, key: str) -> np.ndarray:
    """Per-agent arrays of a result stacked to (T, N, n)."""
    return np.stack(result.agent_arrays[key], axis=1)
