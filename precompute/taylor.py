"""Method B, the paper's benchmark: Taylor tables in w (Dhillon et al. 2014; docs/MODEL.md §5).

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
from collections.abc import Callable

import numpy as np
import scipy.fft

from .coherence import centring_phase_rad, coherence_model
from .gridspectrum import BakeCancelled, GridWindow
from .spectra import physical_weights, spectral_weights
from .tables import Tables, provenance
from .texgrid import PAPER_GRID, TexelGrid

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
    grid: TexelGrid = PAPER_GRID,
    illuminant: str = "E",
    sigma_s_um: float | None = None,
    progress: Callable[[float, str], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
    units: str = "relative",
    tiles: int | str = "auto",
) -> Tables:
    """Bake Method B tables B̂_0…B̂_{L−1} for a :class:`HeightField`, in float64."""
    return bake_taylor_set(field, [L], grid, illuminant, sigma_s_um, progress, cancelled, units, tiles)[L]


def bake_taylor_set(
    field,
    Ls,
    grid: TexelGrid = PAPER_GRID,
    illuminant: str = "E",
    sigma_s_um: float | None = None,
    progress: Callable[[float, str], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
    units: str = "relative",
    tiles: int | str = "auto",
) -> dict[int, Tables]:
    """Method B tables for several L in one pass: {L: Tables}.

    The windowed spectra Â_n and the sums D_p are shared: raising the order from
    N − 1 to N adds the products Â_N conj(Â_m), m ≤ N, to D, and every requested
    L = 2N + 1 takes a snapshot of D at its own N. In ensemble mode (``tiles``, see
    :func:`coherence.coherence_model`) |S|² is linear in D, so the tables are the mean of the
    tiles' tables, each tile expanded around its own mean height.
    """
    orders = {L: taylor_order(L) for L in sorted(set(Ls))}
    top = max(orders.values())
    sigma, tiling = coherence_model(field.heights_um.shape, field.pixel_size_um, sigma_s_um, tiles)
    weights = spectral_weights(illuminant)
    if units == "physical":
        weights = physical_weights(weights, sigma)
    g = grid.samples()
    n = np.arange(top + 1)
    acc = {L: np.zeros((3, L, grid.size, grid.size)) for L in orders}
    steps = tiling.count * weights.count
    # Every tile has the same shape, so one window per wavelength serves them all.
    windows = [GridWindow.build(g, g, lam, tiling.size_px, tiling.size_um(field.pixel_size_um), sigma, np.complex128)
               for lam in weights.wavelengths_um]
    for t, tile in enumerate(tiling.tiles(field.heights_um)):
        spectra_t = np.ascontiguousarray(height_power_spectra(tile - tile.mean(), top).transpose(0, 2, 1))
        for k_lam, (lam, window) in enumerate(zip(weights.wavelengths_um, windows, strict=True)):
            if cancelled is not None and cancelled():
                raise BakeCancelled()
            # Â_n = i^n (2k)^n A_n, so that (2k)^p D_p = Re Σ_{n+m=p} Â_n conj(Â_m).
            factor = (1j) ** n * (2.0 * (2.0 * math.pi / lam)) ** n
            planes = window.apply(spectra_t)
            scaled = (planes[:, :, 0] + 1j * planes[:, :, 1]) * factor[:, None, None]
            re, im = np.ascontiguousarray(scaled.real), np.ascontiguousarray(scaled.imag)
            del scaled, planes
            d_hat = np.zeros((2 * top + 1, grid.size, grid.size))
            for order in range(top + 1):
                cross = re[order] * re[: order + 1] + im[order] * im[: order + 1]  # Re Â_N conj(Â_m)
                cross[:order] *= 2.0  # (N, m) and (m, N)
                d_hat[order : 2 * order + 1] += cross
                for L, wanted in orders.items():
                    if wanted == order:
                        for c in range(3):
                            acc[L][c] += (weights.weights[k_lam, c] / tiling.count) * d_hat[:L]
            if progress is not None:
                progress((t * weights.count + k_lam + 1) / steps, f"wavelength {lam * 1e3:.0f} nm")
    result = {}
    for L, order in orders.items():
        tables_hat = np.moveaxis(acc[L], 0, -1)
        meta = provenance(field, sigma, illuminant, weights)
        meta.update(taylor_order=order, digits_lost=digits_lost(tables_hat), tiles=tiling.meta(field.pixel_size_um))
        result[L] = Tables.from_coefficients("taylor", tables_hat, grid, "paper", None, meta, units)
    return result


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
