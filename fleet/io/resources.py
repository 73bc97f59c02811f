"""How much memory this process may still use: checked before a run records, or a run is read back.

A recording that cannot fit ends, after seconds or minutes of simulation, in a
``MemoryError``; a ``trajectory.npz`` whose headers claim 10⁹ samples makes
``numpy`` allocate before it reads a byte. Both are refused up front against
:func:`memory_budget`: the smaller of

- the memory the system has available (``MemAvailable`` of ``/proc/meminfo``;
  ``os.sysconf`` physical pages where that file does not exist), and
- the room left under the address-space limit (``resource.getrlimit(RLIMIT_AS)``,
  what ``ulimit -v`` sets) above what the process maps already (``VmSize``),

times :data:`HEADROOM` (the arrays are copied at least once while saved or plotted).
"""

from __future__ import annotations

import math
import os
import resource

HEADROOM = 0.5  # the fraction of the free memory one set of recorded arrays may take


def _meminfo(field: str) -> float | None:
    """A field of ``/proc/meminfo`` or ``/proc/self/status`` in bytes (they are given in kB), or None."""
    for name in ("/proc/meminfo", "/proc/self/status"):
        try:
            with open(name, encoding="ascii") as f:
                for line in f:
                    if line.startswith(field + ":"):
                        return float(line.split()[1]) * 1024.0
        except (OSError, ValueError, IndexError):
            continue
    return None


def available_memory() -> float:
    """Memory the system can give this process [bytes] (inf when unknown)."""
    avail = _meminfo("MemAvailable")
    if avail is None:
        try:
            avail = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES"))
        except (ValueError, OSError, AttributeError):
            avail = math.inf
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        used = _meminfo("VmSize") or 0.0
        avail = min(avail, max(float(soft) - used, 0.0))
    return avail


def memory_budget() -> float:
    """What one set of arrays (a recording, a loaded trajectory) may take [bytes]."""
    return HEADROOM * available_memory()
