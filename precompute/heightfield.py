"""Surface height fields: loading from files, validation, procedural fields.

A :class:`HeightField` holds heights ``h[j, i]`` in µm on a square-pixel grid
(MODEL.md §1): ``Ny × Nx`` samples, pixel size ``dx`` µm, row ``j`` grows along
+y, column ``i`` along +x, and sample ``(i, j)`` sits at
``x = (i − Nx/2)·dx``, ``y = (j − Ny/2)·dx`` (measured from the patch centre).

Orientation of files
--------------------
Image-like files (``.png``, ``.tif``/``.tiff``, ``.exr``, ``.gwy``, ``.gsf``
and the plain-text matrices ``.txt``/``.asc``/``.csv``/``.dat``) store the *top*
row as displayed first. MODEL.md puts ``j = 0`` at the *bottom* row as
displayed (Blender's image convention), so their rows are flipped
(``np.flipud``): the top displayed row becomes ``h[-1]``. ``.npy`` arrays are
taken as ``h[j, i]`` directly, without a flip.

Height scaling
--------------
- Integer images (8/16-bit PNG, 8/16/32-bit TIFF) map 0 → 0 µm and the type's
  maximum (255, 65535, …) → ``height_um``, which is then required.
- Float data without units (float TIFF, EXR, ``.npy``, text without a
  ``Value units`` line, GSF without ``ZUnits``, GWY without a z unit) are µm
  as they are when ``height_um`` is None; when ``height_um`` is given they are
  rescaled linearly so that min → 0 and max → ``height_um`` (a constant field
  becomes 0 everywhere).
- Files with units (``.gwy``, ``.gsf``, text with ``Value units``) are
  converted to µm from their units; ``height_um``, if given, overrides them
  (rescale of the range as above). ``pixel_size_um``, if given, overrides the
  file's lateral scale; a file without one needs ``pixel_size_um``.

Colour images: the height is the Rec. 709 luminance
``0.2126 R + 0.7152 G + 0.0722 B`` of the stored code values (no gamma
decoding: a height map is data, not colour); a grey image saved as RGB
therefore reads back its grey value. Alpha is ignored; grey+alpha images use
the grey channel. Pillow reads 16-bit *colour* PNGs at 8 bits; save 16-bit
height maps as grey PNG or TIFF. EXR: channel ``Y`` if present, else ``R``,
else the first channel in name order. Multi-page TIFFs are rejected (not 2-D).

Every load error is a :class:`HeightFieldError` (a ``ValueError``) whose
message names the file; plausibility problems (a height range over 10 µm, or
pixels too coarse for visible light) are :class:`HeightFieldWarning`.
"""
from __future__ import annotations

import hashlib
import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Tuple, Union

import numpy as np

#: Shortest wavelength of the visible spectrum used by the Nyquist check (µm).
NYQUIST_LAMBDA_MIN_UM = 0.38
#: Longest wavelength of the visible spectrum (µm), for the coverage message.
LAMBDA_MAX_UM = 0.78
#: Height ranges above this (µm) trigger a "nm entered as µm?" warning.
MAX_PLAUSIBLE_RANGE_UM = 10.0
#: Smallest accepted number of pixels along either side.
MIN_SIDE_PX = 16

#: File extensions :func:`load_heightfield` reads (lower case, with the dot).
SUPPORTED_EXTENSIONS: Tuple[str, ...] = (
    ".png", ".tif", ".tiff", ".exr", ".npy", ".gwy", ".gsf",
    ".txt", ".asc", ".csv", ".dat",
)

_REC709_LUMA = np.array([0.2126, 0.7152, 0.0722])

# Length units -> µm. Gwyddion stores base SI units ("m"); the prefixed forms
# appear in text exports and hand-written GSF headers.
_LENGTH_UNIT_TO_UM = {
    "m": 1e6, "cm": 1e4, "mm": 1e3, "um": 1.0, "µm": 1.0, "μm": 1.0,
    "micron": 1.0, "microns": 1.0, "nm": 1e-3, "pm": 1e-6,
    "å": 1e-4, "angstrom": 1e-4, "a": 1e-4,
}

SizePx = Union[int, Tuple[int, int]]


class HeightFieldError(ValueError):
    """A height field could not be loaded or is invalid (message names the source)."""


class HeightFieldWarning(UserWarning):
    """A height field loaded, but looks implausible for visible-light diffraction."""


# --------------------------------------------------------------------------
# The HeightField container
# --------------------------------------------------------------------------

def _check_heights(heights: np.ndarray, source: str) -> None:
    """Raise HeightFieldError unless ``heights`` is 2-D, large enough and finite."""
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


