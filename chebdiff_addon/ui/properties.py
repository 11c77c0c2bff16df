"""Settings stored in the .blend file: ``material.chebdiff`` and ``scene.chebdiff``.

``material.chebdiff`` (:class:`ChebdiffMaterialSettings`) holds what a bake needs (the
nanostructure, the method, table counts and resolution, the light spectrum), what the
material's nodes read (strength, F0, orientation, pigment, UV map, quality L, soft-light
samples) and the outcome of the last bake. ``scene.chebdiff`` holds the viewport preview
switch. Strength, Reflectance, Orientation and the per-scale variation (Scale Size, Orientation
Jitter, Strength Variation, Scale Bump) are the group node's own input values
(:data:`.skin_material.NODE_SETTINGS`): the panel shows what is typed on the node and a rebake keeps it.
Changing the UV map updates the owned tangent node (:func:`.skin_material.update_values`),
changing a setting that shapes the nodes (L, soft-light samples) rebuilds the inside of its
diffraction group (:func:`.skin_material.refresh`); editing a setting never raises.

Lengths of the nanostructure are in micrometres, independent of the scene's unit system:
a structure's pixel size is a physical constant whatever scale the scene is modelled at,
and Blender's length subtype would display and parse it through the scene's Unit Scale.
"""
from __future__ import annotations

import json
import math

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty, StringProperty

from ...precompute import validation
from .. import contract
from ..bake import bake_worker, field_notes
from ..shading import skin_material, viewport

#: Base Color of a new skin: a snake's dark pigment (linear reflectance), under the diffraction colours.
DEFAULT_PIGMENT = (0.008, 0.008, 0.008)


def _is_skin(self) -> bool:
    material = self.id_data
    return isinstance(material, bpy.types.Material) and contract.TABLES_PROPERTY in material


def _values_update(self, context):
    if _is_skin(self):
        try:
            skin_material.update_values(self.id_data)
        except Exception as exc:  # editing a setting never raises
            print(f"chebdiff: material update skipped: {exc}")


def _node_setting(setting: str, **options):
    """A FloatProperty that is the group node's input value (:func:`.skin_material.setting_value`)."""
    def read(self):
        try:
            return skin_material.setting_value(self, setting)
        except Exception:  # a panel's draw never raises
            return float(options["default"])

    def write(self, value):
        try:
            skin_material.set_setting_value(self, setting, value)
        except Exception as exc:  # editing a setting never raises
            print(f"chebdiff: {setting} not written to the node: {exc}")

    return FloatProperty(get=read, set=write, **options)


def _structure_update(self, context):
    if _is_skin(self):
        try:
            skin_material.refresh(self.id_data, getattr(context, "scene", None))
        except Exception as exc:
            print(f"chebdiff: material rebuild skipped: {exc}")


def _L_update(self, context):
    if self.method == 'TAYLOR' and self.L % 2 == 0:  # Method B sums 2N+1 powers
        self.L = self.L + 1 if self.L + 1 <= max(self.max_L, 1) else max(self.L - 1, 1)
        return  # the assignment above ran this callback again, with the odd value
    _structure_update(self, context)


def _auto_L_update(self, context):
    """Auto on, or its tolerance changed: pick the smallest L meeting the tolerance."""
    if not self.auto_L or not _is_skin(self):
        return
    try:
        bake_worker.apply_auto_L(self.id_data)
    except Exception as exc:
        print(f"chebdiff: Auto quality skipped: {exc}")


def _base_colour_update(self, context):
    material = self.id_data
    tree = getattr(material, "node_tree", None)
    node = tree.nodes.get(skin_material.BASE_NODE) if tree is not None else None
    if node is not None and node.bl_idname == "ShaderNodeBsdfPrincipled":
        node.inputs["Base Color"].default_value = (*self.base_color, 1.0)


def _resolution_update(self, context):
    if self.resolution % 2 == 0:  # the texel grid is 2N+1 wide
        self.resolution += 1


def _viewport_preview_update(self, context):
    if not self.viewport_preview:
        viewport.free_resources()  # release GPU textures and batches at once
    screen = getattr(context, "screen", None)
    for area in getattr(screen, "areas", ()):
        if area.type == 'VIEW_3D':
            area.tag_redraw()


