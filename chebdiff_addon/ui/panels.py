"""The "Diffraction" panels: Material Properties and the 3D View sidebar.

Both draw the same content for the material being edited (Properties) or the active
object's active material (sidebar): the nanostructure, the appearance, the quality with
its estimated error and memory, and the lights the term uses. What a render path cannot
do (shadows in Cycles without OSL and in EEVEE before Blender 5.3) is said in one line. Settings for
researchers (method, angle range, spectrum, scene fit) sit in the closed "Advanced"
subpanel. Drawing only reads: every number shown was computed by a bake, a check or a
handler.
"""
from __future__ import annotations

import bpy

from .. import contract
from ..bake import bake_worker, field_notes, scene_analysis
from ..shading import diffraction_group, light_loop, skin_material, table_images
from . import bake_text, uv_check


def _progress(layout, fraction: float, text: str) -> None:
    layout.progress(factor=fraction, type='BAR', text=text)


def _note(layout, text: str, icon: str = 'INFO') -> None:
    """One short line (none for no text); longer text is cut at a word and ends with an ellipsis (the
    console has it all)."""
    if not text:
        return
    if len(text) > 70:
        text = text[:67].rsplit(" ", 1)[0] + "…"
    layout.label(text=text, icon=icon)


def _unit_row(layout, settings, prop: str, unit: str) -> None:
    row = layout.row(align=True)
    row.prop(settings, prop)
    row.label(text=unit)


def draw_nanostructure(layout, s, material) -> None:
    box = layout.box()
    box.label(text="Nanostructure", icon='IMAGE_DATA')
    box.prop(s, "source", text="")
    if s.source == 'FILE':
        row = box.row(align=True)
        row.prop(s, "filepath", text="")
        row.operator("chebdiff.import_heightfield", text="", icon='FILEBROWSER').material = material.name
        info = bake_text.file_units_text(s)  # which scales come from the file, which from the settings
        if info:
            _note(box, info, 'DRIVER_DISTANCE')
        preset = field_notes.skin_preset(s.filepath)
        if preset is not None and (abs(s.pixel_size_um - preset[1]) > 1e-6 or abs(s.height_um - preset[2]) > 1e-6):
            box.operator("chebdiff.use_skin_preset", text=f"Use the {preset[0]}'s Measured Scales",
                         icon='PRESET').material = material.name
        box.prop(s, "override_units")
        col = box.column(align=True)
        for prop, applies in zip(("pixel_size_um", "height_um"), bake_text.settings_in_use(s), strict=True):
            row = col.column(align=True)
            row.enabled = applies
            _unit_row(row, s, prop, "µm")
    else:
        box.prop(s, "builtin_size_px")
        col = box.column(align=True)
        _unit_row(col, s, "pixel_size_um", "µm")
        _unit_row(col, s, "height_um", "µm")


def draw_appearance(layout, context, s, material) -> None:
    box = layout.box()
    box.label(text="Appearance", icon='SHADING_RENDERED')
    col = box.column(align=True)
    col.prop(s, "strength")
    col.prop(s, "f0")
    col.prop(s, "orientation_deg")
    draw_scales(box, s)
    if not skin_material.is_skin(material) or skin_material.BASE_NODE in material.node_tree.nodes:  # its own base
        box.prop(s, "base_color")
    obj = getattr(context, "active_object", None)
    if obj is not None and obj.type == 'MESH':
        if len(obj.data.uv_layers) == 0:
            _note(box, "No UV map: the structure's direction is arbitrary (UV > Unwrap)", 'ERROR')
        else:
            box.prop_search(s, "uv_map", obj.data, "uv_layers", icon='GROUP_UVS')
        warning = uv_check.warning(obj)
        if warning:
            _note(box, warning, 'ERROR')
    scene = context.scene
    lights_used, left_out = skin_material.light_layouts(scene, material)
    count = len(lights_used)
    text = f"Lit by {count} light{'s' if count != 1 else ''} of the scene" if count else "No lights in the render"
    box.label(text=text, icon='LIGHT')
    if left_out:
        _note(box, f"{left_out} more lights are left out: the {contract.MAX_LIGHTS} brightest at the object are used",
              'ERROR')
    _note(box, shadow_note(scene), 'INFO')
    box.prop(s, "soft_samples")
    box.prop(s, "light_sampling")


def draw_scales(layout, s) -> None:
    """The per-scale variation: each scale's own orientation, brightness and dome."""
    col = layout.column(align=True)
    col.label(text="Scales", icon='MESH_GRID')
    col.prop(s, "scale_size")
    col.prop(s, "orientation_jitter_deg")
    col.prop(s, "strength_variation")
    col.prop(s, "scale_bump")


