"""Keeping diffraction materials current as the scene changes (called by :mod:`.handlers`).

After any depsgraph update the build record each diffraction material of the scene should
use is recomputed (:func:`.skin_material.desired_record`: the tables, L, the render path of the
engine and shading system, the lights the render uses and their layouts); only when one
differs from what was built is its group rebuilt. So adding, deleting, hiding, retyping or
reshaping a light, switching Cycles ↔ EEVEE or toggling OSL takes effect at once, and so does a
new Bump or Normal Map on the base (the group's Normal follows it), while a moved or re-coloured
light only changes driven values. Nothing runs during a render. A world the group reads through
a capture (:func:`.world_light.source`) is captured again by a timer when it changed (capturing
renders, which a handler must not).
"""
from __future__ import annotations

import json

import bpy

from . import diffraction_screen, light_loop, skin_material, world_light

_built: dict[str, str] = {}


def rendering() -> bool:
    try:
        return bool(bpy.app.is_job_running("RENDER"))
    except (TypeError, ValueError):
        return False


def scene_state(scene) -> str:
    """A text that changes exactly when a diffraction material of ``scene`` needs a rebuild."""
    records = []
    for skin in skin_material.scene_skins(scene):
        records.append([skin.name_full, skin_material.desired_record(skin, scene)[0], skin_material.normal_state(skin)])
    records.append(["screens", diffraction_screen.scene_screens_state(scene)])
    return json.dumps(records, sort_keys=True, default=str)


def sync_scene(scene) -> int:
    """Rebuild what changed in ``scene``; returns the number of groups rebuilt."""
    for skin in skin_material.scene_skins(scene):
        light_loop.link_material(skin)  # follows the artist's rewiring; writes only what differs
    state = scene_state(scene)
    if _built.get(scene.name_full) == state:
        return 0
    rebuilt = skin_material.refresh_scene(scene) + diffraction_screen.refresh_scene(scene)
    _built[scene.name_full] = scene_state(scene)
    return rebuilt


def _recapture_world():
    """Timer: capture the context scene's changed world, then rebuild what uses it (one shot)."""
    scene = bpy.context.scene
    if scene is not None and skin_material.scene_skins(scene):
        world_light.ensure_capture(scene)
        sync_scene(scene)
    return None


def on_depsgraph_update(scene, depsgraph=None) -> None:
    if rendering():
        return
    sync_scene(scene)
    world_changed = depsgraph is not None and any(isinstance(update.id, bpy.types.World)
                                                  for update in depsgraph.updates)
    world = world_light.source(scene) if world_changed else None
    if world is not None and world["kind"] == "CAPTURE" and world["image"] is None and not bpy.app.background \
            and not bpy.app.timers.is_registered(_recapture_world):
        bpy.app.timers.register(_recapture_world, first_interval=0.5)


def on_load_pre(*_args) -> None:
    _built.clear()


def on_load_post(*_args) -> None:
    _built.clear()
    for scene in bpy.data.scenes:
        sync_scene(scene)
