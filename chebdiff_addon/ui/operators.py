"""The material operators (thin: the logic lives in :mod:`..bake` and :mod:`..shading`); the bake's
own are in :mod:`.bake_operators`.

- ``chebdiff.import_heightfield``: choose a height-field file (sets source = FILE).
- ``chebdiff.add_lab_setup``: the paper's Figure 1 lab setup (:func:`.diffraction_screen.make_lab_setup`)
  for the material's tables.
- ``chebdiff.apply_skin``: "Add Diffraction Skin" to the selected objects.
- ``chebdiff.add_to_material``: "Add Diffraction to Material": the diffraction group added to
  an existing material, whose nodes stay as they are.
- ``chebdiff.load_tables``: use tables from an .exr written by ``python -m precompute bake``.
- ``chebdiff.use_skin_preset``: the measured scales of a snake skin's scan (``field_notes.SKIN_PRESETS``).
- ``chebdiff.remove_skin``: take the diffraction off the selected objects' materials: an untouched
  Diffraction Skin goes whole, any other material keeps everything but what the add-on added.
"""
from __future__ import annotations

import os

import bpy
from bpy.props import BoolProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ...precompute.readers import SUPPORTED_EXTENSIONS
from ...precompute.tablefile import TableFileError, load_tables
from .. import contract
from ..bake import assignment, bake_results, bake_settings, bake_worker, field_notes
from ..shading import diffraction_screen, skin_material, table_images
from . import bake_text, uv_check

SHADEABLE_TYPES = {'MESH', 'CURVE', 'SURFACE', 'META', 'FONT'}


def target_material(context, name: str = "") -> bpy.types.Material | None:
    """The named material, else the one being edited, else the active object's."""
    if name:
        return bpy.data.materials.get(name)
    material = getattr(context, "material", None)
    if material is not None:
        return material
    obj = getattr(context, "active_object", None) or getattr(context, "object", None)
    return obj.active_material if obj is not None else None


def selected_shadeable(context) -> list:
    objects = [o for o in (getattr(context, "selected_objects", None) or []) if o.type in SHADEABLE_TYPES]
    active = getattr(context, "active_object", None)
    if not objects and active is not None and active.type in SHADEABLE_TYPES:
        objects = [active]
    return objects


def has_tables(material) -> bool:
    return material is not None and table_images.table_images(material) is not None


def redraw_panels(context) -> None:
    window_screen = getattr(context, "screen", None)
    if window_screen is None:
        return
    for area in window_screen.areas:
        if area.type in {'PROPERTIES', 'VIEW_3D'}:
            area.tag_redraw()


class CHEBDIFF_OT_import_heightfield(bpy.types.Operator, ImportHelper):
    """Choose a height-field file for the diffraction bake"""

    bl_idname = "chebdiff.import_heightfield"
    bl_label = "Import Height Field"
    bl_options = {'REGISTER', 'UNDO'}

    filter_glob: StringProperty(default=";".join(f"*{e}" for e in SUPPORTED_EXTENSIONS), options={'HIDDEN'})
    material: StringProperty(name="Material", default="", options={'SKIP_SAVE'})
    check: BoolProperty(name="Check File", description="Load the file once to check it", default=True)

    def execute(self, context):
        material = target_material(context, self.material)
        if material is None:
            self.report({'ERROR'}, "no material to set the height field on (select an object with a material)")
            return {'CANCELLED'}
        path = bpy.path.abspath(self.filepath)
        if os.path.splitext(path)[1].lower() not in SUPPORTED_EXTENSIONS:
            self.report({'ERROR'}, f"{path}: unsupported height-field type; supported: "
                                   f"{', '.join(SUPPORTED_EXTENSIONS)}")
            return {'CANCELLED'}
        settings = material.chebdiff
        units = ""
        if self.check:
            candidate = bake_settings.BakeSettings(source='FILE', filepath=path, override_units=settings.override_units,
                                              pixel_size_um=settings.pixel_size_um, height_um=settings.height_um)
            try:
                field, messages = bake_settings.load_field(candidate)
            except bake_settings.BakeError as exc:
                settings.last_error = str(exc)
                self.report({'ERROR'}, str(exc))
                return {'CANCELLED'}
            for message in messages:
                self.report({'WARNING'}, message)
            units = bake_text.units_text(bake_settings.cached_file_units(path), settings.override_units) + "; "
        settings.filepath = self.filepath
        settings.source = 'FILE'
        settings.last_error = ""
        preset = field_notes.skin_preset(path)
        offer = f" (the {preset[0]} preset sets its measured scales)" if preset else ""
        self.report({'INFO'}, f"height field {os.path.basename(path)} set on {material.name!r}: {units}bake to "
                              f"use it{offer}")
        return {'FINISHED'}


