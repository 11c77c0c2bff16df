"""Blender side of chebdiff (placeholder while the modules land)."""


def register():
    pass


def unregister():
    pass
