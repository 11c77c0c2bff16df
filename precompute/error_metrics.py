"""Error metrics of table methods against Method BR.

Every error here is measured on direction pairs (ωi, ωv):

- ``relative_error``: Euclidean |ΔXYZ| divided by a scale, by default the 99.5th
  percentile of the reference's Y over the same pairs (robust against the single
  specular peak, which would otherwise make every diffraction error look tiny);
- ``ciede2000``: colour-science's CIE 2000 ΔE between the Lab values of the two
  colours after they are shown as sRGB at a gain (XYZ × gain, clipped to the
  display's [0, 1]) — what a viewer sees of the slice images;
- the split of a table method's error into its two sources: the w-approximation
  (the series evaluated at texel centres against BR at the same snapped (u, v) and
  the true w, with the same factor C·(n·ωi)) and the (u, v) interpolation of the
  texel grid (the remainder);
- ``texel_centre_reference_xyz``: BR at every texel centre, the oracle for a
  table set's series without interpolation.

Colour conversion follows ARCHITECTURE.md: XYZ (equal-energy white) → linear sRGB
with a Bradford adaptation, a fixed 3×3 matrix.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import lookup_coordinates, shading_factor
from .reference import spectrum_sq
from .spectra import SpectralWeights
from .texgrid import TexelGrid

#: Percentile of the reference Y used as the error scale.
SCALE_PERCENTILE = 99.5
_WHITE_E = np.array([1.0 / 3.0, 1.0 / 3.0])
_WHITE_D65 = np.array([0.3127, 0.3290])


@dataclass(frozen=True)
class Summary:
    """Mean, 95th percentile and maximum of a set of non-negative errors."""

    mean: float
    p95: float
    max: float

    @classmethod
    def of(cls, values: np.ndarray) -> Summary:
        values = np.asarray(values, dtype=np.float64).ravel()
        if values.size == 0:
            return cls(0.0, 0.0, 0.0)
        return cls(float(values.mean()), float(np.percentile(values, 95.0)), float(values.max()))

    def as_dict(self, prefix: str) -> dict:
        return {f"{prefix}_mean": self.mean, f"{prefix}_p95": self.p95, f"{prefix}_max": self.max}


def reference_scale(reference_xyz: np.ndarray, percentile: float = SCALE_PERCENTILE) -> float:
    """The 99.5th percentile of the reference Y (floored so that a black reference gives 1e-300)."""
    y = np.asarray(reference_xyz)[..., 1].ravel()
    if y.size == 0:
        return 1.0
    return max(float(np.percentile(y, percentile)), 1e-300)


def relative_error(test_xyz: np.ndarray, reference_xyz: np.ndarray, scale: float | None = None) -> np.ndarray:
    """|test − reference| (Euclidean over XYZ) / scale, per pair."""
    scale = reference_scale(reference_xyz) if scale is None else scale
    return np.linalg.norm(np.asarray(test_xyz) - np.asarray(reference_xyz), axis=-1) / scale


# --------------------------------------------------------------------------
# Display colour
# --------------------------------------------------------------------------

def xyz_to_linear_srgb(xyz: np.ndarray) -> np.ndarray:
    """XYZ (E white) → linear sRGB (Bradford), unclipped."""
    import colour

    return colour.XYZ_to_RGB(np.asarray(xyz, dtype=np.float64), "sRGB", illuminant=_WHITE_E,
                             chromatic_adaptation_transform="Bradford")


def displayed_linear_srgb(xyz: np.ndarray, gain: float) -> np.ndarray:
    """What a display shows of XYZ × gain: linear sRGB clipped to [0, 1]."""
    return np.clip(xyz_to_linear_srgb(np.asarray(xyz) * gain), 0.0, 1.0)


def displayed_lab(xyz: np.ndarray, gain: float) -> np.ndarray:
    """CIE Lab (D65 white, sRGB's own) of the clipped display colour of XYZ × gain."""
    import colour

    rgb = displayed_linear_srgb(xyz, gain)
    xyz_d65 = colour.RGB_to_XYZ(rgb, "sRGB", illuminant=_WHITE_D65, chromatic_adaptation_transform=None)
    return colour.XYZ_to_Lab(xyz_d65, illuminant=_WHITE_D65)


def ciede2000(test_xyz: np.ndarray, reference_xyz: np.ndarray, gain: float) -> np.ndarray:
    """CIE 2000 ΔE between the displayed colours (sRGB-clipped at ``gain``), per pair."""
    import colour

    return np.asarray(colour.delta_E(displayed_lab(test_xyz, gain), displayed_lab(reference_xyz, gain),
                                     method="CIE 2000"))


# --------------------------------------------------------------------------
# Error sources: w-approximation and (u, v) interpolation
# --------------------------------------------------------------------------

def snap_to_texels(grid: TexelGrid, u: np.ndarray) -> np.ndarray:
    """The texel sample nearest (in texture space) to each u; |u| > E snaps to the edge."""
    s = grid.texture_coordinate(u)
    index = np.clip(np.rint(s * grid.size - 0.5).astype(np.intp), 0, grid.size - 1)
    return grid.samples()[index]


def snapped_coordinates(grid: TexelGrid, wi: np.ndarray, wv: np.ndarray):
    """(u_snapped, v_snapped, w) of direction pairs (..., 3), flattened."""
    u, v, w = lookup_coordinates(np.asarray(wi).reshape(-1, 3), np.asarray(wv).reshape(-1, 3))
    return snap_to_texels(grid, u), snap_to_texels(grid, v), w


def snapped_reference_xyz(heights_um, pixel_size_um, wi, wv, grid: TexelGrid, weights: SpectralWeights,
                          sigma_s_um: float | None = None, tiles: int | str = "auto") -> np.ndarray:
    """BR at the texel-snapped (u, v) and the true w, times the pair's true factor: (P, 3)."""
    wi = np.asarray(wi, dtype=np.float64).reshape(-1, 3)
    wv = np.asarray(wv, dtype=np.float64).reshape(-1, 3)
    factor = shading_factor(wi, wv)
    out = np.zeros((len(wi), 3))
    lit = factor > 0
    if lit.any():
        us, vs, w = snapped_coordinates(grid, wi[lit], wv[lit])
        s2 = spectrum_sq(heights_um, pixel_size_um, us, vs, w, weights.wavelengths_um, sigma_s_um, tiles=tiles)
        out[lit] = factor[lit, None] * (s2 @ weights.weights)
    return out


def snapped_table_xyz(tables, wi, wv, L: int | None = None) -> np.ndarray:
    """The tables' series at the texel-snapped (u, v) and the true w, times the true factor: (P, 3).

    Texel centres are exact samples of the bilinear filter, so this is the table
    method without its (u, v) interpolation error.
    """
    wi = np.asarray(wi, dtype=np.float64).reshape(-1, 3)
    wv = np.asarray(wv, dtype=np.float64).reshape(-1, 3)
    factor = shading_factor(wi, wv)
    us, vs, w = snapped_coordinates(tables.grid, wi, wv)
    return factor[:, None] * np.maximum(tables.series(us, vs, w, L), 0.0)


def table_error_split(tables, L, wi, wv, reference_xyz, snapped_reference, scale) -> dict:
    """Total, w-only and interpolation (total − w) relative errors of L tables on pairs."""
    test = tables.evaluate(np.asarray(wi).reshape(-1, 3), np.asarray(wv).reshape(-1, 3), L)
    total = relative_error(test, reference_xyz, scale)
    w_only = relative_error(snapped_table_xyz(tables, wi, wv, L), snapped_reference, scale)
    return {"test": test, "total": total, "w": w_only}


def texel_centre_reference_xyz(field, grid: TexelGrid, w_values, weights: SpectralWeights) -> np.ndarray:
    """BR's spectrally integrated XYZ (no factor C·n·ωi) at every texel centre and each w: (W, G, G, 3).

    What a table set's ``texel_centre_series`` approximates; rows run along v, as the tables' images.
    """
    samples = grid.samples()
    u, v = np.meshgrid(samples, samples)
    out = []
    for w in w_values:
        s2 = spectrum_sq(field.heights_um, field.pixel_size_um, u.ravel(), v.ravel(), np.full(u.size, float(w)),
                         weights.wavelengths_um)
        out.append((s2 @ weights.weights).reshape(grid.size, grid.size, 3))
    return np.stack(out)