class CHEBDIFF_OT_use_skin_preset(bpy.types.Operator):
    """Use the measured pixel size and height range of this snake skin's scan"""

    bl_idname = "chebdiff.use_skin_preset"
    bl_label = "Use Measured Scales"
    bl_options = {'REGISTER', 'UNDO'}

    material: StringProperty(name="Material", default="", options={'SKIP_SAVE'})

    def execute(self, context):
        material = target_material(context, self.material)
        preset = field_notes.skin_preset(material.chebdiff.filepath) if material is not None else None
        if preset is None:
            self.report({'ERROR'}, "the scan file is not one of the measured snake skins")
            return {'CANCELLED'}
        material.chebdiff.pixel_size_um, material.chebdiff.height_um = preset[1:]
        self.report({'INFO'}, f"{preset[0]}: {preset[1]:g} µm pixels, {preset[2]:g} µm height range; bake to use them")
        return {'FINISHED'}


class CHEBDIFF_OT_add_lab_setup(bpy.types.Operator):
    """Add a lab setup at the 3D cursor: a patch of this material's nanostructure, a beam lighting it and a \
screen above it showing its diffraction pattern"""

    bl_idname = "chebdiff.add_lab_setup"
    bl_label = "Add Diffraction Screen (Lab Setup)"
    bl_options = {'REGISTER', 'UNDO'}

    material: StringProperty(name="Material", default="", options={'SKIP_SAVE'})
    incidence_deg: FloatProperty(name="Incidence (°)", description="Beam angle from the patch normal",
                                 default=20.0, min=0.0, max=89.0)
    screen_height: FloatProperty(name="Screen Height", description="Distance of the screen above the patch",
                                 default=1.0, min=1e-3, subtype='DISTANCE')
    screen_size: FloatProperty(name="Screen Size", description="Side of the square screen", default=3.0,
                               min=1e-3, subtype='DISTANCE')
    strength: FloatProperty(name="Strength", description="Brightness of the screen's image (0: the default)",
                            default=0.0, min=0.0)

    def execute(self, context):
        material = target_material(context, self.material)
        if material is None or not has_tables(material):
            self.report({'ERROR'}, "the lab setup needs a material with baked tables (Bake first)")
            return {'CANCELLED'}
        strength = self.strength if self.strength > 0 else diffraction_screen.DEFAULT_SCREEN_STRENGTH
        try:
            patch, beam, screen_obj, screen_material = diffraction_screen.make_lab_setup(
                context.scene, material, origin=tuple(context.scene.cursor.location),
                incidence_deg=self.incidence_deg, screen_height=self.screen_height, screen_size=self.screen_size,
                strength=strength, L=int(material.chebdiff.L), collection=context.collection)
        except Exception as exc:
            self.report({'ERROR'}, f"lab setup failed: {type(exc).__name__}: {exc}")
            return {'CANCELLED'}
        for obj in context.view_layer.objects:
            obj.select_set(False)
        for obj in (patch, beam, screen_obj):
            obj.select_set(True)
        context.view_layer.objects.active = screen_obj
        self.report({'INFO'}, f"lab setup for {material.name!r}: {patch.name}, {beam.name}, {screen_obj.name} "
                              f"({screen_material.name})")
        return {'FINISHED'}