def _check_pixel_size(pixel_size_um: float, source: str) -> float:
    """Return ``pixel_size_um`` as float; raise unless it is finite and > 0."""
    try:
        dx = float(pixel_size_um)
    except (TypeError, ValueError):
        raise HeightFieldError(
            f"{source}: pixel size must be a number, got {pixel_size_um!r}") from None
    if not math.isfinite(dx) or dx <= 0.0:
        raise HeightFieldError(
            f"{source}: pixel size must be positive and finite, got {dx!r} µm")
    return dx


@dataclass(frozen=True, eq=False)
class HeightField:
    """Heights ``h[j, i]`` in µm on a square grid of pixel size ``pixel_size_um``.

    ``heights_um`` is stored as a read-only C-contiguous float64 copy of shape
    ``(Ny, Nx)``; row j grows along +y, column i along +x (MODEL.md §1).
    ``source`` is the file path or a description of the generator call.
    Instances compare by identity; compare :meth:`sha256` digests for content.
    """

    heights_um: np.ndarray
    pixel_size_um: float
    source: str = "<array>"

    def __post_init__(self) -> None:
        source = str(self.source)
        heights = np.array(self.heights_um, dtype=np.float64, order="C", copy=True)
        _check_heights(heights, source)
        dx = _check_pixel_size(self.pixel_size_um, source)
        heights.flags.writeable = False
        object.__setattr__(self, "heights_um", heights)
        object.__setattr__(self, "pixel_size_um", dx)
        object.__setattr__(self, "source", source)

    @property
    def shape(self) -> Tuple[int, int]:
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
    def size_um(self) -> Tuple[float, float]:
        """Patch size ``(Lx, Ly) = (Nx·dx, Ny·dx)`` in µm."""
        return (self.nx * self.pixel_size_um, self.ny * self.pixel_size_um)

    @property
    def height_range_um(self) -> float:
        """Peak-to-valley height ``max − min`` in µm."""
        return float(self.heights_um.max() - self.heights_um.min())

    def coordinates_um(self) -> Tuple[np.ndarray, np.ndarray]:
        """Sample coordinates ``x_i = (i − Nx/2)·dx`` and ``y_j = (j − Ny/2)·dx`` (µm)."""
        return _centred_coordinates_um(self.nx, self.ny, self.pixel_size_um)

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
                  max_range_um: float = MAX_PLAUSIBLE_RANGE_UM) -> "HeightField":
        """Re-check the field and warn about implausible values; return ``self``.

        Raises :class:`HeightFieldError` for the hard errors of ``__post_init__``.
        Emits :class:`HeightFieldWarning` when the height range exceeds
        ``max_range_um`` or when the Nyquist frequency ``1/(2·dx)`` is below
        ``2/lambda_min_um`` (the largest far-field frequency ``|u|/λ`` with
        ``|u| ≤ 2``).
        """
        _check_heights(self.heights_um, self.source)
        _check_pixel_size(self.pixel_size_um, self.source)
        for message in plausibility_warnings(self.height_range_um, self.pixel_size_um,
                                             lambda_min_um, max_range_um):
            warnings.warn(f"{self.source}: {message}", HeightFieldWarning, stacklevel=2)
        return self


def plausibility_warnings(height_range_um: float, pixel_size_um: float,
                          lambda_min_um: float = NYQUIST_LAMBDA_MIN_UM,
                          max_range_um: float = MAX_PLAUSIBLE_RANGE_UM) -> list:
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


# --------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class _RawField:
    """What a format reader returns, before scaling and flipping.

    ``values``: 2-D (or wrong-shaped, checked later) numeric array, top row
    first if ``flip``. ``integer_max``: full-scale code value for integer
    images (None for float data). ``size_um`` (physical ``(width, height)``
    in µm) and ``z_to_um``: the file's own scales, None where it has none
    (``z_to_um`` is NaN for a non-length z unit). ``z_unit``: the file's z
    unit string, for messages ("" when unitless).
    """

    values: np.ndarray
    integer_max: Optional[float] = None
    size_um: Optional[Tuple[float, float]] = None
    z_to_um: Optional[float] = None
    z_unit: str = ""
    flip: bool = True


def _shorten(text: str, limit: int = 120) -> str:
    """``text`` cut to ``limit`` characters (library messages can be huge)."""
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _length_unit_to_um(unit: str) -> Optional[float]:
    """µm per ``unit`` for a length unit string, or None if it is not a length."""
    key = unit.strip().replace("\u00b5", "µ").lower()
    return _LENGTH_UNIT_TO_UM.get(key)


