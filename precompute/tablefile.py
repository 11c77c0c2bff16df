"""One OpenEXR file per table set: every table as float32 channels plus metadata.

Channels ``T{m:02d}.X/Y/Z`` hold table m (the stored, normalised values), and
``domain.lo/hi`` the per-texel w interval when the tables have one. Image rows are
written top-down as EXR expects, so the file shows v = +2 at the top, as Blender
would display it. A string attribute ``chebdiff`` holds JSON: the format version,
method, grid, domain, per-table scales (exact float64 repr) and the provenance of
:func:`tables.provenance`.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from .native import exr_call
from .outputs import replacing
from .table_schema import check_table_description
from .tables import Tables
from .texgrid import TexelGrid
from .validation import InputError

FORMAT_VERSION = 1
ATTRIBUTE = "chebdiff"


class TableFileError(InputError):
    """A table file that cannot be used; the message names the file."""


def channel_name(m: int, component: str) -> str:
    return f"T{m:02d}.{component}"


def save_tables(tables: Tables, path: str | Path) -> Path:
    """Write ``tables`` to ``path`` (an .exr), replaced atomically: any failure, Ctrl-C included, leaves
    ``path`` as it was and no partial file."""
    import OpenEXR

    path = Path(path)
    if not (np.isfinite(tables.images).all() and np.isfinite(tables.scales).all()):
        raise TableFileError(f"{path}: refusing to write tables that hold NaN or Inf values")
    if tables.w_range is not None and not np.isfinite(tables.w_range).all():
        raise TableFileError(f"{path}: refusing to write a w domain that holds NaN or Inf values")
    channels = {}
    for m in range(tables.count):
        for c, name in enumerate("XYZ"):
            channels[channel_name(m, name)] = np.ascontiguousarray(np.flipud(tables.images[m, :, :, c]), np.float32)
    if tables.w_range is not None:
        channels["domain.lo"] = np.ascontiguousarray(np.flipud(tables.w_range[..., 0]), np.float32)
        channels["domain.hi"] = np.ascontiguousarray(np.flipud(tables.w_range[..., 1]), np.float32)
    description = {
        "format_version": FORMAT_VERSION,
        "method": tables.method,
        "L": tables.count,
        "grid_half_count": tables.grid.half_count,
        "grid_exponent": tables.grid.exponent,
        "grid_extent": tables.grid.extent,
        "domain": tables.domain,
        "units": tables.units,
        "scales": [float(s) for s in tables.scales],
        "meta": tables.meta,
    }
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        ATTRIBUTE: json.dumps(description),
    }
    with replacing(path) as partial:
        try:
            exr_call(OpenEXR.File(header, channels).write, str(partial))
        except RuntimeError as exc:  # the OpenEXR binding's only error type
            raise TableFileError(f"{path}: cannot write the table file ({exc})") from exc
    return path


def load_tables(path: str | Path) -> Tables:
    """Read tables written by :func:`save_tables`, all or nothing; clear errors for anything else.

    The whole record is checked before anything is built: the metadata
    (:func:`.table_schema.check_table_description`), its L and grid against the channels, and the values
    (finite texels within [−1, 1], an ordered w domain).
    """
    import OpenEXR

    path = Path(path)
    if path.is_dir():
        raise TableFileError(f"{path}: is a folder, not a table file")
    if not path.is_file():
        raise TableFileError(f"{path}: no such table file")
    try:
        exr = exr_call(OpenEXR.File, str(path), separate_channels=True)
        header = exr.header()
        channels = exr.channels()
    except Exception as exc:  # the OpenEXR binding raises bare RuntimeErrors
        raise TableFileError(f"{path}: not a readable OpenEXR file ({exc})") from exc
    if ATTRIBUTE not in header:
        raise TableFileError(f"{path}: an OpenEXR file, but not chebdiff tables (no '{ATTRIBUTE}' attribute)")
    try:
        description = json.loads(header[ATTRIBUTE])
        version = int(description["format_version"])
    except (ValueError, KeyError, TypeError, RecursionError) as exc:  # RecursionError: JSON nested too deep
        raise TableFileError(f"{path}: the '{ATTRIBUTE}' metadata is damaged ({exc})") from exc
    if version > FORMAT_VERSION:
        raise TableFileError(
            f"{path}: table format version {version} is newer than this chebdiff understands "
            f"({FORMAT_VERSION}); update chebdiff to read it"
        )
    try:
        layout = check_table_description(description)
        pixels = {name: np.asarray(channel.pixels) for name, channel in channels.items()}
        _check_channels(pixels, layout, description.get("domain", "paper"))
        grid = TexelGrid(layout.half_count, layout.exponent, layout.extent)
        images = np.empty((layout.count, grid.size, grid.size, 3), dtype=np.float32)
        for m in range(layout.count):
            for c, name in enumerate("XYZ"):
                images[m, :, :, c] = np.flipud(pixels[channel_name(m, name)])
        w_range = None
        if "domain.lo" in pixels:
            w_range = np.stack([np.flipud(pixels[f"domain.{b}"]) for b in ("lo", "hi")], axis=-1).astype(np.float32)
        _check_values(images, w_range)
        return Tables(description["method"], images, np.asarray(layout.scales, dtype=np.float64), grid,
                      description["domain"], w_range, layout.meta, description.get("units", "relative"))
    except InputError as exc:
        raise TableFileError(f"{path}: {exc}") from None
    except (KeyError, ValueError, TypeError) as exc:
        raise TableFileError(f"{path}: tables are incomplete or inconsistent ({exc})") from exc


def _check_channels(pixels: dict, layout, domain: str) -> None:
    """The channels hold exactly L tables of (2N+1)² texels, and the w domain when the tables have one."""
    size = 2 * layout.half_count + 1
    indices = {int(match.group(1)) for name in pixels if (match := re.fullmatch(r"T(\d+)\.[XYZ]", name))}
    for m in range(layout.count):
        for component in "XYZ":
            if channel_name(m, component) not in pixels:
                raise InputError(f"channel {channel_name(m, component)} is missing (L = {layout.count})")
    if indices != set(range(layout.count)):
        raise InputError(f"the file holds {len(indices)} tables' channels, but its metadata says L = {layout.count}")
    domain_channels = {"domain.lo", "domain.hi"} & set(pixels)
    if domain != "paper" and len(domain_channels) != 2:
        raise InputError(f"domain {domain!r} needs the channels domain.lo and domain.hi")
    if len(domain_channels) == 1:
        raise InputError(f"channel {next(iter(domain_channels))} has no partner")
    for name in [channel_name(m, c) for m in range(layout.count) for c in "XYZ"] + sorted(domain_channels):
        if pixels[name].shape != (size, size):
            raise InputError(f"channel {name} has shape {pixels[name].shape}, expected {(size, size)}")


def _check_values(images: np.ndarray, w_range: np.ndarray | None) -> None:
    """Finite texels within [−1, 1] (the scales, bounded by the schema, carry the magnitude) and a finite,
    ordered w domain."""
    if not np.isfinite(images).all():
        raise InputError("tables hold NaN or Inf values")
    if np.abs(images).max(initial=0.0) > 1.0 + 1e-6:
        raise InputError(f"texels reach {np.abs(images).max():.3g}; stored tables are normalised to [−1, 1]")
    if w_range is not None and not np.isfinite(w_range).all():
        raise InputError("the w domain holds NaN or Inf values")
    if w_range is not None and not (w_range[..., 0] <= w_range[..., 1]).all():
        raise InputError("the w domain is inverted (domain.lo above domain.hi) at some texels")
