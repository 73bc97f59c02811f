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


@numba.njit(cache=True, nogil=True, error_model="numpy")
def sine_drive(tau: np.ndarray, TAU: np.ndarray, TD: np.ndarray, D: np.ndarray, freq: np.ndarray, phase: np.ndarray,
               amp: np.ndarray, t: float, new: bool) -> None:  # pragma: no cover
    """The plant's input in one call (flat arrays of one size): TAU = tau (the drives' torques), D = d(t) by
    :func:`sines` when ``new`` (a t not evaluated before), TD = TAU + D."""
    for k in range(TAU.shape[0]):
        TAU[k] = tau[k]
    if new:
        sines(freq, phase, amp, t, D)
    for k in range(TD.shape[0]):
        TD[k] = TAU[k] + D[k]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def sine_drive_bound(b, t: float, new: bool) -> None:  # pragma: no cover
    """:func:`sine_drive` with its arrays bound once (:class:`fleet.mathematics.bound_call.Bound`)."""
    sine_drive(*b.args, t, new)  # type: ignore[call-arg]  # (mypy reads the Dispatcher, not the function)
