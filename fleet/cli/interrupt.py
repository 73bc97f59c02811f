"""SIGTERM is Ctrl-C: a terminated command saves what it has, like an interrupted one.

``kill PID``, a batch scheduler's time limit, ``timeout`` and ``systemctl stop``
send SIGTERM, whose default action ends the process at once: a run would save
nothing and a sweep would not write its tables. While a command runs,
:func:`sigterm_as_interrupt` makes SIGTERM raise :class:`KeyboardInterrupt` in
the main thread, so every path that handles Ctrl-C (a run saves its partial
result with status ``interrupted`` and exits 1; a sweep keeps its rows, writes
its tables and exits 1; ``finally`` blocks close servers and clusters) handles
SIGTERM the same way. The previous handler is restored afterwards.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt(f"terminated by signal {signal.Signals(signum).name}")


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises ``KeyboardInterrupt`` (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
