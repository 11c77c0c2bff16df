"""Bakes as plain functions and a worker-thread job; the operators stay thin.

Thread rule: :class:`BakeJob.run` (the worker) only computes NumPy; everything
that touches ``bpy`` (reading settings, loading the field, writing images, building
the material) happens on the main thread: :func:`settings_from_material`,
:func:`load_field`, :func:`apply_tables`, :func:`finish_job`.

A failed or cancelled bake changes nothing: images and the node tree are written
only by :func:`apply_tables`, after a bake succeeded.
"""
from __future__ import annotations

import json
import os
import threading
import time
import traceback
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field as dataclass_field, replace

import bpy

# Only what registering needs is imported here: the bake code (SciPy through
# precompute.gridspectrum, colour-science through precompute.spectra) loads when a bake,
# a file load or a report needs it (tests/blender/test_scene_fit.py checks sys.modules).
from ...precompute import heightfield as hf, validation
from ...precompute.errorbound import auto_L, estimate_error_by_L
from ...precompute.procedural import builtin_field
from ...precompute.readers import FileUnits, file_units, load_heightfield
from ...precompute.tables import Tables
from ...precompute.texgrid import TexelGrid
from ..shading import material as skin, nodes, table_images
from . import field_notes, scene_analysis

MAX_CHEBYSHEV_L = validation.MAX_TABLES["chebyshev"]
CONVERGENCE_TOL = 1e-6  # precompute.chebyshev.DEFAULT_TOL
DEFAULT_MATERIAL_NAME = "Diffraction Skin"
#: The material's tables hold the physical BRDF (docs/MODEL.md §7); RU tables are for the paper's comparisons.
UNITS = "physical"

#: Running jobs by material name (main thread only), for the panels and the cancel button.
ACTIVE_JOBS: dict[str, BakeJob] = {}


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


def stdout_progress(label: str, steps: int = 10):
    """A progress callback for headless bakes: one stdout line per 1/``steps`` of the way."""
    last = [-1]

    def progress(fraction, message):
        step = int(fraction * steps)
        if step != last[0]:
            last[0] = step
            print(f"chebdiff: {label}{fraction * 100:5.1f}% {message}", flush=True)

    return progress

def settings_from_material(material: bpy.types.Material) -> BakeSettings:
    return bake_settings(material.chebdiff)


def bake_settings(s) -> BakeSettings:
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


def compute_tables(settings: BakeSettings, field: hf.HeightField,
                   progress: Callable[[float, str], None] | None = None,
                   cancelled: Callable[[], bool] | None = None) -> Tables:
    """The bake itself: pure NumPy, no bpy (runs in the worker thread)."""
    grid = TexelGrid.from_size(settings.resolution)
    tiles = settings.tiles or "auto"
    if settings.method == 'TAYLOR':
        from ...precompute.taylor import bake_taylor

        return bake_taylor(field, L=settings.max_L, grid=grid, illuminant=settings.illuminant, units=UNITS,
                           progress=progress, cancelled=cancelled, tiles=tiles)
    from ...precompute.chebyshev import bake_chebyshev

    if settings.domain == 'SCENE':
        fit = settings.scene_fit
        if fit is None:
            raise BakeError("domain Scene needs the scene analysed first (Fit Tables to Scene)")
        tables = fit.domain.bake(field, settings.max_L, settings.illuminant, units=UNITS, progress=progress,
                                 cancelled=cancelled, tiles=tiles)
        tables.meta["scene_fit"] = dict(fit.meta)
        return tables
    return bake_chebyshev(field, max_L=settings.max_L, grid=grid, illuminant=settings.illuminant,
                          domain=settings.domain.lower(), units=UNITS, progress=progress, cancelled=cancelled,
                          tiles=tiles)


