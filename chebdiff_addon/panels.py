"""The "Diffraction" panels: Material Properties and the 3D View sidebar tab.

Both draw the same thing (:func:`draw_diffraction`) for the material being edited
(Properties) or the active object's active material (sidebar). ``layout.progress``
exists from Blender 4.0 on; without it the progress is drawn as text.
"""
from __future__ import annotations

import bpy

from . import bake_job, scene_analysis, table_images


def _progress(layout, fraction: float, text: str) -> None:
    if hasattr(layout, "progress"):  # Blender 4.0+
        layout.progress(factor=fraction, type='BAR', text=text)
    else:
        layout.label(text=f"{text} ({fraction * 100:.0f}%)", icon='TIME')


def _wrapped(layout, text: str, icon: str, width: int = 60) -> None:
    words, line, first = text.split(), "", True
    for word in words:
        if line and len(line) + len(word) + 1 > width:
            layout.label(text=line, icon=icon if first else 'BLANK1')
            line, first = word, False
        else:
            line = f"{line} {word}" if line else word
    if line:
        layout.label(text=line, icon=icon if first else 'BLANK1')


def draw_diffraction(layout, context, material) -> None:
    scene_settings = getattr(context.scene, "chebdiff", None)
    if material is None:
        layout.label(text="No material: select an object", icon='INFO')
        layout.operator("chebdiff.apply_skin", icon='MATERIAL')
        if scene_settings is not None:
            layout.prop(scene_settings, "viewport_preview")
        return
    s = material.chebdiff
    record = table_images.tables_record(material)
    images = table_images.table_images(material) if record else None

    row = layout.row(align=True)
    row.operator("chebdiff.apply_skin", icon='MATERIAL')
    row.operator("chebdiff.remove_skin", text="", icon='X')

    box = layout.box()
    box.label(text="Height Field", icon='IMAGE_DATA')
    box.prop(s, "source", expand=True)
    if s.source == 'FILE':
        row = box.row(align=True)
        row.prop(s, "filepath", text="")
        row.operator("chebdiff.import_heightfield", text="", icon='FILEBROWSER').material = material.name
    else:
        box.prop(s, "builtin_size_px")
    col = box.column(align=True)
    col.prop(s, "pixel_size_um")
    col.prop(s, "height_um")

    box = layout.box()
    box.label(text="Tables", icon='TEXTURE')
    box.prop(s, "method")
    col = box.column(align=True)
    col.prop(s, "max_L")
    col.prop(s, "resolution")
    if s.method == 'CHEBYSHEV':
        box.prop(s, "domain")
    box.prop(s, "illuminant")
    if s.illuminant == 'FILE':
        box.prop(s, "illuminant_path", text="")

    job = bake_job.ACTIVE_JOBS.get(material.name)
    if job is not None:
        row = box.row(align=True)
        _progress(row, job.fraction, f"Baking {job.fraction * 100:.0f}%  {job.message}")
        row.operator("chebdiff.cancel_bake", text="", icon='CANCEL').material = material.name
    else:
        row = box.row(align=True)
        row.operator("chebdiff.bake", icon='RENDER_STILL').material = material.name
        row.operator("chebdiff.load_tables", text="", icon='FILE_FOLDER').material = material.name

    if record is not None:
        count = int(record.get("L", 0))
        size = int(record.get("grid_size", 0))
        sub = box.column(align=True)
        sub.label(text=f"Baked: {count} {record.get('method', '?')} tables, {size}×{size}"
                       + (f", {s.bake_seconds:.1f} s" if s.bake_seconds else ""), icon='CHECKMARK')
        if images is None:
            sub.label(text="Table images are missing: bake again", icon='ERROR')
    elif s.status == 'NONE':
        box.label(text="Not baked yet", icon='INFO')
    if s.last_error:
        _wrapped(box, s.last_error, 'ERROR')
    if s.last_warning:
        _wrapped(box, s.last_warning, 'INFO')

    box = layout.box()
    box.label(text="Shading", icon='SHADING_RENDERED')
    row = box.row(align=True)
    sub = row.row(align=True)
    sub.enabled = not s.auto_L
    sub.prop(s, "L")
    row.prop(s, "auto_L", toggle=True)
    if s.auto_L:
        box.prop(s, "error_tolerance")
    if record is not None:
        draw_error_and_memory(box, s, record)
    else:
        memory = bake_job.memory_bytes(s.resolution, min(s.L, s.max_L), s.domain != 'PAPER')
        box.label(text=f"Texture memory (estimate): {bake_job.format_bytes(memory)}")
    col = box.column(align=True)
    col.prop(s, "gain_ru")
    col.prop(s, "f0")
    col.prop(s, "orientation_deg")
    box.prop(s, "base_color")
    obj = getattr(context, "active_object", None)
    if obj is not None and obj.type == 'MESH':
        box.prop_search(s, "uv_map", obj.data, "uv_layers", icon='GROUP_UVS')
    box.prop(s, "light_count")
    col = box.column(align=True)
    for i in range(1, s.light_count + 1):
        col.prop(s, f"light_{i}")
    if scene_settings is not None:
        layout.prop(scene_settings, "viewport_preview", icon='HIDE_OFF')

    draw_scene_fit(layout.box(), s, material, record, job is not None)

    box = layout.box()
    box.label(text="Lab Setup (paper, Figure 1)", icon='LIGHT_SUN')
    row = box.row()
    row.enabled = images is not None
    row.operator("chebdiff.add_lab_setup", icon='MESH_PLANE').material = material.name


