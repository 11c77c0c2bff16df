"""Leave out what a scene does not need: tables fitted to the (u, v, w) a scene can produce.

A scene's cameras and lights reach only part of the lookup space: |u|, |v| up to
some E < 2 and, at each (u, v), a w interval much shorter than [−2, 0]. Two savings
follow (both allowed by docs/MODEL.md §4 as named options):

- a cropped texel grid of extent E (``TexelGrid(extent=E)``): the same number of
  texels covers less of (u, v), so the texels are finer and the same error needs
  fewer of them;
- per-texel w intervals (``bake_chebyshev(..., domain='scene', w_range=...)``):
  a function of w on a short interval needs fewer Chebyshev terms, i.e. fewer tables.

:func:`fit_scene_domain` takes *only arrays of sampled (u, v, w)*, so the add-on's
side (sampling cameras and lights over the frame range with bpy) stays separate:
it passes ``scene_uvw(wi, wv)`` of its sampled direction pairs. The w range of a
texel covers every sampled w whose bilinear footprint touches that texel, is
dilated to the neighbouring texels (so lookups between samples stay inside) plus a
margin, and clipped to the range directions can reach; texels that no sample's
footprint reaches get the scene's whole sampled w range (so that directions between
sparse samples still fall inside, at a cost in accuracy only there). A lookup blends the four
texels' (w_lo, w_hi) bilinearly, and each of those covers the sample's w, so the
blend covers it too (:func:`coverage`).

What this buys (L, memory and bake time at equal error) is measured by
``analysis/scene_gain.py``, outside the extension.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .texgrid import U_MAX, TexelGrid

DEFAULT_MARGIN = 0.02
DEFAULT_W_MARGIN = 0.02
MIN_EXTENT = 0.05


@dataclass
class SceneDomain:
    """A cropped grid and per-texel w intervals for one scene."""

    extent: float
    grid: TexelGrid
    w_range: np.ndarray  # (G, G, 2) float64, rows along v: [w_lo, w_hi]
    supported: np.ndarray  # (G, G) bool: texels touched by samples (after dilation)
    samples: int

    def bake(self, field, max_L: int = 8, illuminant: str = "E", **kwargs):
        """Method M tables on this domain."""
        from .chebyshev import bake_chebyshev

        return bake_chebyshev(field, max_L, self.grid, illuminant, domain="scene", w_range=self.w_range, **kwargs)

    @property
    def mean_w_width(self) -> float:
        """Mean w interval width over the supported texels (the paper's is 2)."""
        width = self.w_range[..., 1] - self.w_range[..., 0]
        return float(width[self.supported].mean()) if self.supported.any() else 0.0


def scene_uvw(wi: np.ndarray, wv: np.ndarray):
    """(u, v, w) of the lit direction pairs (n·ωi > 0 and n·ωv > 0), flattened."""
    from .geometry import lookup_coordinates

    wi = np.asarray(wi, dtype=np.float64).reshape(-1, 3)
    wv = np.asarray(wv, dtype=np.float64).reshape(-1, 3)
    lit = (wi[:, 2] > 0) & (wv[:, 2] > 0)
    return lookup_coordinates(wi[lit], wv[lit])


def _shift_reduce(a: np.ndarray, radius: int, op) -> np.ndarray:
    """min/max over a (2r+1)² neighbourhood with edge padding (pure NumPy)."""
    if radius <= 0:
        return a
    g = a.shape[0]
    p = np.pad(a, radius, mode="edge")
    out = a.copy()
    for dj in range(-radius, radius + 1):
        for di in range(-radius, radius + 1):
            out = op(out, p[radius + dj : radius + dj + g, radius + di : radius + di + a.shape[1]])
    return out


def _footprint(grid: TexelGrid, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two texel indices a bilinear lookup at u reads (clamped)."""
    x = grid.texture_coordinate(u) * grid.size - 0.5
    i0 = np.floor(x).astype(np.intp)
    return np.clip(i0, 0, grid.size - 1), np.clip(i0 + 1, 0, grid.size - 1)


def fit_scene_domain(u, v, w, grid_size: int, margin: float = DEFAULT_MARGIN, w_margin: float = DEFAULT_W_MARGIN,
                     exponent: float = 5.0, dilate: int = 1, extent: float | None = None) -> SceneDomain:
    """Fit a cropped grid and per-texel w intervals to sampled (u, v, w) of a scene.

    ``u, v, w``: arrays of equal size (any shape) of lookup coordinates the scene
    produces (e.g. :func:`scene_uvw` of sampled camera/light direction pairs).
    ``margin``: added to max(|u|, |v|) for the extent (≤ 2). ``w_margin``: added on
    both sides of every texel's interval. ``dilate``: texels of dilation of the
    intervals to neighbours. ``extent``: override the fitted extent.
    """
    u = np.asarray(u, dtype=np.float64).ravel()
    v = np.asarray(v, dtype=np.float64).ravel()
    w = np.asarray(w, dtype=np.float64).ravel()
    if not (u.size == v.size == w.size):
        raise ValueError(f"u, v, w must have the same size, got {u.size}, {v.size}, {w.size}")
    keep = np.isfinite(u) & np.isfinite(v) & np.isfinite(w) & (w < 0)
    u, v, w = u[keep], v[keep], w[keep]
    if u.size == 0:
        raise ValueError("no usable (u, v, w) samples (all non-finite or with w ≥ 0)")
    if extent is None:
        extent = float(max(np.abs(u).max(), np.abs(v).max())) + margin
    extent = float(min(U_MAX, max(extent, MIN_EXTENT)))
    grid = TexelGrid.from_size(grid_size, exponent, extent)
    g = grid.size
    lo = np.full((g, g), np.inf)
    hi = np.full((g, g), -np.inf)
    ia, ib = _footprint(grid, u)
    ja, jb = _footprint(grid, v)
    for jj in (ja, jb):
        for ii in (ia, ib):
            np.minimum.at(lo, (jj, ii), w)
            np.maximum.at(hi, (jj, ii), w)
    lo = _shift_reduce(lo, dilate, np.minimum)
    hi = _shift_reduce(hi, dilate, np.maximum)
    supported = np.isfinite(lo)
    # Texels no sample reaches get the scene's whole w range: lookups there (between sparse
    # samples) stay inside at the cost of accuracy only there.
    lo = np.where(supported, lo, float(w.min()))
    hi = np.where(supported, hi, float(w.max()))
    lo = lo - w_margin
    hi = np.minimum(hi + w_margin, 0.0)
    s = grid.samples()
    reach = -np.sqrt(np.clip(4.0 - s[None, :] ** 2 - s[:, None] ** 2, 0.0, None))
    reach = _shift_reduce(reach, max(dilate, 1), np.minimum)  # the deepest w any neighbouring lookup can reach
    lo = np.clip(lo, np.maximum(reach, -2.0), 0.0)
    hi = np.clip(hi, lo, 0.0)
    return SceneDomain(extent, grid, np.stack([lo, hi], axis=-1), supported, int(u.size))


def coverage(domain: SceneDomain, u, v, w) -> float:
    """Fraction of samples whose w lies inside the bilinearly looked-up [w_lo, w_hi] (1.0 = all)."""
    from .texgrid import bilinear_lookup

    u, v, w = (np.asarray(a, dtype=np.float64).ravel() for a in (u, v, w))
    s, t = domain.grid.texture_coordinate(u), domain.grid.texture_coordinate(v)
    # Tables store w_range as float32; allow its rounding.
    bounds = bilinear_lookup(domain.w_range.astype(np.float32).astype(np.float64), s, t)
    tol = 1e-6
    inside = (w >= bounds[:, 0] - tol) & (w <= bounds[:, 1] + tol)
    return float(inside.mean()) if inside.size else 1.0
