"""A disk cache of the certified σ_min of each robot model (:mod:`fleet.mathematics.sigma_min`).

The branch-and-bound costs 0.01 s (two-link arm) to 4.5 s (UR5), and a model it cannot prove
(UR3, Kinova, Panda) its whole budget, 10–15 s: once per process is already paid by every
joint-space run of such a fleet. Its answer depends only on the model and on the search's code
and budget, so it is kept in ``<cache root>/sigma_min.json`` (:func:`fleet.kernel_cache.cache_root`)
under the SHA-256 of the model's serialisation (``Model.saveToString``: joints, axes, limits,
inertias, armature), the budget and the source of the search's modules: a change to any of them
is a new key, never a stale answer. The file is replaced atomically; a cache that cannot be read
or written is ignored (the search runs).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from ..kernel_cache import PACKAGE, cache_root

FILE = "sigma_min.json"
_SOURCES = ("mathematics/sigma_min.py", "mathematics/model_bounds.py", "io/bound_cache.py")


def model_key(model, budget: int) -> str:
    """The cache key of ``model``'s certified σ_min with a search of ``budget`` boxes."""
    h = hashlib.sha256()
    h.update(model.saveToString().encode())
    h.update(f"\0{int(budget)}\0".encode())
    for rel in _SOURCES:
        h.update((PACKAGE / rel).read_bytes())
    return h.hexdigest()


def _read(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def cached_sigma_min(model, budget: int, compute: Callable[[], float | None],
                     root: Path | None = None) -> float | None:
    """``compute()`` (a certified σ_min or None) through the disk cache (module docstring)."""
    return cached_bound(model, budget, "sigma_min", compute, root)


def _valid(v) -> bool:
    """A stored bound: None (not proved), a finite number > 0, or a list of them."""
    if v is None:
        return True
    vals = v if isinstance(v, list) else [v]
    return bool(vals) and all(isinstance(x, float) and math.isfinite(x) and x > 0 for x in vals)


def cached_bound(model, budget: int, name: str, compute: Callable, root: Path | None = None):
    """``compute()`` (a certified bound of ``model``: a number, a list of numbers or None) through the disk
    cache under ``name`` (module docstring); lists come back as lists."""
    path = (root or cache_root()) / FILE
    key = model_key(model, budget)
    entry = _read(path).get(key)
    if isinstance(entry, dict) and name in entry and _valid(entry[name]):
        return entry[name]
    value = compute()
    if value is not None and not isinstance(value, float):
        value = [float(x) for x in value]
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        data = _read(path)  # another process may have added entries meanwhile
        data.setdefault(key, {})[name] = value
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".sigma_min.", suffix=".json")
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(data, f)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    except OSError:
        pass
    return value
