"""Blender side of chebdiff: settings, panels, operators, table images, materials, batch command.

``register()`` / ``unregister()`` are called by the extension's root ``__init__.py``; each
module below registers its own classes (or handlers) and is unregistered in reverse order.
"""
from __future__ import annotations

from . import handlers
from .bake import bake_worker, batch, scene_analysis
from .shading import viewport
from .ui import bake_operators, operators, panels, properties

#: Registered in this order, unregistered in reverse.
MODULES = (properties, operators, bake_operators, panels, batch, handlers, viewport)


def register():
    for module in MODULES:
        module.register()


def unregister():
    for job in list(bake_worker.ACTIVE_JOBS.values()):
        job.cancel()
    scene_analysis.cancel_pending_check()
    for module in reversed(MODULES):
        module.unregister()