def _luminance(values: np.ndarray) -> np.ndarray:
    """Collapse a trailing channel axis: Rec. 709 luminance of RGB, else channel 0."""
    if values.ndim != 3:
        return values
    if values.shape[-1] >= 3:
        return np.tensordot(values[..., :3].astype(np.float64), _REC709_LUMA, axes=1)
    return values[..., 0]


def _integer_max(dtype: np.dtype) -> Optional[float]:
    """Full-scale value of an integer (or bool) dtype; None for float dtypes."""
    if dtype == np.bool_:
        return 1.0
    if np.issubdtype(dtype, np.integer):
        return float(np.iinfo(dtype).max)
    return None


def _read_png(path: Path) -> _RawField:
    from PIL import Image

    with Image.open(path) as image:
        image.load()
        mode = image.mode
        if mode in ("P", "PA", "CMYK", "YCbCr", "LAB", "HSV"):
            image = image.convert("RGBA" if "A" in mode else "RGB")
            mode = image.mode
        values = np.asarray(image)
    if mode == "1":
        integer_max: Optional[float] = 1.0
    elif mode.startswith("I;16") or mode == "I":
        # Pillow opens 16-bit grey PNGs as "I;16" or (older versions) "I".
        integer_max = 65535.0
    elif mode == "F":
        integer_max = None
    else:
        integer_max = 255.0
    values = _luminance(values)
    return _RawField(values=values.astype(np.float64), integer_max=integer_max)


def _read_tiff(path: Path) -> _RawField:
    import tifffile

    with tifffile.TiffFile(path) as tif:
        series = tif.series[0]
        values = series.asarray()
        axes = series.axes
    if "S" in axes and values.ndim == len(axes):
        values = np.moveaxis(values, axes.index("S"), -1)
    integer_max = _integer_max(values.dtype)
    if np.iscomplexobj(values):
        raise HeightFieldError(f"{path}: complex TIFF data is not a height field")
    if values.ndim == 3 and "S" not in axes:
        raise HeightFieldError(
            f"{path}: TIFF holds {values.shape[0]} pages/planes (shape {values.shape}); "
            f"need a single 2-D image")
    values = _luminance(values)
    return _RawField(values=values.astype(np.float64), integer_max=integer_max)


def _read_exr(path: Path) -> _RawField:
    import OpenEXR

    exr = OpenEXR.File(str(path), separate_channels=True)
    channels = exr.channels()
    if not channels:
        raise HeightFieldError(f"{path}: EXR file has no channels")
    for name in ("Y", "R"):
        if name in channels:
            break
    else:
        name = sorted(channels)[0]
    values = np.asarray(channels[name].pixels)
    return _RawField(values=values.astype(np.float64))


def _read_npy(path: Path) -> _RawField:
    values = np.load(path, allow_pickle=False)
    if not (np.issubdtype(values.dtype, np.number) or values.dtype == np.bool_) \
            or np.iscomplexobj(values):
        raise HeightFieldError(f"{path}: .npy dtype {values.dtype} is not real numeric")
    return _RawField(values=values.astype(np.float64), flip=False)


def _square_pixel_size_um(source: str, size_um: Tuple[float, float],
                          shape: Tuple[int, int]) -> float:
    """Pixel size from the physical patch size ``(width, height)`` and the
    array shape ``(Ny, Nx)``; raise on non-square pixels."""
    (width_um, height_um), (ny, nx) = size_um, shape
    dx, dy = width_um / nx, height_um / ny
    if not (math.isfinite(dx) and math.isfinite(dy)) or dx <= 0 or dy <= 0:
        raise HeightFieldError(
            f"{source}: physical size {width_um!r} × {height_um!r} µm gives an invalid "
            f"pixel size")
    if abs(dx - dy) > 1e-3 * max(dx, dy):
        raise HeightFieldError(
            f"{source}: pixels are not square (dx = {dx:.6g} µm, dy = {dy:.6g} µm); "
            f"resample the field or pass pixel_size_um to override")
    return dx


def _z_scale(unit: str) -> Tuple[Optional[float], str]:
    """(µm per z unit or None when unitless, unit). Non-length units give NaN."""
    unit = (unit or "").strip()
    if not unit:
        return None, ""
    factor = _length_unit_to_um(unit)
    return (float("nan") if factor is None else factor), unit


