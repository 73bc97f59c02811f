"""Read-only arrays for frozen value objects."""

from __future__ import annotations

import numpy as np


def readonly(a, *, copy: bool = True) -> np.ndarray:
    """``a`` as a float array that cannot be written to.

    Args:
        a: array-like.
        copy: copy into a new float array first (default); ``False`` marks a
            freshly built array in place, without a copy.
    """
    out = np.array(a, dtype=float) if copy else a
    out.setflags(write=False)
    return out