class ChebdiffMaterialSettings(bpy.types.PropertyGroup):
    # --- the nanostructure ------------------------------------------------------------
    source: EnumProperty(
        name="Nanostructure",
        description="Where the surface's nanostructure (its height field) comes from",
        items=[
            ('BUILTIN', "Built-in Snake Skin", "A procedural finger-like nanostructure like a snake's scales; "
                                                "no file needed"),
            ('FILE', "Measured Scan", "A measured or modelled height field: an AFM scan (Gwyddion .gwy/.gsf, "
                                       "text matrix) or an image (PNG, TIFF, OpenEXR) or a NumPy .npy in µm"),
        ],
        default='BUILTIN',
    )
    filepath: StringProperty(name="Scan File", description="The height-field file of the nanostructure",
                             subtype='FILE_PATH', default="")
    override_units: BoolProperty(
        name="Override Units",
        description="Use the pixel size and height range below instead of the file's own units (Gwyddion files, "
                    "text matrices with units, float images and .npy carry them; 8- and 16-bit images need a "
                    "height range)",
        default=False,
    )
    pixel_size_um: FloatProperty(
        name="Pixel Size",
        description="Lateral size of one height-field pixel, in micrometres (µm); a scan file's own pixel size is "
                    "used instead unless Override Units is on",
        default=0.1, min=validation.PIXEL_SIZE_RANGE_UM[0], max=validation.PIXEL_SIZE_RANGE_UM[1], soft_min=0.005,
        soft_max=1.0, precision=4, step=1,
    )
    height_um: FloatProperty(
        name="Height Range",
        description="Height of an 8- or 16-bit image's full scale (white), or the range other heights are rescaled "
                    "to, in micrometres (µm); a scan file's own height units are used instead unless Override Units "
                    "is on",
        default=field_notes.DEFAULT_HEIGHT_UM, min=0.0, max=validation.MAX_HEIGHT_RANGE_UM, soft_max=2.0,
        precision=4, step=1,
    )
    builtin_size_px: IntProperty(
        name="Structure Samples", description="Side of the built-in nanostructure in pixels (more: a larger patch)",
        default=256, min=validation.FIELD_SIZE_RANGE_PX[0], max=validation.FIELD_SIZE_RANGE_PX[1],
    )
    # --- how the tables are baked --------------------------------------------------
    method: EnumProperty(
        name="Method",
        description="How the view-dependent colour is tabulated",
        items=[
            ('CHEBYSHEV', "Chebyshev", "Chebyshev series in the half-vector's height (Dhillon & Ghosh 2016): two "
                                       "to four tables suffice"),
            ('TAYLOR', "Taylor", "Taylor series (Dhillon et al. 2014), for comparison: needs many more tables, "
                                 "an odd count"),
        ],
        default='CHEBYSHEV',
    )
    max_L: IntProperty(
        name="Highest Quality",
        description="The highest Quality a bake prepares (each step is one more texture per light; Chebyshev: "
                    "at most 8, Taylor: odd): more takes longer to bake and more memory",
        default=4, min=1, max=199, soft_max=8,
    )
    resolution: IntProperty(
        name="Table Resolution",
        description="Texels per side of each table (odd): 251 for interactive work, 501 as in the paper; finer "
                    "tables show sharper colours in close-ups",
        default=251, min=3, max=2001, soft_max=1001, update=_resolution_update,
    )
    domain: EnumProperty(
        name="Angle Range",
        description="Which viewing and lighting angles the tables cover",
        items=[
            ('PAPER', "All Angles", "Every pair of directions, as in the paper"),
            ('REACHABLE', "All Angles, Fitted", "Every pair of directions, with each texel's range fitted to the "
                                                "angles that can reach it (converges with fewer tables)"),
            ('SCENE', "This Scene", "Only the angles the scene's cameras, lights and objects produce over the frame "
                                    "range (Fit Tables to Scene): less memory, fewer tables"),
        ],
        default='PAPER',
    )
    illuminant: EnumProperty(
        name="Light Spectrum",
        description="The spectrum the colours are computed for; each lamp's colour then tints it",
        items=[
            ('E', "Equal Energy", "Flat spectrum (CIE illuminant E): white lamps look white"),
            ('D65', "Daylight", "Noon daylight (CIE illuminant D65)"),
            ('A', "Incandescent", "Tungsten lamp (CIE illuminant A)"),
            ('FILE', "From File", "A spectral power distribution from a CSV file of 'wavelength nm, value' rows "
                                  "(a laser: one line)"),
        ],
        default='E',
    )
    illuminant_path: StringProperty(name="Spectrum File", description="CSV of 'wavelength nm, value' rows",
                                    subtype='FILE_PATH', default="")
    tiles: IntProperty(
        name="Sparkle Smoothing",
        description="For a scan much larger than the patch light stays coherent over: 0 = automatic, "
                    "1 = the whole scan as one patch, N = the colours of N overlapping patches across the scan "
                    "averaged (less sparkle, a smoother sheen)",
        default=0, min=0, max=256, soft_max=16,
    )
    # --- scene fit (angle range This Scene) -------------------------------------------
    scene_max_frames: IntProperty(
        name="Frames Sampled", description="At most this many frames of the frame range are analysed",
        default=24, min=1, max=1000, soft_max=100,
    )
    scene_frame_step: IntProperty(
        name="Frame Step", description="Analyse every k-th frame (0: spread automatically over the frame range)",
        default=0, min=0, soft_max=50,
    )
    scene_max_vertices: IntProperty(
        name="Vertices per Object", description="At most this many vertices (corners) of each object are analysed",
        default=2000, min=1, soft_max=20000,
    )
    scene_frustum: BoolProperty(name="Camera View Only", description="Keep only surface points the camera sees",
                                default=True)
    scene_grid_exponent: FloatProperty(
        name="Detail Near the Mirror",
        description="How strongly the fitted tables crowd their detail around the mirror direction: 5, as in "
                    "the paper, keeps most of it there; 2 spreads it evenly over the angles the scene uses",
        default=2.0, min=1.0, max=8.0,
    )
    scene_check_on_frame_change: BoolProperty(
        name="Check on Frame Change",
        description="After frame changes, check that the camera and lights stay inside what was baked (throttled)",
        default=True,
    )
    scene_outside: FloatProperty(name="Outside Baked Range", default=-1.0,
                                 description="Share of the last checked frame's directions outside the baked range "
                                             "(-1: not checked)")
    scene_outside_frame: IntProperty(name="Checked Frame", description="The frame last checked", default=0)
    scene_check_seconds: FloatProperty(name="Check Time", description="Seconds the last check took", default=0.0)
    # --- the material ----------------------------------------------------------------
    L: IntProperty(
        name="Quality",
        description="How closely the colours follow the exact ones: each step adds one texture lookup per light "
                    "(slower); the estimated error is shown below; at most the Highest Quality baked",
        default=2, min=1, max=199, soft_max=8, update=_L_update,
    )
    auto_L: BoolProperty(
        name="Auto",
        description="Use the fewest tables whose estimated error is within the tolerance",
        default=False, update=_auto_L_update,
    )
    error_tolerance: FloatProperty(
        name="Error Tolerance",
        description="Error allowed by Auto quality, relative to the brightest reflection: a bound on how far the "
                    "tables' series may depart from the exact colour at the texel centres",
        default=0.02, min=1e-6, max=1.0, soft_min=1e-4, soft_max=0.2, precision=4, step=0.1, subtype='FACTOR',
        update=_auto_L_update,
    )
    strength: _node_setting(
        "strength", name="Strength",
        description="Multiplies the physical brightness of the diffraction colours (1: energy-conserving, as a "
                    "real surface of this reflectance); the diffraction node's Strength",
        default=contract.DEFAULT_STRENGTH, min=0.0, soft_max=10.0,
    )
    f0: _node_setting(
        "f0", name="Reflectance",
        description="Share of light reflected straight back (the Fresnel reflectance at normal incidence, F0): "
                    "0.045 for keratin (snake scales) or chitin (insect wings), 0.04 for most plastics",
        default=contract.DEFAULT_SKIN_F0, min=0.001, max=1.0, precision=3,
    )
    orientation_deg: _node_setting(
        "orientation_deg", name="Orientation",
        description="Rotation of the nanostructure about the surface normal, in degrees",
        default=0.0, soft_min=-180.0, soft_max=180.0,
    )
    scale_size: _node_setting(
        "scale_size", name="Scale Size",
        description="Size of one scale in the UV map's units (1: the whole map): the cells the variations below "
                    "pick their random values in",
        default=0.02, min=1e-5, max=1.0, precision=4, step=0.1,
    )
    orientation_jitter_deg: _node_setting(
        "orientation_jitter_deg", name="Orientation Jitter",
        description="Each scale's nanostructure turns by a random angle within ± this many degrees about the "
                    "normal (0: every scale follows Orientation)",
        default=0.0, min=0.0, max=180.0,
    )
    strength_variation: _node_setting(
        "strength_variation", name="Strength Variation",
        description="Each scale's brightness is Strength × a random factor within 1 ± this (0: all scales alike)",
        default=0.0, min=0.0, max=1.0, subtype='FACTOR',
    )
    scale_bump: _node_setting(
        "scale_bump", name="Scale Bump",
        description="How much each scale's dome tilts the diffraction's normal toward its rim (0: flat; the "
                    "base's own normal is not changed)",
        default=0.0, min=0.0, max=1.0, subtype='FACTOR',
    )
    base_color: FloatVectorProperty(
        name="Base Color",
        description="Colour of the skin's pigment under the diffraction layer (the base's Base Color; a snake's "
                    "is nearly black)",
        subtype='COLOR', size=3, min=0.0, max=1.0, default=DEFAULT_PIGMENT, update=_base_colour_update,
    )
    uv_map: StringProperty(
        name="UV Map", description="UV map whose U direction orients the nanostructure (empty: the active one)",
        default="", update=_values_update,
    )
    soft_samples: IntProperty(
        name="Soft Light Samples",
        description="Lights of visible size (suns, spheres, area lights) are integrated over their shape by "
                    "multiple importance sampling, with this many light and reflection samples per render "
                    "sample (more: less noise, slower); 0 treats every light as a point",
        default=1, min=0, max=4, update=_structure_update,
    )
    light_sampling: EnumProperty(
        name="Light Sampling",
        description="How many of the scene's lights each render sample evaluates",
        items=[('ALL', "Every Light", "Each render sample evaluates every light: the least noise per sample, "
                                     "a cost that grows with the number of lights"),
               ('SAMPLED', "Sampled", "Each render sample evaluates the light that brings most of the light to "
                                      "the point and one of the others, chosen by its brightness there toward "
                                      "the surface's reflection: a cost that grows far more slowly with the "
                                      "lights, a little more noise per sample and less at equal render time")],
        default='ALL', update=_structure_update,
    )
    # --- the last bake (written by bake_results on the main thread) ------------------------
    status: EnumProperty(
        name="Status", description="Outcome of the last bake",
        items=[('NONE', "Not Baked", "No tables yet"), ('DONE', "Baked", "The tables are in the file"),
               ('FAILED', "Failed", "The last bake failed; earlier tables, if any, are kept"),
               ('CANCELLED', "Cancelled", "The last bake was cancelled; earlier tables, if any, are kept")],
        default='NONE',
    )
    last_error: StringProperty(name="Last Error", description="Why the last bake or load failed", default="")
    last_warning: StringProperty(name="Last Warning", description="What the last bake or build warned about",
                                 default="")
    last_note: StringProperty(name="Last Note", description="What the last bake noted, for information",
                              default="")
    bake_seconds: FloatProperty(name="Bake Time", description="Seconds the last bake took", default=0.0)
    error_by_L_json: StringProperty(
        name="Estimated Error by Quality", default="",
        description="JSON list: estimated error for 1, 2, … tables, relative to the brightest reflection",
    )

    def error_by_L(self) -> list[float]:
        try:
            return [float(e) for e in json.loads(self.error_by_L_json or "[]")]
        except (ValueError, TypeError):
            return []

    def orientation_rad(self) -> float:
        return math.radians(self.orientation_deg)


class ChebdiffSceneSettings(bpy.types.PropertyGroup):
    viewport_preview: BoolProperty(
        name="Viewport Preview",
        description="Draw the diffraction colours in the 3D viewport, in any shading mode (GPU preview)",
        default=False,
        update=_viewport_preview_update,
    )


CLASSES = (ChebdiffMaterialSettings, ChebdiffSceneSettings)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Material.chebdiff = bpy.props.PointerProperty(type=ChebdiffMaterialSettings)
    bpy.types.Scene.chebdiff = bpy.props.PointerProperty(type=ChebdiffSceneSettings)


def unregister():
    del bpy.types.Scene.chebdiff
    del bpy.types.Material.chebdiff
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
