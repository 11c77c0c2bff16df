"""What a bake reads, checked before any work starts: the snapshot of ``material.chebdiff`` (plain
values, safe in the worker thread), the height field's scales and the file-units cache, and the height
field itself.

Runs on the main thread (it reads ``bpy`` and files); :mod:`.bake_worker` takes the snapshot into the thread.
"""
from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field as dataclass_field

import bpy

# Only what registering needs is imported here: the bake code (SciPy through
# precompute.gridspectrum, colour-science through precompute.spectra) loads when a bake,
# a file load or a report needs it (tests/blender/test_scene_fit.py checks sys.modules).
from ...precompute import heightfield as hf, validation
from ...precompute.procedural import builtin_field
from ...precompute.readers import FileUnits, file_units, load_heightfield
from ..shading import table_images
from . import field_notes

MAX_CHEBYSHEV_L = validation.MAX_TABLES["chebyshev"]

#: The material's tables hold the physical BRDF (docs/MODEL.md §7); RU tables are for the paper's comparisons.
UNITS = "physical"


class BakeError(Exception):
    """A bake that cannot start or finish; the message is meant for the user."""


#: What a refusal calls each setting: the panel's labels (the batch command names its flags instead).
LABELS = {"filepath": "Scan File", "pixel_size_um": "Pixel Size", "height_um": "Height Range",
          "builtin_size_px": "Structure Samples", "max_L": "Highest Quality", "resolution": "Table Resolution",
          "illuminant": "Light Spectrum"}


@dataclass(frozen=True)
class BakeSettings:
    """A snapshot of ``material.chebdiff`` for a bake (plain values, safe in a thread)."""

    source: str = 'BUILTIN'
    filepath: str = ""
    override_units: bool = False
    pixel_size_um: float = 0.1
    height_um: float = field_notes.DEFAULT_HEIGHT_UM
    builtin_size_px: int = 256
    method: str = 'CHEBYSHEV'
    max_L: int = 4
    resolution: int = 251
    domain: str = 'PAPER'
    illuminant: str = "E"
    #: 0 = auto, 1 = one window, N = N coherence tiles along the shorter axis.
    tiles: int = 0
    #: domain SCENE: the fitted domain and its record (scene_analysis.SceneFit).
    scene_fit: object = dataclass_field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class FieldScales:
    """The scales a bake reads its height field with (µm): None keeps the file's own."""

    pixel_size_um: float | None
    height_um: float | None


#: readers.file_units by (path, modification time, size): the FileUnits or the refusal's message.
_FILE_UNITS: dict[tuple, FileUnits | str] = {}

_FILE_UNITS_KEPT = 16


def cached_file_units(path: str) -> FileUnits:
    """:func:`readers.file_units` of ``path``, cached until the file changes (the panel asks on every draw).

    Raises :class:`~precompute.heightfield.HeightFieldError` naming the file, as loading would.
    """
    try:
        stat = os.stat(path)
    except OSError:
        return file_units(path)  # says what is wrong with the path
    key = (path, stat.st_mtime_ns, stat.st_size)
    found = _FILE_UNITS.get(key)
    if found is None:
        try:
            found = file_units(path)
        except validation.InputError as exc:
            found = str(exc)
        if len(_FILE_UNITS) >= _FILE_UNITS_KEPT:
            _FILE_UNITS.clear()
        _FILE_UNITS[key] = found
    if isinstance(found, str):
        raise hf.HeightFieldError(found)
    return found


def field_scales(settings: BakeSettings, names: dict = LABELS) -> FieldScales:
    """The scales of the height field, checked: a file's own units unless ``override_units``; the Pixel Size
    setting where the file records no pixel size and the Height Range setting where its heights need a scale
    (integer images, non-length z units). Raises :class:`validation.InputError` naming the setting or file."""
    if settings.source != 'FILE':
        validation.check_field_size_px(settings.builtin_size_px, names["builtin_size_px"])
        return FieldScales(validation.check_pixel_size_um(settings.pixel_size_um, names["pixel_size_um"]),
                           validation.check_height_um(settings.height_um, names["height_um"]))
    if not settings.filepath:
        raise validation.InputError(f"{names['filepath']}: no height-field file chosen (Import Height Field, or use "
                                    f"the built-in field)")
    units = cached_file_units(settings.filepath)
    pixel = height = None
    if settings.override_units or units.pixel_size_um is None:
        pixel = validation.check_pixel_size_um(settings.pixel_size_um, names["pixel_size_um"])
    else:
        validation.check_pixel_size_um(units.pixel_size_um, f"{settings.filepath}: pixel size")
    if settings.override_units or units.height == "needs_scale":
        height = validation.check_height_um(settings.height_um, names["height_um"])
    else:
        validation.check_height_range_um(units.height_range_um, f"{settings.filepath}: height range")
    return FieldScales(pixel, height)