def shadow_note(scene) -> str:
    """Who shadows the term on this engine and Blender, in one line."""
    if scene.render.engine == "CYCLES":
        path, mode = skin_material.render_path(scene)
        if path == "OSL" or diffraction_group.traces_shadows(path, mode):
            return ""
        return "Not shadowed here: Cycles shadows it from Blender 5.2 (or with OSL), EEVEE from 5.3"
    if light_loop.available():
        return "Shadowed by EEVEE (its light loop, Blender 5.3+)"
    return "Not shadowed here: EEVEE shadows it from Blender 5.3, Cycles from 5.2 (or with OSL)"


def draw_quality(layout, s, material, record, running: bool) -> None:
    box = layout.box()
    box.label(text="Quality", icon='TEXTURE')
    row = box.row(align=True)
    sub = row.row(align=True)
    sub.enabled = not s.auto_L
    sub.prop(s, "L")
    row.prop(s, "auto_L", toggle=True)
    errors = s.error_by_L()
    if record is not None and errors:
        L = max(1, min(s.L, len(errors)))
        error = errors[L - 1]
        meets = error <= s.error_tolerance
        box.label(text=f"Estimated error {error:.1%} of the brightest reflection",
                  icon='CHECKMARK' if meets else ('ERROR' if s.auto_L else 'INFO'))
        if not meets and not s.auto_L:
            box.label(text=f"Above the {s.error_tolerance:.1%} tolerance: raise Quality or use Auto")
    if s.auto_L or record is not None:
        box.prop(s, "error_tolerance")
    box.prop(s, "resolution")
    if record is not None:
        L = max(1, min(s.L, int(record.get("L", s.L))))
        memory = bake_worker.table_memory(record, L)
        box.label(text=f"Texture memory {bake_text.format_bytes(memory['images'])}", icon='MEMORY')
    job = bake_worker.ACTIVE_JOBS.get(material.name)
    row = box.row(align=True)
    if job is not None:
        _progress(row, job.fraction, f"Baking {job.fraction * 100:.0f}%  {job.message}")
        row.operator("chebdiff.cancel_bake", text="", icon='CANCEL').material = material.name
    else:
        row.operator("chebdiff.bake", icon='RENDER_STILL').material = material.name
        row.operator("chebdiff.load_tables", text="", icon='FILE_FOLDER').material = material.name
    if record is None:
        box.label(text="Not baked yet" if s.status == 'NONE' else "No tables", icon='INFO')
    elif s.bake_seconds:
        box.label(text=f"Baked up to Quality {int(record['L'])}, {int(record['grid_size'])}² texels, "
                       f"in {s.bake_seconds:.1f} s", icon='CHECKMARK')
    if s.last_error:
        _note(box, s.last_error, 'ERROR')
    if s.last_warning:
        _note(box, s.last_warning, 'ERROR')
    if s.last_note:
        _note(box, s.last_note, 'INFO')


def draw_diffraction(layout, context, material) -> None:
    scene_settings = getattr(context.scene, "chebdiff", None)
    if material is None:
        layout.label(text="No material: select an object", icon='INFO')
        layout.operator("chebdiff.apply_skin", icon='MATERIAL')
        return
    s = material.chebdiff
    record = table_images.tables_record(material)
    row = layout.row(align=True)
    if skin_material.is_skin(material):
        row.operator("chebdiff.apply_skin", icon='MATERIAL')
        row.operator("chebdiff.remove_skin", text="", icon='X')
    else:
        row.operator("chebdiff.apply_skin", icon='MATERIAL')
        row.operator("chebdiff.add_to_material", icon='ADD').material = material.name
    draw_nanostructure(layout, s, material)
    draw_appearance(layout, context, s, material)
    draw_quality(layout, s, material, record, material.name in bake_worker.ACTIVE_JOBS)
    if scene_settings is not None:
        layout.prop(scene_settings, "viewport_preview", icon='HIDE_OFF')
    row = layout.row()
    row.enabled = table_images.table_images(material) is not None
    row.operator("chebdiff.add_lab_setup", icon='MESH_PLANE').material = material.name


