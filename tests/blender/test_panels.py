"""The Diffraction panel's draw code, run against a recording layout (background mode has no UI).

Every ``prop`` must name a real property, every ``operator`` a registered operator,
every icon a real icon; the draw code must read only stored values (no analysis, no
bake, no heavy import).
"""
from __future__ import annotations

import sys

from test_scene_fit import _scene


class _Recorder:
    def __init__(self, bpy, log):
        self._bpy = bpy
        self._log = log
        self.enabled = True
        self.active = True
        self.alert = False
        self.use_property_split = False

    def _icon(self, icon):
        icons = self._bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items.keys()
        assert icon in icons, icon

    def _child(self, *args, **kwargs):
        return _Recorder(self._bpy, self._log)

    row = column = box = split = _child

    def label(self, text="", icon='NONE', **kwargs):
        self._icon(icon)
        self._log.append(("label", text))

    def prop(self, data, name, icon='NONE', **kwargs):
        self._icon(icon)
        assert name in data.bl_rna.properties, name
        self._log.append(("prop", name))

    def prop_search(self, data, name, search_data, search_name, icon='NONE', **kwargs):
        self._icon(icon)
        assert name in data.bl_rna.properties and hasattr(search_data, search_name), name

    def operator(self, idname, text=None, icon='NONE', **kwargs):
        self._icon(icon)
        group, name = idname.split(".")
        getattr(getattr(self._bpy.ops, group), name).get_rna_type()  # raises if not registered
        self._log.append(("operator", idname))

        class Props:
            pass

        return Props()

    def progress(self, **kwargs):
        self._log.append(("progress", kwargs.get("text", "")))


class _Context:
    def __init__(self, bpy):
        self.scene = bpy.context.scene
        self.active_object = bpy.context.active_object
        self.screen = None


def _draw(bpy, ext, material):
    log = []
    ext.chebdiff_addon.panels.draw_diffraction(_Recorder(bpy, log), _Context(bpy), material)
    return log


def _texts(log):
    return " | ".join(text for kind, text in log if kind == "label")


def test_panel_before_and_after_bake_and_fit(empty_scene, bpy_module):
    bpy = bpy_module
    ext = empty_scene
    scene, grid, material, sun, camera = _scene(bpy)
    log = _draw(bpy, ext, material)
    assert ("operator", "chebdiff.fit_to_scene") in log and ("operator", "chebdiff.add_lab_setup") in log
    assert "Not baked yet" in _texts(log)
    assert ("prop", "auto_L") in log and ("prop", "error_tolerance") not in log

    material.chebdiff.max_L = 3
    assert bpy.ops.chebdiff.bake(material=material.name) == {'FINISHED'}
    material.chebdiff.auto_L = True
    log = _draw(bpy, ext, material)
    text = _texts(log)
    assert ("prop", "error_tolerance") in log
    assert f"Estimated error at L = {material.chebdiff.L}" in text and "of the peak" in text
    assert "relative to the brightest table value" in text  # what the estimate means
    assert "float32" in text and "float16" in text
    assert ("operator", "chebdiff.check_coverage") not in log  # paper-domain tables: nothing to check

    material.chebdiff.resolution = 51
    assert bpy.ops.chebdiff.fit_to_scene(material=material.name) == {'FINISHED'}
    log = _draw(bpy, ext, material)
    text = _texts(log)
    assert ("operator", "chebdiff.check_coverage") in log
    assert "Fitted to frames 1…47" in text and "direction pairs" in text
    material.chebdiff.scene_outside = 0.25
    material.chebdiff.scene_outside_frame = 12
    assert "moved outside what was baked: 25.0%" in _texts(_draw(bpy, ext, material))
    before = set(sys.modules)
    _draw(bpy, ext, material)
    assert set(sys.modules) == before


def test_panel_without_material(empty_scene, bpy_module):
    log = _draw(bpy_module, empty_scene, None)
    assert ("operator", "chebdiff.apply_skin") in log
