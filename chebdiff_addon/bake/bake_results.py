"""Baked or loaded tables into the .blend file (main thread): the images, the settings they set,
the diffraction group; a finished job reported; the synchronous bake of scripts and the batch command.

A failed or cancelled bake changes nothing: images and the node tree are written only by
:func:`apply_tables`, after a bake succeeded.
"""
from __future__ import annotations

import json
import traceback
from collections.abc import Callable

import bpy

from ...precompute.tables import Tables
from ..shading import nodes, skin_material, table_images
from .bake_settings import UNITS, BakeError
from .bake_worker import ACTIVE_JOBS, BakeJob, apply_auto_L, error_by_L, find_material, new_job

DEFAULT_MATERIAL_NAME = "Diffraction Skin"


def ensure_skin(material: bpy.types.Material) -> None:
    """Give ``material`` the diffraction group: the ready layout if it has no nodes of its own
    (a new material), else the group added to what it has."""
    if skin_material.is_skin(material):
        return
    tree = nodes.material_tree(material)
    own = [n for n in tree.nodes if n.bl_idname not in {"ShaderNodeBsdfPrincipled", "ShaderNodeOutputMaterial"}]
    untouched = not own and not any(link.from_node.bl_idname != "ShaderNodeBsdfPrincipled" for link in tree.links)
    if untouched:
        skin_material.new_skin_tree(material)
    else:
        skin_material.insert_into_tree(material)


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
    skin_material.refresh(material, force=True, capture_world=True)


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
