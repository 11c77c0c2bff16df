"""Method M, the seed paper's method: Chebyshev coefficients in w per texel (docs/MODEL.md §4).

For every texel (u, v) the spectrally integrated XYZ(w) is sampled at first-kind
Chebyshev nodes of the sampling interval [−2, 0] and turned into coefficients by a
DCT. The node count is estimated from the distribution of height differences and the
spectral weights (:func:`coefficient_decay`) and then verified: the interpolant must match
two extra samples (not at nodes) to ``tol`` of each channel's peak, otherwise the node
count grows. Truncating the series at L terms gives the
L-table set, so one bake serves every L ≤ ``max_L``.

Domains: ``paper`` keeps [−2, 0] for every texel. ``reachable`` re-expands each
texel's series on [−sqrt(4 − u² − v²), 0], the w that directions can reach, which
is shorter near the rim and so converges with fewer terms. ``scene`` takes any
per-texel interval from the caller (``w_range``), e.g. the w a scene's cameras and
lights can produce.
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Callable

import numpy as np
from scipy.special import jv

from .coherence import coherence_model
from .gridspectrum import DEFAULT_MEMORY_BUDGET_BYTES, FlopCount, SpectrumGrid, default_workers, spectral_sum
from .spectra import SpectralWeights, physical_weights, spectral_weights
from .tables import PAPER_W_RANGE, Tables, provenance
from .texgrid import PAPER_GRID, TexelGrid

SAMPLE_W_RANGE = PAPER_W_RANGE  # samples always cover the paper's w; other domains re-expand
DOMAINS = ("paper", "reachable", "scene")
DEFAULT_MAX_L = 8
DEFAULT_TOL = 1e-6
MAX_NODES = 512
#: Chebyshev variables of the two verification samples (irrational-looking, never nodes).
CHECK_X = np.array([0.6180339887, -0.4142135624])
#: Narrowest per-texel w interval; the rim of the reachable domain is a point.
MIN_DOMAIN_WIDTH = 1e-3
#: Histogram bins of the heights, and of the pair phases, behind the node count's estimate.
HEIGHT_BINS = 256
PHASE_BINS = 512


class ConvergenceWarning(UserWarning):
    """The Chebyshev samples did not converge to the requested tolerance."""


def chebyshev_nodes(count: int) -> np.ndarray:
    """First-kind nodes x_k = cos(π (k + ½)/K), k = 0…K−1 (descending)."""
    return np.cos(np.pi * (np.arange(count) + 0.5) / count)


def node_transform(count: int) -> np.ndarray:
    """The (K, K) matrix taking values at K first-kind nodes to the interpolant's Chebyshev
    coefficients (a DCT-II): c_m = (2 − δ_m0)/K Σ_k v_k cos(π m (k + ½)/K)."""
    m = np.arange(count)
    dct = np.cos(np.pi * m[:, None] * (m[None, :] + 0.5) / count) * (2.0 / count)
    dct[0] *= 0.5
    return dct


def coefficients_from_nodes(values: np.ndarray, axis: int = 0, transform: np.ndarray | None = None) -> np.ndarray:
    """Chebyshev coefficients c_m of the interpolant through values at first-kind nodes.

    One matrix product with :func:`node_transform` (or ``transform``, whose rows may add other
    linear functionals of the values): the bake's K is a few dozen at most and the values span
    every texel, where BLAS beats K-point FFTs.
    """
    count = values.shape[axis]
    transform = node_transform(count) if transform is None else transform
    values = np.asarray(values, dtype=np.float64)
    shape = values.shape
    grouped = values.reshape(math.prod(shape[:axis]), count, math.prod(shape[axis + 1 :]))
    return np.matmul(transform, grouped).reshape(shape[:axis] + (len(transform),) + shape[axis + 1 :])


def evaluate_series(coeffs: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Σ_m c_m T_m(x) by Clenshaw's recurrence; ``coeffs`` has the degree on axis 0."""
    b1 = np.zeros(np.broadcast_shapes(coeffs.shape[1:], np.shape(x)))
    b2 = np.zeros_like(b1)
    for c in coeffs[:0:-1]:
        b1, b2 = 2.0 * x * b1 - b2 + c, b1
    return x * b1 - b2 + coeffs[0]