def check_settings(settings: BakeSettings, names: dict = LABELS) -> FieldScales:
    """Refuse, before any work starts, what the shared input rules (:mod:`precompute.validation`) refuse: the
    height field's file and scales, the table count and resolution (and the bake's memory), the illuminant.

    Raises :class:`BakeError` with one line naming the setting (``names``) or the file; returns the field's scales.
    """
    try:
        scales = field_scales(settings, names)
        method = settings.method.lower()
        validation.check_max_L(settings.max_L, method, names["max_L"])
        table_images.check_renderable(method, settings.max_L, method == "chebyshev" and settings.domain != 'PAPER',
                                       names["max_L"])
        validation.check_resolution(settings.resolution, method, settings.max_L, name=names["resolution"])
        validation.check_illuminant(settings.illuminant, names["illuminant"])
    except ValueError as exc:  # InputError, and a table count no shader renders
        raise BakeError(str(exc)) from None
    return scales


def settings_from_material(material: bpy.types.Material) -> BakeSettings:
    return snapshot(material.chebdiff)


def snapshot(s) -> BakeSettings:
    """The snapshot of ``material.chebdiff``, or of anything with its attributes (the batch command's values)."""
    illuminant = s.illuminant
    if illuminant == 'FILE':
        illuminant = bpy.path.abspath(s.illuminant_path) if s.illuminant_path else ""
    return BakeSettings(
        source=s.source,
        filepath=bpy.path.abspath(s.filepath) if s.filepath else "",
        override_units=bool(s.override_units),
        pixel_size_um=float(s.pixel_size_um),
        height_um=float(s.height_um),
        builtin_size_px=int(s.builtin_size_px),
        method=s.method,
        max_L=int(s.max_L),
        resolution=int(s.resolution),
        domain=s.domain,
        illuminant=illuminant,
        tiles=int(s.tiles),
    )


def load_field(settings: BakeSettings, names: dict = LABELS) -> tuple[hf.HeightField, list[str]]:
    """The height field and any plausibility warnings, after :func:`check_settings` (raises BakeError naming
    the setting or the file). A pixel size that loses only the deepest violet is no warning
    (:func:`.field_notes.split_notes`)."""
    scales = check_settings(settings, names)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", hf.HeightFieldWarning)
        try:
            if settings.source == 'FILE':
                field = load_heightfield(settings.filepath, pixel_size_um=scales.pixel_size_um,
                                         height_um=scales.height_um)
            else:
                field = builtin_field("finger", pixel_size_um=scales.pixel_size_um,
                                      size_px=settings.builtin_size_px, height_um=scales.height_um)
        except hf.HeightFieldError as exc:
            raise BakeError(str(exc)) from exc
        except (OSError, ValueError) as exc:  # anything a reader lets through still names the file
            raise BakeError(f"{settings.filepath or 'built-in field'}: {exc}") from exc
    messages = [str(w.message) for w in caught if issubclass(w.category, hf.HeightFieldWarning)]
    return field, field_notes.split_notes(field, messages)[0]


@contextmanager
def restored_on_error(settings, names: tuple[str, ...]) -> Iterator[None]:
    """Put ``names`` of ``settings`` (``material.chebdiff``) back as they were when the block raises
    :class:`BakeError`: an operator that sets up a bake changes the settings only for a bake that starts."""
    saved = {name: getattr(settings, name) for name in names}
    try:
        yield
    except BakeError:
        for name, value in saved.items():
            setattr(settings, name, value)
        raise
