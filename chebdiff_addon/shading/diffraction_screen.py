"""The "Diffraction Screen": the paper's Figure 1 lab setup as a material.

A patch (an Empty) carries the nanostructure; its object axes are the surface frame (+X
tangent, +Y bitangent, +Z normal). A beam (a sun: its +Z axis points back to the source;
or a point light) lights it. A screen object wearing the "Diffraction Screen" material
shows at each point P the patch's reflected radiance for

    ωv = normalize(P − patch location),  ωi = direction back to the beam's source,

both in the patch's frame, as emission: strength · gamut(colour ⊙ M · (E · XYZ(ωi, ωv))), the
gamut map the skin uses (no channel negative). The
lookup is the very point-lookup group of the skin (:func:`.table_lookup.point_group`, one
source of truth); the patch and the beam reach the nodes through drivers that need no
Python, so moving the patch or the beam updates the screen on any Blender.
"""
from __future__ import annotations

import json
import math

import bpy

from .. import contract
from . import colour_space, diffraction_group, light_data, nodes, table_images, table_lookup

SCREEN_MATERIAL = "Diffraction Screen"
FRAME_GROUP = "chebdiff Screen Frame"
FRAME_VERSION = 2
DEFAULT_SCREEN_STRENGTH = 0.05


def frame_group():
    """World-space patch and beam → ωi, ωv in the patch frame and the beam's irradiance E⊥."""
    group, current = nodes.versioned_group(
        FRAME_GROUP, FRAME_VERSION,
        [("Patch Location", "NodeSocketVector"), ("Patch Rotation", "NodeSocketVector"),
         ("Beam Location", "NodeSocketVector"), ("Beam Rotation", "NodeSocketVector"),
         ("Is Sun", "NodeSocketFloat"), ("Power", "NodeSocketFloat")],
        [("Light", "NodeSocketVector"), ("View", "NodeSocketVector"), ("Irradiance", "NodeSocketFloat")])
    if current:
        return group
    b = nodes.Builder(group)
    gin, gout = nodes.group_io(group, b)
    patch_location, patch_rotation, beam_location, beam_rotation, is_sun, power = (gin.outputs[i] for i in range(6))
    position = b.node("ShaderNodeNewGeometry").outputs["Position"]
    sun_direction = b.node("ShaderNodeVectorRotate", [(0, (0.0, 0.0, 1.0)), ("Rotation", beam_rotation)],
                           rotation_type="EULER_XYZ").outputs[0]
    to_beam = b.vmath("SUBTRACT", beam_location, patch_location)
    d2 = b.math("MAXIMUM", b.vmath("DOT_PRODUCT", to_beam, to_beam), 1e-12)
    light_world = b.vselect(is_sun, b.vmath("NORMALIZE", sun_direction), b.vmath("NORMALIZE", to_beam))
    irradiance = b.math("MULTIPLY", power, b.select(is_sun, 1.0, b.math("DIVIDE", 1.0, b.math("MULTIPLY", d2,
                                                                                               4.0 * math.pi))))
    view_world = b.vmath("NORMALIZE", b.vmath("SUBTRACT", position, patch_location))
    to_local = dict(rotation_type="EULER_XYZ", invert=True)
    light = b.node("ShaderNodeVectorRotate", [(0, light_world), ("Rotation", patch_rotation)], **to_local).outputs[0]
    view = b.node("ShaderNodeVectorRotate", [(0, view_world), ("Rotation", patch_rotation)], **to_local).outputs[0]
    group.links.new(light, gout.inputs["Light"])
    group.links.new(view, gout.inputs["View"])
    group.links.new(irradiance, gout.inputs["Irradiance"])
    b.finish(gout)
    return group


def _screen_mode(scene) -> str:
    return "LINEAR" if scene.render.engine == "CYCLES" else "MANUAL"