def phase_bandwidth(height_range_um: float, wavelength_min_um: float, w_range=SAMPLE_W_RANGE) -> float:
    """a such that XYZ(w(x)) is a sum of e^{i a' x} with |a'| ≤ a (x the Chebyshev variable).

    |S|² mixes phases 2π κ (h_p − h_q), so a = 2π Δh (Δw/2)/λ_min.
    """
    return 2.0 * math.pi * height_range_um * 0.5 * (w_range[1] - w_range[0]) / wavelength_min_um


def coefficient_decay(centred_heights_um: np.ndarray, weights: SpectralWeights, w_range=SAMPLE_W_RANGE) -> np.ndarray:
    """Estimated |c_n| / peak of the spectrally integrated XYZ(w) for n = 0, 1, …: the worst of X, Y, Z.

    A pair of samples (p, q) adds exp(2πi (w/λ)(h_p − h_q)) to |S|² (docs/MODEL.md §3); on the
    Chebyshev variable that is e^{i a x} times a phase, a = 2π |h_p − h_q| (Δw/2)/λ, whose
    coefficients are 2 i^n J_n(a). This sums 2 |J_n(a)| over the distribution of height
    differences (the autocorrelation of a height histogram, each pair of bins at its largest
    difference) and over each channel's spectral weights, normalised by the channel's total
    weight (a mirror's peak): the bound of a flat window at the specular texel, with no
    cancellation. Unlike (a/2)^n/n! at the largest difference and the shortest wavelength it
    follows the field's real heights and the illuminant's real colours.
    """
    h = np.asarray(centred_heights_um, dtype=np.float64).ravel()
    span = float(h.max() - h.min()) if h.size else 0.0
    if span == 0.0 or weights.count == 0:
        return np.array([1.0, 0.0])
    counts, _ = np.histogram(h, bins=HEIGHT_BINS)
    p = counts / counts.sum()
    pairs = np.correlate(p, p, "full")[HEIGHT_BINS - 1 :]  # bins k apart, k ≥ 0
    pairs[1:] *= 2.0
    difference_um = np.minimum(np.arange(1, HEIGHT_BINS + 1) * (span / HEIGHT_BINS), span)
    half_width = 0.5 * (w_range[1] - w_range[0])
    phase = 2.0 * math.pi * half_width * difference_um[None, :] / weights.wavelengths_um[:, None]  # (Λ, bins)
    edges = np.linspace(0.0, float(phase.max()), PHASE_BINS + 1)
    mass = np.stack([np.histogram(phase, edges, weights=(weights.weights[:, c, None] / weights.weights[:, c].sum())
                                  * pairs[None, :])[0] for c in range(3) if weights.weights[:, c].sum() > 0])
    orders = np.arange(int(math.e * edges[-1] / 2.0) + 40)  # past e·a/2, (a/2)^n/n! falls faster than 2^−n
    bessel = np.abs(jv(orders[:, None], edges[None, 1:]))  # each phase bin at its upper edge
    return (2.0 * mass @ bessel.T).max(axis=0)


def node_count(decay: np.ndarray, max_L: int, tol: float) -> int:
    """Nodes K whose interpolant misses the samples by about 2 Σ_{n≥K} |c_n| ≤ ``tol``.

    The kept coefficients c_m pick up c_{2K−m} (first-kind nodes), inside that tail too.
    """
    tail = np.cumsum(decay[::-1])[::-1]
    converged = np.flatnonzero(2.0 * tail <= tol)
    nodes = int(converged[0]) if converged.size else MAX_NODES
    return int(min(MAX_NODES, max(max_L + 1, nodes)))