@dataclass
class BakeJob:
    """One bake: ``run()`` is the worker body (callable directly, or via ``start()``)."""

    material_name: str
    material_uid: int
    settings: BakeSettings
    field: hf.HeightField
    warnings: list[str] = dataclass_field(default_factory=list)
    #: informational lines for the panel (:func:`.field_notes.violet_note`), not warnings
    notes: list[str] = dataclass_field(default_factory=list)
    state: str = 'PENDING'  # PENDING, RUNNING, DONE, FAILED, CANCELLED
    fraction: float = 0.0
    message: str = ""
    tables: Tables | None = None
    error: str = ""
    started: float = 0.0
    seconds: float = 0.0
    on_progress: Callable[[float, str], None] | None = None
    #: pick the smallest L meeting the tolerance when applied (Fit Tables to Scene, Auto L)
    pick_L: bool = False

    def __post_init__(self):
        self._cancel = threading.Event()
        self._thread: threading.Thread | None = None

    # worker side ---------------------------------------------------------------------
    def progress(self, fraction: float, message: str) -> None:
        self.fraction = max(0.0, min(1.0, float(fraction)))
        self.message = message
        if self.on_progress is not None:
            self.on_progress(self.fraction, message)

    def cancel(self) -> None:
        self._cancel.set()

    def is_cancelled(self) -> bool:
        return self._cancel.is_set()

    def run(self) -> None:
        from ...precompute.gridspectrum import BakeCancelled

        self.state = 'RUNNING'
        self.started = time.perf_counter()
        try:
            # No warnings.catch_warnings here: it is not thread-safe. Convergence is read from meta.
            tables = compute_tables(self.settings, self.field, self.progress, self.is_cancelled)
            if self.is_cancelled():
                raise BakeCancelled()
            sample_error = float(tables.meta.get("sample_error", 0.0) or 0.0)
            if sample_error > CONVERGENCE_TOL:
                self.warnings.append(f"Chebyshev samples did not converge (error {sample_error:.1e} of the peak)")
            self.tables = tables
            self.state = 'DONE'
        except BakeCancelled:
            self.state = 'CANCELLED'
            self.error = "bake cancelled"
        except MemoryError:
            self.state = 'FAILED'
            self.error = "out of memory (lower the resolution or the field size)"
        except Exception as exc:  # reported to the user on the main thread
            self.state = 'FAILED'
            self.error = f"{type(exc).__name__}: {exc}"
            traceback.print_exc()
        finally:
            self.seconds = time.perf_counter() - self.started

    def start(self) -> None:
        self._thread = threading.Thread(target=self.run, name=f"chebdiff bake {self.material_name}", daemon=True)
        self.state = 'RUNNING'
        self._thread.start()

    @property
    def finished(self) -> bool:
        return self.state in ('DONE', 'FAILED', 'CANCELLED') and (self._thread is None or not self._thread.is_alive())

    def join(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)


def scene_fit(material: bpy.types.Material, scene=None, samples=None):
    """Analyse the scene for the material and fit the domain (main thread); raises BakeError."""
    s = material.chebdiff
    scene = scene if scene is not None else bpy.context.scene
    try:
        if samples is None:
            samples = scene_analysis.analyse_scene(scene, material, max_frames=s.scene_max_frames,
                                                   frame_step=s.scene_frame_step,
                                                   max_vertices=s.scene_max_vertices, frustum=s.scene_frustum)
        return scene_analysis.fit_domain(samples, int(s.resolution), exponent=float(s.scene_grid_exponent))
    except (scene_analysis.SceneAnalysisError, ValueError) as exc:
        raise BakeError(str(exc)) from exc


def new_job(material: bpy.types.Material, scene=None, samples=None) -> BakeJob:
    """Snapshot the settings, check them and load the field (main thread); raises BakeError.

    Domain SCENE (Chebyshev) then analyses ``scene`` (default: the context's), or uses
    the given ``samples`` (:class:`scene_analysis.SceneSamples`).
    """
    settings = settings_from_material(material)
    field, messages = load_field(settings)
    if settings.domain == 'SCENE' and settings.method == 'CHEBYSHEV':
        settings = replace(settings, scene_fit=scene_fit(material, scene, samples))
    note = field_notes.violet_note(field.pixel_size_um)
    return BakeJob(material.name, material.session_uid, settings, field, warnings=messages,
                   notes=[note] if note else [], pick_L=bool(material.chebdiff.auto_L))


# ---------------------------------------------------------------------------------------
# main thread: results into the .blend file
# ---------------------------------------------------------------------------------------