def _read_gwy(path: Path) -> _RawField:
    import gwyfile
    from gwyfile.objects import GwyDataField

    obj = gwyfile.load(str(path))
    if isinstance(obj, GwyDataField):
        field = obj
    else:
        keys = sorted((int(m.group(1)), k) for k in obj.keys()
                      if (m := re.fullmatch(r"/(\d+)/data", str(k)))
                      and isinstance(obj[k], GwyDataField))
        if not keys:
            raise HeightFieldError(f"{path}: .gwy file contains no data field (channel)")
        field = obj[keys[0][1]]
    values = np.asarray(field.data, dtype=np.float64)
    ny, nx = values.shape

    def unit_of(key: str) -> str:
        unit = field.get(key)
        return "" if unit is None else str(unit.get("unitstr", "") or "")

    size_um = None
    xy_factor = _length_unit_to_um(unit_of("si_unit_xy"))
    if xy_factor is not None and field.xreal and field.yreal:
        size_um = (float(field.xreal) * xy_factor, float(field.yreal) * xy_factor)
    z_to_um, z_unit = _z_scale(unit_of("si_unit_z"))
    return _RawField(values=values, size_um=size_um, z_to_um=z_to_um,
                     z_unit=z_unit)


_GSF_MAGIC = b"Gwyddion Simple Field 1.0"