class CHEBDIFF_OT_apply_skin(bpy.types.Operator):
    """Give the selected objects the diffraction material (baking the tables first if needed)"""

    bl_idname = "chebdiff.apply_skin"
    bl_label = "Add Diffraction Skin"
    bl_options = {'REGISTER', 'UNDO'}

    material: StringProperty(name="Material", description="Material to use (created if missing)",
                             default=bake_results.DEFAULT_MATERIAL_NAME)
    new_material: BoolProperty(name="New Material", description="Always create a new material", default=False)
    bake: BoolProperty(name="Bake", description="Bake the tables if the material has none", default=True)

    @classmethod
    def poll(cls, context):
        return bool(selected_shadeable(context))

    def execute(self, context):
        objects = selected_shadeable(context)
        if not objects:
            self.report({'ERROR'}, "select a mesh (or curve, text, surface) object")
            return {'CANCELLED'}
        name = self.material or bake_results.DEFAULT_MATERIAL_NAME
        material = None if self.new_material else bpy.data.materials.get(name)
        if material is None:
            material = bpy.data.materials.new(name)
            skin_material.new_skin_tree(material)
        else:
            bake_results.ensure_skin(material)  # Blender's default nodes only: the ready layout; else added to
        for obj in objects:
            skin_material.assign_material(obj, material)
        return _finish_skin(self, context, material, objects, self.bake)


def _finish_skin(op, context, material, objects, bake: bool):
    """Warn about missing UV maps, then use the tables the material has or bake them."""
    names = ", ".join(o.name for o in objects) or material.name
    for warning in uv_check.skin_warnings(objects, material.chebdiff.uv_map):
        op.report({'WARNING'}, warning)
    if has_tables(material):
        skin_material.refresh(material, context.scene, force=True)
        op.report({'INFO'}, f"{material.name!r} on {names}")
        return {'FINISHED'}
    if not bake:
        op.report({'INFO'}, f"{material.name!r} on {names} (not baked yet: it renders no diffraction)")
        return {'FINISHED'}
    if bpy.app.background or context.window is None:
        level, message = bake_results.bake_material(material, scene=context.scene)
        op.report({level}, f"{material.name!r} on {names}: {message}")
        return {'CANCELLED'} if level == 'ERROR' else {'FINISHED'}
    bpy.ops.chebdiff.bake('INVOKE_DEFAULT', material=material.name)
    op.report({'INFO'}, f"{material.name!r} on {names}; baking its tables…")
    return {'FINISHED'}


class CHEBDIFF_OT_add_to_material(bpy.types.Operator):
    """Add the diffraction colours to the active material: its nodes stay, its base shader's specular goes to 0 \
(the diffraction holds it) and the diffraction follows its normal"""

    bl_idname = "chebdiff.add_to_material"
    bl_label = "Add Diffraction to Material"
    bl_options = {'REGISTER', 'UNDO'}

    material: StringProperty(name="Material", default="", options={'SKIP_SAVE'})
    bake: BoolProperty(name="Bake", description="Bake the tables if the material has none", default=True)

    def execute(self, context):
        material = target_material(context, self.material)
        if material is None:
            self.report({'ERROR'}, "no material to add the diffraction to (select an object with a material)")
            return {'CANCELLED'}
        if skin_material.is_skin(material):
            self.report({'INFO'}, f"{material.name!r} already has the diffraction group")
            return {'CANCELLED'}
        skin_material.insert_into_tree(material)
        users = [o for o in context.scene.objects if any(sl.material == material for sl in o.material_slots)]
        return _finish_skin(self, context, material, users, self.bake)


