"""The add-on's application handlers, registered in one place.

Each entry routes one ``bpy.app.handlers`` list to plain functions of the modules that
care (material rebuilds on engine and light changes, the viewport preview's caches, the
scene-fit coverage check). The wrappers are ``persistent`` (they survive loading a file)
and never let an exception escape into Blender: a failing callback prints one line.
"""
from __future__ import annotations

import bpy

from .bake import scene_analysis
from .shading import material_sync, viewport

#: (handler list, callbacks) in call order.
ROUTES = (
    ("depsgraph_update_post", (material_sync.on_depsgraph_update, viewport.on_depsgraph_update)),
    ("load_pre", (viewport.on_load_pre, material_sync.on_load_pre)),
    ("load_post", (material_sync.on_load_post,)),
    ("frame_change_post", (scene_analysis.on_frame_change,)),
)

_installed: list = []


def _route(callbacks):
    @bpy.app.handlers.persistent
    def handler(*args):
        for callback in callbacks:
            try:
                callback(*args)
            except Exception as exc:  # a handler must never break Blender
                print(f"chebdiff: {callback.__module__}.{callback.__name__} skipped: {type(exc).__name__}: {exc}")

    return handler


def register():
    for list_name, callbacks in ROUTES:
        handler = _route(callbacks)
        getattr(bpy.app.handlers, list_name).append(handler)
        _installed.append((list_name, handler))


def unregister():
    for list_name, handler in _installed:
        handlers = getattr(bpy.app.handlers, list_name)
        if handler in handlers:
            handlers.remove(handler)
    _installed.clear()
