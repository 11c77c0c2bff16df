"""chebdiff: Diffraction Skin, a Blender extension (Blender 4.2 LTS and newer).

The extension's root package (it imports as ``bl_ext.<repository>.chebdiff``):
registration is delegated to :mod:`.chebdiff_addon`, the NumPy bake code lives in
:mod:`.precompute`. Only relative imports are used inside the extension.

Outside Blender (pytest importing ``precompute`` from the repository root) this file
is never imported as a package, so it must not import ``bpy`` at module level either.
"""


def register():
    from . import chebdiff_addon

    chebdiff_addon.register()


def unregister():
    from . import chebdiff_addon

    chebdiff_addon.unregister()
