"""The world as the diffraction term sees it, in the directions the BRDF draws.

The diffraction group evaluates the world's radiance itself (:class:`Radiance`), read live from
the world where its shape allows (:func:`source`):

- ``COLOUR``: a Background shader of a plain colour: the colour × Strength, both driven;
- ``ENVIRONMENT``: a Background fed by an Environment Texture (optionally through a Mapping
  node): the same image, projection and mapping in the group, × the driven Strength. A new
  image or a reloaded file is what the group reads; a different node layout rebuilds it;
- ``CAPTURE``: any other world (a sky texture, mixed shaders, a linked Strength): rendered once
  by Cycles through an equirectangular camera into a small packed float image
  (``chebdiff.world``) at Strength 1, × the driven Strength. The image records what it was
  captured from (:func:`world_signature`); :func:`ensure_capture` captures again when the world
  changed. Capturing renders, so it runs from operators, the batch command and a timer, never
  inside a depsgraph handler: in a background session a procedural world follows its
  Strength, and its other changes after the bake need the batch command's bake (or Bake) to be
  captured.

Drivers are evaluated by Blender itself, so a saved file renders the same without the add-on.
"""
from __future__ import annotations

import json
import math
import os
import tempfile

import bpy
import numpy as np

from .. import contract
from . import nodes

#: Width × height of the capture: 1.4° per pixel, the width of a skin's specular lobe.
CAPTURE_SIZE = (256, 128)
CAPTURE_SAMPLES = 16


def _value(socket):
    value = getattr(socket, "default_value", None)
    if value is None:
        return None
    return [round(float(x), 6) for x in value] if hasattr(value, "__len__") else round(float(value), 6)


def world_signature(world) -> str | None:
    """What a capture of the world depends on (node types, values, links, images), as text; None: no
    world. The Background's unlinked Strength is left out: the group drives it (:class:`Radiance`)."""
    if world is None:
        return None
    tree = node_tree(world)
    if tree is None:
        return json.dumps({"colour": list(world.color)})
    background = _background(tree)
    driven = (background.name, "Strength") if background is not None and not background.inputs[1].is_linked else None
    entries = []
    for node in sorted(tree.nodes, key=lambda n: n.name):
        image = getattr(node, "image", None)
        entries.append([node.name, node.bl_idname, image.name_full if image is not None else None,
                        [[s.identifier, _value(s)] for s in node.inputs
                         if not s.is_linked and (node.name, s.identifier) != driven]])
    links = sorted([link.from_node.name, link.from_socket.identifier, link.to_node.name, link.to_socket.identifier]
                   for link in tree.links)
    return json.dumps([entries, links])


def node_tree(world):
    """The world's node tree, or None where Blender 4.x renders its plain colour (nodes off)."""
    if bpy.app.version < (5, 0, 0) and not world.use_nodes:
        return None
    return world.node_tree


def _linked_node(socket):
    return socket.links[0].from_node if socket.is_linked and socket.links else None


def _background(tree):
    """The Background node feeding the world's active output directly, or None."""
    outputs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputWorld"
               and getattr(n, "target", "ALL") in ("ALL", "CYCLES")]
    output = next((n for n in outputs if n.is_active_output), outputs[0] if outputs else None)
    node = _linked_node(output.inputs["Surface"]) if output is not None else None
    return node if node is not None and node.bl_idname == "ShaderNodeBackground" else None


def _mapping(environment):
    """The Mapping node between the world's coordinates and ``environment`` ('' for none), or None
    where the texture's Vector comes from anything else."""
    node = _linked_node(environment.inputs["Vector"])
    if node is None:
        return ""
    if node.bl_idname != "ShaderNodeMapping" or any(s.is_linked for s in list(node.inputs)[1:]):
        return None
    source_node = _linked_node(node.inputs["Vector"])
    if source_node is None or (source_node.bl_idname == "ShaderNodeTexCoord"
                               and node.inputs["Vector"].links[0].from_socket.name == "Generated"):
        return node
    return None


def source(scene) -> dict | None:
    """How the diffraction term reads ``scene``'s world (module docstring), or None where there is
    none or glossy rays do not see it: {"kind", "world", "background": node name or "", and for
    ENVIRONMENT "environment", "mapping": node names ("": none), "image"; for CAPTURE "image":
    the current capture or None}."""
    world = scene.world
    if world is None or not glossy_visible(scene):
        return None
    tree = node_tree(world)
    if tree is None:
        return {"kind": "COLOUR", "world": world, "background": ""}
    background = _background(tree)
    if background is not None and not background.inputs["Strength"].is_linked:
        colour = _linked_node(background.inputs["Color"])
        if colour is None:
            return {"kind": "COLOUR", "world": world, "background": background.name}
        if colour.bl_idname == "ShaderNodeTexEnvironment" and colour.image is not None \
                and background.inputs["Color"].links[0].from_socket.name == "Color":
            mapping = _mapping(colour)
            if mapping is not None:
                return {"kind": "ENVIRONMENT", "world": world, "background": background.name,
                        "environment": colour.name, "mapping": mapping.name if mapping else "",
                        "image": colour.image}
    return {"kind": "CAPTURE", "world": world,
            "background": background.name if background is not None and not background.inputs[1].is_linked else "",
            "image": captured(scene)}


