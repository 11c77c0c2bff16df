"""The height-field type of docs/MODEL.md §1: heights in µm on a square-pixel grid, with its checks.

A :class:`HeightField` holds heights ``h[j, i]`` in µm on a square-pixel grid:
``Ny × Nx`` samples, pixel size ``dx`` µm, row ``j`` grows along +y, column ``i``
along +x, and sample ``(i, j)`` sits at ``x = (i − Nx/2)·dx``, ``y = (j − Ny/2)·dx``
(measured from the patch centre). Files are read by :mod:`.readers`, procedural
fields made by :mod:`.procedural`.

Every invalid field is a :class:`HeightFieldError` (a :class:`~.validation.InputError`)
whose message names the source; pixel sizes and height ranges follow the rules of
:mod:`.validation` (a field's range must keep its phases computable). Plausibility
problems (a height range over 10 µm, or pixels too coarse for visible light, whose
frequencies past Nyquist go dark) are :class:`HeightFieldWarning`.
"""
from __future__ import annotations

import hashlib
import math
import warnings
from dataclasses import dataclass

import numpy as np

from . import validation

#: Shortest wavelength of the visible spectrum used by the Nyquist check (µm).
NYQUIST_LAMBDA_MIN_UM = validation.SHORTEST_WAVELENGTH_UM
#: Longest wavelength of the visible spectrum (µm), for the coverage message.
LAMBDA_MAX_UM = 0.78
#: Height ranges above this (µm) trigger a "nm entered as µm?" warning.
MAX_PLAUSIBLE_RANGE_UM = 10.0
#: Smallest accepted number of pixels along either side.
MIN_SIDE_PX = validation.FIELD_SIZE_RANGE_PX[0]


class HeightFieldError(validation.InputError):
    """A height field could not be loaded or is invalid (message names the source)."""


class HeightFieldWarning(UserWarning):
    """A height field loaded, but looks implausible for visible-light diffraction."""


def check_heights(heights: np.ndarray, source: str) -> None:
    """Raise HeightFieldError unless ``heights`` is 2-D, large enough, finite and spans a finite range."""
    if heights.ndim != 2:
        raise HeightFieldError(
            f"{source}: height field must be 2-D, got {heights.ndim}-D array of shape "
            f"{heights.shape}")
    ny, nx = heights.shape
    if nx < MIN_SIDE_PX or ny < MIN_SIDE_PX:
        raise HeightFieldError(
            f"{source}: height field is {nx} × {ny} pixels; need at least "
            f"{MIN_SIDE_PX} pixels a side")
    bad = int(np.count_nonzero(~np.isfinite(heights)))
    if bad:
        raise HeightFieldError(
            f"{source}: {bad} of {heights.size} height samples are NaN or Inf")
    low, high = float(heights.min()), float(heights.max())
    if not math.isfinite(high - low):
        raise HeightFieldError(
            f"{source}: values span {low:.3g} … {high:.3g}, a range beyond float64's")



def centred_coordinates_um(nx: int, ny: int, pixel_size_um: float) -> tuple[np.ndarray, np.ndarray]:
    """``x_i = (i − Nx/2)·dx`` (shape (Nx,)) and ``y_j = (j − Ny/2)·dx`` (shape (Ny,)), in µm."""
    x = (np.arange(nx) - nx / 2.0) * pixel_size_um
    y = (np.arange(ny) - ny / 2.0) * pixel_size_um
    return x, y


def rescale_to_range(values: np.ndarray, height_um: float) -> np.ndarray:
    """Linear map min → 0, max → ``height_um`` (µm); a constant field becomes 0."""
    low, high = float(values.min()), float(values.max())
    if high > low:
        return (values - low) * (height_um / (high - low))
    return np.zeros_like(values)