def _read_gsf(path: Path) -> _RawField:
    """Gwyddion Simple Field: text header, 1–4 NULs to a multiple of 4, float32 LE."""
    blob = path.read_bytes()
    if not blob.startswith(_GSF_MAGIC):
        raise HeightFieldError(f"{path}: not a Gwyddion Simple Field (bad magic line)")
    header_len = blob.find(b"\0")
    if header_len < 0:
        raise HeightFieldError(f"{path}: GSF header is not terminated by NUL padding")
    header = {}
    for line in blob[:header_len].decode("utf-8", errors="replace").splitlines()[1:]:
        if "=" in line:
            key, _, value = line.partition("=")
            header[key.strip()] = value.strip()
    try:
        nx, ny = int(header["XRes"]), int(header["YRes"])
    except (KeyError, ValueError):
        raise HeightFieldError(f"{path}: GSF header lacks valid XRes/YRes") from None
    if nx <= 0 or ny <= 0:
        raise HeightFieldError(f"{path}: GSF header has XRes={nx}, YRes={ny}")
    offset = (header_len // 4 + 1) * 4
    expected = 4 * nx * ny
    found = len(blob) - offset
    if found != expected:
        raise HeightFieldError(
            f"{path}: GSF data is {found} bytes, expected {expected} "
            f"({nx} × {ny} float32){'; file truncated' if found < expected else ''}")
    values = np.frombuffer(blob, dtype="<f4", count=nx * ny, offset=offset)
    values = values.reshape(ny, nx).astype(np.float64)

    size_um = None
    xy_factor = _length_unit_to_um(header.get("XYUnits", ""))
    if xy_factor is not None and "XReal" in header:
        try:
            x_real = float(header["XReal"])
            y_real = float(header.get("YReal", x_real * ny / nx))
        except ValueError:
            raise HeightFieldError(f"{path}: GSF XReal/YReal are not numbers") from None
        size_um = (x_real * xy_factor, y_real * xy_factor)
    z_to_um, z_unit = _z_scale(header.get("ZUnits", ""))
    return _RawField(values=values, size_um=size_um, z_to_um=z_to_um,
                     z_unit=z_unit)


_TEXT_SIZE_RE = re.compile(
    r"^#\s*(width|height)\s*:\s*([-+]?[0-9]*[.,]?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(\S*)",
    re.IGNORECASE)
_TEXT_ZUNIT_RE = re.compile(r"^#\s*value\s+units?\s*:\s*(\S*)", re.IGNORECASE)
_TEXT_SPLIT_RE = re.compile(r"[\s,;]+")


def _read_text(path: Path) -> _RawField:
    """Plain-text matrix (AFM export); '#' lines are comments, Gwyddion keys parsed."""
    blob = path.read_bytes()
    try:
        text = blob.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = blob.decode("latin-1")  # e.g. 'µ' as 0xB5
    sizes_um = {}
    z_unit = None
    data_lines = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            if m := _TEXT_SIZE_RE.match(stripped):
                factor = _length_unit_to_um(m.group(3) or "")
                if factor is not None:
                    sizes_um[m.group(1).lower()] = float(m.group(2).replace(",", ".")) * factor
            elif m := _TEXT_ZUNIT_RE.match(stripped):
                z_unit = m.group(1)
            continue
        data_lines.append((number, stripped))
    if not data_lines:
        raise HeightFieldError(f"{path}: text file contains no data rows")
    # "1,5;2,5" style (decimal comma, semicolon separator): only when no '.' at all.
    decimal_comma = (any(";" in l for _, l in data_lines)
                     and not any("." in l for _, l in data_lines))
    rows = []
    for number, line in data_lines:
        if decimal_comma:
            line = line.replace(",", ".")
        tokens = [t for t in _TEXT_SPLIT_RE.split(line) if t]
        try:
            rows.append([float(t) for t in tokens])
        except ValueError as exc:
            raise HeightFieldError(
                f"{path}: line {number} is not numeric ({_shorten(str(exc))})") from None
        if len(rows[-1]) != len(rows[0]):
            raise HeightFieldError(
                f"{path}: line {number} has {len(rows[-1])} values, expected "
                f"{len(rows[0])} (ragged matrix)")
    values = np.asarray(rows, dtype=np.float64)
    ny, nx = values.shape
    size_um = None
    if "width" in sizes_um:
        size_um = (sizes_um["width"], sizes_um.get("height", sizes_um["width"] * ny / nx))
    z_to_um, z_unit = _z_scale(z_unit or "")
    return _RawField(values=values, size_um=size_um, z_to_um=z_to_um,
                     z_unit=z_unit)


_READERS: dict = {
    ".png": _read_png, ".tif": _read_tiff, ".tiff": _read_tiff, ".exr": _read_exr,
    ".npy": _read_npy, ".gwy": _read_gwy, ".gsf": _read_gsf,
    ".txt": _read_text, ".asc": _read_text, ".csv": _read_text, ".dat": _read_text,
}


def _rescale_range(values: np.ndarray, height_um: float) -> np.ndarray:
    """Linear map min → 0, max → ``height_um``; a constant field becomes 0."""
    low, high = float(values.min()), float(values.max())
    if high > low:
        return (values - low) * (height_um / (high - low))
    return np.zeros_like(values)


def _scale_to_um(raw: _RawField, height_um: Optional[float], source: str) -> np.ndarray:
    """Apply the module's height-scaling rules to a reader's values."""
    values = raw.values
    if raw.integer_max is not None:
        if height_um is None:
            raise HeightFieldError(
                f"{source}: integer image (full scale {raw.integer_max:g}) needs height_um, "
                f"the height in µm of full white")
        return values * (height_um / raw.integer_max)
    if height_um is not None:
        return _rescale_range(values, height_um)
    if raw.z_to_um is None:
        return values
    if not math.isfinite(raw.z_to_um):
        raise HeightFieldError(
            f"{source}: z unit {raw.z_unit!r} is not a length; pass height_um to rescale")
    return values * raw.z_to_um


def load_heightfield(path: Union[str, Path], pixel_size_um: Optional[float] = None,
                     height_um: Optional[float] = None) -> HeightField:
    """Load a height field from ``path`` (format chosen by the extension).

    Parameters
    ----------
    path
        One of :data:`SUPPORTED_EXTENSIONS` (case-insensitive).
    pixel_size_um
        Pixel size in µm; required unless the file records its lateral scale
        (``.gwy``, ``.gsf``, text with ``# Width:``), which it then overrides.
    height_um
        Integer images: height of full scale (required). Other data: if given,
        the heights are rescaled so that min → 0 and max → ``height_um``.

    Returns a :class:`HeightField` (rows flipped for image-like files, see the
    module docstring), after :meth:`HeightField.validated`, which may emit
    :class:`HeightFieldWarning`. Raises :class:`HeightFieldError` naming the
    file for every problem.
    """
    path = Path(path)
    source = str(path)
    if pixel_size_um is not None:
        pixel_size_um = _check_pixel_size(pixel_size_um, source)
    if height_um is not None:
        try:
            height_um = float(height_um)
        except (TypeError, ValueError):
            raise HeightFieldError(
                f"{source}: height_um must be a number, got {height_um!r}") from None
        if not math.isfinite(height_um) or height_um < 0:
            raise HeightFieldError(
                f"{source}: height_um must be finite and ≥ 0, got {height_um!r}")
    extension = path.suffix.lower()
    reader: Optional[Callable[[Path], _RawField]] = _READERS.get(extension)
    if reader is None:
        raise HeightFieldError(
            f"{source}: unsupported file extension {path.suffix or '(none)'!r}; supported: "
            f"{', '.join(SUPPORTED_EXTENSIONS)}")
    if not path.exists():
        raise HeightFieldError(f"{source}: file not found")
    if not path.is_file():
        raise HeightFieldError(f"{source}: not a regular file")
    try:
        raw = reader(path)
    except HeightFieldError:
        raise
    except Exception as exc:  # any library failure: corrupt, truncated, wrong type
        raise HeightFieldError(
            f"{source}: cannot read {extension} file (corrupt, truncated or not that "
            f"format): {type(exc).__name__}: {_shorten(str(exc))}") from exc
    _check_heights(raw.values, source)
    heights = _scale_to_um(raw, height_um, source)
    if raw.flip:
        heights = np.flipud(heights)
    if pixel_size_um is None and raw.size_um is not None:
        pixel_size_um = _square_pixel_size_um(source, raw.size_um, raw.values.shape)
    if pixel_size_um is None:
        raise HeightFieldError(
            f"{source}: the file does not record its pixel size; pass pixel_size_um")
    return HeightField(heights, pixel_size_um, source).validated()


# --------------------------------------------------------------------------
# Procedural fields
# --------------------------------------------------------------------------

def _parse_size_px(size_px: SizePx) -> Tuple[int, int]:
    """``(Nx, Ny)`` from an int (square) or a 2-sequence ``(Nx, Ny)``."""
    if isinstance(size_px, (int, np.integer)) and not isinstance(size_px, bool):
        return int(size_px), int(size_px)
    try:
        nx, ny = size_px  # type: ignore[misc]
    except (TypeError, ValueError):
        raise ValueError(f"size_px must be an int or (Nx, Ny), got {size_px!r}") from None
    if any(isinstance(n, bool) or int(n) != n for n in (nx, ny)):
        raise ValueError(f"size_px must hold integers, got {size_px!r}")
    return int(nx), int(ny)


def _centred_coordinates_um(nx: int, ny: int, pixel_size_um: float
                            ) -> Tuple[np.ndarray, np.ndarray]:
    """``x_i = (i − Nx/2)·dx`` (shape (Nx,)) and ``y_j = (j − Ny/2)·dx`` (shape (Ny,))."""
    x = (np.arange(nx) - nx / 2.0) * pixel_size_um
    y = (np.arange(ny) - ny / 2.0) * pixel_size_um
    return x, y


def _along_um(nx: int, ny: int, pixel_size_um: float, angle_deg: float) -> np.ndarray:
    """Coordinate along the direction at ``angle_deg`` from +x (towards +y), shape (Ny, Nx)."""
    x, y = _centred_coordinates_um(nx, ny, pixel_size_um)
    theta = math.radians(angle_deg)
    c, s = math.cos(theta), math.sin(theta)
    if angle_deg % 360 == 0:  # keep the exact coordinates for the unrotated case
        c, s = 1.0, 0.0
    return c * x[None, :] + s * y[:, None]


def _resolve_period_um(nx: int, pixel_size_um: float, period_um: Optional[float],
                       periods: Optional[float]) -> float:
    """Period from ``period_um`` or from ``periods`` whole periods across ``Lx``."""
    if (period_um is None) == (periods is None):
        raise ValueError("give exactly one of period_um and periods")
    if periods is not None:
        if not periods > 0:
            raise ValueError(f"periods must be > 0, got {periods!r}")
        period_um = nx * pixel_size_um / periods
    if not (math.isfinite(period_um) and period_um > 0):
        raise ValueError(f"period_um must be positive and finite, got {period_um!r}")
    return float(period_um)


def sinusoidal_grating(size_px: SizePx, pixel_size_um: float,
                       period_um: Optional[float] = None, amplitude_um: float = 0.1,
                       angle_deg: float = 0.0, *, periods: Optional[float] = None
                       ) -> HeightField:
    """``h = a·sin(2π x'/d)``, ``x' = x cos θ + y sin θ``, x, y from the patch centre.

    Give either ``period_um`` (d) or ``periods``: the number of whole periods
    across the patch width ``Lx = Nx·dx`` (then ``d = Lx/periods``). With a
    whole number of periods along x (and ``angle_deg = 0``) the field is
    periodic across the patch, the case of MODEL.md's Jacobi–Anger oracle; with
    ``period_um`` that holds when ``Nx·dx`` is a multiple of d.
    """
    nx, ny = _parse_size_px(size_px)
    dx = _check_pixel_size(pixel_size_um, "sinusoidal_grating")
    d = _resolve_period_um(nx, dx, period_um, periods)
    if not (math.isfinite(amplitude_um) and amplitude_um >= 0):
        raise ValueError(f"amplitude_um must be finite and ≥ 0, got {amplitude_um!r}")
    heights = amplitude_um * np.sin(2.0 * np.pi * _along_um(nx, ny, dx, angle_deg) / d)
    source = (f"sinusoidal_grating(size_px=({nx}, {ny}), pixel_size_um={dx:g}, "
              f"period_um={d:g}, amplitude_um={amplitude_um:g}, angle_deg={angle_deg:g})")
    return HeightField(heights, dx, source)


def blazed_grating(size_px: SizePx, pixel_size_um: float,
                   period_um: Optional[float] = None, depth_um: float = 0.1,
                   angle_deg: float = 0.0, *, periods: Optional[float] = None
                   ) -> HeightField:
    """Sawtooth ``h = depth·frac(x'/d)``: facets rise along +x' then drop by ``depth``.

    ``x'`` as in :func:`sinusoidal_grating`; a facet starts (h = 0) at the
    patch centre. Heights lie in ``[0, depth_um)``. By MODEL.md oracle 2 it
    throws its light towards −x.
    """
    nx, ny = _parse_size_px(size_px)
    dx = _check_pixel_size(pixel_size_um, "blazed_grating")
    d = _resolve_period_um(nx, dx, period_um, periods)
    if not (math.isfinite(depth_um) and depth_um >= 0):
        raise ValueError(f"depth_um must be finite and ≥ 0, got {depth_um!r}")
    t = _along_um(nx, ny, dx, angle_deg) / d
    fraction = np.clip(t - np.floor(t + 1e-9), 0.0, 1.0)  # snap round-off at facet starts
    source = (f"blazed_grating(size_px=({nx}, {ny}), pixel_size_um={dx:g}, "
              f"period_um={d:g}, depth_um={depth_um:g}, angle_deg={angle_deg:g})")
    return HeightField(depth_um * fraction, dx, source)


def periodic_gaussian_filter(values: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur of a periodic array (std ``sigma_px`` pixels), exact in Fourier space.

    NumPy only, so the add-on's built-in field needs no SciPy.
    """
    fy = np.fft.fftfreq(values.shape[0])[:, None]
    fx = np.fft.rfftfreq(values.shape[1])[None, :]
    transfer = np.exp(-2.0 * (np.pi * sigma_px) ** 2 * (fx * fx + fy * fy))
    return np.fft.irfft2(np.fft.rfft2(values) * transfer, s=values.shape)


def _smoothstep(t: np.ndarray) -> np.ndarray:
    """Cubic smoothstep of t clipped to [0, 1]."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def finger_nanostructure(size_px: SizePx = 256, pixel_size_um: float = 0.1,
                         ridge_spacing_um: float = 1.2, height_um: float = 0.3,
                         seed: int = 0, *, ridge_axis: str = "y") -> HeightField:
    """Quasi-periodic finger-like ridges resembling snake-skin nanostructure.

    The patch is cut into bands across the ridges' length (each band about
    2.5 spacings long, jittered); in every band, rounded ridges ("fingers")
    run along ``ridge_axis`` at a jittered spacing of about
    ``ridge_spacing_um`` with a small random tilt, each with its own start,
    end (ending short of the band so that seams appear), height and a gentle
    rise towards its tip, and the result is smoothed slightly. The field is
    periodic across the patch (the band and ridge counts are whole numbers),
    deterministic for a ``seed``, and spans exactly ``[0, height_um]``.

    ``ridge_axis="y"`` (default): ridges elongated along y, stacked along x.
    ``"x"`` swaps the roles (the measured Xenopeltis sample in
    ``shared/data`` has its fingers along x). A faint smoothed roughness (4 %
    of the ridge height) breaks the regularity. Vectorised: a 256² field takes
    a few tens of milliseconds.
    """
    nx, ny = _parse_size_px(size_px)
    dx = _check_pixel_size(pixel_size_um, "finger_nanostructure")
    if not (math.isfinite(ridge_spacing_um) and ridge_spacing_um > 0):
        raise ValueError(f"ridge_spacing_um must be > 0, got {ridge_spacing_um!r}")
    if not (math.isfinite(height_um) and height_um >= 0):
        raise ValueError(f"height_um must be finite and ≥ 0, got {height_um!r}")
    if ridge_axis not in ("x", "y"):
        raise ValueError(f"ridge_axis must be 'x' or 'y', got {ridge_axis!r}")
    rng = np.random.default_rng(seed)

    # a: along the ridges, b: across them (stacking direction).
    n_a, n_b = (ny, nx) if ridge_axis == "y" else (nx, ny)
    length_a, length_b = n_a * dx, n_b * dx
    a = (np.arange(n_a) + 0.5) * dx
    b = (np.arange(n_b) + 0.5) * dx

    # Bands along a, ~2.5 spacings long, tiling the patch periodically.
    n_bands = max(1, int(round(length_a / (2.5 * ridge_spacing_um))))
    band_len = rng.uniform(0.75, 1.25, n_bands)
    band_len *= length_a / band_len.sum()
    band_start = np.concatenate(([0.0], np.cumsum(band_len)[:-1]))
    shift = rng.uniform(0.0, length_a)
    a_rel = np.mod(a - shift, length_a)
    band = np.clip(np.searchsorted(band_start, a_rel, side="right") - 1, 0, n_bands - 1)
    t_um = a_rel - band_start[band]                 # position inside the band, (n_a,)

    # Ridges across b: a whole number per patch so that the field is periodic.
    n_ridges = max(1, int(round(length_b / ridge_spacing_um)))
    spacing = length_b / n_ridges
    phase = rng.uniform(0.0, 1.0, n_bands)          # per-band offset, in spacings
    jitter = np.clip(rng.normal(0.0, 0.08, (n_bands, n_ridges)), -0.2, 0.2)
    tilt = np.clip(rng.normal(0.0, 0.03, (n_bands, n_ridges)), -0.06, 0.06)  # per spacing
    start_um = rng.uniform(0.0, 0.2, (n_bands, n_ridges)) * spacing
    end_short_um = rng.uniform(0.05, 0.45, (n_bands, n_ridges)) * spacing
    peak = rng.uniform(0.75, 1.0, (n_bands, n_ridges))
    half_width = 0.42                                # ridge half-width, in spacings
    tip_round_um = 0.3 * spacing

    b_rel = b[None, :] / spacing - phase[band][:, None]   # (n_a, n_b), in spacings
    k0 = np.floor(b_rel).astype(np.int64)
    t = t_um[:, None]
    lengths = band_len[band][:, None]
    heights = np.zeros((n_a, n_b))
    for k in (k0, k0 + 1):
        idx = (band[:, None], np.mod(k, n_ridges))
        centre = k + jitter[idx] + tilt[idx] * (t / spacing)
        across = np.abs(b_rel - centre) / half_width
        profile = _smoothstep((1.0 - across) / 0.7)           # rounded, flat-topped
        s0, s1 = start_um[idx], lengths - end_short_um[idx]
        ends = _smoothstep((t - s0) / tip_round_um) * _smoothstep((s1 - t) / tip_round_um)
        rise = 0.55 + 0.45 * np.clip((t - s0) / np.maximum(s1 - s0, 1e-12), 0.0, 1.0)
        heights = np.maximum(heights, peak[idx] * profile * ends * rise)
    roughness = rng.standard_normal((n_a, n_b))
    roughness = periodic_gaussian_filter(roughness, sigma_px=0.1 * spacing / dx)
    roughness *= 0.04 / max(float(roughness.std()), 1e-12)
    heights = periodic_gaussian_filter(heights + roughness, sigma_px=0.06 * spacing / dx)
    if ridge_axis == "x":
        heights = heights.T                          # (n_a, n_b) = (Nx, Ny) -> (Ny, Nx)
    heights = _rescale_range(heights, height_um)
    source = (f"finger_nanostructure(size_px=({nx}, {ny}), pixel_size_um={dx:g}, "
              f"ridge_spacing_um={ridge_spacing_um:g}, height_um={height_um:g}, "
              f"seed={seed}, ridge_axis={ridge_axis!r})")
    return HeightField(heights, dx, source)


def random_field(size_px: SizePx, pixel_size_um: float, correlation_length_um: float,
                 rms_height_um: float, seed: int = 0) -> HeightField:
    """Gaussian random field with Gaussian autocorrelation, zero mean, exact RMS.

    White noise is filtered in Fourier space so that the autocorrelation is
    ``rms² · exp(−r²/ℓ²)`` (ℓ = ``correlation_length_um``: the lag at which
    it falls to 1/e), i.e. power spectrum ``∝ exp(−π² ℓ² f²)``. The result is
    periodic across the patch, mean-subtracted and scaled so that its sample
    RMS is exactly ``rms_height_um``. Deterministic for a ``seed``.
    """
    nx, ny = _parse_size_px(size_px)
    dx = _check_pixel_size(pixel_size_um, "random_field")
    if not (math.isfinite(correlation_length_um) and correlation_length_um > 0):
        raise ValueError(f"correlation_length_um must be > 0, got {correlation_length_um!r}")
    if not (math.isfinite(rms_height_um) and rms_height_um >= 0):
        raise ValueError(f"rms_height_um must be finite and ≥ 0, got {rms_height_um!r}")
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((ny, nx))
    fx = np.fft.fftfreq(nx, d=dx)
    fy = np.fft.fftfreq(ny, d=dx)
    f2 = fx[None, :] ** 2 + fy[:, None] ** 2
    amplitude = np.exp(-0.5 * np.pi ** 2 * correlation_length_um ** 2 * f2)
    heights = np.fft.ifft2(np.fft.fft2(noise) * amplitude).real
    heights -= heights.mean()
    rms = float(np.sqrt(np.mean(heights ** 2)))
    heights = heights * (rms_height_um / rms) if rms > 0 else np.zeros_like(heights)
    source = (f"random_field(size_px=({nx}, {ny}), pixel_size_um={dx:g}, "
              f"correlation_length_um={correlation_length_um:g}, "
              f"rms_height_um={rms_height_um:g}, seed={seed})")
    return HeightField(heights, dx, source)
