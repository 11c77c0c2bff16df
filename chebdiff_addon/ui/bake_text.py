"""The panels' and operators' lines about a bake's input: where a scan's scales come from, which
settings apply, byte sizes. Drawing reads them on every redraw, so none of them raises."""
from __future__ import annotations

import bpy

from ...precompute.readers import FileUnits
from ..bake.bake_settings import cached_file_units


def units_text(units: FileUnits, override: bool) -> str:
    """One short line: which of a scan's scales come from its file and which from the settings."""
    own = [text for text in (f"{units.pixel_size_um:.3g} µm pixels" if units.pixel_size_um is not None else "",
                             f"{units.height_range_um:.3g} µm range" if units.height == "absolute" else "") if text]
    if not own:
        return "The file has no units: Pixel Size and Height Range apply"
    if override:
        return f"Settings apply; the file has {', '.join(own)}"
    if len(own) == 2:
        return f"From the file: {', '.join(own)}"
    return f"From the file: {own[0]}; {'Height Range' if units.pixel_size_um is not None else 'Pixel Size'} applies"


def _panel_units(settings) -> FileUnits | str:
    """The file units of ``material.chebdiff``'s scan file, or why there are none ("" when no file is set)."""
    path = bpy.path.abspath(settings.filepath) if settings.filepath else ""
    if not path:
        return ""
    try:
        return cached_file_units(path)
    except Exception as exc:  # a panel's draw never raises
        return f"Cannot read the file: {str(exc).removeprefix(path + ': ')}"


def file_units_text(settings) -> str:
    """The panel's line on the scan file's units for ``material.chebdiff`` (cached by path and modification
    time; never raises), e.g. "From the file: 0.5 µm pixels, 0.245 µm range"."""
    units = _panel_units(settings)
    return units if isinstance(units, str) else units_text(units, settings.override_units)


def settings_in_use(settings) -> tuple[bool, bool]:
    """Whether the Pixel Size and the Height Range settings apply to ``material.chebdiff``'s next bake."""
    units = _panel_units(settings)
    if settings.source != 'FILE' or settings.override_units or isinstance(units, str):
        return True, True
    return units.pixel_size_um is None, units.height == "needs_scale"


def format_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} GiB"