@dataclass(frozen=True, eq=False)
class HeightField:
    """Heights ``h[j, i]`` in µm on a square grid of pixel size ``pixel_size_um``.

    ``heights_um`` is stored as a read-only C-contiguous float64 copy of shape
    ``(Ny, Nx)``; row j grows along +y, column i along +x (docs/MODEL.md §1).
    ``source`` is the file path or a description of the generator call.
    Instances compare by identity; compare :meth:`sha256` digests for content.
    """

    heights_um: np.ndarray
    pixel_size_um: float
    source: str = "<array>"

    def __post_init__(self) -> None:
        source = str(self.source)
        heights = np.array(self.heights_um, dtype=np.float64, order="C", copy=True)
        check_heights(heights, source)
        try:
            validation.check_height_range_um(float(heights.max() - heights.min()))
            validation.check_height_offset_um(float(heights.min()), float(heights.max()))
        except validation.InputError as exc:
            raise HeightFieldError(f"{source}: {exc}") from None
        dx = validation.check_pixel_size_um(self.pixel_size_um, f"{source}: pixel size", HeightFieldError)
        heights.flags.writeable = False
        object.__setattr__(self, "heights_um", heights)
        object.__setattr__(self, "pixel_size_um", dx)
        object.__setattr__(self, "source", source)

    @property
    def shape(self) -> tuple[int, int]:
        """``(Ny, Nx)``."""
        return self.heights_um.shape  # type: ignore[return-value]

    @property
    def nx(self) -> int:
        """Number of samples along x (columns)."""
        return int(self.heights_um.shape[1])

    @property
    def ny(self) -> int:
        """Number of samples along y (rows)."""
        return int(self.heights_um.shape[0])

    @property
    def size_um(self) -> tuple[float, float]:
        """Patch size ``(Lx, Ly) = (Nx·dx, Ny·dx)`` in µm."""
        return (self.nx * self.pixel_size_um, self.ny * self.pixel_size_um)

    @property
    def height_range_um(self) -> float:
        """Peak-to-valley height ``max − min`` in µm."""
        return float(self.heights_um.max() - self.heights_um.min())

    def coordinates_um(self) -> tuple[np.ndarray, np.ndarray]:
        """Sample coordinates ``x_i = (i − Nx/2)·dx`` and ``y_j = (j − Ny/2)·dx`` (µm)."""
        return centred_coordinates_um(self.nx, self.ny, self.pixel_size_um)

    def centred(self) -> np.ndarray:
        """Heights minus their mean (a new, writable float64 array)."""
        return self.heights_um - self.heights_um.mean()

    def sha256(self) -> str:
        """Hex SHA-256 of the float64 heights, the shape and the pixel size.

        Independent of ``source``, byte order and platform, so it identifies the
        field's content across runs (e.g. as a cache key for baked tables).
        """
        digest = hashlib.sha256()
        digest.update(b"chebdiff.HeightField.v1")
        digest.update(np.asarray(self.shape, dtype="<i8").tobytes())
        digest.update(np.asarray([self.pixel_size_um], dtype="<f8").tobytes())
        digest.update(np.ascontiguousarray(self.heights_um, dtype="<f8").tobytes())
        return digest.hexdigest()

    def validated(self, lambda_min_um: float = NYQUIST_LAMBDA_MIN_UM,
                  max_range_um: float = MAX_PLAUSIBLE_RANGE_UM) -> HeightField:
        """Re-check the field and warn about implausible values; return ``self``.

        Raises :class:`HeightFieldError` for the hard errors of ``__post_init__``.
        Emits :class:`HeightFieldWarning` when the height range exceeds
        ``max_range_um`` or when the Nyquist frequency ``1/(2·dx)`` is below
        ``2/lambda_min_um`` (the largest far-field frequency ``|u|/λ`` with
        ``|u| ≤ 2``).
        """
        check_heights(self.heights_um, self.source)
        validation.check_pixel_size_um(self.pixel_size_um, f"{self.source}: pixel size", HeightFieldError)
        for message in plausibility_warnings(self.height_range_um, self.pixel_size_um,
                                             lambda_min_um, max_range_um):
            warnings.warn(f"{self.source}: {message}", HeightFieldWarning, stacklevel=2)
        return self


def plausibility_warnings(height_range_um: float, pixel_size_um: float,
                          lambda_min_um: float = NYQUIST_LAMBDA_MIN_UM,
                          max_range_um: float = MAX_PLAUSIBLE_RANGE_UM) -> list[str]:
    """Return the plausibility warning messages (strings) for a field's scales."""
    messages = []
    if height_range_um > max_range_um:
        messages.append(
            f"height range {height_range_um:.4g} µm exceeds {max_range_um:g} µm "
            f"(looks like nm entered as µm?)")
    nyquist_per_um = 1.0 / (2.0 * pixel_size_um)
    needed_per_um = 2.0 / lambda_min_um
    if nyquist_per_um < needed_per_um:
        full_from_um = 4.0 * pixel_size_um  # λ/(2 dx) ≥ 2  ⇔  λ ≥ 4 dx
        if full_from_um <= LAMBDA_MAX_UM:
            coverage = (f"the whole hemisphere (|u| ≤ 2) is covered only for "
                        f"λ ≥ {full_from_um * 1e3:.0f} nm")
        else:
            coverage = (f"the whole hemisphere (|u| ≤ 2) is covered for no visible "
                        f"wavelength (needs λ ≥ {full_from_um * 1e3:.0f} nm)")
        messages.append(
            f"pixel size {pixel_size_um:.4g} µm is too coarse for visible light: the "
            f"Nyquist frequency 1/(2·dx) = {nyquist_per_um:.4g} µm⁻¹ is below "
            f"2/λmin = {needed_per_um:.4g} µm⁻¹ (λmin = {lambda_min_um * 1e3:.0f} nm); "
            f"table frequencies beyond Nyquist, i.e. |u| > λ/(2·dx), go dark; "
            f"{coverage}")
    return messages

