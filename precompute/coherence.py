"""The coherence window of docs/MODEL.md §3 as sparse, separable weights on DFT bins, and its tiles.

S(u, v, w, λ) = Σ_st F(ξs, ξt) g(u/λ − ξs) g(v/λ − ξt), g(d) = exp(−d²/(2 ξf²)),
ξf = 1/(2π σs). With the default σs = min(Lx, Ly)/4 the Gaussian is 0.64 bins wide,
so each frequency touches about ten bins per axis: the sums are separable and
banded. Bins outside the DFT's range do not exist (no periodic wrap).

Ensemble mode (:class:`Tiling`): a lit area much larger than the coherence length is a
set of mutually incoherent coherence cells, whose intensities add. A field spanning many
σs is cut into overlapping tiles of ≈ 4σs, each with the window centred on it, and
|S|²_ens = (1/T) Σ_t |S_t|² (docs/ARCHITECTURE.md, "Coherence cells").
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def default_sigma_s_um(size_um: tuple[float, float]) -> float:
    """σs = min(Lx, Ly)/4, so that 4σs spans the patch as in the paper."""
    return min(size_um) / 4.0


#: Tile edge in units of σs: 4σs spans a tile, as the default window spans the patch.
TILE_SIGMAS = 4.0
#: Least overlap of neighbouring tiles (the window is Gaussian, so tiles half a tile apart
#: weight every sample about equally).
TILE_OVERLAP = 0.5
#: Smallest tile edge in pixels.
MIN_TILE_PX = 16


@dataclass(frozen=True)
class Tiling:
    """Tiles of ``size_px`` = (nx, ny) samples whose |S|² are averaged; one tile is the whole field.

    Tile (a, b) covers columns ``starts_x[a]…+nx`` and rows ``starts_y[b]…+ny``; each tile is a patch
    of its own (coordinates from its centre, DFT of its samples, the window on its bins).
    """

    size_px: tuple[int, int]
    starts_x: tuple[int, ...] = (0,)
    starts_y: tuple[int, ...] = (0,)

    @property
    def count(self) -> int:
        return len(self.starts_x) * len(self.starts_y)

    @property
    def origins_px(self) -> list[tuple[int, int]]:
        """(first column, first row) of every tile."""
        return [(i, j) for j in self.starts_y for i in self.starts_x]

    def tiles(self, heights: np.ndarray) -> list[np.ndarray]:
        """Views of ``heights`` (Ny, Nx), one per tile."""
        nx, ny = self.size_px
        return [heights[j : j + ny, i : i + nx] for i, j in self.origins_px]

    def size_um(self, pixel_size_um: float) -> tuple[float, float]:
        return (self.size_px[0] * pixel_size_um, self.size_px[1] * pixel_size_um)

    def meta(self, pixel_size_um: float) -> dict:
        """What a table file records about the tiles."""
        def overlap(starts, size):
            return 0.0 if len(starts) < 2 else 1.0 - max(np.diff(starts)) / size

        return {
            "mode": "ensemble" if self.count > 1 else "single",
            "count": self.count,
            "per_axis": [len(self.starts_x), len(self.starts_y)],
            "size_px": list(self.size_px),
            "size_um": [round(s, 9) for s in self.size_um(pixel_size_um)],
            "overlap": [overlap(self.starts_x, self.size_px[0]), overlap(self.starts_y, self.size_px[1])],
        }


def tile_starts(n: int, tile: int, overlap: float = TILE_OVERLAP) -> tuple[int, ...]:
    """First samples of tiles of ``tile`` px spread evenly over ``n`` px, neighbours sharing ≥ ``overlap``."""
    if tile >= n:
        return (0,)
    count = math.ceil((n - tile) / (tile * (1.0 - overlap)) - 1e-9) + 1
    return tuple(int(round(a * (n - tile) / (count - 1))) for a in range(count))


def smooth_size(n: int) -> int:
    """Smallest m ≥ n whose prime factors are 2, 3 and 5 (a fast FFT length)."""
    m = max(1, n)
    while True:
        r = m
        for p in (2, 3, 5):
            while r % p == 0:
                r //= p
        if r == 1:
            return m
        m += 1


def coherence_model(shape_px: tuple[int, int], pixel_size_um: float, sigma_s_um: float | None = None,
                    tiles: int | str = "auto") -> tuple[float, Tiling]:
    """σs and the tiling for a field of ``shape_px`` = (Ny, Nx) samples.

    ``tiles``: 1 is one window over the whole field; N ≥ 2 puts N tiles along the shorter axis
    (as many along the other as the overlap needs) and σs defaults to a quarter of a tile;
    ``"auto"`` keeps σs (default min(Lx, Ly)/4) and tiles with edges of ≈ 4σs when the shorter
    axis spans at least two of them, else uses one window.
    """
    ny, nx = shape_px
    short = min(nx, ny)
    count = None if tiles == "auto" else int(tiles)
    if count is not None and count < 1:
        raise ValueError(f"tiles must be 'auto' or a count ≥ 1, got {tiles!r}")
    if count is None or count == 1:
        sigma = default_sigma_s_um((nx * pixel_size_um, ny * pixel_size_um)) if sigma_s_um is None else sigma_s_um
        edge = TILE_SIGMAS * sigma / pixel_size_um
        if count == 1 or short < 2.0 * edge:
            return sigma, Tiling((nx, ny))
        edge = smooth_size(int(round(edge)))
    else:
        edge = smooth_size(math.ceil(2.0 * short / (count + 1)))  # N tiles, half overlapping, span the axis
        sigma = edge * pixel_size_um / TILE_SIGMAS if sigma_s_um is None else sigma_s_um
    if edge < MIN_TILE_PX:
        raise ValueError(f"tiles of {edge} px are too small (at least {MIN_TILE_PX} px; fewer tiles or a larger σs)")
    size = (min(edge, nx), min(edge, ny))
    return sigma, Tiling(size, tile_starts(nx, size[0]), tile_starts(ny, size[1]))


def xi_f(sigma_s_um: float) -> float:
    """Spectral coherence width ξf = 1/(2π σs) in µm⁻¹."""
    return 1.0 / (2.0 * math.pi * sigma_s_um)


def band_halfwidth_bins(sigma_s_um: float, length_um: float, rel_tol: float) -> float:
    """Half-width (in bins) beyond which the Gaussian weight is below ``rel_tol``."""
    return math.sqrt(2.0 * math.log(1.0 / rel_tol)) * xi_f(sigma_s_um) * length_um


def bin_offset(n: int) -> int:
    """Centred bin s ∈ [−m, n − m) with m = n // 2 is stored at index s + m."""
    return n // 2