def bake_chebyshev(
    field,
    max_L: int = DEFAULT_MAX_L,
    grid: TexelGrid = PAPER_GRID,
    illuminant: str = "E",
    domain: str = "paper",
    sigma_s_um: float | None = None,
    tol: float = DEFAULT_TOL,
    memory_budget_bytes: int = DEFAULT_MEMORY_BUDGET_BYTES,
    progress: Callable[[float, str], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
    counts: FlopCount | None = None,
    w_range: np.ndarray | None = None,
    units: str = "relative",
    tiles: int | str = "auto",
    threads: int | None = None,
) -> Tables:
    """Bake Method M tables (``max_L`` of them) for a :class:`HeightField`.

    ``units``: "relative" (the paper's, docs/MODEL.md §3) or "physical" (§7).

    ``w_range`` (G, G, 2) gives each texel's [w_lo, w_hi] for ``domain="scene"``.
    ``tiles``: ``"auto"``, 1 or N, see :func:`coherence.coherence_model`; ``threads``
    (default: one per core) share the wavelengths.

    ``progress(fraction, message)`` is called as wavelengths finish; ``cancelled()``
    is polled between FFT stacks (from the bake's threads) and raises :class:`BakeCancelled` when true.
    """
    if domain not in DOMAINS:
        raise ValueError(f"unknown domain {domain!r}; choose one of {', '.join(DOMAINS)}")
    if max_L < 1:
        raise ValueError(f"max_L must be at least 1, got {max_L}")
    if domain == "reachable":
        w_range = reachable_w_range(grid)
    elif domain == "scene":
        if w_range is None or np.shape(w_range) != (grid.size, grid.size, 2):
            raise ValueError(f"domain 'scene' needs a w_range of shape {(grid.size, grid.size, 2)}")
        w_range = _valid_w_range(np.asarray(w_range, dtype=np.float64))
    else:
        w_range = None
    sigma, tiling = coherence_model(field.heights_um.shape, field.pixel_size_um, sigma_s_um, tiles)
    heights = field.centred()
    weights = spectral_weights(illuminant)
    if units == "physical":
        weights = physical_weights(weights, sigma)
    threads = default_workers() if threads is None else threads
    g = grid.samples()
    bandwidth = phase_bandwidth(float(heights.max() - heights.min()), float(weights.wavelengths_um.min()))
    nodes = node_count(coefficient_decay(heights, weights), max_L, tol)
    engine = SpectrumGrid.prepare(heights, field.pixel_size_um, g, g, sigma, tiling, memory_budget_bytes, threads)
    del heights  # the engine keeps its own float32 copy; a 4096² field's float64 one is 134 MB
    counts = FlopCount() if counts is None else counts
    attempts = []
    while True:
        x = np.concatenate([chebyshev_nodes(nodes), CHECK_X])
        w = SAMPLE_W_RANGE[0] + (x + 1.0) * 0.5 * (SAMPLE_W_RANGE[1] - SAMPLE_W_RANGE[0])
        report = None if progress is None else (lambda f, m, n=nodes: progress(f, f"{m}, {n} Chebyshev nodes"))
        # Σ_λ |S|² · weights on the texel grid at each w: (3, len(w), G, G), float64.
        samples = spectral_sum(engine, w, weights.wavelengths_um, weights.weights, threads, counts, report, cancelled)
        # The coefficients and the interpolant at the check points (the basis T_m(x) there applied
        # to them) in one pass over the samples.
        dct = node_transform(nodes)
        transform = np.vstack([dct, np.polynomial.chebyshev.chebvander(CHECK_X, nodes - 1) @ dct])
        both = coefficients_from_nodes(samples[:, :nodes], axis=1, transform=transform)
        coeffs, check = both[:, :nodes], both[:, nodes:]  # (3, K, G, G), (3, checks, G, G)
        # Each channel against its own peak: a violet line has Z ≫ Y.
        channel_peaks = np.maximum(samples.reshape(3, -1).max(axis=1), 1e-300)
        peak = float(channel_peaks[1])
        misfit = np.abs(check - samples[:, nodes:]).max(axis=(1, 2, 3))
        error = float((misfit / channel_peaks).max())
        attempts.append((nodes, error))
        if error <= tol or nodes >= MAX_NODES:
            break
        nodes = min(MAX_NODES, int(math.ceil(1.5 * nodes)) + 1)
    if error > tol:
        warnings.warn(
            f"Chebyshev samples of {field.source} did not converge: error {error:.2e} of the peak "
            f"with {nodes} nodes (tolerance {tol:.0e})",
            ConvergenceWarning,
            stacklevel=2,
        )
    if w_range is not None:
        coeffs = _reexpand(coeffs, w_range)
    kept = coeffs[:, :max_L]
    truncation = _truncation_error(coeffs, peak, max_L)
    meta = provenance(field, sigma, illuminant, weights)
    meta.update(
        node_count=nodes,
        node_attempts=attempts,
        sample_error=error,
        phase_bandwidth_rad=bandwidth,
        truncation_error_by_L=truncation,
        peak_Y=peak,
        tiles=tiling.meta(field.pixel_size_um),
    )
    return Tables.from_coefficients("chebyshev", np.moveaxis(kept, 0, -1), grid, domain, w_range, meta, units)


def _truncation_error(coeffs: np.ndarray, peak: float, max_L: int) -> list[float]:
    """Bound on max_texels |Σ_{m≥L} c_m T_m| / peak for L = 1…max_L (|T_m| ≤ 1)."""
    luminance = coeffs[1]  # (K, G, G)
    bounds = [0.0] * max_L
    suffix = np.zeros(luminance.shape[1:])  # Σ_{m≥L} |c_m|, from the top down
    for L in range(len(luminance) - 1, 0, -1):
        suffix += np.abs(luminance[L])
        if L <= max_L:
            bounds[L - 1] = float(suffix.max()) / peak
    return bounds


def reachable_w_range(grid: TexelGrid) -> np.ndarray:
    """Per-texel [w_lo, w_hi] = [−sqrt(4 − u² − v²), 0], shape (G, G, 2), rows along v."""
    g = grid.samples()
    r2 = g[None, :] ** 2 + g[:, None] ** 2
    w_lo = -np.sqrt(np.clip(4.0 - r2, MIN_DOMAIN_WIDTH**2, None))
    return np.stack([w_lo, np.zeros_like(w_lo)], axis=-1)


def _valid_w_range(w_range: np.ndarray) -> np.ndarray:
    """Clip intervals into [−2, 0] and widen those narrower than MIN_DOMAIN_WIDTH."""
    lo = np.clip(w_range[..., 0], SAMPLE_W_RANGE[0], SAMPLE_W_RANGE[1])
    hi = np.clip(w_range[..., 1], SAMPLE_W_RANGE[0], SAMPLE_W_RANGE[1])
    lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
    short = hi - lo < MIN_DOMAIN_WIDTH
    lo = np.where(short, np.maximum(SAMPLE_W_RANGE[0], hi - MIN_DOMAIN_WIDTH), lo)
    hi = np.where(short, lo + MIN_DOMAIN_WIDTH, hi)
    return np.stack([lo, hi], axis=-1)


def _reexpand(coeffs: np.ndarray, w_range: np.ndarray) -> np.ndarray:
    """Coefficients on each texel's own [w_lo, w_hi] from the global [−2, 0] series.

    The global interpolant is converged, so evaluating it at the sub-interval's
    nodes and transforming again is exact to the sampling tolerance.
    """
    count = coeffs.shape[1]
    w_lo, w_hi = w_range[..., 0], w_range[..., 1]
    values = np.empty_like(coeffs)
    series = np.moveaxis(coeffs, 1, 0)  # (K, 3, G, G)
    for k, xk in enumerate(chebyshev_nodes(count)):
        w = w_lo + (xk + 1.0) * 0.5 * (w_hi - w_lo)
        values[:, k] = evaluate_series(series, (w + 1.0)[None])  # x on [−2, 0] is w + 1
    return coefficients_from_nodes(values, axis=1)