def running_job(material: bpy.types.Material) -> BakeJob | None:
    """The bake running for ``material`` (found by its session id, so a rename keeps it), or None."""
    return next((job for job in ACTIVE_JOBS.values() if job.material_uid == material.session_uid), None)


def find_material(job: BakeJob) -> bpy.types.Material | None:
    """The job's material, found by its session id: renaming it during a bake keeps the result."""
    for material in bpy.data.materials:
        if material.session_uid == job.material_uid:
            return material
    return None


def error_by_L(tables: Tables) -> list[float]:
    """The estimated error of L = 1…count tables, relative to the peak (``precompute.errorbound``)."""
    return [float(e) for e in estimate_error_by_L(tables)]


class _RecordedTables:
    """What ``precompute.errorbound.auto_L`` reads of Method M tables, from a tables record."""

    def __init__(self, record: dict):
        self.method = record.get("method", "chebyshev")
        self.count = int(record.get("L", 0))
        self.meta = dict(record.get("meta") or {})


def pick_auto_L(material: bpy.types.Material, tables: Tables | None = None) -> tuple[int, bool] | None:
    """(L, meets the tolerance) by ``precompute.errorbound.auto_L`` for the material's tables."""
    if tables is None:
        record = table_images.tables_record(material)
        if record is None:
            return None
        recorded = _RecordedTables(record)
        if recorded.method == "chebyshev" and recorded.meta.get("truncation_error_by_L"):
            tables = recorded
        else:
            tables = table_images.read_tables(material)
            if tables is None:
                return None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        L = int(auto_L(tables, float(material.chebdiff.error_tolerance)))
    return L, not any(issubclass(w.category, UserWarning) for w in caught)


def apply_auto_L(material: bpy.types.Material, tables: Tables | None = None) -> int | None:
    """Set ``L`` to the smallest L meeting ``error_tolerance``; returns it (None: no tables)."""
    picked = pick_auto_L(material, tables)
    if picked is None:
        return None
    L, met = picked
    s = material.chebdiff
    note = f"no quality meets the tolerance {s.error_tolerance:.1e}; using all {L} tables"
    if s.L != L:
        s.L = L
    parts = [p for p in s.last_warning.split("; ") if p and not p.startswith("no quality meets")]
    if not met:
        parts.append(note)
    if "; ".join(parts) != s.last_warning:
        s.last_warning = "; ".join(parts)
    return L


def table_memory(record: dict, L: int) -> dict:
    """Memory of L tables of a record: the table data (RGB per table, + RG w domain) at float32
    and float16 (``Tables.nbytes``), and the RGBA float32 images Blender holds: L tables, the
    w domain and the BRDF's sampling images (``table_images.prepare``)."""
    size = int(record.get("grid_size", 0))
    texels = size * size
    domain = bool(record.get("domain_image"))
    sampling = record.get("sampling") or {}
    cells = max(size - 1, 0)
    sampling_texels = (int(sampling.get("row_slots", 0)) + cells * int(sampling.get("column_slots", 0)) // 4
                       + cells * cells) if sampling else 0
    return {
        "float32": L * texels * 3 * 4 + (texels * 2 * 4 if domain else 0),
        "float16": L * texels * 3 * 2 + (texels * 2 * 2 if domain else 0),
        "images": ((L + (1 if domain else 0)) * texels + sampling_texels) * 4 * 4,
    }


def ensure_skin(material: bpy.types.Material) -> None:
    """Give ``material`` the diffraction group: the ready layout if it has no nodes of its own
    (a new material), else the group added to what it has."""
    if skin.is_skin(material):
        return
    tree = nodes.material_tree(material)
    own = [n for n in tree.nodes if n.bl_idname not in {"ShaderNodeBsdfPrincipled", "ShaderNodeOutputMaterial"}]
    untouched = not own and not any(link.from_node.bl_idname != "ShaderNodeBsdfPrincipled" for link in tree.links)
    if untouched:
        skin.new_skin_tree(material)
    else:
        skin.insert_into_tree(material)


