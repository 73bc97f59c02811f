"""Loading scenario files (TOML) into validated, frozen objects.

``load_scenario(path, overrides)`` reads the file with the standard ``tomllib``,
applies ``--set key=value`` overrides to the raw table, validates it against
:mod:`fleet.io.schema`, and turns every problem into one :class:`ScenarioError`
naming the file, the key path, the bad value and what would be valid.
"""

from __future__ import annotations

import difflib
import re
import types
import typing
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pydantic import BaseModel, ValidationError

from ..errors import ScenarioError
from . import toml_text
from .fleet_size import check_fleet_size
from .input_files import read_regular_file
from .schema import ScenarioCfg

MAX_FILE_BYTES = 10_000_000  # [bytes] cap on a scenario file (docs/scenarios.md)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: the parsed configuration and where it came from."""

    cfg: ScenarioCfg
    source: str
    raw: dict
    overrides: tuple[str, ...] = ()  # the --set KEY=VALUE strings applied to the file

    @property
    def name(self) -> str:
        return self.cfg.name or Path(self.source).stem

    def error(self, key: str, message: str) -> ScenarioError:
        """A ScenarioError about ``key`` of this scenario (blaming the ``--set`` that set it, if one did)."""
        return ScenarioError(message, source=blame(self.source, key, self.overrides), key=key)


def read_scenario_bytes(path: str | Path) -> bytes:
    """The bytes of a scenario file: a regular file of at most MAX_FILE_BYTES bytes."""
    src = str(path)
    return read_regular_file(
        path, max_bytes=MAX_FILE_BYTES, what="a scenario", error=lambda msg: ScenarioError(msg, source=src)
    )


def read_toml(path: str | Path) -> dict:
    """Read a TOML file; every OS or syntax problem becomes a ScenarioError."""
    return parse_toml(read_scenario_bytes(path), str(path))


def parse_toml(data: bytes, src: str) -> dict:
    """Decode and parse the bytes of a scenario file (see :func:`fleet.io.toml_text.loads`)."""
    if not data.strip():
        raise ScenarioError("file is empty; a scenario needs [formation], [control] and [[agents]]", source=src)
    if b"\x00" in data:
        raise ScenarioError("is a binary file, not a TOML scenario", source=src)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"is not UTF-8 text (byte {exc.start})", source=src) from exc
    return toml_text.loads(text, source=src)


