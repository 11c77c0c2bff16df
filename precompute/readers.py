"""Height-field files: PNG, TIFF, OpenEXR, ``.npy``, Gwyddion ``.gwy``/``.gsf``, plain-text AFM matrices.

:func:`load_heightfield` reads one file into a :class:`~.heightfield.HeightField`;
:func:`load_named_heightfield` also takes ``builtin:NAME`` for a field of
:data:`.procedural.BUILTIN_FIELDS` (the command line's and the report's source).

Orientation of files
--------------------
Image-like files (``.png``, ``.tif``/``.tiff``, ``.exr``, ``.gwy``, ``.gsf``
and the plain-text matrices ``.txt``/``.asc``/``.csv``/``.dat``) store the *top*
row as displayed first. docs/MODEL.md §1 puts ``j = 0`` at the *bottom* row as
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
else the first channel in name order that is not alpha, with a warning
(alpha alone is refused). Multi-page TIFFs are rejected (not 2-D).

:func:`file_units` reports a file's own lateral scale and height units without
loading it into a field, so a front end can show them and use them unless the
user overrides them.

Every load error is a :class:`~.heightfield.HeightFieldError` whose message
names the file. The format libraries (Pillow, tifffile, OpenEXR, gwyfile) are
imported only when a file of theirs is read.
"""
from __future__ import annotations

import math
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from .field_header import field_pixels
from .heightfield import (
    MIN_SIDE_PX,
    HeightField,
    HeightFieldError,
    HeightFieldWarning,
    check_heights,
    rescale_to_range,
)
from .native import exr_call
from .procedural import BUILTIN_PREFIX, builtin_field
from .validation import InputError, check_field_memory, check_height_um, check_pixel_size_um

