"""BRDF slices like the paper's Figures 3–4: normal incidence, views over the hemisphere.

A slice is an image whose pixel (row, col) is the view direction
(sin θv cos φv, sin θv sin φv) on the unit disc, row 0 at +y; the light comes
straight down the normal, or from a fixed oblique direction (``incidence_deg``,
``azimuth_deg``: :func:`.geometry.slice_view_grid`). Colours are XYZ in relative units × a gain, shown in
sRGB (colour-science, E white balanced to D65 by Bradford), clipped to [0, 1].
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .geometry import DEFAULT_F0, slice_view_grid
from .reference import reference_xyz
from .spectra import spectral_weights

#: The gain (RU) the paper shows its BRDF slices at (Figures 3–4; docs/MODEL.md §3).
PAPER_SLICE_GAIN_RU = 4000.0


def reference_slice_xyz(field, size: int, illuminant: str = "E", f0: float = DEFAULT_F0,
                        sigma_s_um: float | None = None, tiles: int | str = "auto", *, incidence_deg: float = 0.0,
                        azimuth_deg: float = 90.0) -> np.ndarray:
    """Method BR slice: XYZ of shape (size, size, 3); 0 outside the disc."""
    wi, wv, inside = slice_view_grid(size, incidence_deg, azimuth_deg)
    xyz = np.zeros((size, size, 3))
    xyz[inside] = reference_xyz(field.heights_um, field.pixel_size_um, wi[inside], wv[inside],
                                spectral_weights(illuminant), f0, sigma_s_um, tiles=tiles)
    return xyz


def tables_slice_xyz(tables, size: int, L: int | None = None, f0: float = DEFAULT_F0, *,
                     incidence_deg: float = 0.0, azimuth_deg: float = 90.0) -> np.ndarray:
    """The same slice through lookup tables (what a shader shows)."""
    wi, wv, inside = slice_view_grid(size, incidence_deg, azimuth_deg)
    xyz = np.zeros((size, size, 3))
    xyz[inside] = tables.evaluate(wi[inside], wv[inside], L=L, f0=f0)
    return xyz


def xyz_to_srgb(xyz: np.ndarray) -> np.ndarray:
    """Linear XYZ (E white) → display sRGB in [0, 1] (clipped), through colour-science."""
    import colour

    white_e = np.array([1.0 / 3.0, 1.0 / 3.0])
    rgb = colour.XYZ_to_RGB(xyz, "sRGB", illuminant=white_e, chromatic_adaptation_transform="Bradford",
                            apply_cctf_encoding=False)
    return colour.cctf_encoding(np.clip(rgb, 0.0, 1.0), function="sRGB")


def srgb_image(xyz: np.ndarray, gain: float) -> np.ndarray:
    """uint8 RGB image of XYZ × gain."""
    return np.round(xyz_to_srgb(np.asarray(xyz) * gain) * 255.0).astype(np.uint8)


def save_png(image: np.ndarray, path: str | Path, colors: int | None = None) -> Path:
    """Write an 8-bit image (H, W[, C]) as PNG, whatever the name ends in; returns the path.

    ``colors``: store an RGB image with an adaptive palette of that many colours (no
    dithering), which halves the file of a slice.
    """
    from PIL import Image

    path = Path(path)
    picture = Image.fromarray(image)
    if colors is not None and picture.mode == "RGB":
        picture = picture.quantize(colors=colors, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    picture.save(path, format="PNG", optimize=colors is not None)
    return path