def is_dark(world_source: dict | None) -> bool:
    """Whether the world adds nothing and cannot change without a depsgraph update (a black, un-animated
    plain colour or an empty capture): the group then leaves the world term out."""
    if world_source is None:
        return True
    world = world_source["world"]
    if world.animation_data is not None:
        return False
    if world_source["kind"] == "CAPTURE":
        image = world_source["image"]
        return image is None or not float(image.get(contract.WORLD_PEAK_PROPERTY, 0.0)) > 0.0
    if world_source["kind"] != "COLOUR":
        return False
    if not world_source["background"]:
        return max(world.color) <= 0.0
    background = world.node_tree.nodes[world_source["background"]]
    colour, strength = background.inputs["Color"].default_value, background.inputs["Strength"].default_value
    return max(colour[:3]) <= 0.0 or strength <= 0.0


def source_signature(world_source: dict | None) -> list | None:
    """What a group built for ``world_source`` depends on (its driven values excluded)."""
    if world_source is None:
        return None
    entry = [world_source["kind"], world_source["world"].name_full, world_source["background"]]
    if world_source["kind"] == "ENVIRONMENT":
        world = world_source["world"]
        environment = world.node_tree.nodes[world_source["environment"]]
        entry += [environment.name, world_source["image"].name_full, environment.projection,
                  environment.interpolation, world_source["mapping"]]
        if world_source["mapping"]:
            entry.append(world.node_tree.nodes[world_source["mapping"]].vector_type)
    elif world_source["kind"] == "CAPTURE":
        image = world_source["image"]
        entry.append(image.get(contract.WORLD_SIGNATURE_PROPERTY) if image is not None else None)
    return entry


def _input_path(node_name: str, index: int) -> str:
    """The data path, from the world, of input ``index``'s value on the world's node ``node_name``."""
    return f'node_tree.nodes["{bpy.utils.escape_identifier(node_name)}"].inputs[{index}].default_value'


class Radiance:
    """The world's radiance (RGB in the working space) inside a diffraction group being built by
    ``b``: values driven by the world, read once per group; :meth:`at` a world-space direction."""

    def __init__(self, b: nodes.Builder, world_source: dict):
        self.b, self.source = b, world_source
        world, background = world_source["world"], world_source["background"]
        self.strength = 1.0
        if background:
            path = _input_path(background, 1)
            self.strength = b.value("World Strength", world.node_tree.nodes[background].inputs[1].default_value)
            nodes.drive(self.strength, None, world, data_path=path, id_type="WORLD")
        self.colour = self.mapping = None
        if world_source["kind"] == "COLOUR":
            if background:
                path = _input_path(background, 0)
                value = world.node_tree.nodes[background].inputs[0].default_value
            else:
                path, value = "color", world.color
            self.colour = b.rgb("World Colour", tuple(value))
            for index in range(3):
                nodes.drive(self.colour, index, world, data_path=f"{path}[{index}]", id_type="WORLD")
        elif world_source["kind"] == "ENVIRONMENT" and world_source["mapping"]:
            self.mapping = world.node_tree.nodes[world_source["mapping"]]

    def _mapped(self, direction, j: int):
        """``direction`` through a copy of the world's Mapping node, its inputs driven."""
        b, world, mapping = self.b, self.source["world"], self.mapping
        node = b.node("ShaderNodeMapping", [(0, direction)], vector_type=mapping.vector_type,
                      name=f"World Mapping {j}")
        for index, socket in enumerate(node.inputs):
            if index == 0 or not socket.enabled:
                continue
            socket.default_value = mapping.inputs[index].default_value
            for axis in range(3):
                nodes.drive(socket, axis, world, id_type="WORLD",
                            data_path=f"{_input_path(mapping.name, index)}[{axis}]")
        return node.outputs[0]

    def at(self, direction, j: int):
        """The radiance toward the world-space unit vector ``direction`` (the ``j``-th BRDF draw)."""
        b, kind = self.b, self.source["kind"]
        if kind == "COLOUR":
            return b.vmath("SCALE", self.colour, scale=self.strength)
        if kind == "ENVIRONMENT":
            world = self.source["world"]
            environment = world.node_tree.nodes[self.source["environment"]]
            vector = self._mapped(direction, j) if self.mapping is not None else direction
            radiance = b.node("ShaderNodeTexEnvironment", [(0, vector)], image=self.source["image"],
                              interpolation=environment.interpolation, projection=environment.projection,
                              name=f"World Radiance {j}").outputs["Color"]
        else:
            radiance = b.node("ShaderNodeTexEnvironment", [(0, direction)], image=self.source["image"],
                              interpolation="Linear", projection="EQUIRECTANGULAR",
                              name=f"World Radiance {j}").outputs["Color"]
        return b.vmath("SCALE", radiance, scale=self.strength) if self.source["background"] else radiance


