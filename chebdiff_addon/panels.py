"""The "Diffraction" panels: Material Properties and the 3D View sidebar tab.

Both draw the same thing (:func:`draw_diffraction`) for the material being edited
(Properties) or the active object's active material (sidebar). ``layout.progress``
exists from Blender 4.0 on; without it the progress is drawn as text.
"""
from __future__ import annotations

import bpy

from . import bake_job, table_images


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
    box.prop(s, "L")
    if record is not None:
        L = min(s.L, int(record.get("L", s.L)))
        errors = s.error_by_L()
        if errors and 1 <= L <= len(errors):
            box.label(text=f"Estimated error at L = {L}: {errors[L - 1]:.1e} of the peak")
        elif record.get("method") == "taylor":
            digits = record.get("meta", {}).get("digits_lost")
            if digits is not None:
                box.label(text=f"Taylor sum loses about {float(digits):.1f} digits")
        memory = bake_job.memory_bytes(int(record.get("grid_size", 0)), L, bool(record.get("domain_image")))
        box.label(text=f"Texture memory at L = {L}: {bake_job.format_bytes(memory)}")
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
