"""Blender side of chebdiff: settings, panels, operators, table images, batch command.

``register()`` / ``unregister()`` are called by the extension's root ``__init__.py``.
Modules owned elsewhere that register classes of their own (the viewport preview,
``viewport.py``) are registered here too when present, with a ``register()`` of their own.
"""
from __future__ import annotations

import importlib

from . import bake_job, batch, operators, panels, properties, scene_analysis, table_images  # noqa: F401

#: Our modules, registered in this order and unregistered in reverse.
_MODULES = (properties, operators, panels, batch, scene_analysis)
#: Optional modules of other engineers, registered if importable and they have register().
_OPTIONAL = ("viewport", "lights", "material")

_registered_optional: list = []


def _optional_modules():
    found = []
    for name in _OPTIONAL:
        try:
            module = importlib.import_module(f".{name}", __name__)
        except ImportError as exc:
            if getattr(exc, "name", None) in (f"{__name__}.{name}", name):
                continue  # not written yet
            raise
        if hasattr(module, "register") and hasattr(module, "unregister"):
            found.append(module)
    return found


def register():
    for module in _MODULES:
        module.register()
    _registered_optional.clear()
    for module in _optional_modules():
        module.register()
        _registered_optional.append(module)


def unregister():
    for module in reversed(_registered_optional):
        module.unregister()
    _registered_optional.clear()
    for job in list(bake_job.ACTIVE_JOBS.values()):
        job.cancel()
    for module in reversed(_MODULES):
        module.unregister()
