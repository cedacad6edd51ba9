"""The uniform grid on -2.5 amax <= x <= 1.5 amax and the elastic deflection V = K p (DC-FFT)."""
from __future__ import annotations

import math

import numpy as np
import scipy.fft as sfft
import scipy.linalg as sla

from .distributive_krylov import deflect, kernel_spectrum

DENSE_DEFLECTION_MAX_N = 256     # up to this N the dense Toeplitz product beats the FFT's call overhead


class Grid:
    """Uniform grid on [-2.5 a, 1.5 a] and its influence coefficients (DC-FFT)."""

    def __init__(self, amax_m: float, n: int, e_prime_pa: float):
        self.n = int(n)
        self.amax = float(amax_m)
        self.x = np.linspace(-2.5 * amax_m, 1.5 * amax_m, self.n)
        self.dx = float(self.x[1] - self.x[0])
        self.e_prime = float(e_prime_pa)
        d = np.arange(self.n) * self.dx
        self.kern = influence(d, self.dx, e_prime_pa)          # K[|i - j|]
        # circulant embedding of the Toeplitz K in an FFT length >= 2N - 1 (fft_length)
        self.nfft = fft_length(2 * self.n - 1)
        self.kf = kernel_spectrum(self.kern, self.nfft)          # real: K is symmetric
        self._dense = None

    def deflect(self, p: np.ndarray) -> np.ndarray:
        if self.n <= DENSE_DEFLECTION_MAX_N:
            return self.dense @ p
        # the numba kernel (rocket-fft): scipy.fft's Python layers cost ~4x the transform at N 1024
        out = np.empty(self.n)
        deflect(np.ascontiguousarray(p, dtype=float), self.kf, self.nfft, out)
        return out

    @property
    def dense(self) -> np.ndarray:
        if self._dense is None:
            self._dense = sla.toeplitz(self.kern)
        return self._dense


def fft_length(m: int) -> int:
    """The 5-smooth length L = 2^a 3^b 5^c >= m of least estimated pocketfft cost L (a + 2 b + 2.5 c).
    scipy's next_fast_len takes the smallest, and many radix-3 passes make that slower than a larger
    length. The weights fit every comparison measured (a deflection, rfft and irfft by rocket-fft,
    interleaved): N 1213 2430 35.5 us / 2560 25.0 us; N 2424 4860 55 / 5120 43; N 1595 3200 32 /
    4096 39; N 1796 3600 37 / 4096 39; N 3462 7200 45 / 8192 52 (the length taken first)."""
    best, cost = 0, math.inf
    for a in range(int(math.log2(2 * m)) + 1):
        for b in range(int(math.log(2 * m, 3)) + 1):
            base = 2**a * 3**b
            if base > 2 * m:
                break
            c = 0
            while base * 5**c < m:
                c += 1
            L = base * 5**c
            est = L * (a + 2.0 * b + 2.5 * c)
            if L <= 2 * m and est < cost:
                best, cost = L, est
    return best


def influence(d: np.ndarray, dx: float, e_prime: float) -> np.ndarray:
    """Plane-strain influence coefficients of piecewise-constant pressure cells at distances d."""
    def F(u):
        au = np.abs(u)
        return np.where(au > 0, u * np.log(np.where(au > 0, au, 1.0)) - u, 0.0)
    return -(4.0 / (math.pi * e_prime)) * (F(d + 0.5 * dx) - F(d - 0.5 * dx))
