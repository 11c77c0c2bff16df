"""|S|² on the whole (u, v) texel grid for many κ = w/λ, and its spectral integral: the bake's engine.

For one wavelength every κ needs one FFT of the phase function; the window is the same for
all of them, so it is applied to a stack of spectra as two banded real matrix products
(:class:`GridWindow`). Phasors, spectra and window products run in single precision
(complex64): the error against the float64 reference stays near 1e-6 of the local value
(tested), well inside the tables' float32 storage. The spectral sum runs in float64.

The work (a group of wavelengths on a stack of κ) is shared out to one thread per core: FFTs,
BLAS and NumPy's loops release the GIL, so every kernel runs on all cores without splitting
any single FFT. Each thread keeps its arrays from item to item (fresh ones page-fault on first
touch) and folds its group of wavelengths into the spectral sum with one matrix product. The
κ stack shrinks so that the threads' working sets stay under ``memory_budget_bytes``, which
bounds memory for fields of any size (a 4096² field streams one κ at a time).

In ensemble mode (:class:`coherence.Tiling`) |S|² is the mean over the tiles; each tile is
a patch of its own, so the FFTs are of tile size.

Cost per (λ, κ, tile): one complex FFT of the tile (≈ 5·N log₂N flops), one phasor (a sine
of 2N arguments) and the two window products (:meth:`GridWindow.macs`).
"""
from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields

import numpy as np
import scipy.fft

from .coherence import Tiling, band_matrix_blocks, band_weights, centring_phase_rad

#: Window weights below this fraction of the peak are dropped when baking tables
#: (well below float32 table precision).
BAKE_WINDOW_TOL = 1e-10
DEFAULT_MEMORY_BUDGET_BYTES = 512 * 2**20
#: A thread's κ stack stays near this size, so that the phasors, spectra and window stages
#: share the cache: larger stacks only stream through memory and save no work.
STACK_CACHE_BYTES = 8 * 2**20
#: Rows of S squared at once in the window's second stage, while they are in cache.
SQUARE_ROWS = 32
#: Wavelengths whose |S|² one work item keeps for its κ stack and sums in float32 (one matrix
#: product, ≤ 8 roundings) before adding the sum to the float64 total: each pass over the total
#: (memory-bound) serves this many.
WAVELENGTH_GROUP = 8
#: Columns of one partial sum: it stays in cache until it is added to the total, and the product
#: is small enough for BLAS to run it on the calling thread (spread over BLAS's own threads, two
#: bake threads' products took 1.7× as long).
SUM_CHUNK = 2**13


class BakeCancelled(Exception):
    """Raised when the caller's cancel check returns True; nothing is returned."""


@dataclass
class FlopCount:
    """Operation counts of a bake, to print the floor they imply beside the time.

    ``fft_points`` counts points of full 2-D FFTs; a pruned transform counts the points of the
    full FFT that costs the same (:meth:`GridWindow.fft_points`).
    """

    ffts: int = 0
    fft_points: int = 0
    window_macs: int = 0
    phasors: int = 0

    def add(self, other: FlopCount) -> None:
        for f in fields(self):
            setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))

    def floor_seconds(self, fft_rate: float, mac_rate: float, phasor_rate: float) -> float:
        """Time the counted work takes at the given throughputs (per second)."""
        return self.fft_points / fft_rate + self.window_macs / mac_rate + self.phasors / phasor_rate


def default_workers() -> int:
    """Cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


class Workspace:
    """Arrays one thread reuses from stack to stack, by name; a request views the front of a flat buffer."""

    def __init__(self):
        self._flat: dict[tuple[str, np.dtype], np.ndarray] = {}

    def array(self, name: str, shape: tuple[int, ...], dtype) -> np.ndarray:
        dtype = np.dtype(dtype)
        size = math.prod(shape)
        flat = self._flat.get((name, dtype))
        if flat is None or flat.size < size:
            flat = np.empty(size, dtype)
            self._flat[(name, dtype)] = flat
        return flat[:size].reshape(shape)


def phasor_scale(heights_t_um: np.ndarray) -> np.ndarray:
    """2π h with every value twice, (…, 2) float32: the phasor's argument per unit κ."""
    scale = np.empty(np.shape(heights_t_um) + (2,), np.float32)
    np.multiply(heights_t_um, 2.0 * math.pi, out=scale[..., 0])
    scale[..., 1] = scale[..., 0]
    return scale