def load_scenario(path: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Read, override and validate a scenario file.

    Args:
        path: the ``.toml`` file.
        overrides: ``"key.path=value"`` strings (value in TOML syntax, bare words
            taken as strings), e.g. ``"control.b=20"``, ``"agents[0].q0=[1, 2]"``.

    Raises:
        ScenarioError: anything wrong, with file, key, value and the fix.
    """
    raw = read_toml(path)
    for item in overrides:
        apply_override(raw, item, f"{path}: --set '{item}'")
    try:
        sc = validate(raw, str(path))
    except ScenarioError as exc:
        if overrides and exc.source == str(path):
            raise ScenarioError(exc.detail, source=blame(str(path), exc.key, overrides), key=exc.key) from None
        raise
    return sc if not overrides else Scenario(sc.cfg, sc.source, sc.raw, tuple(overrides))


def blame(source: str, key: str | None, overrides: Sequence[str]) -> str:
    """``source``, or ``"source: --set 'K=V'"`` when the last ``--set`` of ``key`` (or of a
    table holding it, or of a key inside it) put the bad value there."""
    if not key:
        return source
    for item in reversed(overrides):
        k = item.split("=", 1)[0].strip()
        try:
            k = _fmt_loc(_split_key(k, source))
        except ScenarioError:
            continue
        if key == k or key.startswith((k + ".", k + "[")) or k.startswith((key + ".", key + "[")):
            return f"{source}: --set '{item}'"
    return source


def validate(raw: dict, source: str) -> Scenario:
    """Validate a raw table (as read from TOML) into a :class:`Scenario`."""
    check_fleet_size(raw, source)  # before anything else: 100 000 agents are refused at once
    toml_text.check_nesting(raw, source=source)  # --set and --vary can nest too
    try:
        cfg = ScenarioCfg.model_validate(raw)
    except ValidationError as exc:
        raise _to_scenario_error(exc, source) from None
    counts = Counter(a.name for a in cfg.agents)  # linear: fleets may be large
    dup = sorted(n for n, c in counts.items() if c > 1)
    if dup:
        raise ScenarioError(f"agent names must be unique; repeated: {', '.join(dup)}", source=source, key="agents")
    return Scenario(cfg, source, raw)


# ------------------------------------------------------------------ overrides
_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")


def _split_key(key: str, source: str) -> list[str | int]:
    parts: list[str | int] = []
    for piece in key.split("."):
        if piece.isdigit():
            parts.append(int(piece))
            continue
        m = _PART.fullmatch(piece)
        if not m:
            raise ScenarioError(f"--set key '{key}' is not a key path like control.b or agents[0].q0", source=source)
        parts.append(m.group(1))
        parts += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return parts


def _parse_value(text: str, source: str, key: str):
    try:
        return toml_text.loads(f"v = {text}", source=source, key=key, what="the --set/--vary value")["v"]
    except toml_text.TomlSyntaxError:
        return text  # a bare word: a string


def apply_override(raw: dict, item: str, source: str) -> None:
    """Apply one ``key=value`` override to the raw table in place."""
    if "=" not in item:
        raise ScenarioError(f"--set needs key=value, got '{item}'", source=source)
    key, text = (s.strip() for s in item.split("=", 1))
    parts = _split_key(key, source)
    node = raw
    for depth, part in enumerate(parts[:-1]):
        nxt = parts[depth + 1]
        where = _fmt_loc(parts[: depth + 1])
        if isinstance(part, int):
            if not isinstance(node, list) or part >= len(node):
                size = len(node) if isinstance(node, list) else 0
                raise ScenarioError(f"--set: index {part} is out of range (there are {size})", source=source, key=where)
            node = node[part]
        else:
            if not isinstance(node, dict):
                raise ScenarioError("--set: not a table", source=source, key=where)
            if part not in node:
                node[part] = [] if isinstance(nxt, int) else {}
            node = node[part]
    last = parts[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or last >= len(node):
            raise ScenarioError(f"--set: index {last} is out of range", source=source, key=key)
        node[last] = _parse_value(text, source, key)
    else:
        if not isinstance(node, dict):
            raise ScenarioError("--set: not a table", source=source, key=key)
        node[last] = _parse_value(text, source, key)


# ------------------------------------------------------------- error messages
def _fmt_loc(loc: Sequence) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


def _unwrap(tp):
    """Yield the BaseModel classes a field annotation may hold (through list/Optional/Union)."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        yield from _unwrap(typing.get_args(tp)[0])
    elif origin in (list, typing.Union, types.UnionType):
        for a in typing.get_args(tp):
            yield from _unwrap(a)
    elif isinstance(tp, type) and issubclass(tp, BaseModel):
        yield tp


def _model_at(loc: Sequence) -> type[BaseModel] | None:
    """The model class whose keys live at ``loc`` (None if unknown)."""
    cls: type[BaseModel] = ScenarioCfg
    for part in loc:
        if isinstance(part, int):
            continue
        if part in cls.model_fields:
            cands = list(_unwrap(cls.model_fields[part].annotation))
            if not cands:
                return None
            cls = cands[0]
            continue
        # a discriminated-union tag such as 'pulses'
        match = None
        for sub in _all_models():
            f = sub.model_fields.get("type")
            if f is not None and typing.get_args(f.annotation) == (part,):
                match = sub
        if match is None:
            return None
        cls = match
    return cls


def _all_models():
    from . import schema

    return [v for v in vars(schema).values() if isinstance(v, type) and issubclass(v, schema.Section)]


_TAGS = {"constant", "pulses", "sine"}


def _is_member(part) -> bool:
    """A union-member segment of a pydantic location (e.g. 'float', 'list[float]')."""
    return isinstance(part, str) and (
        "[" in part or part in {"float", "int", "str", "bool", "constrained-float"} or part.startswith("literal")
    )


def _key_loc(loc: list) -> list:
    return [p for p in loc if not (isinstance(p, str) and (p in _TAGS or _is_member(p)))]


def _tags(loc) -> int:
    return 0


def _pretty_type(kind: str) -> str:
    return {
        "float": "a number",
        "int": "an integer",
        "str": "a string",
        "bool": "true or false",
        "list[float]": "a list of numbers",
        "list[list[float]]": "a matrix (list of lists of numbers)",
        "constrained-float": "a positive number",
    }.get(kind, kind.replace("literal[", "one of [").replace("'", '"'))


def _to_scenario_error(exc: ValidationError, source: str) -> ScenarioError:
    # an unknown key is usually a typo of a missing one: report it first (with its suggestion)
    errs = sorted(exc.errors(), key=lambda x: x["type"] != "extra_forbidden")
    e = errs[0]
    loc = list(e["loc"])
    key_loc = _key_loc(loc)
    same = [x for x in errs if _key_loc(list(x["loc"])) == key_loc]
    errs = [x for x in errs if _key_loc(list(x["loc"])) != key_loc]
    etype = e["type"]
    more = _more(errs)
    if len(same) > 1 and etype != "extra_forbidden":  # a union: every alternative failed
        kinds = [str(x["loc"][len(key_loc) + _tags(x["loc"])]) for x in same if len(x["loc"]) > len(key_loc)]
        shown = repr(e.get("input"))[:80]
        alts = ", ".join(dict.fromkeys(_pretty_type(k) for k in kinds))
        return ScenarioError(f"must be {alts}; got {shown}{more}", source=source, key=_fmt_loc(key_loc))
    if etype == "extra_forbidden":
        bad = loc[-1]
        model = _model_at(loc[:-1])
        valid = sorted(model.model_fields) if model else []
        hint = difflib.get_close_matches(str(bad), valid, n=1)
        msg = f"unknown key '{bad}'"
        if hint:
            msg += f"; did you mean '{hint[0]}'?"
        if valid:
            msg += f" Valid keys here: {', '.join(valid)}"
        return ScenarioError(msg + more, source=source, key=_fmt_loc(key_loc))
    if etype == "missing":
        return ScenarioError(f"required key is missing{more}", source=source, key=_fmt_loc(key_loc))
    value = e.get("input")
    shown = repr(value)
    if len(shown) > 80:
        shown = shown[:77] + "..."
    msg, suggest = e["msg"].removeprefix("Value error, "), ""  # our validators' messages, without pydantic's label
    if etype == "union_tag_invalid":
        msg = "disturbance 'type' must be one of 'constant', 'pulses', 'sine'"
        tag = value.get("type") if isinstance(value, dict) else None
        shown, suggest = repr(tag), _did_you_mean(tag, sorted(_TAGS))
    elif etype == "union_tag_not_found":
        msg = "each disturbance needs a 'type' key: 'constant', 'pulses' or 'sine'"
    elif etype == "literal_error":
        expected = e.get("ctx", {}).get("expected")
        msg = f"must be one of {expected}"
        suggest = _did_you_mean(value, re.findall(r"'([^']*)'", str(expected)))
    return ScenarioError(f"{msg}; got {shown}{suggest}{more}", source=source, key=_fmt_loc(key_loc))


MAX_LISTED = 5  # further problems listed in one error line


def _did_you_mean(value, valid: Sequence[str]) -> str:
    """``"; did you mean 'x'?"`` for a string close to one valid value, else ``""``."""
    if not isinstance(value, str):
        return ""
    hint = difflib.get_close_matches(value, list(valid), n=1, cutoff=0.6)
    return f"; did you mean '{hint[0]}'?" if hint else ""


def _more(errs: list) -> str:
    """The other problems of a validation, listed (at most MAX_LISTED, then a count)."""
    if not errs:
        return ""
    shown = []
    for x in errs[:MAX_LISTED]:
        loc = _fmt_loc(_key_loc(list(x["loc"])))
        got = "" if x["type"] in ("missing", "extra_forbidden") else f" (got {repr(x.get('input'))[:40]})"
        what = "unknown key" if x["type"] == "extra_forbidden" else x["msg"]
        shown.append(f"{loc}: {what}{got}")
    rest = len(errs) - len(shown)
    tail = f"; and {rest} more (fix these and run 'fleet check' again)" if rest > 0 else ""
    return f" (also {len(errs)} more problem{'s' if len(errs) > 1 else ''}: {'; '.join(shown)}{tail})"
