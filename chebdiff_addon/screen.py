"""The "Diffraction Screen": the paper's Figure 1 lab setup as a material.

A patch (an Empty or the patch plane) carries the nanostructure; its object axes are
the surface frame (+X tangent, +Y bitangent, +Z normal). A beam (a sun: its +Z axis
points back to the source; or a point light) lights it. A screen object wearing the
"Diffraction Screen" material shows at each point P the patch's BRDF for

    ωv = normalize(P − patch location),  ωi = direction back to the beam's source,

both in the patch's frame, as emission: gain · colour ⊙ M · (E · XYZ(ωi, ωv)). The
lookups are the very ``chebdiff Diffraction`` node group of :mod:`.material` (one
source of truth); the patch and beam reach the nodes through non-scripted drivers
(:mod:`.lights`), so moving or rotating the patch or the beam updates the screen.
The screen uses the node path in every engine (Cycles SVM or OSL, EEVEE).
"""
from __future__ import annotations

import json
import math

import bpy

from . import lights, material as mat

SCREEN_MATERIAL = "Diffraction Screen"
SCREEN_FRAME_GROUP = "chebdiff Screen Frame"
SCREEN_KEY = "chebdiff_screen"
SCREEN_FRAME_VERSION = 1
PATCH_LOCATION = "Patch Location"
PATCH_ROTATION = "Patch Rotation"


def screen_frame_group():
    """World-space patch and beam data → ωi, ωv in the patch frame, and the irradiance."""
    group, current = mat.versioned_group(
        SCREEN_FRAME_GROUP, SCREEN_FRAME_VERSION,
        [("Patch Location", "NodeSocketVector"), ("Patch Rotation", "NodeSocketVector"),
         ("Light Location", "NodeSocketVector"), ("Light Direction", "NodeSocketVector"),
         ("Is Sun", "NodeSocketFloat"), ("Energy", "NodeSocketFloat")],
        [("Light Direction", "NodeSocketVector"), ("View Direction", "NodeSocketVector"),
         ("Irradiance", "NodeSocketFloat")])
    if current:
        return group
    b = mat.Builder(group)
    gin, gout = mat._group_io(group, b)
    patch_loc, patch_rot, light_loc, light_dir, is_sun, energy = (gin.outputs[i] for i in range(6))
    position = b.node("ShaderNodeNewGeometry").outputs["Position"]
    to_local = dict(rotation_type="EULER_XYZ", invert=True)
    view_world = b.vmath("NORMALIZE", b.vmath("SUBTRACT", position, patch_loc))
    light_world, irradiance = mat.light_incidence(b, patch_loc, light_loc, light_dir, is_sun, energy)
    wi = b.node("ShaderNodeVectorRotate", [(0, light_world), ("Rotation", patch_rot)], **to_local).outputs[0]
    wv = b.node("ShaderNodeVectorRotate", [(0, view_world), ("Rotation", patch_rot)], **to_local).outputs[0]
    group.links.new(wi, gout.inputs[0])
    group.links.new(wv, gout.inputs[1])
    group.links.new(irradiance, gout.inputs[2])
    b.place(gout, max(b.depth.values()) + 1)
    return group


def _bind_beam(tree, beam) -> None:
    """Slot 0 of the screen: a light through :func:`lights.bind_light`, any other object
    as a unit-strength white sun along its −Z axis."""
    if lights.is_light(beam) or beam is None:
        lights.bind_light(tree, 0, beam)
        return
    names = lights.slot_names(0)
    nodes = tree.nodes
    lights.bind_object_transform(tree, nodes[names["location"]], nodes[names["rotation"]], beam)
    nodes[names["colour"]].outputs[0].default_value = (1.0, 1.0, 1.0, 1.0)
    nodes[names["energy"]].outputs[0].default_value = 1.0
    nodes[names["is_sun"]].outputs[0].default_value = 1.0


