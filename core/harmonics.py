"""Harmonic amplitudes of periodic signals and the paper's "rms" (§3, DESIGN §1).

A periodic signal sampled at n equally spaced cycle positions tau_k = k/n (one mesh period) is
x_k = A_0 + sum_q A_q cos(2 pi q k/n + phase_q); the paper's rms is

    x_rms = sqrt(sum_{q=1..Q} A_q^2)        (mean A_0 excluded),

which is sqrt(2) times the statistical rms of the fluctuating part when Q covers the spectrum.
"""
from __future__ import annotations

import numpy as np

from .errors import InputError


def harmonic_amplitudes(x, harmonics: int) -> np.ndarray:
    """A_q, q = 1..harmonics, of samples x over one period (last axis). Needs n >= 2 Q + 1 samples."""
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    if harmonics < 1 or 2 * harmonics + 1 > n:
        raise InputError("dynamics.harmonics", harmonics, f"[1, {(n - 1) // 2}] for {n} positions per cycle")
    X = np.fft.rfft(x, axis=-1) / n
    return 2.0 * np.abs(X[..., 1:harmonics + 1])


def harmonic_phases(x, harmonics: int) -> np.ndarray:
    """phase_q (cosine form) of harmonics q = 1..harmonics."""
    x = np.asarray(x, dtype=float)
    X = np.fft.rfft(x, axis=-1)
    return np.angle(X[..., 1:harmonics + 1])


def paper_rms(x, harmonics: int) -> float | np.ndarray:
    """sqrt(sum_{q=1..Q} A_q^2) (the paper's rms, mean excluded)."""
    a = harmonic_amplitudes(x, harmonics)
    return np.sqrt((a ** 2).sum(-1))
