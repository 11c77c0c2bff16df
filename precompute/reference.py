"""Method BR, the reference: XYZ for arbitrary (ωi, ωv) pairs, in float64 (docs/MODEL.md §3).

The phase function p = exp(2πi κ h) depends on the pair only through κ = w/λ.
The κ axis is cut into short intervals; inside one, around its centre κ0,

    F(κ) = Σ_n (κ − κ0)^n · DFT{p(κ0) (2πi h)^n / n!},

a Taylor series whose terms are bounded by x^n/n! with x = 2π max|h| |κ − κ0|.
Intervals are short enough (x ≤ 0.02) that seven terms reach 1e-15 of |F| ≤ 1,
i.e. the result equals the definition to float64 round-off, while the FFTs are shared by
every pair and wavelength in the interval. The window then reads only the few
bins around (u/λ, v/λ) (see :mod:`coherence`). In ensemble mode the result is the mean
of the tiles' |S|², each tile a patch of its own (:class:`coherence.Tiling`).
"""
from __future__ import annotations

import math

import numpy as np

from .coherence import BandWeights, band_weights, centring_phase_rad, coherence_model
from .geometry import DEFAULT_F0, lookup_coordinates, shading_factor
from .spectra import SpectralWeights, physical_weights, spectral_weights

#: Window weights below this fraction of the peak are dropped in the reference.
REFERENCE_WINDOW_TOL = 1e-13
#: Bound on the Taylor argument 2π max|h| |κ − κ0| inside one κ interval.
TAYLOR_STEP_BOUND = 0.02
TAYLOR_TERM_TOL = 1e-15
_ITEM_BATCH = 4096


def taylor_term_count(x_max: float, tol: float = TAYLOR_TERM_TOL) -> int:
    """Smallest n with x_max^n / n! < tol (terms 0…n−1 are kept)."""
    n, term = 1, 1.0
    while term * x_max / n >= tol:
        term *= x_max / n
        n += 1
    return n + 1


def spectrum_sq(
    heights_um: np.ndarray,
    pixel_size_um: float,
    u: np.ndarray,
    v: np.ndarray,
    w: np.ndarray,
    wavelengths_um: np.ndarray,
    sigma_s_um: float | None = None,
    window_tol: float = REFERENCE_WINDOW_TOL,
    tiles: int | str = "auto",
) -> np.ndarray:
    """|S(u, v, w, λ)|² for pairs (u, v, w) of shape (P,) and wavelengths (Λ,): (P, Λ).

    ``tiles``: ``"auto"``, 1 or N (:func:`coherence.coherence_model`); with several tiles,
    the mean of their |S|².
    """
    heights_um = np.asarray(heights_um, dtype=np.float64)
    sigma, tiling = coherence_model(heights_um.shape, pixel_size_um, sigma_s_um, tiles)
    h = np.stack([tile - tile.mean() for tile in tiling.tiles(heights_um)])  # (T, ny, nx)
    _, ny, nx = h.shape
    size_um = tiling.size_um(pixel_size_um)
    lam = np.asarray(wavelengths_um, dtype=np.float64)
    kappa = (np.asarray(w)[:, None] / lam[None, :]).ravel()
    bx = band_weights((np.asarray(u)[:, None] / lam).ravel(), nx, size_um[0], sigma, window_tol)
    by = band_weights((np.asarray(v)[:, None] / lam).ravel(), ny, size_um[1], sigma, window_tol)

    h_max = float(np.abs(h).max())
    if h_max == 0.0:
        step, n_terms = math.inf, 1
        interval = np.zeros(kappa.shape, dtype=np.int64)
        centres = np.zeros(1)
    else:
        step = 2.0 * TAYLOR_STEP_BOUND / (2.0 * math.pi * h_max)  # interval length in κ
        n_terms = taylor_term_count(TAYLOR_STEP_BOUND)
        k_lo = kappa.min() if kappa.size else 0.0
        interval = np.floor((kappa - k_lo) / step).astype(np.int64)
        centres = k_lo + (np.arange(interval.max() + 1 if kappa.size else 0) + 0.5) * step

    ramp = centring_phase_rad(nx, ny)
    powers = _taylor_powers(h, n_terms)
    result = np.empty(kappa.shape)
    order = np.argsort(interval, kind="stable")
    bounds = np.searchsorted(interval[order], np.arange(len(centres) + 1))
    for c, kappa0 in enumerate(centres):
        items = order[bounds[c] : bounds[c + 1]]
        if items.size == 0:
            continue
        base = np.exp(1j * (2.0 * math.pi * kappa0 * h - ramp))
        spectra = np.fft.ifft2(base[None] * powers, axes=(-2, -1))  # NumPy serves: small, float64
        # Per tile, bins as rows, Taylor terms (real, imaginary interleaved) as columns: one gather per item.
        by_bin = np.ascontiguousarray(spectra.reshape(n_terms, len(h), -1).transpose(1, 2, 0)).view(np.float64)
        for lo in range(0, items.size, _ITEM_BATCH):
            batch = items[lo : lo + _ITEM_BATCH]
            result[batch] = _windowed_sum_sq(by_bin, nx, bx, by, batch, kappa[batch] - kappa0)
    return result.reshape(len(u), len(lam))