def ensure_screen_material(material, images, tables_meta, patch, beam, gain: float = 1000.0,
                           f0: float = 0.04, L: int | None = None, scene=None) -> None:
    """(Re)build ``material`` as a Diffraction Screen for ``patch`` lit by ``beam``."""
    scene = scene if scene is not None else bpy.context.scene
    images = [im if not isinstance(im, str) else bpy.data.images[im] for im in images]
    meta = mat.normalise_meta(tables_meta, len(images))
    images = [im for im in images if im.name != meta["domain_image"]]
    if tables_meta and tables_meta.get("L"):
        images = images[: int(tables_meta["L"])]
    if not images:
        raise ValueError("ensure_screen_material needs at least one table image")
    L = len(images) if not L else max(1, min(int(L), len(images)))
    _, mode = mat.render_path(scene, L)
    for image in images[:L]:
        mat._prepare_image(image)
    if bpy.app.version < (5, 0, 0) and not material.use_nodes:
        material.use_nodes = True
    mat.no_emission_sampling(material)
    tree = material.node_tree
    mat._clear(tree)
    b = mat.Builder(tree)
    gain_socket = mat._value_node(b, mat.GAIN, gain)
    f0_socket = mat._value_node(b, mat.F0, f0)
    patch_loc = b.node("ShaderNodeCombineXYZ", name=PATCH_LOCATION, label=PATCH_LOCATION).outputs[0]
    patch_rot = b.node("ShaderNodeCombineXYZ", name=PATCH_ROTATION, label=PATCH_ROTATION).outputs[0]
    location, direction, light_colour, energy, is_sun = mat._light_nodes(b, 0)
    frame = mat.group_node(b, screen_frame_group(), [(0, patch_loc), (1, patch_rot), (2, location), (3, direction),
                                                     (4, is_sun), (5, energy)], name="Screen Frame")
    core = mat.diffraction_group(images, meta, L, mode)
    diff = mat.group_node(b, core, [(0, frame.outputs[0]), (1, frame.outputs[1]), (2, f0_socket)],
                          name="Screen Diffraction")
    xyz = b.vmath("SCALE", diff.outputs[0], scale=frame.outputs[2])
    rgb = mat.group_node(b, mat.xyz_group(), [(0, xyz)], name="Screen XYZ to RGB").outputs[0]
    rgb = b.vmath("SCALE", b.vmath("MULTIPLY", rgb, light_colour), scale=gain_socket)
    emission = b.node("ShaderNodeEmission", [(0, rgb), (1, 1.0)], name=mat.EMISSION)
    out = b.node("ShaderNodeOutputMaterial", [("Surface", emission.outputs[0])], name="Material Output")
    out.is_active_output = True
    lights.bind_object_transform(tree, tree.nodes[PATCH_LOCATION], tree.nodes[PATCH_ROTATION], patch)
    _bind_beam(tree, beam)
    material[SCREEN_KEY] = json.dumps({
        "images": [im.name for im in images], "meta": meta, "L": L, "mode": mode,
        "patch": patch.name if patch is not None else "", "beam": beam.name if beam is not None else "",
    })
    mat.remove_unused_groups()


def update_screen_material(material, gain: float | None = None, f0: float | None = None) -> None:
    nodes = material.node_tree.nodes
    if gain is not None:
        nodes[mat.GAIN].outputs[0].default_value = float(gain)
    if f0 is not None:
        nodes[mat.F0].outputs[0].default_value = float(f0)


def make_lab_setup(scene, images, tables_meta, origin=(0.0, 0.0, 0.0), incidence_deg: float = 20.0,
                   screen_height: float = 1.0, screen_size: float = 3.0, gain: float = 1000.0,
                   L: int | None = None, collection=None):
    """Patch (Empty) + beam (sun) + screen (plane above the patch, facing it) at ``origin``.

    Returns (patch, beam, screen, material). The beam comes in at ``incidence_deg`` from
    the patch normal in the patch's XZ plane; the screen spans view directions up to
    atan(screen_size / (2 · screen_height)) from the normal.
    """
    collection = collection if collection is not None else scene.collection
    ox, oy, oz = origin
    patch = bpy.data.objects.new("Diffraction Patch", None)
    patch.empty_display_type = "PLAIN_AXES"
    patch.empty_display_size = 0.2
    patch.location = origin
    collection.objects.link(patch)

    beam_data = bpy.data.lights.new("Beam", "SUN")
    beam_data.energy = 1.0
    beam_data.angle = 0.0
    beam = bpy.data.objects.new("Beam", beam_data)
    beam.location = (ox + 0.5 * math.sin(math.radians(incidence_deg)), oy, oz + 0.5)
    beam.rotation_euler = (0.0, math.radians(incidence_deg), 0.0)
    collection.objects.link(beam)

    mesh = bpy.data.meshes.new("Diffraction Screen")
    h = 0.5 * screen_size
    mesh.from_pydata([(-h, -h, 0.0), (h, -h, 0.0), (h, h, 0.0), (-h, h, 0.0)], [], [(0, 1, 2, 3)])
    mesh.uv_layers.new(name="UVMap")
    screen = bpy.data.objects.new("Diffraction Screen", mesh)
    screen.location = (ox, oy, oz + screen_height)
    collection.objects.link(screen)
    material = bpy.data.materials.get(SCREEN_MATERIAL) or bpy.data.materials.new(SCREEN_MATERIAL)
    screen.data.materials.append(material)
    ensure_screen_material(material, images, tables_meta, patch, beam, gain=gain, L=L, scene=scene)
    return patch, beam, screen, material


def refresh_screen_material(material, scene) -> bool:
    """Rebuild a Diffraction Screen whose lookup mode no longer fits the scene's engine."""
    record = json.loads(material.get(SCREEN_KEY, "null") or "null")
    if not record:
        return False
    _, mode = mat.render_path(scene, int(record["L"]))
    if mode == record["mode"]:
        return False
    images = [bpy.data.images.get(name) for name in record["images"]]
    if any(image is None for image in images):
        return False
    nodes = material.node_tree.nodes
    gain = nodes[mat.GAIN].outputs[0].default_value if mat.GAIN in nodes else 1000.0
    f0 = nodes[mat.F0].outputs[0].default_value if mat.F0 in nodes else 0.04
    meta = dict(record["meta"])
    ensure_screen_material(material, images, meta, bpy.data.objects.get(record["patch"]),
                           bpy.data.objects.get(record["beam"]), gain=gain, f0=f0, L=record["L"], scene=scene)
    return True