def draw_error_and_memory(box, s, record) -> None:
    """The estimated error and the memory of the L in use (values stored at bake time)."""
    L = max(1, min(s.L, int(record.get("L", s.L))))
    errors = s.error_by_L()
    col = box.column(align=True)
    if errors and 1 <= L <= len(errors):
        error = errors[L - 1]
        meets = error <= s.error_tolerance
        col.label(text=f"Estimated error at L = {L}: {error:.1e} of the peak"
                       + ("" if not s.auto_L else (" (meets the tolerance)" if meets else " (above the tolerance)")),
                  icon='CHECKMARK' if meets else 'INFO')
        if record.get("method") == "taylor":
            col.label(text="Estimate: the tail of the stored Taylor terms", icon='BLANK1')
        else:
            col.label(text="Bound on the w-approximation error at the texel", icon='BLANK1')
            col.label(text="centres, relative to the brightest table value", icon='BLANK1')
            col.label(text="(the lookup between texels is not included)", icon='BLANK1')
    elif record.get("method") == "taylor":
        digits = record.get("meta", {}).get("digits_lost")
        if digits is not None:
            col.label(text=f"Taylor sum loses about {float(digits):.1f} digits")
    memory = bake_job.table_memory(record, L)
    col = box.column(align=True)
    col.label(text=f"Table memory at L = {L}: {bake_job.format_bytes(memory['float32'])} float32, "
                   f"{bake_job.format_bytes(memory['float16'])} float16", icon='MEMORY')
    col.label(text=f"As Blender RGBA float images: {bake_job.format_bytes(memory['images'])}", icon='BLANK1')


def draw_scene_fit(box, s, material, record, running: bool) -> None:
    """Fit Tables to Scene, what was fitted, and the coverage check (never computed here)."""
    box.label(text="Scene Fit", icon='SCENE_DATA')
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
    fit = (record or {}).get("meta", {}).get("scene_fit") if record else None
    if record is None or record.get("domain") != "scene":
        return
    if fit:
        col = box.column(align=True)
        col.label(text=f"Fitted to frames {fit.get('frame_start')}…{fit.get('frame_end')} "
                       f"(step {fit.get('frame_step')}, {len(fit.get('frames', []))} sampled)", icon='INFO')
        col.label(text=f"{fit.get('samples', 0)} direction pairs; extent {float(fit.get('extent', 2)):.2f}, "
                       f"mean w width {float(fit.get('mean_w_width', 2)):.2f} (paper: 2, 2)", icon='BLANK1')
    row = box.row(align=True)
    row.operator("chebdiff.check_coverage", icon='VIEWZOOM').material = material.name
    row.prop(s, "scene_check_on_frame_change", text="", icon='TIME')
    if s.scene_outside > scene_analysis.OUTSIDE_WARN:
        _wrapped(box, f"The scene has moved outside what was baked: {s.scene_outside:.1%} of the directions at "
                      f"frame {s.scene_outside_frame} (Fit Tables to Scene again)", 'ERROR')
    elif s.scene_outside >= 0:
        box.label(text=f"Frame {s.scene_outside_frame}: inside the baked domain ({s.scene_outside:.1%} outside)",
                  icon='CHECKMARK')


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


class CHEBDIFF_PT_sidebar(bpy.types.Panel):
    bl_label = "Diffraction"
    bl_idname = "CHEBDIFF_PT_sidebar"
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Diffraction"

    def draw(self, context):
        obj = context.active_object
        draw_diffraction(self.layout, context, obj.active_material if obj is not None else None)


CLASSES = (CHEBDIFF_PT_material, CHEBDIFF_PT_sidebar)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