def phasor_offset(nx: int, ny: int) -> np.ndarray:
    """(π/2 − ramp, −ramp) per sample, x first, (Nx, Ny, 2) float32; ramp reduced to [−π, π).

    sin(κ·2πh + offset) is then (cos, sin) of κ·2πh − ramp: the real and imaginary parts
    of a complex64 phasor, from one sine over the interleaved float view.
    """
    ramp = centring_phase_rad(nx, ny).T
    ramp += math.pi
    np.remainder(ramp, 2.0 * math.pi, out=ramp)
    offset = np.empty((nx, ny, 2), np.float32)
    np.subtract(1.5 * math.pi, ramp, out=offset[..., 0])  # π/2 − (ramp − π)
    np.subtract(math.pi, ramp, out=offset[..., 1])
    return offset


def phasor(scale: np.ndarray, offset: np.ndarray, kappa: float, out: np.ndarray) -> np.ndarray:
    """exp(i (κ·2πh − ramp)) into ``out`` (complex64), from :func:`phasor_scale` and :func:`phasor_offset`.

    |κ·2πh| stays below 2π·5.3 µm⁻¹·max|h| (a few tens of rad for real skins), so the float32
    argument carries an absolute phase error of a few 1e-6 rad: below the float32 precision
    of the stored tables, and 7× faster than float64 trigonometry.
    """
    view = out.view(np.float32).reshape(scale.shape)
    np.multiply(scale, np.float32(kappa), out=view)
    np.add(view, offset, out=view)
    np.sin(view, out=view)
    return out