def apply_tables(material: bpy.types.Material, tables: Tables, pick_L: bool | None = None) -> None:
    """Store baked or loaded tables on the material in one step and rebuild its diffraction group.

    Everything that can fail (non-finite values, the BRDF's sampling images) is computed before the
    first image changes, so a failure raises and leaves the previous tables and nodes as they were.
    """
    if tables.units != UNITS:
        raise BakeError(f"these tables are in {tables.units} units, for comparisons with the paper; the material "
                        f"renders physical tables: bake them with --units {UNITS}")
    table_images.check_renderable(tables.method, tables.count, tables.w_range is not None, "L")
    prepared = table_images.prepare(material.name, tables)
    estimates = error_by_L(tables)
    table_images.write(material, prepared)
    s = material.chebdiff
    s.status = 'DONE'
    s.last_error = ""
    s.error_by_L_json = json.dumps(estimates)
    s.method = 'TAYLOR' if tables.method == "taylor" else 'CHEBYSHEV'
    if s.L > tables.count:
        s.L = tables.count
    if tables.domain == "scene":
        s.domain = 'SCENE'
        s.scene_outside = -1.0  # not checked yet
    if pick_L if pick_L is not None else s.auto_L:
        apply_auto_L(material, tables)
    ensure_skin(material)
    skin.refresh(material, force=True, capture_world=True)


def finish_job(material: bpy.types.Material | None, job: BakeJob) -> tuple[str, str]:
    """Apply a finished job on the main thread; returns (report level, message)."""
    ACTIVE_JOBS.pop(job.material_name, None)
    if material is None:
        return 'ERROR', f"material {job.material_name!r} was deleted during the bake; nothing was stored"
    s = material.chebdiff
    if job.state == 'CANCELLED':
        s.status = 'CANCELLED' if s.status != 'DONE' else 'DONE'
        s.last_error = "last bake cancelled; previous tables kept"
        return 'WARNING', f"bake of {material.name!r} cancelled; previous tables kept"
    if job.state != 'DONE' or job.tables is None:
        s.status = 'FAILED' if s.status != 'DONE' else 'DONE'
        s.last_error = job.error or "bake failed"
        return 'ERROR', f"bake of {material.name!r} failed: {s.last_error}"
    previous_warning = s.last_warning
    s.last_warning = ""  # what this bake warns about replaces the last bake's warnings
    try:
        apply_tables(material, job.tables, pick_L=job.pick_L or bool(s.auto_L))
    except Exception as exc:
        traceback.print_exc()
        s.last_warning = previous_warning
        s.last_error = f"storing the tables failed: {type(exc).__name__}: {exc}"
        return 'ERROR', f"storing the tables of {material.name!r} failed; previous tables kept: {exc}"
    s.bake_seconds = job.seconds
    s.last_note = "; ".join(job.notes)
    s.last_warning = "; ".join(dict.fromkeys(job.warnings + [p for p in s.last_warning.split("; ") if p]))
    message = (f"baked {job.tables.count} {job.tables.method} tables at {job.tables.grid.size}² "
               f"for {material.name!r} in {job.seconds:.1f} s")
    return ('WARNING' if s.last_warning else 'INFO'), message + (f" ({s.last_warning})" if s.last_warning else "")


def bake_material(material: bpy.types.Material, progress: Callable[[float, str], None] | None = None,
                  cancelled: Callable[[], bool] | None = None, scene=None, samples=None,
                  pick_L: bool = False) -> tuple[str, str]:
    """Synchronous bake (background mode, scripts, batch): returns (level, message).

    Angle range SCENE analyses ``scene`` (or takes ``samples``) first; ``pick_L`` picks the
    smallest L meeting the tolerance afterwards (as Auto does).
    """
    try:
        job = new_job(material, scene, samples)
        job.pick_L = job.pick_L or pick_L
    except BakeError as exc:
        material.chebdiff.status = 'FAILED' if material.chebdiff.status != 'DONE' else 'DONE'
        material.chebdiff.last_error = str(exc)
        return 'ERROR', str(exc)
    job.on_progress = progress
    if cancelled is not None:
        original = job.is_cancelled
        job.is_cancelled = lambda: original() or cancelled()
    job.run()
    return finish_job(find_material(job), job)


def format_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} GiB"