def _taylor_powers(h: np.ndarray, n_terms: int) -> np.ndarray:
    """(2πi h)^n / n! for n = 0…n_terms−1, shape (n_terms,) + h.shape."""
    powers = np.empty((n_terms,) + h.shape, dtype=np.complex128)
    powers[0] = 1.0
    for n in range(1, n_terms):
        powers[n] = powers[n - 1] * (2j * math.pi * h / n)
    return powers


def _windowed_sum_sq(
    by_bin: np.ndarray, nx: int, bx: BandWeights, by: BandWeights, items: np.ndarray, dkappa: np.ndarray
) -> np.ndarray:
    """Mean over tiles of |Σ_st g_t g_s Σ_n dκ^n G_n[t, s]|² for a batch of items of one κ interval.

    ``by_bin``: (T, ny·nx, 2·n_terms), one row of Taylor terms per bin and tile.
    """
    rows = by.start[items, None] + np.arange(by.width)[None, :]
    index = rows[:, :, None] * nx + (bx.start[items, None] + np.arange(bx.width)[None, :])[:, None, :]
    total = np.zeros(len(items))
    for tile in by_bin:
        block = tile[index]  # (B, wy, wx, 2·n_terms)
        along_x = np.matmul(bx.weights[items, None, None, :], block)[:, :, 0]  # (B, wy, 2·n_terms)
        terms = np.matmul(by.weights[items, None, :], along_x)[:, 0].view(np.complex128)  # (B, n_terms)
        s = terms[:, -1]
        for n in range(terms.shape[1] - 2, -1, -1):  # Horner in κ − κ0
            s = s * dkappa + terms[:, n]
        total += s.real**2 + s.imag**2
    return total / len(by_bin)


def reference_xyz(
    heights_um: np.ndarray,
    pixel_size_um: float,
    wi: np.ndarray,
    wv: np.ndarray,
    weights: SpectralWeights | None = None,
    f0: float = DEFAULT_F0,
    sigma_s_um: float | None = None,
    units: str = "relative",
    tiles: int | str = "auto",
) -> np.ndarray:
    """Method BR: XYZ for direction pairs of shape (..., 3) → (..., 3).

    ``units``: "relative" (docs/MODEL.md §3) or "physical" (§7: the weights take 4πσs²/λ² and
    the factor applies Schlick's reflectance once), as :meth:`Tables.evaluate`. ``tiles``: the
    coherence cells (:func:`coherence_model`); σs is then the tiles' own.
    """
    weights = spectral_weights("E") if weights is None else weights
    if units == "physical":
        sigma, _ = coherence_model(heights_um.shape, pixel_size_um, sigma_s_um, tiles)
        weights = physical_weights(weights, sigma)
    wi = np.asarray(wi, dtype=np.float64)
    wv = np.asarray(wv, dtype=np.float64)
    shape = np.broadcast_shapes(wi.shape, wv.shape)
    wi = np.broadcast_to(wi, shape).reshape(-1, 3)
    wv = np.broadcast_to(wv, shape).reshape(-1, 3)
    factor = shading_factor(wi, wv, f0, units)
    xyz = np.zeros((len(wi), 3))
    lit = factor > 0
    if lit.any():
        u, v, w = lookup_coordinates(wi[lit], wv[lit])
        s2 = spectrum_sq(heights_um, pixel_size_um, u, v, w, weights.wavelengths_um, sigma_s_um, tiles=tiles)
        xyz[lit] = factor[lit, None] * (s2 @ weights.weights)
    return xyz.reshape(shape)
