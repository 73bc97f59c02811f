"""What a sweep runs: the cartesian product of ``--vary`` values times the seeds.

A :class:`SweepSpec` is built from the command line (or Python) and validated
before any worker starts: every ``--vary`` key and value is applied to the
scenario and checked against the schema, so a typo costs exit code 2, not a
cluster full of failed runs. :meth:`SweepSpec.jobs` lists one :class:`RunJob`
per run, each keyed by a hash of the scenario file's bytes, the ``--set``
overrides, its parameter values, its seed and the initial-state draw, so a
rerun into the same directory recognises the runs it already has.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
from dataclasses import dataclass
from typing import Any

from ..errors import ScenarioError
from ..io.scenario import apply_override, parse_toml, read_scenario_bytes, validate
from .initial import INIT_METHOD

MAX_RUNS = 100_000  # a larger plan is almost certainly a typo in --seeds (and days of work): refused up front
FULL_CHECK = 2_000  # up to this many combinations each one is validated; beyond, each value on its own


@dataclass(frozen=True)
class Param:
    """One ``--vary KEY=V1,V2,...``: the key path and its values (TOML text and parsed)."""

    key: str
    texts: tuple[str, ...]
    values: tuple[Any, ...]


@dataclass(frozen=True)
class RunJob:
    """One run of a sweep, as shipped to a Dask worker (plain data, picklable).

    Attributes:
        key: 16 hex digits identifying the run (see :func:`run_key`).
        params: varied key path -> value of this run.
        seed: the run's seed (sets ``simulation.seed`` and draws the initial state).
        overrides: ``key=value`` items applied on top of ``raw`` (the varied values
            and ``simulation.seed``); the drawn ``q0`` are added by the worker.
        base_overrides: the sweep's ``--set`` items (already applied to ``raw``).
        raw: the scenario table with ``base_overrides`` applied.
        source: the scenario file, for messages.
        randomize: draw random initial configurations from the seed.
    """

    key: str
    params: dict[str, Any]
    seed: int
    overrides: tuple[str, ...]
    base_overrides: tuple[str, ...]
    raw: dict
    source: str
    randomize: bool


def split_values(text: str) -> list[str]:
    """Split ``V1,V2,...`` at the commas outside brackets and quotes (``[1, 2],[3, 4]``)."""
    out, depth, quote, cur = [], 0, "", ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        cur += ch
    out.append(cur.strip())
    return out


def parse_vary(item: str, source: str) -> Param:
    """Parse ``KEY=V1,V2,...`` (values in TOML syntax, bare words are strings)."""
    key, sep, rest = item.partition("=")
    key = key.strip()
    texts = split_values(rest) if sep else []
    if not key or not sep or not all(texts):
        raise ScenarioError(
            f"--vary needs KEY=V1,V2,... (e.g. control.b=5,10,20), got '{item}'", source=source
        )
    if len(set(texts)) != len(texts):
        raise ScenarioError(f"--vary {key}: a value is repeated in '{rest}'", source=source)
    values = []
    for t in texts:
        probe: dict = {}
        apply_override(probe, f"v={t}", source)  # the same value syntax as --set
        values.append(probe["v"])
    return Param(key, tuple(texts), tuple(values))


def parse_seeds(text: str, limit: int = MAX_RUNS) -> tuple[int, ...]:
    """``A:B`` (A included, B excluded), a list ``1,2,5``, or one seed ``7``; seeds are >= 0.

    The number of seeds is checked against ``limit`` arithmetically, before the
    tuple is built: ``0:10000000000`` is refused at once, not after filling the memory.
    """
    bad = ScenarioError(
        f"--seeds must be A:B (B excluded), a list 1,2,5 or one integer >= 0; got '{text}'"
    )
    try:
        if ":" in text:
            a, b = (int(s) for s in text.split(":"))
            if b - a > limit:
                raise ScenarioError(
                    f"--seeds {text} is {b - a} seeds; a sweep has at most {limit} runs; use a shorter range"
                )
            seeds = tuple(range(a, b))
        else:
            seeds = tuple(int(s) for s in text.split(","))
    except ValueError:
        raise bad from None
    if not seeds or min(seeds) < 0:
        raise bad
    if len(set(seeds)) != len(seeds):
        raise ScenarioError(f"--seeds: a seed is repeated in '{text}'")
    return seeds


def _key_of(item: str) -> str:
    return item.split("=", 1)[0].strip()


def run_key(digest: str, base_overrides, params: dict, seed: int, randomize: bool) -> str:
    """Hash of everything that defines a run's result (16 hex digits of SHA-256)."""
    blob = {
        "scenario_sha256": digest,
        "set": list(base_overrides),
        "params": params,
        "seed": seed,
        "init": INIT_METHOD if randomize else None,
    }
    text = json.dumps(blob, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: scenario, ``--set`` items, varied parameters, seeds."""

    scenario: str
    digest: str
    raw: dict
    base_overrides: tuple[str, ...]
    params: tuple[Param, ...]
    seeds: tuple[int, ...]
    randomize: bool = True
    inputs: tuple[tuple[str, str], ...] = ()  # (path, sha256) of robot files (fleet.sweep.inputs)

    @classmethod
    def create(cls, scenario, vary=(), seeds="0:1", overrides=(), randomize=True) -> SweepSpec:
        """Read the scenario and check every parameter combination against the schema.

        Raises:
            ScenarioError: an unreadable scenario, a malformed ``--vary``/``--seeds``,
                a key given twice, or a combination the schema rejects.
        """
        src = str(scenario)
        data = read_scenario_bytes(src)  # read once: the digest is of the bytes parsed
        raw = parse_toml(data, src)
        digest = hashlib.sha256(data).hexdigest()
        for item in overrides:
            apply_override(raw, item, src)
        validate(raw, src)
        params = tuple(parse_vary(v, src) for v in vary)
        seed_tuple = parse_seeds(seeds) if isinstance(seeds, str) else tuple(int(s) for s in seeds)
        spec = cls(src, digest, raw, tuple(overrides), params, seed_tuple, bool(randomize))
        spec.check_keys()  # the size first: 10⁶ combinations are refused before any is built
        for combo in spec.checked_combinations():
            spec.scenario_for(combo, spec.seeds[0])
        return spec

    def checked_combinations(self) -> list[dict[str, str]]:
        """The combinations :meth:`create` validates: all of them up to :data:`FULL_CHECK`, else each
        value of each ``--vary`` once, the other keys at their first value (a combination that the
        schema still refuses then becomes a failed row)."""
        n = math.prod(len(p.values) for p in self.params)
        if n <= FULL_CHECK:
            return self.combinations()
        first = {p.key: p.texts[0] for p in self.params}
        return [{**first, p.key: t} for p in self.params for t in p.texts]

    def with_inputs(self) -> SweepSpec:
        """This spec with :attr:`inputs` set: the scenario (with its ``--set`` items) is built, which
        validates its robots, and every robot file it reads is hashed (:mod:`fleet.sweep.inputs`).

        Raises:
            FleetError: the scenario does not build (exit 2 before any worker starts).
        """
        from ..io.build import build_system
        from .inputs import fleet_inputs

        system, _ = build_system(validate(self.raw, self.scenario))
        varied = [v for p in self.params for v in p.values]
        return dataclasses.replace(self, inputs=tuple(fleet_inputs(system, varied).items()))

    def check_keys(self) -> None:
        keys = [p.key for p in self.params]
        sets = {_key_of(o) for o in self.base_overrides}
        if "simulation.seed" in sets:
            raise ScenarioError(
                "--set simulation.seed: each run's seed comes from --seeds; drop the --set",
                source=self.scenario,
            )
        for k in keys:
            if keys.count(k) > 1:
                raise ScenarioError(
                    f"--vary {k} is given twice; list all its values in one --vary",
                    source=self.scenario,
                )
            if k in sets:
                raise ScenarioError(f"{k} is both --set and --vary; drop one", source=self.scenario)
            if k == "simulation.seed":
                raise ScenarioError(
                    "vary the seed with --seeds, not --vary simulation.seed", source=self.scenario
                )
            if self.randomize and k.endswith(".q0"):
                raise ScenarioError(
                    f"--vary {k} conflicts with the random initial configurations; "
                    "pass --no-randomize",
                    source=self.scenario,
                )
        combos = math.prod(len(p.values) for p in self.params)
        n = len(self.seeds) * combos
        if n > MAX_RUNS:
            raise ScenarioError(
                f"the sweep has {n} runs ({combos} combinations x {len(self.seeds)} seeds; limit {MAX_RUNS}), "
                "refused before any work; use fewer values or seeds, or split it into several sweeps",
                source=self.scenario,
            )

    @property
    def keys(self) -> tuple[str, ...]:
        """The varied key paths, in ``--vary`` order."""
        return tuple(p.key for p in self.params)

    def combinations(self) -> list[dict[str, str]]:
        """Every combination of values as {key: TOML text}, the last ``--vary`` fastest."""
        texts = [p.texts for p in self.params]
        return [dict(zip(self.keys, c, strict=True)) for c in itertools.product(*texts)]

    def overrides_for(self, combo: dict[str, str], seed: int) -> tuple[str, ...]:
        return (*(f"{k}={t}" for k, t in combo.items()), f"simulation.seed={seed}")

    def scenario_for(self, combo: dict[str, str], seed: int):
        """The validated scenario of one combination (without the random initial state)."""
        raw = copy.deepcopy(self.raw)
        for item in self.overrides_for(combo, seed):
            apply_override(raw, item, self.scenario)
        return validate(raw, self.scenario)

    def jobs(self) -> list[RunJob]:
        """One job per combination and seed, seeds innermost."""
        out = []
        for combo in self.combinations():
            values = {p.key: p.values[p.texts.index(combo[p.key])] for p in self.params}
            for seed in self.seeds:
                key = run_key(self.digest, self.base_overrides, values, seed, self.randomize)
                out.append(
                    RunJob(
                        key,
                        values,
                        seed,
                        self.overrides_for(combo, seed),
                        self.base_overrides,
                        self.raw,
                        self.scenario,
                        self.randomize,
                    )
                )
        return out

    def definition(self) -> dict:
        """What must match for two invocations to share a sweep directory."""
        return {
            "scenario_sha256": self.digest,
            "set": list(self.base_overrides),
            "vary_keys": list(self.keys),
            "randomize": self.randomize,
            "init": INIT_METHOD if self.randomize else None,
            "input_files": dict(self.inputs),
        }
