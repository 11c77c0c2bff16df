"""What the add-on says about a height field's scales, in the artist's words.

The two measured snake skins of Dhillon et al. 2014 (Sunbeam, *Xenopeltis unicolor*, and Corn
snake, *Elaphe guttata*) come as 8-bit images with no scale: :func:`skin_preset` recognises them
by name, and the panel offers their measured scales. Their 0.1 µm pixels resolve every angle
only from 400 nm up, which the bake's plausibility check warns about (docs/MODEL.md §1: frequencies
past Nyquist go dark); losing only the deepest violet at the widest angles is no fault of the
scan, so it becomes one informational line (:func:`violet_note`).
"""
from __future__ import annotations

import os

from ...precompute import heightfield as hf

#: Height Range of a new material (µm): the Sunbeam snake's measured scales.
DEFAULT_HEIGHT_UM = 0.44
#: The measured snake skins of Dhillon et al. 2014 by a word of their file names: (name, pixel size µm,
#: height range µm). Their 8-bit images record no scale; these are the thesis scripts' values
#: (``../shared/data/README.md``).
SKIN_PRESETS = {
    "xenopeltis_unicolor": ("Sunbeam Snake", 0.1, 0.44),
    "elaphe_guttata": ("Corn Snake", 0.1, 0.375),
}
#: A pixel size that resolves every angle from this wavelength up (µm, λ = 4·dx) is only noted,
#: not warned about: the deepest violet fades at the widest angles, which no one sees.
VIOLET_NOTE_UM = 0.45


def skin_preset(path: str) -> tuple[str, float, float] | None:
    """(name, pixel size µm, height range µm) of a measured snake skin's scan file, or None."""
    stem = os.path.basename(path).lower()
    return next((preset for word, preset in SKIN_PRESETS.items() if word in stem), None)


def violet_note(pixel_size_um: float) -> str:
    """One informational line for pixels that resolve every angle only from 4·dx on, when that is violet."""
    from_um = 4.0 * pixel_size_um
    if from_um <= hf.NYQUIST_LAMBDA_MIN_UM or from_um > VIOLET_NOTE_UM:
        return ""
    return f"{pixel_size_um:.3g} µm pixels: violet below {from_um * 1e3:.0f} nm fades at the widest angles"


def split_notes(field: hf.HeightField, messages: list[str]) -> tuple[list[str], list[str]]:
    """(warnings, notes): the "too coarse for visible light" warning becomes :func:`violet_note`
    where only the deepest violet is lost."""
    note = violet_note(field.pixel_size_um)
    if not note:
        return messages, []
    return [m for m in messages if "too coarse for visible light" not in m], [note]
