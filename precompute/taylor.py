"""Method B, the paper's benchmark: Taylor tables in w (Dhillon et al. 2014; MODEL.md §5).

With mean-centred heights and k = 2π/λ, p = Σ_n (i k w h)^n/n!, so
S = Σ_n (i k w)^n A_n with A_n the windowed DFT{h^n}/n!, and |S|² = Σ_p (k w)^p D_p,
D_p = Σ_{n+m=p} Re(i^(n−m) A_n A_m*). Tables hold B_p = ∫ k^p D_p I Γ dλ / ∫ I ȳ dλ
for p = 0…2N (L = 2N + 1). They are stored against the basis (w/2)^p, i.e. as
B̂_p = 2^p B_p, which keeps every table and scale inside float32's range for
realistic fields. The runtime sum cancels terms far larger than its result when
k|w| max|h| is large; :func:`digits_lost` measures how many digits that costs.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
import scipy.fft

from .coherence import centring_phase_rad, default_sigma_s_um
from .gridspectrum import BakeCancelled, GridWindow
from .spectra import spectral_weights
from .tables import Tables, provenance
from .texgrid import TexelGrid

DEFAULT_L = 67


def taylor_order(L: int) -> int:
    """Highest Taylor order N for L = 2N + 1 tables."""
    if L < 1 or L % 2 == 0:
        raise ValueError(f"Method B uses L = 2N + 1 tables (odd), got L = {L}")
    return (L - 1) // 2


def height_power_spectra(centred_heights_um: np.ndarray, order: int) -> np.ndarray:
    """Centred DFT{h^n}/n! (mean-normalised, + sign) for n = 0…order: (order+1, Ny, Nx)."""
    ny, nx = centred_heights_um.shape
    ramp = np.exp(-1j * centring_phase_rad(nx, ny))
    powers = np.empty((order + 1, ny, nx), dtype=np.complex128)
    powers[0] = ramp
    for n in range(1, order + 1):
        powers[n] = powers[n - 1] * (centred_heights_um / n)
    return scipy.fft.ifft2(powers, axes=(-2, -1), workers=-1)


def bake_taylor(
    field,
    L: int = DEFAULT_L,
    grid: TexelGrid = TexelGrid(),
    illuminant: str = "E",
    sigma_s_um: float | None = None,
    progress: Callable[[float, str], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> Tables:
    """Bake Method B tables B̂_0…B̂_{L−1} for a :class:`HeightField`, in float64."""
    order = taylor_order(L)
    sigma = default_sigma_s_um(field.size_um) if sigma_s_um is None else sigma_s_um
    heights = field.centred()
    weights = spectral_weights(illuminant)
    spectra = height_power_spectra(heights, order)
    g = grid.samples()
    n = np.arange(order + 1)
    tables = np.zeros((L, grid.size, grid.size, 3))
    for l, lam in enumerate(weights.wavelengths_um):
        if cancelled is not None and cancelled():
            raise BakeCancelled()
        window = GridWindow.build(g, g, lam, (field.nx, field.ny), field.size_um, sigma, np.complex128)
        # Â_n = i^n (2k)^n A_n, so that (2k)^p D_p = Re Σ_{n+m=p} Â_n conj(Â_m).
        factor = (1j) ** n * (2.0 * (2.0 * math.pi / lam)) ** n
        scaled = window.apply(spectra) * factor[:, None, None]
        d_hat = _autoconvolution_real(scaled)
        tables += d_hat[..., None] * weights.weights[l]
        if progress is not None:
            progress((l + 1) / weights.count, f"wavelength {lam * 1e3:.0f} nm")
    meta = provenance(field, sigma, illuminant, weights)
    meta.update(taylor_order=order, digits_lost=digits_lost(tables))
    return Tables.from_coefficients("taylor", tables, grid, "paper", None, meta)


def _autoconvolution_real(a: np.ndarray, rows_per_chunk: int = 64) -> np.ndarray:
    """Re Σ_{n+m=p} a_n conj(a_m) for p = 0…2N along axis 0, by FFT along n.

    The FFT's round-off is relative to the largest term; since the runtime basis
    (w/2)^p is at most 1 in size, that is also the round-off of the evaluated sum.
    """
    order = a.shape[0] - 1
    size = scipy.fft.next_fast_len(2 * order + 1)
    out = np.empty((2 * order + 1,) + a.shape[1:])
    for lo in range(0, a.shape[1], rows_per_chunk):
        rows = slice(lo, lo + rows_per_chunk)
        fa = scipy.fft.fft(a[:, rows], n=size, axis=0, workers=-1)
        fc = scipy.fft.fft(np.conj(a[:, rows]), n=size, axis=0, workers=-1)
        out[:, rows] = scipy.fft.ifft(fa * fc, axis=0, workers=-1)[: 2 * order + 1].real
    return out


def digits_lost(tables_hat: np.ndarray) -> float:
    """Decimal digits the runtime sum Σ B̂_p (w/2)^p cancels at w = −2 (worst case).

    log10(max over texels of Σ_p |B̂_p| / max over texels of |Σ_p B̂_p (−1)^p|), on Y.
    """
    y = tables_hat[..., 1]
    signs = (-1.0) ** np.arange(len(y))
    magnitude = np.abs(y).sum(axis=0).max()
    value = np.abs(np.tensordot(signs, y, axes=1)).max()
    if value <= 0:
        return 0.0
    return float(max(0.0, math.log10(magnitude / value)))