def build_screen(material, skin, patch, beam, strength: float = DEFAULT_SCREEN_STRENGTH, f0: float | None = None,
                 L: int | None = None, scene=None) -> None:
    """(Re)build ``material`` as a Diffraction Screen showing ``skin``'s tables on ``patch`` lit by ``beam``."""
    scene = scene if scene is not None else bpy.context.scene
    record = table_images.tables_record(skin)
    found = table_images.table_images(skin)
    if record is None or found is None:
        raise ValueError(f"material {skin.name!r} has no baked tables to show")
    meta = table_lookup.lookup_meta(record)
    L = int(record["L"]) if not L else max(1, min(int(L), int(record["L"])))
    f0 = float(skin.chebdiff.f0) if f0 is None else float(f0)
    mode = _screen_mode(scene)
    tree = nodes.material_tree(material)
    nodes.clear_tree(tree)
    b = nodes.Builder(tree)
    patch_location = b.node("ShaderNodeCombineXYZ", name="Patch Location", label="Patch Location")
    patch_rotation = b.node("ShaderNodeCombineXYZ", name="Patch Rotation", label="Patch Rotation")
    nodes.drive_transform(tree, patch_location, patch, "LOC")
    nodes.drive_transform(tree, patch_rotation, patch, "ROT")
    if light_data.is_light(beam):
        data = light_data.light_nodes(b, 0, beam)
        beam_inputs = [("Beam Location", data["location"]), ("Beam Rotation", data["rotation"]),
                       ("Is Sun", 1.0 if beam.data.type == "SUN" else 0.0), ("Power", data["power"])]
        light_colour = data["colour"]
    else:  # any other object: a unit white sun along its −Z axis
        beam_location = b.node("ShaderNodeCombineXYZ", name="Beam Location", label="Beam Location")
        beam_rotation = b.node("ShaderNodeCombineXYZ", name="Beam Rotation", label="Beam Rotation")
        nodes.drive_transform(tree, beam_location, beam, "LOC")
        nodes.drive_transform(tree, beam_rotation, beam, "ROT")
        beam_inputs = [("Beam Location", beam_location.outputs[0]), ("Beam Rotation", beam_rotation.outputs[0]),
                       ("Is Sun", 1.0), ("Power", 1.0)]
        light_colour = (1.0, 1.0, 1.0)
    frame = b.group(frame_group(), [("Patch Location", patch_location.outputs[0]),
                                    ("Patch Rotation", patch_rotation.outputs[0])] + beam_inputs, name="Screen Frame")
    lookup = table_lookup.point_group(found["tables"], found["domain"], meta, L, mode)
    looked = b.group(lookup, [(0, frame.outputs["Light"]), (1, frame.outputs["View"]), (2, b.value("F0", f0))])
    xyz = b.vmath("SCALE", looked.outputs[0], scale=frame.outputs["Irradiance"])
    rgb = b.vmath("MULTIPLY", b.group(diffraction_group.xyz_group(), [(0, xyz)]).outputs[0], light_colour)
    luminance = [float(x) for x in colour_space.working_luminance()]
    rgb = b.group(diffraction_group.gamut_group(), [(0, rgb), (1, luminance)]).outputs[0]
    rgb = b.vmath("SCALE", rgb, scale=b.value("Strength", strength))
    emission = b.node("ShaderNodeEmission", [(0, rgb), (1, 1.0)])
    output = b.node("ShaderNodeOutputMaterial", [("Surface", emission.outputs[0])])
    output.is_active_output = True
    material.cycles.emission_sampling = "NONE"
    material[contract.SCREEN_PROPERTY] = json.dumps({
        "skin": skin.name, "L": L, "mode": mode, "patch": patch.name, "beam": beam.name if beam is not None else "",
        "images": [image.name for image in found["tables"]]})
    table_lookup.remove_unused()


def make_lab_setup(scene, skin, origin=(0.0, 0.0, 0.0), incidence_deg: float = 20.0, screen_height: float = 1.0,
                   screen_size: float = 3.0, strength: float = DEFAULT_SCREEN_STRENGTH, L: int | None = None,
                   collection=None):
    """Patch (Empty) + beam (sun) + screen (plane above the patch, facing it) at ``origin``.

    Returns (patch, beam, screen, material). The beam comes in at ``incidence_deg`` from the
    patch normal in the patch's XZ plane; the screen spans view directions up to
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
    build_screen(material, skin, patch, beam, strength=strength, L=L, scene=scene)
    return patch, beam, screen, material


def _screen_record(material) -> dict | None:
    try:
        return json.loads(material.get(contract.SCREEN_PROPERTY, "null") or "null")
    except (TypeError, ValueError):
        return None


def scene_screens_state(scene) -> list:
    """What the scene's screens depend on beyond drivers: their lookup mode and skins' images."""
    return [[m.name_full, _screen_mode(scene), table_images.tables_record(bpy.data.materials.get(r["skin"]))
             is not None] for m, r in _scene_screens(scene)]


def _scene_screens(scene):
    seen = set()
    for obj in scene.objects:
        for slot in getattr(obj, "material_slots", ()):
            material = slot.material
            record = _screen_record(material) if material is not None else None
            if record and material.name_full not in seen:
                seen.add(material.name_full)
                yield material, record


def refresh_scene(scene) -> int:
    """Rebuild the scene's Diffraction Screens whose lookup mode or tables changed."""
    rebuilt = 0
    for material, record in list(_scene_screens(scene)):
        skin = bpy.data.materials.get(record["skin"])
        found = table_images.table_images(skin) if skin is not None else None
        current = [image.name for image in found["tables"]] if found else None
        if record["mode"] == _screen_mode(scene) and current == record["images"]:
            continue
        patch, beam = bpy.data.objects.get(record["patch"]), bpy.data.objects.get(record["beam"])
        if found is None or patch is None:
            continue
        tree = material.node_tree
        strength = tree.nodes["Strength"].outputs[0].default_value if "Strength" in tree.nodes else \
            DEFAULT_SCREEN_STRENGTH
        f0 = tree.nodes["F0"].outputs[0].default_value if "F0" in tree.nodes else None
        build_screen(material, skin, patch, beam, strength=strength, f0=f0, L=record["L"], scene=scene)
        rebuilt += 1
    return rebuilt
