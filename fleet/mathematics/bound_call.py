r"""A compiled kernel's fixed arguments bound once: :class:`Bound`, and :func:`entry`.

Numba's dispatcher types and unboxes every argument of every call: about 0.1 µs per
array on this project's machine, so a kernel called at every evaluation with twenty
arrays that never change pays about 2 µs a call for arguments it already had. A
:class:`Bound` holds such arguments in one Numba structref (unboxed once, when it is
built); a compiled trampoline reads them as ``b.args`` and calls the kernel with
``kernel(*b.args)`` (one boxed object crosses the boundary, the kernel itself is
unchanged and is still the one implementation). :func:`entry` returns the compiled
entry point of a dispatcher for one set of argument types, which skips the typing of
the arguments on every call as well (measured: 0.75 µs less a call for 18 arrays,
0.6 µs for a structref, whose type the dispatcher otherwise finds in Python).

No address is cast: the structref keeps references to the arrays themselves.
"""

from __future__ import annotations

from collections.abc import Callable

import numba
from numba.core import types
from numba.experimental import structref


@structref.register
class BoundType(types.StructRef):
    """Numba type of :class:`Bound`: one field ``args`` (a tuple of the bound arguments)."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


class Bound(structref.StructRefProxy):
    """``Bound(args)``: the tuple ``args`` (arrays, typed lists, tuples of them, scalars) in one boxed object.

    The arrays are held by reference: the kernel reads and writes the caller's buffers.
    """

    @property
    def args(self) -> tuple:
        return _args(self)


@numba.njit(cache=True)
def _args(b):  # pragma: no cover - compiled
    return b.args


structref.define_proxy(Bound, BoundType, ["args"])


@numba.njit(cache=True)
def _new(args):  # pragma: no cover - compiled (Bound's own constructor is compiled anew in every process)
    return Bound(args)


def bind(*args) -> Bound:
    """A :class:`Bound` of ``args`` (built by a cached compiled constructor)."""
    return _new(args)


def entry(dispatcher, *args) -> Callable:
    """The compiled entry point of ``dispatcher`` for the types of ``args`` (compiled, or loaded from
    Numba's cache, now; nothing is run).

    Calling it skips the dispatcher's typing of each argument; it must then only be called with
    arguments of these types (the bound buffers and the same kinds of the others). Falls back to the
    dispatcher itself if this Numba returns no callable entry point.
    """
    point = dispatcher.compile(tuple(numba.typeof(a) for a in args))
    return point if callable(point) else dispatcher