def draw_advanced(layout, context, material) -> None:
    s = material.chebdiff
    record = table_images.tables_record(material)
    col = layout.column()
    col.prop(s, "method")
    col.prop(s, "max_L")
    if s.method == 'CHEBYSHEV':
        col.prop(s, "domain")
    col.prop(s, "illuminant")
    if s.illuminant == 'FILE':
        col.prop(s, "illuminant_path", text="")
    col.prop(s, "tiles")
    if record is not None:
        tiles = record.get("meta", {}).get("tiles", {})
        if tiles.get("mode") == "ensemble":
            width_um, height_um = tiles["size_um"]
            col.label(text=f"Averaged over {tiles['count']} patches of {width_um:.3g} × {height_um:.3g} µm")
        L = max(1, min(s.L, int(record.get("L", s.L))))
        memory = bake_worker.table_memory(record, L)
        col.label(text=f"Table data: {bake_text.format_bytes(memory['float32'])} float32, "
                       f"{bake_text.format_bytes(memory['float16'])} float16")
        if record.get("method") == "taylor" and record.get("meta", {}).get("digits_lost") is not None:
            col.label(text=f"The Taylor sum loses about {float(record['meta']['digits_lost']):.1f} digits "
                           "of precision")
    draw_scene_fit(layout.box(), s, material, record, material.name in bake_worker.ACTIVE_JOBS)


def draw_scene_fit(box, s, material, record, running: bool) -> None:
    """Fit Tables to Scene, what was fitted, and the coverage check (never computed here)."""
    box.label(text="Fit to Scene", icon='SCENE_DATA')
    col = box.column(align=True)
    col.prop(s, "scene_max_frames")
    col.prop(s, "scene_frame_step")
    col.prop(s, "scene_max_vertices")
    col = box.column(align=True)
    col.prop(s, "scene_grid_exponent")
    col.prop(s, "scene_frustum")
    row = box.row(align=True)
    row.enabled = not running
    row.operator("chebdiff.fit_to_scene", icon='VIEW_CAMERA').material = material.name
    if record is None or record.get("domain") != "scene":
        return
    fit = record.get("meta", {}).get("scene_fit")
    if fit:
        box.label(text=f"Fitted to frames {fit.get('frame_start')}–{fit.get('frame_end')}, "
                       f"{len(fit.get('frames', []))} sampled", icon='INFO')
    row = box.row(align=True)
    row.operator("chebdiff.check_coverage", icon='VIEWZOOM').material = material.name
    row.prop(s, "scene_check_on_frame_change", text="", icon='TIME')
    if s.scene_outside > scene_analysis.OUTSIDE_WARN:
        _note(box, f"Frame {s.scene_outside_frame}: {s.scene_outside:.0%} of the view is outside the fitted angles",
              'ERROR')
    elif s.scene_outside >= 0:
        box.label(text=f"Frame {s.scene_outside_frame}: inside the fitted angles", icon='CHECKMARK')


def _sidebar_material(context):
    obj = context.active_object
    return obj.active_material if obj is not None else None


class CHEBDIFF_PT_material(bpy.types.Panel):
    bl_label = "Diffraction"
    bl_idname = "CHEBDIFF_PT_material"
    bl_space_type = 'PROPERTIES'
    bl_region_type = 'WINDOW'
    bl_context = "material"

    @classmethod
    def poll(cls, context):
        return getattr(context, "material", None) is not None

    def draw(self, context):
        draw_diffraction(self.layout, context, context.material)


class CHEBDIFF_PT_material_advanced(bpy.types.Panel):
    bl_label = "Advanced"
    bl_idname = "CHEBDIFF_PT_material_advanced"
    bl_space_type = 'PROPERTIES'
    bl_region_type = 'WINDOW'
    bl_context = "material"
    bl_parent_id = "CHEBDIFF_PT_material"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        draw_advanced(self.layout, context, context.material)


class CHEBDIFF_PT_sidebar(bpy.types.Panel):
    bl_label = "Diffraction"
    bl_idname = "CHEBDIFF_PT_sidebar"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Diffraction"

    def draw(self, context):
        draw_diffraction(self.layout, context, _sidebar_material(context))


class CHEBDIFF_PT_sidebar_advanced(bpy.types.Panel):
    bl_label = "Advanced"
    bl_idname = "CHEBDIFF_PT_sidebar_advanced"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Diffraction"
    bl_parent_id = "CHEBDIFF_PT_sidebar"
    bl_options = {'DEFAULT_CLOSED'}

    @classmethod
    def poll(cls, context):
        return _sidebar_material(context) is not None

    def draw(self, context):
        draw_advanced(self.layout, context, _sidebar_material(context))


CLASSES = (CHEBDIFF_PT_material, CHEBDIFF_PT_material_advanced, CHEBDIFF_PT_sidebar, CHEBDIFF_PT_sidebar_advanced)

register, unregister = bpy.utils.register_classes_factory(CLASSES)
