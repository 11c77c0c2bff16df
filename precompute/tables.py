"""Lookup tables and the evaluator that computes exactly what a shader computes.

A :class:`Tables` holds L images of (X, Y, Z) coefficients on the texel grid.
Table m stores ``coefficients[m] / scales[m]`` (values within [−1, 1], friendly to
float16 and to image storage); the runtime sum is

    Method M:  XYZ = C (n·ωi) · max(0, Σ_m scales[m] · table_m(u, v) · T_m(x(w)))
    Method B:  XYZ = C (n·ωi) · max(0, Σ_p scales[p] · table_p(u, v) · (w/2)^p)

with bilinear lookups at the non-linear texture coordinates of :mod:`texgrid` and,
for per-texel w domains, a bilinear lookup of the (w_lo, w_hi) image as well.
:meth:`Tables.evaluate` is the specification the OSL, node and GLSL paths are
tested against.
"""
from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field as dataclass_field

import numpy as np

from .geometry import DEFAULT_F0, UNITS, lookup_coordinates, shading_factor
from .spectra import WAVELENGTH_MAX_NM, WAVELENGTH_MIN_NM, WAVELENGTH_STEP_NM, SpectralWeights
from .texgrid import TexelGrid, bilinear_lookup

METHODS = ("chebyshev", "taylor")
PAPER_W_RANGE = (-2.0, 0.0)


def provenance(field, sigma_s_um: float, illuminant: str, weights: SpectralWeights) -> dict:
    """Metadata that ties tables to the height field and settings that made them."""
    return {
        "heightfield_source": str(field.source),
        "heightfield_sha256": field.sha256(),
        "heightfield_shape": [int(field.ny), int(field.nx)],
        "pixel_size_um": float(field.pixel_size_um),
        "patch_size_um": [float(s) for s in field.size_um],
        "height_range_um": float(field.height_range_um),
        "sigma_s_um": float(sigma_s_um),
        "illuminant": str(illuminant),
        "wavelength_nm": [WAVELENGTH_MIN_NM, WAVELENGTH_MAX_NM, WAVELENGTH_STEP_NM],
        "wavelengths_used": int(weights.count),
    }


