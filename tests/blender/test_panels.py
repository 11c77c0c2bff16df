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


def _draw_advanced(bpy, ext, material):
    log = []
    ext.chebdiff_addon.panels.draw_advanced(_Recorder(bpy, log), _Context(bpy), material)
    return log


def _texts(log):
    return " | ".join(text for kind, text in log if kind == "label")


def test_panel_before_and_after_bake_and_fit(empty_scene, bpy_module):
    bpy = bpy_module
    ext = empty_scene
    scene, grid, material, sun, camera = _scene(bpy)
    log = _draw(bpy, ext, material)
    assert ("operator", "chebdiff.add_to_material") in log and ("operator", "chebdiff.add_lab_setup") in log
    assert "Not baked yet" in _texts(log)
    assert ("prop", "auto_L") in log and ("prop", "error_tolerance") not in log
    assert ("operator", "chebdiff.fit_to_scene") in _draw_advanced(bpy, ext, material)

    material.chebdiff.max_L = 3
    assert bpy.ops.chebdiff.bake(material=material.name) == {'FINISHED'}
    material.chebdiff.auto_L = True
    log = _draw(bpy, ext, material)
    text = _texts(log)
    assert ("prop", "error_tolerance") in log and ("operator", "chebdiff.remove_skin") in log
    assert "Estimated error" in text and "of the brightest reflection" in text
    assert "Texture memory" in text and "Lit by 1 light of the scene" in text
    eevee_shadows = ext.chebdiff_addon.light_loop.available()  # EEVEE (the factory engine) 5.3+
    assert ("Shadowed by EEVEE" in text) == eevee_shadows and ("Not shadowed here" in text) != eevee_shadows
    assert ("label", "µm") in log  # the unit beside the length, not in its name
    assert all(len(t) <= 70 for kind, t in log if kind == "label"), "a warning longer than one short line"
    advanced = _draw_advanced(bpy, ext, material)
    assert "float32" in _texts(advanced) and "float16" in _texts(advanced)
    assert ("operator", "chebdiff.check_coverage") not in advanced  # all-angle tables: nothing to check
    scene.render.engine = 'CYCLES'
    assert "Not shadowed here" in _texts(_draw(bpy, ext, material))  # Cycles without OSL
    scene.cycles.shading_system = True
    assert "Not shadowed here" not in _texts(_draw(bpy, ext, material))

    material.chebdiff.resolution = 51
    assert bpy.ops.chebdiff.fit_to_scene(material=material.name) == {'FINISHED'}
    advanced = _draw_advanced(bpy, ext, material)
    assert ("operator", "chebdiff.check_coverage") in advanced
    assert "Fitted to frames 1–47" in _texts(advanced)
    material.chebdiff.scene_outside = 0.25
    material.chebdiff.scene_outside_frame = 12
    assert "25% of the view is outside the fitted angles" in _texts(_draw_advanced(bpy, ext, material))
    before = set(sys.modules)
    _draw(bpy, ext, material)
    _draw_advanced(bpy, ext, material)
    assert set(sys.modules) == before


def test_panel_without_material(empty_scene, bpy_module):
    log = _draw(bpy_module, empty_scene, None)
    assert ("operator", "chebdiff.apply_skin") in log