#: File extensions :func:`load_heightfield` reads (lower case, with the dot).
SUPPORTED_EXTENSIONS: tuple[str, ...] = (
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
    integer_max: float | None = None
    size_um: tuple[float, float] | None = None
    z_to_um: float | None = None
    z_unit: str = ""
    flip: bool = True


def _shorten(text: str, limit: int = 120) -> str:
    """``text`` cut to ``limit`` characters (library messages can be huge)."""
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _length_unit_to_um(unit: str) -> float | None:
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


def _integer_max(dtype: np.dtype) -> float | None:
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
        integer_max: float | None = 1.0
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

    exr = exr_call(OpenEXR.File, str(path), separate_channels=True)
    channels = exr.channels()
    if not channels:
        raise HeightFieldError(f"{path}: EXR file has no channels")
    name = next((n for n in ("Y", "R") if n in channels), None)
    if name is None:
        colours = [n for n in sorted(channels) if n.rsplit(".", 1)[-1] != "A"]
        if not colours:
            names = ", ".join(sorted(channels))
            raise HeightFieldError(f"{path}: EXR file has no Y or R channel, only alpha ({names}); an alpha mask is "
                                   f"no height field: store the heights as Y or R")
        name = colours[0]
        warnings.warn(f"{path}: EXR file has no Y or R channel; heights read from channel {name}",
                      HeightFieldWarning, stacklevel=2)
    values = np.asarray(channels[name].pixels)
    return _RawField(values=values.astype(np.float64))


def _read_npy(path: Path) -> _RawField:
    values = np.load(path, allow_pickle=False)
    if not (np.issubdtype(values.dtype, np.number) or values.dtype == np.bool_) \
            or np.iscomplexobj(values):
        raise HeightFieldError(f"{path}: .npy dtype {values.dtype} is not real numeric")
    return _RawField(values=values.astype(np.float64), flip=False)


def _square_pixel_size_um(source: str, size_um: tuple[float, float],
                          shape: tuple[int, int]) -> float:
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


def _z_scale(unit: str) -> tuple[float | None, str]:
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
    decimal_comma = (any(";" in text_line for _, text_line in data_lines)
                     and not any("." in text_line for _, text_line in data_lines))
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


_READERS: dict[str, Callable[[Path], _RawField]] = {
    ".png": _read_png, ".tif": _read_tiff, ".tiff": _read_tiff, ".exr": _read_exr,
    ".npy": _read_npy, ".gwy": _read_gwy, ".gsf": _read_gsf,
    ".txt": _read_text, ".asc": _read_text, ".csv": _read_text, ".dat": _read_text,
}



def _scale_to_um(raw: _RawField, height_um: float | None, source: str) -> np.ndarray:
    """Apply the module's height-scaling rules to a reader's values."""
    values = raw.values
    if raw.integer_max is not None:
        if height_um is None:
            raise HeightFieldError(
                f"{source}: integer image (full scale {raw.integer_max:g}) needs height_um, "
                f"the height in µm of full white")
        return values * (height_um / raw.integer_max)
    if height_um is not None:
        return rescale_to_range(values, height_um)
    if raw.z_to_um is None:
        return values
    if not math.isfinite(raw.z_to_um):
        raise HeightFieldError(
            f"{source}: z unit {raw.z_unit!r} is not a length; pass height_um to rescale")
    return values * raw.z_to_um


def load_heightfield(path: str | Path, pixel_size_um: float | None = None,
                     height_um: float | None = None) -> HeightField:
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
        pixel_size_um = check_pixel_size_um(pixel_size_um, f"{source}: pixel size", HeightFieldError)
    try:
        height_um = check_height_um(height_um, "height_um")
    except InputError as exc:
        raise HeightFieldError(f"{source}: {exc}") from None
    raw = _read_raw(path)
    heights = _scale_to_um(raw, height_um, source)
    if raw.flip:
        heights = np.flipud(heights)
    if pixel_size_um is None and raw.size_um is not None:
        pixel_size_um = _square_pixel_size_um(source, raw.size_um, raw.values.shape)
    if pixel_size_um is None:
        raise HeightFieldError(
            f"{source}: the file does not record its pixel size; pass pixel_size_um")
    return HeightField(heights, pixel_size_um, source).validated()


def _read_raw(path: Path) -> _RawField:
    """The reader's values and scales of a supported file, checked (2-D, large enough, finite), after the
    memory its size needs (from its header) is found available."""
    source = str(path)
    extension = path.suffix.lower()
    reader: Callable[[Path], _RawField] | None = _READERS.get(extension)
    if reader is None:
        raise HeightFieldError(
            f"{source}: unsupported file extension {path.suffix or '(none)'!r}; supported: "
            f"{', '.join(SUPPORTED_EXTENSIONS)}")
    if not path.exists():
        raise HeightFieldError(f"{source}: file not found")
    if not path.is_file():
        raise HeightFieldError(f"{source}: not a regular file")
    try:
        check_field_memory(field_pixels(path), source)
    except InputError as exc:
        raise HeightFieldError(str(exc)) from None
    try:
        raw = reader(path)
    except HeightFieldError:
        raise
    except Exception as exc:  # any library failure: corrupt, truncated, wrong type
        raise HeightFieldError(
            f"{source}: cannot read {extension} file (corrupt, truncated or not that "
            f"format): {type(exc).__name__}: {_shorten(str(exc))}") from exc
    check_heights(raw.values, source)
    return raw


@dataclass(frozen=True)
class FileUnits:
    """A height-field file's own units, as :func:`load_heightfield` uses them when nothing overrides them.

    ``pixel_size_um``: the lateral scale the file records (None: it records none, a pixel size is needed).
    ``height``: "absolute" when the values are heights — converted from the file's z unit, or µm as they
    are for float data without one — and "needs_scale" for integer images and non-length z units, which
    need a height (full scale or range) in µm. ``z_unit``: the file's z unit ("" when it has none).
    ``shape``: (Ny, Nx). ``height_range_um``: the peak-to-valley range in µm ("absolute" only, else None).
    """

    pixel_size_um: float | None
    height: Literal["absolute", "needs_scale"]
    z_unit: str
    shape: tuple[int, int]
    height_range_um: float | None


def file_units(path: str | Path) -> FileUnits:
    """The units ``path`` carries itself, read without baking; :class:`HeightFieldError` as loading would.

    A front end shows them and uses them unless the user overrides them; the values it uses go through
    :func:`.validation.check_pixel_size_um` and :func:`.validation.check_height_range_um` like any other.
    """
    path = Path(path)
    if path.suffix.lower() == ".png" and path.is_file():
        return _png_units(path)
    raw = _read_raw(path)
    shape = (int(raw.values.shape[0]), int(raw.values.shape[1]))
    pixel = None if raw.size_um is None else _square_pixel_size_um(str(path), raw.size_um, shape)
    scale = 1.0 if raw.z_to_um is None else raw.z_to_um
    if raw.integer_max is not None or not math.isfinite(scale):
        return FileUnits(pixel, "needs_scale", raw.z_unit, shape, None)
    return FileUnits(pixel, "absolute", raw.z_unit, shape, float(np.ptp(raw.values)) * scale)



def _png_units(path: Path) -> FileUnits:
    """A PNG's units from its chunks alone: its samples are integers, which always need a height. The chunks
    are checked whole (Pillow's verify: every CRC and the end) and the memory its size needs, but no pixel is
    decoded: a panel showing a 140 KB PNG of 12000² pixels would take seconds and gigabytes."""
    from PIL import Image

    try:
        check_field_memory(field_pixels(path), str(path))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)  # the memory rule decides
            with Image.open(path) as image:
                nx, ny = image.size
                image.verify()
    except InputError as exc:
        raise HeightFieldError(str(exc)) from None
    except Exception as exc:  # corrupt, truncated, not a PNG
        raise HeightFieldError(f"{path}: cannot read .png file (corrupt, truncated or not that format): "
                               f"{type(exc).__name__}: {_shorten(str(exc))}") from exc
    if min(nx, ny) < MIN_SIDE_PX:  # as check_heights says it of the pixels
        raise HeightFieldError(f"{path}: height field is {nx} × {ny} pixels; need at least {MIN_SIDE_PX} pixels a side")
    return FileUnits(None, "needs_scale", "", (ny, nx), None)


def load_named_heightfield(name: str, pixel_size_um: float | None = None,
                           height_um: float | None = None) -> HeightField:
    """The height field a command line names: a file (:func:`load_heightfield`) or ``builtin:NAME``.

    For ``builtin:NAME`` (:func:`.procedural.builtin_field`, 256² pixels) ``pixel_size_um``
    defaults to 0.1 µm and ``height_um`` to the field's own height scale.
    """
    if not name.startswith(BUILTIN_PREFIX):
        return load_heightfield(name, pixel_size_um=pixel_size_um, height_um=height_um)
    key = name[len(BUILTIN_PREFIX):]
    if pixel_size_um is None:
        return builtin_field(key, height_um=height_um)
    return builtin_field(key, pixel_size_um=pixel_size_um, height_um=height_um)