@dataclass
class Tables:
    """L coefficient images and what is needed to use them.

    ``images``: float32, shape (L, G, G, 3), index [m, j (v), i (u), XYZ], row j = 0 at
    v = −2 (the bottom row of a Blender or OpenGL texture). ``w_range``: None for the
    paper's [−2, 0] everywhere, else float32 (G, G, 2) per-texel [w_lo, w_hi].
    ``units``: "relative" (docs/MODEL.md §3, the paper's) or "physical" (§7: the coefficients
    include 4πσs²/λ², and the runtime factor applies Schlick's reflectance once).
    """

    method: str
    images: np.ndarray
    scales: np.ndarray
    grid: TexelGrid
    domain: str = "paper"
    w_range: np.ndarray | None = None
    meta: dict = dataclass_field(default_factory=dict)
    units: str = "relative"

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}")
        if self.units not in UNITS:
            raise ValueError(f"unknown units {self.units!r}; choose one of {', '.join(UNITS)}")
        if self.images.ndim != 4 or self.images.shape[1:] != (self.grid.size, self.grid.size, 3):
            raise ValueError(f"tables of shape {self.images.shape} do not fit a {self.grid.size}² grid")
        self.scales = np.asarray(self.scales, dtype=np.float64)
        self.meta = json.loads(json.dumps(self.meta))  # plain JSON types, as a table file holds them

    @classmethod
    def from_coefficients(cls, method, coefficients, grid, domain="paper", w_range=None, meta=None,
                          units: str = "relative") -> Tables:
        """Normalise float64 coefficients (L, G, G, 3) into stored images and scales."""
        coefficients = np.asarray(coefficients, dtype=np.float64)
        # max |c| as max(c.max(), −c.min()): no float64 temporary of the coefficients' size
        scales = np.maximum(coefficients.max(axis=(1, 2, 3)), -coefficients.min(axis=(1, 2, 3)))
        scales[scales == 0] = 1.0
        images = np.empty(coefficients.shape, np.float32)
        # Plane by plane: the bake's coefficients come channel-major, and one transposing pass over
        # all of them runs at a quarter of this speed.
        for table, scale in enumerate(scales):
            for c in range(coefficients.shape[-1]):
                np.divide(coefficients[table, ..., c], scale, out=images[table, ..., c], casting="same_kind")
        w_range = None if w_range is None else np.asarray(w_range, dtype=np.float32)
        return cls(method, images, scales, grid, domain, w_range, dict(meta or {}), units)

    @property
    def count(self) -> int:
        """L, the number of tables."""
        return len(self.images)

    def coefficients(self) -> np.ndarray:
        """float64 coefficients (L, G, G, 3) = images × scales."""
        return self.images.astype(np.float64) * self.scales[:, None, None, None]

    def nbytes(self, bytes_per_value: int = 4, L: int | None = None) -> int:
        """Texture memory of L tables (RGB) plus the domain image, at the given precision."""
        L = self.count if L is None else L
        texels = self.grid.size**2
        domain = 0 if self.w_range is None else texels * 2 * bytes_per_value
        return L * texels * 3 * bytes_per_value + domain

    def truncated(self, L: int) -> Tables:
        """The first L tables (Method M: the L-term series; Method B: powers below L)."""
        if not 1 <= L <= self.count:
            raise ValueError(f"L must be within 1…{self.count}, got {L}")
        return Tables(self.method, self.images[:L].copy(), self.scales[:L].copy(), self.grid, self.domain,
                      self.w_range, copy.deepcopy(self.meta), self.units)

    def w_bounds(self, s: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The Chebyshev interval [w_lo, w_hi] seen by a lookup at (s, t)."""
        if self.w_range is None:
            return np.full(np.shape(s), PAPER_W_RANGE[0]), np.full(np.shape(s), PAPER_W_RANGE[1])
        bounds = bilinear_lookup(self.w_range.astype(np.float64), s, t)
        return bounds[..., 0], bounds[..., 1]

    def series(self, u: np.ndarray, v: np.ndarray, w: np.ndarray, L: int | None = None) -> np.ndarray:
        """The unclamped table sum at lookup coordinates (u, v, w): shape (..., 3)."""
        L = self.count if L is None else L
        s = self.grid.texture_coordinate(u)
        t = self.grid.texture_coordinate(v)
        if self.method == "chebyshev":
            w_lo, w_hi = self.w_bounds(s, t)
            x = chebyshev_variable(w, w_lo, w_hi)
            basis = chebyshev_basis(x, L)
        else:
            basis = power_basis(0.5 * np.asarray(w, dtype=np.float64), L)
        total = np.zeros(np.shape(s) + (3,))
        for m in range(L):
            total += (self.scales[m] * basis[m])[..., None] * bilinear_lookup(self.images[m], s, t)
        return total

    def evaluate(self, wi: np.ndarray, wv: np.ndarray, L: int | None = None, f0: float = DEFAULT_F0) -> np.ndarray:
        """XYZ for direction pairs (..., 3), as the shaders compute it.

        Relative units: docs/MODEL.md §3. Physical tables: the reflected radiance per unit
        irradiance facing the light, f·(n·ωi) (§7), with the illuminant normalised to
        ∫ I ȳ dλ = 1.
        """
        wi = np.asarray(wi, dtype=np.float64)
        wv = np.asarray(wv, dtype=np.float64)
        u, v, w = lookup_coordinates(wi, wv)
        factor = shading_factor(wi, wv, f0, self.units)
        return factor[..., None] * np.maximum(self.series(u, v, w, L), 0.0)

    def texel_centre_series(self, L: int | None = None, w: float | np.ndarray = -2.0) -> np.ndarray:
        """The sum at every texel centre for one w: (G, G, 3), without interpolation."""
        L = self.count if L is None else L
        coeffs = self.coefficients()[:L]
        if self.method == "chebyshev":
            if self.w_range is None:
                w_lo, w_hi = PAPER_W_RANGE
            else:
                w_lo, w_hi = self.w_range[..., 0].astype(np.float64), self.w_range[..., 1].astype(np.float64)
            basis = chebyshev_basis(np.asarray(chebyshev_variable(w, w_lo, w_hi), dtype=np.float64), L)
        else:
            basis = power_basis(0.5 * np.asarray(w, dtype=np.float64), L)
        return sum(np.asarray(basis[m])[..., None] * coeffs[m] for m in range(L))


def chebyshev_variable(w, w_lo, w_hi) -> np.ndarray:
    """x = 2 (w − w_lo)/(w_hi − w_lo) − 1, clamped to [−1, 1] (the shaders' formula)."""
    return np.clip(2.0 * (w - w_lo) / np.maximum(np.subtract(w_hi, w_lo), 1e-12) - 1.0, -1.0, 1.0)


def chebyshev_basis(x: np.ndarray, L: int) -> list[np.ndarray]:
    """T_0…T_{L−1} at x by the three-term recurrence."""
    basis = [np.ones_like(x), x]
    for _ in range(2, L):
        basis.append(2.0 * x * basis[-1] - basis[-2])
    return basis[:L]


def power_basis(z: np.ndarray, L: int) -> list[np.ndarray]:
    """z^0…z^{L−1} with z = w/2 (Method B's stored basis)."""
    basis = [np.ones_like(z)]
    for _ in range(1, L):
        basis.append(basis[-1] * z)
    return basis
