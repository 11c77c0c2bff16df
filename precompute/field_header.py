"""A height-field file's sample count from its header, without reading its pixels.

A 140 KB PNG may hold 12000² pixels; decoding it to learn that costs gigabytes and seconds. The memory
rule (:func:`.validation.check_field_memory`) needs only the count: PNG's IHDR chunk, TIFF's header through
tifffile, OpenEXR's data window with ``header_only``, the ``.npy`` header. Formats whose
size is in a text or tagged header (``.gwy``, ``.gsf``, plain text) are bounded by the file's size: at
least 4 bytes a sample for the binary ones, 2 (a digit and a separator) for text.
"""
from __future__ import annotations

import math
from pathlib import Path

#: Fewest bytes a sample takes in the formats read by size (float32 and up; one digit and a separator).
BYTES_PER_SAMPLE = {".gwy": 4, ".gsf": 4, ".txt": 2, ".asc": 2, ".csv": 2, ".dat": 2}


def _png_pixels(path: Path) -> int:
    """Width × height from the IHDR chunk, which the PNG standard puts first (Pillow would refuse a header
    beyond its decompression-bomb limit before saying the size)."""
    with open(path, "rb") as handle:
        head = handle.read(24)
    if head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        raise ValueError("not a PNG header")
    return int.from_bytes(head[16:20], "big") * int.from_bytes(head[20:24], "big")


def _tiff_pixels(path: Path) -> int:
    import tifffile

    with tifffile.TiffFile(path) as tif:
        series = tif.series[0]
        samples = series.shape[series.axes.index("S")] if "S" in series.axes else 1
        return math.prod(series.shape) // samples


def _exr_pixels(path: Path) -> int:
    import OpenEXR

    from .native import exr_call

    (x0, y0), (x1, y1) = exr_call(OpenEXR.File, str(path), header_only=True).header()["dataWindow"]
    return (int(x1) - int(x0) + 1) * (int(y1) - int(y0) + 1)


def _npy_pixels(path: Path) -> int:
    import numpy as np

    with open(path, "rb") as handle:
        major, _ = np.lib.format.read_magic(handle)
        read_header = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
        shape, _, _ = read_header(handle)
    return math.prod(shape)


_HEADERS = {".png": _png_pixels, ".tif": _tiff_pixels, ".tiff": _tiff_pixels, ".exr": _exr_pixels,
            ".npy": _npy_pixels}


def field_pixels(path) -> int | None:
    """The samples the height-field file ``path`` holds (an upper bound for the formats read by size); None
    when it cannot tell (a damaged header, an unknown format: the reader then names the problem)."""
    path = Path(path)
    extension = path.suffix.lower()
    try:
        if extension in _HEADERS:
            return int(_HEADERS[extension](path))
        if extension in BYTES_PER_SAMPLE:
            return path.stat().st_size // BYTES_PER_SAMPLE[extension]
    except Exception:  # a damaged header: the reader refuses the file with its own message
        return None
    return None
