"""Disturbances that are all sines, evaluated in one compiled call: d_k(t) = a_k sin(ω_k t + φ_k)."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True, error_model="numpy")
def sines(freq: np.ndarray, phase: np.ndarray, amp: np.ndarray, t: float, out: np.ndarray) -> None:  # pragma: no cover
    """out[k] = sin(freq[k] t + phase[k]) amp[k]: the operations of
    :class:`~fleet.plant.disturbance_bank.DisturbanceBank` (flat arrays of one size)."""
    for k in range(out.shape[0]):
        out[k] = math.sin(freq[k] * t + phase[k]) * amp[k]
