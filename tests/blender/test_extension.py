"""Install, enable, disable, re-enable the extension in a real Blender."""
import sys

ADDON_MODULE = "bl_ext.user_default.chebdiff"


def test_installed_and_enabled(extension, bpy_module):
    assert extension.__name__ == ADDON_MODULE
    assert ADDON_MODULE in bpy_module.context.preferences.addons


def test_empty_scene_reenables(empty_scene, bpy_module):
    assert ADDON_MODULE in bpy_module.context.preferences.addons
    assert len(bpy_module.data.objects) == 0
