"""The Diffraction panel's draw code, run against a recording layout (background mode has no UI).

Every ``prop`` must name a real property, every ``operator`` a registered operator,
every icon a real icon; the draw code must read only stored values (no analysis, no
bake, no heavy import).
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
from test_scene_fit import _scene

DATA = Path(__file__).resolve().parents[3] / "shared" / "data"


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
        self._log.append(("icon", text, icon))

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
        if text:
            self._log.append(("label", text))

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
    ext.chebdiff_addon.ui.panels.draw_diffraction(_Recorder(bpy, log), _Context(bpy), material)
    return log


def _draw_advanced(bpy, ext, material):
    log = []
    ext.chebdiff_addon.ui.panels.draw_advanced(_Recorder(bpy, log), _Context(bpy), material)
    return log


def _texts(log):
    return " | ".join(entry[1] for entry in log if entry[0] == "label")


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
    eevee_shadows = ext.chebdiff_addon.shading.light_loop.available()  # EEVEE (the factory engine) 5.3+
    assert ("Shadowed by EEVEE" in text) == eevee_shadows and ("Not shadowed here" in text) != eevee_shadows
    assert ("label", "µm") in log  # the unit beside the length, not in its name
    assert all(len(entry[1]) <= 70 for entry in log if entry[0] == "label"), "a warning longer than one short line"
    advanced = _draw_advanced(bpy, ext, material)
    assert "float32" in _texts(advanced) and "float16" in _texts(advanced)
    assert ("operator", "chebdiff.check_coverage") not in advanced  # all-angle tables: nothing to check
    scene.render.engine = 'CYCLES'
    raycast = ext.chebdiff_addon.shading.diffraction_group.has_raycast()  # Cycles 5.2+ shadows through Raycast nodes
    assert ("Not shadowed here" in _texts(_draw(bpy, ext, material))) != raycast  # Cycles without OSL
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


def _icons(log, start: str) -> list[str]:
    return [icon for entry in log if entry[0] == "icon" and entry[1].startswith(start) for icon in entry[2:]]


def test_the_error_has_a_checkmark_only_within_the_tolerance(empty_scene, bpy_module):
    bpy = bpy_module
    ext = empty_scene
    _, _, material, _, _ = _scene(bpy)
    material.chebdiff.max_L = 2
    assert bpy.ops.chebdiff.bake(material=material.name) == {'FINISHED'}
    s = material.chebdiff
    error = s.error_by_L()[s.L - 1]
    s.error_tolerance = error * 2.0
    assert _icons(_draw(bpy, ext, material), "Estimated error") == ['CHECKMARK']
    s.error_tolerance = error / 2.0
    log = _draw(bpy, ext, material)
    assert _icons(log, "Estimated error") == ['INFO']
    assert f"Above the {s.error_tolerance:.1%} tolerance" in _texts(log)


@pytest.mark.skipif(not DATA.is_dir(), reason="needs ../shared/data")
@pytest.mark.parametrize("stem, name, height_um", [("xenopeltis_unicolor_100", "Sunbeam Snake", 0.44),
                                                   ("elaphe_guttata_100", "Corn Snake", 0.375)])
def test_a_measured_snake_skin_is_offered_its_scales_and_noted_once(stem, name, height_um, empty_scene, bpy_module,
                                                                    capfd):
    """Its measured scales are offered where the settings differ; its 0.1 µm pixels, which lose only the
    deepest violet at the widest angles, give one informational line, also after a rebake."""
    bpy = bpy_module
    ext = empty_scene
    _, _, material, _, _ = _scene(bpy)
    s = material.chebdiff
    s.height_um = 0.3
    path = DATA / f"{stem}.png"
    assert bpy.ops.chebdiff.import_heightfield(filepath=str(path), material=material.name) == {'FINISHED'}
    assert f"the {name} preset" in capfd.readouterr().out
    assert ("operator", "chebdiff.use_skin_preset") in _draw(bpy, ext, material)
    assert bpy.ops.chebdiff.use_skin_preset(material=material.name) == {'FINISHED'}
    assert (s.pixel_size_um, s.height_um) == pytest.approx((0.1, height_um))
    assert ("operator", "chebdiff.use_skin_preset") not in _draw(bpy, ext, material)
    s.resolution, s.max_L = 31, 2
    for _ in range(2):
        assert bpy.ops.chebdiff.bake(material=material.name) == {'FINISHED'}
    note = "0.1 µm pixels: violet below 400 nm fades at the widest angles"
    assert s.last_note == note and s.last_warning == ""
    assert "Warning" not in capfd.readouterr().out  # the bake reports it as information
    log = _draw(bpy, ext, material)
    assert [entry for entry in log if entry[0] == "icon" and entry[1] == note] == [("icon", note, 'INFO')]


def test_a_mesh_without_uvs_has_a_lasting_note(empty_scene, bpy_module):
    bpy = bpy_module
    _, grid, material, _, _ = _scene(bpy)
    grid.data.uv_layers.remove(grid.data.uv_layers[0])
    bpy.context.view_layer.objects.active = grid
    assert "No UV map" in _texts(_draw(bpy, empty_scene, material))


def test_tooltips_are_one_clean_line_and_every_group_socket_has_one(empty_scene, bpy_module):
    bpy = bpy_module
    ext = empty_scene
    for cls in ext.chebdiff_addon.ui.operators.CLASSES + ext.chebdiff_addon.ui.bake_operators.CLASSES:
        group, name = cls.bl_idname.split(".")
        description = getattr(getattr(bpy.ops, group), name).get_rna_type().description
        assert description and "\n" not in description and "  " not in description, cls.bl_idname
    _, grid, material, _, _ = _scene(bpy)
    assert bpy.ops.chebdiff.add_to_material(material=material.name, bake=False) == {'FINISHED'}
    group = material.node_tree.nodes["chebdiff Diffraction"].node_tree
    sockets = [item for item in group.interface.items_tree if item.item_type == 'SOCKET' and item.in_out == 'INPUT']
    group_inputs = ext.chebdiff_addon.shading.diffraction_group.INPUTS
    assert [item.name for item in sockets] == [entry[0] for entry in group_inputs]
    assert all(item.description for item in sockets)
    panel_names = {prop.name for prop in bpy.types.Material.bl_rna.properties["chebdiff"].fixed_type.properties}
    assert {"Strength", "Reflectance", "Orientation"} <= panel_names & {item.name for item in sockets}
