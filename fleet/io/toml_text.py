"""Parsing TOML text from users (scenario files, ``--set`` and ``--vary`` values) with bounded nesting.

``tomllib`` parses arrays and inline tables recursively, so text such as
``x = [[[[...]]]]`` a few hundred levels deep raises ``RecursionError``, and a
20 000-part table header ``[a.a.a...]`` parses into a table that deep, which
later breaks every recursive walk (validation, ``copy.deepcopy``, JSON). A
scenario needs at most 6 levels (``agents[i].observer.L[row][col]`` counts the
top-level table, the agents array, the agent, the observer, L and its row), so
anything deeper than :data:`MAX_NESTING` is refused with a message instead.
An integer literal with more digits than Python converts (4300) is refused too.
"""

from __future__ import annotations

import tomllib

from ..errors import ScenarioError


class TomlSyntaxError(ScenarioError):
    """Text that is not TOML (a ``--set`` value that fails it is taken as a bare string)."""


#: Deepest nesting of tables and arrays accepted, the top-level table counting 1.
MAX_NESTING = 16


def nesting_depth(value) -> int:
    """Levels of dicts and lists in ``value`` (a scalar: 0, ``{}``: 1, ``{"a": [1]}``: 2).

    Iterative, so it cannot itself hit the recursion limit.
    """
    deepest, stack = 0, [(value, 1)]
    while stack:
        node, depth = stack.pop()
        children: list
        if isinstance(node, dict):
            children = list(node.values())
        elif isinstance(node, list):
            children = node
        else:
            continue
        deepest = max(deepest, depth)
        stack.extend((c, depth + 1) for c in children if isinstance(c, dict | list))
    return deepest


def check_nesting(value, *, source: str | None, key: str | None = None, what: str = "the scenario") -> None:
    """Raise unless ``value`` is nested at most :data:`MAX_NESTING` levels deep."""
    depth = nesting_depth(value)
    if depth > MAX_NESTING:
        raise ScenarioError(
            f"{what} nests tables/arrays {depth} levels deep; at most {MAX_NESTING} are allowed "
            "(a scenario needs 6)",
            source=source,
            key=key,
        )


def loads(text: str, *, source: str | None, key: str | None = None, what: str = "the scenario") -> dict:
    """``tomllib.loads`` whose every failure is a :class:`ScenarioError` and whose result is shallow.

    Raises:
        TomlSyntaxError: invalid TOML.
        ScenarioError: nesting too deep for the parser or deeper
            than :data:`MAX_NESTING`, or an integer with too many digits.
    """
    too_deep = f"{what} nests arrays/inline tables too deeply to parse; at most {MAX_NESTING} levels are allowed"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TomlSyntaxError(f"invalid TOML: {exc}", source=source, key=key) from None
    except RecursionError:
        raise ScenarioError(too_deep, source=source, key=key) from None
    except ValueError as exc:  # int() of a literal with more than sys.get_int_max_str_digits() digits
        raise ScenarioError(
            f"invalid TOML: a number is too long ({str(exc).split(';')[0]})", source=source, key=key
        ) from None
    check_nesting(data, source=source, key=key, what=what)
    return data