class CHEBDIFF_OT_load_tables(bpy.types.Operator, ImportHelper):
    """Use tables from an OpenEXR table file (made by the command line's bake)"""

    bl_idname = "chebdiff.load_tables"
    bl_label = "Load Tables"
    bl_options = {'REGISTER', 'UNDO'}

    filename_ext = ".exr"
    filter_glob: StringProperty(default="*.exr", options={'HIDDEN'})
    material: StringProperty(name="Material", default="", options={'SKIP_SAVE'})

    def execute(self, context):
        path = bpy.path.abspath(self.filepath)
        material = target_material(context, self.material)
        objects = selected_shadeable(context) if material is None else []
        if material is None and not objects:
            self.report({'ERROR'}, f"{path}: no material or object to load the tables onto")
            return {'CANCELLED'}
        if material is not None and bake_worker.running_job(material) is not None:
            return self._refuse(material, f"{path}: a bake of {material.name!r} is running and would replace "
                                          f"these tables when it finishes; cancel it or wait")
        slots, created = assignment.slots_of(objects), None
        try:
            tables = load_tables(path)  # the whole file checked before anything changes
            if material is None:  # a new material: never another object's
                material = created = bpy.data.materials.new(bake_results.DEFAULT_MATERIAL_NAME)
                for obj in objects:
                    skin_material.assign_material(obj, material)
            bake_results.apply_tables(material, tables)  # every image computed before the first one changes
        except Exception as exc:  # never leave Blender in a bad state over a file
            assignment.restore(slots, created)
            known = isinstance(exc, (TableFileError, bake_settings.BakeError, ValueError))
            reason = str(exc) if known else f"cannot use these tables ({type(exc).__name__}: {exc})"
            return self._refuse(None if created else material,
                                reason if reason.startswith(path) else f"{path}: {reason}")
        s = material.chebdiff
        s.max_L = tables.count
        s.resolution = tables.grid.size
        s.domain = {"reachable": 'REACHABLE', "scene": 'SCENE'}.get(tables.domain, 'PAPER')
        level = 'WARNING' if s.last_warning else 'INFO'
        self.report({level}, f"loaded {tables.count} {tables.method} tables ({tables.grid.size}²) from "
                             f"{os.path.basename(path)} into {material.name!r}"
                             + (f" ({s.last_warning})" if s.last_warning else ""))
        return {'FINISHED'}

    def _refuse(self, material, message: str):
        """Say why the file is refused (in ``last_error`` too); the tables, the other settings and the status
        stay as they were."""
        if material is not None:
            material.chebdiff.last_error = message
        self.report({'ERROR'}, message + "; the previous tables are kept")
        return {'CANCELLED'}


class CHEBDIFF_OT_remove_skin(bpy.types.Operator):
    """Take the diffraction off the selected objects' materials: only what it added goes, the material's own \
nodes, links and values stay"""

    bl_idname = "chebdiff.remove_skin"
    bl_label = "Remove Diffraction"
    bl_options = {'REGISTER', 'UNDO'}

    delete_unused: BoolProperty(name="Delete Unused", default=True,
                                description="Delete an untouched Diffraction Skin material once no object uses it")

    @classmethod
    def poll(cls, context):
        return bool(selected_shadeable(context))

    def execute(self, context):
        whole, taken_out = set(), set()
        for obj in selected_shadeable(context):
            for slot in obj.material_slots:
                material = slot.material
                if material is None or not (skin_material.is_skin(material) or contract.TABLES_PROPERTY in material):
                    continue
                if material.name in bake_worker.ACTIVE_JOBS:
                    self.report({'WARNING'}, f"{material.name!r} is baking: cancel the bake first")
                    continue
                if skin_material.is_untouched_skin(material):  # nothing of the artist's in it: the material goes
                    whole.add(material.name)
                    slot.material = None
                elif material.name not in taken_out:
                    taken_out.add(material.name)
                    skin_material.take_out(material)
        deleted = {name for name in whole if self.delete_unused and skin_material.delete_if_unused(name)}
        if not whole and not taken_out:
            self.report({'WARNING'}, "no diffraction on the selected objects")
            return {'CANCELLED'}
        self.report({'INFO'}, f"diffraction removed: {', '.join(sorted(whole | taken_out))}"
                              + (f" (deleted {', '.join(sorted(deleted))})" if deleted else ""))
        return {'FINISHED'}


CLASSES = (
    CHEBDIFF_OT_import_heightfield,
    CHEBDIFF_OT_use_skin_preset,
    CHEBDIFF_OT_add_lab_setup,
    CHEBDIFF_OT_apply_skin,
    CHEBDIFF_OT_add_to_material,
    CHEBDIFF_OT_load_tables,
    CHEBDIFF_OT_remove_skin,
)


def menu_func(self, context):
    self.layout.operator(CHEBDIFF_OT_apply_skin.bl_idname, icon='MATERIAL')


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.VIEW3D_MT_object.append(menu_func)


def unregister():
    bpy.types.VIEW3D_MT_object.remove(menu_func)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
