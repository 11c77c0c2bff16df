"""The one schema of a table file's metadata (ARCHITECTURE.md, Table files), checked field by field.

Every reader of a table file (``info``, ``eval``, ``slice``, the add-on's Load Tables) goes through
:func:`check_table_description`, so a tampered or damaged record is refused with one line naming the
field, never a traceback and never a silently wrong table. NumPy-free, standard library only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .texgrid import U_MAX
from .validation import GRID_EXPONENT_RANGE, MAX_TABLES, InputError, _number, _whole

#: The methods and w domains a table file may hold (precompute.chebyshev.DOMAINS), and their units.
METHODS = tuple(MAX_TABLES)
DOMAINS = ("paper", "reachable", "scene")
UNITS = ("relative", "physical")
#: Largest per-table scale (the peak |coefficient|) a file may carry: a mirror reflecting into a cone of
#: 1 µrad peaks at 3e11 sr⁻¹, and the shader's sums of L such terms must stay far within float32.
MAX_SCALE = 1e12
#: Metadata numbers a table file's readers compute with (errorbound, storage).
NUMERIC_META = ("sample_error", "peak_Y")


@dataclass(frozen=True)
class TableLayout:
    """A table file's metadata, checked: the table count, the texel grid, the scales and the provenance."""

    count: int
    half_count: int
    exponent: float
    extent: float
    scales: tuple[float, ...]
    meta: dict


def _short(value, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _finite_numbers(values, name: str) -> tuple[float, ...]:
    if not isinstance(values, list) or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in values):
        raise InputError(f"{name} must be a list of numbers, got {_short(values)}")
    if not all(math.isfinite(v) for v in values):
        raise InputError(f"{name} holds NaN or Inf: {_short(values)}")
    return tuple(float(v) for v in values)


def _choice(description: dict, key: str, choices: tuple[str, ...], default: str) -> str:
    value = description.get(key, default)
    if value not in choices:
        raise InputError(f"{key} {_short(value)}: must be one of {', '.join(choices)}")
    return value


def _check_count(count, method: str) -> int:
    count = _whole(count, "L")
    if not 1 <= count <= MAX_TABLES[method]:
        raise InputError(f"L {count}: a {method} table file holds 1–{MAX_TABLES[method]} tables")
    if method == "taylor" and count % 2 == 0:
        raise InputError(f"L {count}: Taylor (Method B) tables come as 2N+1, an odd count")
    return count


def _check_scales(scales, count: int) -> tuple[float, ...]:
    scales = _finite_numbers(scales, "scales")
    if len(scales) != count:
        raise InputError(f"{len(scales)} scales for L = {count} tables")
    bad = [s for s in scales if not 0 < s <= MAX_SCALE]
    if bad:
        raise InputError(f"scale {bad[0]:g}: a table's scale is its peak |coefficient|, positive and at most "
                         f"{MAX_SCALE:g}")
    return scales


def _check_tiles(tiles) -> None:
    """``meta.tiles`` as :meth:`.coherence.Tiling.meta` writes it."""
    if not isinstance(tiles, dict):
        raise InputError(f"meta tiles {_short(tiles)}: not a JSON object")
    if tiles.get("mode") not in ("single", "ensemble"):
        raise InputError(f"meta tiles mode {_short(tiles.get('mode'))}: must be single or ensemble")
    count = _whole(tiles.get("count"), "meta tiles count")
    for key in ("per_axis", "size_px", "size_um"):
        pair = _finite_numbers(tiles.get(key), f"meta tiles {key}")
        if len(pair) != 2 or min(pair) <= 0:
            raise InputError(f"meta tiles {key} {_short(list(pair))}: must be two positive numbers")
    per_axis = tiles["per_axis"]
    if count < 1 or count != per_axis[0] * per_axis[1]:
        raise InputError(f"meta tiles count {count}: must be per_axis {per_axis[0]} × {per_axis[1]}")


def _check_meta(meta, count: int) -> dict:
    if not isinstance(meta, dict):
        raise InputError(f"meta is {type(meta).__name__}, not a JSON object")
    if "truncation_error_by_L" in meta:
        errors = _finite_numbers(meta["truncation_error_by_L"], "meta truncation_error_by_L")
        if any(e < 0 for e in errors):
            raise InputError(f"meta truncation_error_by_L holds negative errors: {_short(errors)}")
        if len(errors) < count:
            raise InputError(f"meta truncation_error_by_L holds {len(errors)} errors for L = {count} tables (one "
                             f"per L is needed)")
    for key in NUMERIC_META:
        if key in meta:
            number = meta[key]
            if isinstance(number, bool) or not isinstance(number, (int, float)) or not 0 <= number < math.inf:
                raise InputError(f"meta {key} {_short(number)}: must be a finite number ≥ 0")
    if "tiles" in meta:
        _check_tiles(meta["tiles"])
    return meta


def check_table_description(description) -> TableLayout:
    """The ``chebdiff`` metadata of a table file, every field checked; raises :class:`InputError`.

    method chebyshev or taylor; L a whole number within the method's :data:`.validation.MAX_TABLES`
    (Taylor: odd); grid_half_count ≥ 1; grid_exponent within :data:`.validation.GRID_EXPONENT_RANGE`;
    grid_extent in (0, 2]; domain and units known; L scales in (0, :data:`MAX_SCALE`]; meta a dict whose
    ``truncation_error_by_L`` (if any) holds at least L finite errors ≥ 0, whose :data:`NUMERIC_META` are finite
    numbers ≥ 0 and whose ``tiles`` (if any) are the coherence tiles. The channels are the file's business
    (:func:`.tablefile.load_tables` matches them against L and the grid).
    """
    if not isinstance(description, dict):
        raise InputError(f"the metadata is {type(description).__name__}, not a JSON object")
    try:
        count, half, exponent = description["L"], description["grid_half_count"], description["grid_exponent"]
        scales = description["scales"]
    except KeyError as exc:
        raise InputError(f"the metadata lacks {exc}") from None
    method = _choice(description, "method", METHODS, "chebyshev")
    _choice(description, "domain", DOMAINS, "paper")
    _choice(description, "units", UNITS, "relative")
    if method == "taylor" and description.get("domain", "paper") != "paper":
        raise InputError(f"domain {description['domain']}: Taylor (Method B) tables use the paper's w")
    count = _check_count(count, method)
    half = _whole(half, "grid_half_count")
    if half < 1:
        raise InputError(f"grid_half_count {half}: must be at least 1 (2N+1 ≥ 3 texels per axis)")
    exponent = _number(exponent, "grid_exponent")
    low, high = GRID_EXPONENT_RANGE
    if not low <= exponent <= high:
        raise InputError(f"grid_exponent {exponent:g}: must lie within {low:g}–{high:g} (u = E·(i/N)^p; the paper's "
                         f"p is 5)")
    extent = _number(description.get("grid_extent", U_MAX), "grid_extent")
    if not 0.0 < extent <= U_MAX:
        raise InputError(f"grid_extent {extent:g}: must lie in (0, {U_MAX:g}] (the largest |u| and |v| the grid "
                         f"covers; u² + v² ≤ 4)")
    scales = _check_scales(scales, count)
    meta = _check_meta(description.get("meta", {}), count)
    return TableLayout(count, half, exponent, extent, scales, meta)
