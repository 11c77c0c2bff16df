"""A bake as a worker-thread job, and what follows from its tables: Auto L and their memory.

Thread rule: :meth:`BakeJob.run` (the worker) only computes NumPy; everything that touches ``bpy``
(reading settings, loading the field, writing images, building the material) happens on the main
thread: :func:`new_job` before, :func:`.bake_results.finish_job` after.
"""
from __future__ import annotations

import threading
import time
import traceback
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field as dataclass_field, replace

import bpy

from ...precompute import heightfield as hf
from ...precompute.errorbound import auto_L, estimate_error_by_L
from ...precompute.tables import Tables
from ...precompute.texgrid import TexelGrid
from ..shading import table_images
from . import field_notes, scene_analysis
from .bake_settings import UNITS, BakeError, BakeSettings, load_field, settings_from_material

CONVERGENCE_TOL = 1e-6  # precompute.chebyshev.DEFAULT_TOL

#: Running jobs by material name (main thread only), for the panels and the cancel button.
ACTIVE_JOBS: dict[str, BakeJob] = {}


def stdout_progress(label: str, steps: int = 10):
    """A progress callback for headless bakes: one stdout line per 1/``steps`` of the way."""
    last = [-1]

    def progress(fraction, message):
        step = int(fraction * steps)
        if step != last[0]:
            last[0] = step
            print(f"chebdiff: {label}{fraction * 100:5.1f}% {message}", flush=True)

    return progress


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