def centring_phase_rad(nx: int, ny: int) -> np.ndarray:
    """Phase ramp that makes ``ifft2`` return bins in centred order, shape (ny, nx).

    ``ifft2(p · exp(−i ramp))[s + m]`` is ``ifft2(p)[s]``; the remaining factor
    (−1)^(s+t) from measuring x from the patch centre is folded into the weights.
    The ramp is reduced modulo 2π exactly, in integers.
    """
    mx, my = bin_offset(nx), bin_offset(ny)
    i = np.arange(nx)
    j = np.arange(ny)
    ramp_x = (i * mx % nx) / nx
    ramp_y = (j * my % ny) / ny
    return 2.0 * math.pi * (ramp_y[:, None] + ramp_x[None, :])


@dataclass(frozen=True)
class BandWeights:
    """Banded window weights: frequency q touches bins ``start[q] + 0…width−1``.

    ``weights[q, b]`` already includes the centring sign (−1)^s; bins outside
    [0, n) carry weight 0 and ``start`` is clipped so indexing stays in range.
    """

    start: np.ndarray  # (Q,) int
    weights: np.ndarray  # (Q, width)

    @property
    def width(self) -> int:
        return self.weights.shape[1]


def band_weights(freq_um: np.ndarray, n: int, length_um: float, sigma_s_um: float, rel_tol: float) -> BandWeights:
    """Window weights for frequencies ``freq_um`` (µm⁻¹) on an ``n``-bin axis of length ``length_um``."""
    freq_um = np.asarray(freq_um, dtype=np.float64).ravel()
    half = band_halfwidth_bins(sigma_s_um, length_um, rel_tol)
    width = min(n, int(math.floor(2.0 * half)) + 1)  # integers in a span of 2·half
    m = bin_offset(n)
    centre_bin = freq_um * length_um  # continuous bin coordinate s
    first = np.ceil(centre_bin - half).astype(np.int64)
    start = np.clip(first + m, 0, n - width)
    s = start[:, None] - m + np.arange(width)[None, :]
    d = freq_um[:, None] - s / length_um
    weights = np.exp(-(d * d) / (2.0 * xi_f(sigma_s_um) ** 2))
    weights[np.abs(s - centre_bin[:, None]) > half] = 0.0
    weights *= np.where(s % 2 == 0, 1.0, -1.0)
    return BandWeights(start, weights)


def band_matrix_blocks(band: BandWeights, max_group: int = 32,
                       max_waste: float = 1.5) -> list[tuple[slice, slice, np.ndarray]]:
    """Split banded weights into dense blocks for matrix products.

    Consecutive frequencies are grouped while the group's dense block (the union
    of its bins × its frequencies) holds at most ``max_waste`` times the band's own
    entries: near the centre of the non-linear grid many texels share bins, near the
    rim each texel has bins of its own. Returns ``(freq_slice, bin_slice, block)``
    with ``block`` of shape (bins, freqs), so that ``out[..., freq_slice] =
    data[..., bin_slice] @ block``. Groups whose weights are all zero (beyond the
    DFT range) are skipped.
    """
    blocks = []
    # Python ints and bools: the grouping loop is scalar, and NumPy calls on a few elements cost more.
    starts, width = band.start.tolist(), band.width
    live = band.weights.any(axis=1).tolist()
    offsets = np.arange(width)
    count = len(starts)
    lo = 0
    while lo < count:
        hi = lo + 1
        while hi < count and hi - lo < max_group:
            span = starts[hi] + width - starts[lo]
            if span * (hi + 1 - lo) > max_waste * width * (hi + 1 - lo) + width * width:
                break
            hi += 1
        if any(live[lo:hi]):
            b_lo, b_hi = min(starts[lo:hi]), max(starts[lo:hi]) + width
            block = np.zeros((b_hi - b_lo, hi - lo))
            block[band.start[lo:hi, None] - b_lo + offsets, np.arange(hi - lo)[:, None]] = band.weights[lo:hi]
            blocks.append((slice(lo, hi), slice(b_lo, b_hi), block))
        lo = hi
    return blocks