def _unwritten(blocks, count: int) -> list[slice]:
    """The ranges of ``count`` frequencies that no block writes (their bins lie beyond the DFT)."""
    written = np.zeros(count, dtype=bool)
    for fs, _, _ in blocks:
        written[fs] = True
    edges = np.flatnonzero(np.diff(np.concatenate([[1], written.astype(np.int8), [1]])))
    return [slice(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _bins_read(blocks) -> slice:
    """The range of bins that any block reads."""
    return slice(min(bs.start for _, bs, _ in blocks), max(bs.stop for _, bs, _ in blocks)) if blocks else slice(0, 0)


def _shifted(blocks, offset: int) -> list:
    """Blocks with their bin slices ``offset`` bins earlier."""
    return [(fs, slice(bs.start - offset, bs.stop - offset), block) for fs, bs, block in blocks]


def _row_groups(blocks, rows: int) -> list:
    """Consecutive blocks whose outputs adjoin, merged into groups of at most ``rows`` rows:
    ``(group slice, [(slice within the group, bin slice, weights), …])``."""
    groups = []
    for fs, bs, block in blocks:
        if groups and groups[-1][0].stop == fs.start and fs.stop - groups[-1][0].start <= rows:
            start = groups[-1][0].start
            local = slice(fs.start - start, fs.stop - start)
            groups[-1] = (slice(start, fs.stop), groups[-1][1] + [(local, bs, block)])
        else:
            groups.append((fs, [(slice(0, fs.stop - fs.start), bs, block)]))
    return groups


@dataclass(frozen=True)
class GridWindow:
    """The coherence window of one wavelength on the texel grid, as dense blocks.

    :meth:`apply` maps centred spectra (k, Nx, Ny) — bins along x on the middle axis — to the
    windowed sums S on the grid, as real and imaginary planes (k, len(v_grid), 2, len(u_grid));
    :meth:`power` maps phasors to |S|², FFTs included. Both stages contract an axis with real
    weights acting on float views, so a complex multiply-add costs two real ones. The first
    contracts x and writes its result transposed (rows: the real and imaginary parts of each y
    bin, columns: u), which is the layout the second needs to contract y as a plain matrix
    product: the spectra are never transposed. Only the y bins that some v texel reads
    (``bins_y``, all of them for the shortest wavelengths, half for the longest on the paper's
    grid) pass the first stage.
    """

    blocks_u: list  # (u slice, x-bin slice, weights (bins, u))
    blocks_u_t: list  # the same weights transposed, (u, bins)
    blocks_v_t: list  # (v slice, y-bin slice counted from bins_y.start, weights (v, bins))
    groups_v: list  # blocks_v_t in groups of at most SQUARE_ROWS rows, see _row_groups
    bins_y: slice  # the y bins that blocks_v_t read
    shape: tuple[int, int]  # (len(v_grid), len(u_grid))
    unwritten_u: list
    unwritten_v: list
    dtype: type = np.complex64

    @classmethod
    def build(cls, u_grid, v_grid, wavelength_um, n_xy, size_um, sigma_s_um, dtype=np.complex64) -> GridWindow:
        nx, ny = n_xy
        real = np.finfo(dtype).dtype
        bu = band_matrix_blocks(band_weights(np.asarray(u_grid) / wavelength_um, nx, size_um[0], sigma_s_um,
                                             BAKE_WINDOW_TOL))
        if (nx, size_um[0]) == (ny, size_um[1]) and np.array_equal(u_grid, v_grid):
            bv = bu  # a square patch on a square grid: one set of weights serves both axes
        else:
            bv = band_matrix_blocks(band_weights(np.asarray(v_grid) / wavelength_um, ny, size_um[1], sigma_s_um,
                                                 BAKE_WINDOW_TOL))
        bins_y = _bins_read(bv)
        blocks_u = [(fs, bs, np.ascontiguousarray(block, dtype=real)) for fs, bs, block in bu]
        blocks_u_t = [(fs, bs, np.ascontiguousarray(block.T, dtype=real)) for fs, bs, block in bu]
        blocks_v_t = _shifted([(fs, bs, np.ascontiguousarray(block.T, dtype=real)) for fs, bs, block in bv],
                              bins_y.start)
        return cls(blocks_u, blocks_u_t, blocks_v_t, _row_groups(blocks_v_t, SQUARE_ROWS), bins_y,
                   (len(v_grid), len(u_grid)), _unwritten(bu, len(u_grid)), _unwritten(bv, len(v_grid)), dtype)

    def pruned(self, nx: int) -> bool:
        """Whether :meth:`power` transforms y only for the u rows it keeps (half the x bins or fewer)."""
        return 2 * self.shape[1] <= nx

    def macs(self, nx: int, ny: int) -> int:
        """Real multiply-adds per spectrum."""
        gu, rows_y = self.shape[1], self.bins_y.stop - self.bins_y.start
        return 2 * (sum(b.size for _, _, b in self.blocks_u) * rows_y + sum(b.size for _, _, b in self.blocks_v_t) * gu)

    def _along_x(self, spectra: np.ndarray, workspace: Workspace) -> np.ndarray:
        """First stage of spectra (k, Nx, len(bins_y)): (k, len(bins_y), 2·len(u)), row t holding the
        real then the imaginary parts of the t-th y bin read. The spectra may be a view with
        strided rows (the matrix products read them in place) but not strided columns."""
        real = np.finfo(self.dtype).dtype
        spectra = np.asarray(spectra, dtype=self.dtype)
        if spectra.strides[-1] != spectra.itemsize:
            spectra = np.ascontiguousarray(spectra)
        k, nx, ny = spectra.shape
        gu = self.shape[1]
        src = spectra.view(real)  # (k, Nx, 2Ny): x bins as rows
        mid = workspace.array("window_mid", (k, 2 * ny, gu), real)  # rows (y bin, re|im), columns u
        for fs in self.unwritten_u:
            mid[:, :, fs] = 0.0
        for fs, bs, block in self.blocks_u:
            np.matmul(src[:, bs, :].transpose(0, 2, 1), block, out=mid[:, :, fs])
        return mid.reshape(k, ny, 2 * gu)

    def apply(self, spectra: np.ndarray, workspace: Workspace | None = None) -> np.ndarray:
        """Planes (k, len(v), 2, len(u)) of S for spectra (k, Nx, Ny) of this window's dtype."""
        workspace = Workspace() if workspace is None else workspace
        mid = self._along_x(spectra[:, :, self.bins_y], workspace)
        gv, gu = self.shape
        out = workspace.array("window_out", (len(mid), gv, 2 * gu), mid.dtype)
        for fs in self.unwritten_v:
            out[:, fs, :] = 0.0
        for fs, bs, block_t in self.blocks_v_t:
            np.matmul(block_t, mid[:, bs, :], out=out[:, fs, :])
        return out.reshape(len(mid), gv, 2, gu)

    def power(self, phases: np.ndarray, out: np.ndarray, workspace: Workspace | None = None, add: bool = False,
              fft_workers: int = 1) -> np.ndarray:
        """|S|² (k, len(v), len(u)) into ``out`` (added to it when ``add``) for complex64 phasors (k, Nx, Ny).

        Both FFTs happen here, in place in ``phases`` (mean-normalised, as ``ifft2``). When the
        grid has at most half as many u as x bins (:meth:`pruned`), x is transformed and contracted
        first and y is transformed only for the rows kept, then transposed (a small array) for the
        second stage. Otherwise y is transformed first (along contiguous rows) and x only for the
        y bins in ``bins_y``. The second stage runs block by block and squares each group of rows
        while it is in cache. Only ufuncs and matrix products, which release the GIL, touch the
        data: the bake's threads run side by side.
        """
        workspace = Workspace() if workspace is None else workspace
        k, nx, ny = phases.shape
        gu = self.shape[1]
        real = np.finfo(self.dtype).dtype
        if self.pruned(nx):
            src = scipy.fft.ifft(phases, axis=1, workers=fft_workers, overwrite_x=True).view(real)  # (k, Nx, 2Ny)
            rows_u = workspace.array("window_mid", (k, gu, 2 * ny), real)
            for fs in self.unwritten_u:
                rows_u[:, fs, :] = 0.0
            for fs, bs, block_t in self.blocks_u_t:
                np.matmul(block_t, src[:, bs, :], out=rows_u[:, fs, :])
            along_y = scipy.fft.ifft(rows_u.view(self.dtype), axis=2, workers=fft_workers, overwrite_x=True)
            mid = workspace.array("window_t", (k, self.bins_y.stop - self.bins_y.start, gu), self.dtype)
            np.copyto(mid, along_y[:, :, self.bins_y].transpose(0, 2, 1))
            self._along_y_power(mid.view(real), out, workspace, add, interleaved=True)
        else:
            scipy.fft.ifft(phases, axis=2, workers=fft_workers, overwrite_x=True)
            # In place on the view: pocketfft transforms strided data without a copy.
            columns = scipy.fft.ifft(phases[:, :, self.bins_y], axis=1, workers=fft_workers, overwrite_x=True)
            self._along_y_power(self._along_x(columns, workspace), out, workspace, add, interleaved=False)
        return out

    def _along_y_power(self, mid: np.ndarray, out: np.ndarray, workspace: Workspace, add: bool,
                       interleaved: bool) -> None:
        """Second stage and squares: ``mid`` (k, Ny, 2·len(u)) holds per y bin the real then the
        imaginary parts of the u row, or (``interleaved``) the u row of complex values."""
        k, gu = len(mid), self.shape[1]
        if not add:
            for fs in self.unwritten_v:
                out[:, fs, :] = 0.0
        for group, blocks in self.groups_v:
            rows = workspace.array("window_rows", (k, group.stop - group.start, 2 * gu), mid.dtype)
            for fs, bs, block_t in blocks:
                np.matmul(block_t, mid[:, bs, :], out=rows[:, fs, :])
            np.square(rows, out=rows)
            if interleaved:
                re, im = rows[:, :, 0::2], rows[:, :, 1::2]
            else:
                re, im = rows[:, :, :gu], rows[:, :, gu:]
            if add:
                out[:, group, :] += re
                out[:, group, :] += im
            else:
                np.add(re, im, out=out[:, group, :])

    def fft_points(self, nx: int, ny: int) -> float:
        """Points of a full 2-D FFT of (Nx, Ny) that cost what :meth:`power` transforms (a 1-D pass
        over n points costing n log₂ n, whichever the axis)."""
        full = math.log2(nx) + math.log2(ny)
        if self.pruned(nx):
            return nx * ny * (math.log2(nx) + self.shape[1] / nx * math.log2(ny)) / full
        return nx * ny * (math.log2(ny) + (self.bins_y.stop - self.bins_y.start) / ny * math.log2(nx)) / full


@dataclass(frozen=True)
class SpectrumGrid:
    """|S|² of one height field on one texel grid with one window width: the bake's inputs.

    ``scale`` is :func:`phasor_scale` of the mean-centred field, x first; ``offset`` is
    :func:`phasor_offset` for the tile shape; ``stack`` the κ per FFT stack that keeps every
    thread's working set within its share of the memory budget.
    """

    scale: np.ndarray
    offset: np.ndarray
    pixel_size_um: float
    u_grid: np.ndarray
    v_grid: np.ndarray
    sigma_s_um: float
    tiling: Tiling
    stack: int

    @classmethod
    def prepare(cls, heights_um, pixel_size_um, u_grid, v_grid, sigma_s_um, tiling: Tiling | None = None,
                memory_budget_bytes: int = DEFAULT_MEMORY_BUDGET_BYTES, threads: int = 1) -> SpectrumGrid:
        """``heights_um`` (Ny, Nx) should be mean-centred (it keeps the phase small)."""
        ny, nx = heights_um.shape
        tiling = Tiling((nx, ny)) if tiling is None else tiling
        tx, ty = tiling.size_px
        gv, gu = len(v_grid), len(u_grid)
        # Per κ and thread: the phasors (FFT'd in place) and the window's first stage, which the
        # cache should hold, and a wavelength group's |S|² samples.
        per_kappa_transform = 8 * tx * ty + 8 * ty * gu
        per_kappa = per_kappa_transform + 4 * WAVELENGTH_GROUP * gv * gu
        stack = max(1, min(memory_budget_bytes // (max(1, threads) * per_kappa),
                           STACK_CACHE_BYTES // per_kappa_transform))
        return cls(phasor_scale(np.asarray(heights_um).T), phasor_offset(tx, ty), float(pixel_size_um),
                   np.asarray(u_grid, dtype=np.float64), np.asarray(v_grid, dtype=np.float64), float(sigma_s_um),
                   tiling, int(stack))

    @property
    def shape(self) -> tuple[int, int]:
        return (len(self.v_grid), len(self.u_grid))

    def window(self, wavelength_um: float) -> GridWindow:
        return GridWindow.build(self.u_grid, self.v_grid, wavelength_um, self.tiling.size_px,
                                self.tiling.size_um(self.pixel_size_um), self.sigma_s_um)

    def spectrum_sq(self, window: GridWindow, kappas: np.ndarray, out: np.ndarray, workspace: Workspace,
                    counts: FlopCount | None = None, fft_workers: int = 1) -> np.ndarray:
        """Mean over the tiles of |S|² for the κ of one stack into ``out`` (k, len(v), len(u)), float32."""
        k = len(kappas)
        tx, ty = self.tiling.size_px
        phases = workspace.array("phases", (k, tx, ty), np.complex64)
        for t, (i0, j0) in enumerate(self.tiling.origins_px):
            scale = self.scale[i0 : i0 + tx, j0 : j0 + ty]
            if self.tiling.count > 1:
                # One contiguous copy per stack: phasors over strided rows run at half speed.
                contiguous = workspace.array("tile_scale", scale.shape, scale.dtype)
                np.copyto(contiguous, scale)
                scale = contiguous
            for row, kappa in enumerate(kappas):
                phasor(scale, self.offset, float(kappa), phases[row])
            window.power(phases, out, workspace, add=t > 0, fft_workers=fft_workers)
        if self.tiling.count > 1:
            out *= np.float32(1.0 / self.tiling.count)
        if counts is not None:
            items = k * self.tiling.count
            counts.ffts += items
            counts.fft_points += int(round(items * window.fft_points(tx, ty)))
            counts.phasors += items * tx * ty
            counts.window_macs += items * window.macs(tx, ty)
        return out


def grid_spectrum_sq(heights_um, pixel_size_um, u_grid, v_grid, wavelength_um, kappas, sigma_s_um,
                     tiling: Tiling | None = None) -> np.ndarray:
    """|S|² (k, len(v_grid), len(u_grid)) float32 for one wavelength; ``heights_um`` mean-centred."""
    grid = SpectrumGrid.prepare(heights_um, pixel_size_um, u_grid, v_grid, sigma_s_um, tiling)
    window = grid.window(wavelength_um)
    kappas = np.asarray(kappas, dtype=np.float64)
    out = np.empty((len(kappas),) + grid.shape, np.float32)
    workspace = Workspace()
    for lo in range(0, len(kappas), grid.stack):
        grid.spectrum_sq(window, kappas[lo : lo + grid.stack], out[lo : lo + grid.stack], workspace)
    return out


def wavelength_groups(count: int, largest: int = WAVELENGTH_GROUP) -> list[range]:
    """``count`` wavelengths in consecutive groups of at most ``largest``, as even as possible."""
    groups = -(-count // largest)
    edges = [round(i * count / groups) for i in range(groups + 1)]
    return [range(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def spectral_sum(
    grid: SpectrumGrid,
    w_samples: np.ndarray,
    wavelengths_um: np.ndarray,
    weights: np.ndarray,
    threads: int = 1,
    counts: FlopCount | None = None,
    progress: Callable[[float, str], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> np.ndarray:
    """Σ_λ weights[λ, c] · |S(u, v, κ = w/λ)|² on the grid: (C, len(w), len(v), len(u)), float64.

    The work is shared out as items of one wavelength group (:func:`wavelength_groups`) and one
    κ stack, which ``threads`` threads take in turn: each item keeps its group's |S|² for its
    stack and adds their weighted sum to the float64 total once, so the total is read and
    written once per group, not once per wavelength. The costliest items (short wavelengths,
    whose windows read the most bins) come first, the cheapest last, so the threads finish
    together. ``progress(fraction, message)`` runs on the calling thread as items finish, in
    order; ``cancelled()`` is polled (from the threads) between FFT stacks and raises
    :class:`BakeCancelled` when true.
    """
    w_samples = np.asarray(w_samples, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    n_w, (gv, gu), channels = len(w_samples), grid.shape, weights.shape[1]
    # Not np.zeros: its calloc'd memory gets no transparent huge pages, and faulting in 4 KiB
    # pages costs several passes over the array.
    total = np.empty((channels, n_w, gv, gu))
    total.fill(0.0)
    threads = max(1, min(threads, len(wavelengths_um)))
    fft_workers = max(1, default_workers() // threads)
    stacks = [slice(lo, min(lo + grid.stack, n_w)) for lo in range(0, n_w, grid.stack)]
    items = [(group, ks) for group in wavelength_groups(len(wavelengths_um)) for ks in stacks]
    # One lock per κ stack: items of different stacks add to different parts of the total.
    locks = {ks.start: threading.Lock() for ks in stacks}
    local = threading.local()

    def run(group: range, ks: slice) -> FlopCount:
        if not hasattr(local, "workspace"):
            local.workspace = Workspace()
        workspace, done = local.workspace, FlopCount()
        samples = workspace.array("samples", (len(group), ks.stop - ks.start, gv, gu), np.float32)
        for b, i in enumerate(group):
            if cancelled is not None and cancelled():
                raise BakeCancelled()
            lam = float(wavelengths_um[i])
            grid.spectrum_sq(windows[i].result(), w_samples[ks] / lam, samples[b], workspace, done, fft_workers)
        # The group's weighted sum (one float32 matrix product), column chunk by column chunk, each
        # widened and added to the float64 total while it is in cache.
        group_weights = weights[group.start : group.stop].T.astype(np.float32)
        flat, into = samples.reshape(len(group), -1), total[:, ks].reshape(channels, -1)
        for c0 in range(0, flat.shape[1], SUM_CHUNK):
            cols = slice(c0, min(c0 + SUM_CHUNK, flat.shape[1]))
            part = workspace.array("part", (channels, cols.stop - cols.start), np.float32)
            np.matmul(group_weights, flat[:, cols], out=part)
            # Widened first: a float64 += float32 add casts through small buffers at a third of the speed.
            wide = workspace.array("wide", part.shape, np.float64)
            np.copyto(wide, part)
            with locks[ks.start]:
                into[:, cols] += wide
        return done

    # The windows are built, in wavelength order, by a thread of their own: building one is mostly
    # Python (scalar loops, small arrays), which overlaps the items' FFTs and matrix products
    # instead of holding them up.
    with ThreadPoolExecutor(1, thread_name_prefix="chebdiff-windows") as builder, \
            ThreadPoolExecutor(threads, thread_name_prefix="chebdiff-bake") as pool:
        windows = [builder.submit(grid.window, float(lam)) for lam in wavelengths_um]
        futures = [pool.submit(run, group, ks) for group, ks in items]
        try:
            for n, ((group, _), future) in enumerate(zip(items, futures, strict=True), start=1):
                done = future.result()
                if cancelled is not None and cancelled():  # items that finished meanwhile report nothing
                    raise BakeCancelled()
                if counts is not None:
                    counts.add(done)
                if progress is not None:
                    nm = wavelengths_um[[group.start, group.stop - 1]] * 1e3
                    progress(n / len(items), f"wavelengths {nm[0]:.0f}–{nm[1]:.0f} nm")
        except BaseException:
            for future in futures + windows:
                future.cancel()
            raise
    return total