def glossy_visible(scene) -> bool:
    """Whether glossy rays see the world in Cycles (the world's ray visibility)."""
    world = scene.world
    visibility = getattr(world, "cycles_visibility", None) if world is not None else None
    return bool(getattr(visibility, "glossy", True)) if world is not None else False


def captured(scene):
    """The capture of ``scene``'s world when it is current, else None."""
    image = bpy.data.images.get(contract.WORLD_IMAGE)
    signature = world_signature(scene.world)
    if image is None or signature is None or image.get(contract.WORLD_SIGNATURE_PROPERTY) != signature:
        return None
    return image


def _render_world(scene, path: str) -> None:
    capture = bpy.data.scenes.new("chebdiff world capture")
    camera = bpy.data.objects.new("chebdiff world camera", bpy.data.cameras.new("chebdiff world camera"))
    try:
        capture.world = scene.world
        capture.render.engine = "CYCLES"
        capture.cycles.device = "CPU"
        capture.cycles.samples = CAPTURE_SAMPLES
        capture.cycles.use_denoising = False
        capture.cycles.use_adaptive_sampling = False
        capture.render.resolution_x, capture.render.resolution_y = CAPTURE_SIZE
        capture.render.resolution_percentage = 100
        capture.render.film_transparent = False
        capture.view_settings.view_transform = "Standard"
        capture.view_settings.look = "None"
        capture.view_settings.exposure = 0.0
        capture.render.image_settings.file_format = "OPEN_EXR"
        capture.render.image_settings.color_depth = "32"
        capture.render.filepath = path
        camera.data.type = "PANO"
        camera.data.panorama_type = "EQUIRECTANGULAR"
        # Turned so that the image's (u, v) is the Environment Texture's for the same direction.
        camera.rotation_euler = (math.pi / 2, 0.0, -math.pi / 2)
        capture.collection.objects.link(camera)
        capture.camera = camera
        bpy.ops.render.render(write_still=True, scene=capture.name)
    finally:
        camera_data = camera.data
        bpy.data.objects.remove(camera)
        bpy.data.cameras.remove(camera_data)
        bpy.data.scenes.remove(capture)


def _unit_strength(world):
    """The Background Strength the group drives (:class:`Radiance`): (socket, its value), or None."""
    tree = node_tree(world)
    background = _background(tree) if tree is not None else None
    if background is None or background.inputs["Strength"].is_linked:
        return None
    return background.inputs["Strength"], float(background.inputs["Strength"].default_value)


def capture(scene):
    """Render ``scene``'s world at Strength 1 into the packed float image ``chebdiff.world``; returns it
    (None: no world)."""
    signature = world_signature(scene.world)
    if signature is None:
        return None
    folder = tempfile.mkdtemp(prefix="chebdiff-world-")
    path = os.path.join(folder, "world.exr")
    strength = _unit_strength(scene.world)
    try:
        if strength is not None:
            strength[0].default_value = 1.0
        _render_world(scene, path)
        loaded = bpy.data.images.load(path)
        pixels = np.empty(loaded.size[0] * loaded.size[1] * 4, dtype=np.float32)
        loaded.pixels.foreach_get(pixels)
        width, height = loaded.size
        bpy.data.images.remove(loaded)
    finally:
        if strength is not None:
            strength[0].default_value = strength[1]
        for name in os.listdir(folder):
            os.remove(os.path.join(folder, name))
        os.rmdir(folder)
    pixels = np.nan_to_num(pixels.reshape(height, width, 4), nan=0.0, posinf=0.0, neginf=0.0)
    pixels[..., :3] = np.maximum(pixels[..., :3], 0.0)
    image = bpy.data.images.get(contract.WORLD_IMAGE)
    if image is not None and tuple(image.size) != (width, height):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(contract.WORLD_IMAGE, width, height, alpha=True, float_buffer=True, is_data=True)
    elif image.packed_file is not None:
        image.unpack(method='REMOVE')
        image.source = 'GENERATED'
        image.use_generated_float = True
    image.use_half_precision = False
    image.colorspace_settings.name = "Non-Color"  # the values are the working space's radiance already
    image.use_fake_user = True
    image.pixels.foreach_set(pixels.ravel())
    image.update()
    image.pack()
    image[contract.WORLD_SIGNATURE_PROPERTY] = signature
    image[contract.WORLD_PEAK_PROPERTY] = float(pixels[..., :3].max())
    return image


def ensure_capture(scene):
    """The current capture of ``scene``'s world where the group reads a capture (:func:`source`),
    rendering it when the world changed; None for any other world."""
    found = source(scene)
    if found is None or found["kind"] != "CAPTURE":
        return None
    return found["image"] or capture(scene)
