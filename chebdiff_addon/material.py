"""Diffraction Skin materials: the "Diffraction (chebdiff)" group in a material, kept current.

"Add Diffraction Skin" builds a ready material: a Principled BSDF (the skin's pigment) plus
the group's Shader through an Add Shader, and a UV Tangent node feeding the group's Tangent
(:func:`new_skin_tree`). "Add Diffraction to Material" inserts the group and the tangent
into an existing material instead
(:func:`insert_into_tree`). From then on the add-on only ever touches the nodes it owns
(``contract.OWNED_NODES``, found by name) and the inside of the group: a bake, a change of L,
of the render engine or of the lights (:func:`refresh`) rebuilds the group's inside, and a
setting (:func:`update_values`) writes its own input values; every other node, link and
value of the material stays as the artist left it.

Several materials can share one group: a group is reused by every material whose tables,
L, render path and lights give the same build record (:func:`.diffraction_group.build_record`).
"""
from __future__ import annotations

import math

import bpy

from . import colour, contract, diffraction_group, light_loop, lights, nodes, table_images, table_lookup, world_light

#: Owned node names (contract.OWNED_NODES).
GROUP_NODE = contract.OWNED_NODES["group"]
BASE_NODE = contract.OWNED_NODES["base"]
ADD_NODE = contract.OWNED_NODES["add"]
TANGENT_NODE = contract.OWNED_NODES["tangent"]
OUTPUT_NODE = contract.OWNED_NODES["output"]


def render_path(scene) -> tuple[str, str]:
    """('OSL' | 'NODES', 'LINEAR' | 'MANUAL') for the scene's engine and shading system."""
    if scene.render.engine == "CYCLES":
        return ("OSL" if scene.cycles.shading_system else "NODES"), "LINEAR"
    return "NODES", "MANUAL"


def material_objects(scene, material) -> list:
    """The scene's objects that wear ``material`` in a slot."""
    return [obj for obj in scene.objects
            if any(slot.material == material for slot in getattr(obj, "material_slots", ()))]


def assign_material(obj, material: bpy.types.Material) -> None:
    """Put ``material`` in the object's active slot (a first slot if it has none)."""
    if obj.data is None or not hasattr(obj.data, "materials"):
        return
    if len(obj.material_slots) == 0:
        obj.data.materials.append(material)
    else:
        obj.material_slots[obj.active_material_index].material = material


def light_layouts(scene, material) -> tuple[list, int]:
    """([(light, 'POINT' | 'SHAPE')] for the group, lights left out beyond the limit)."""
    points = [tuple(obj.matrix_world.translation) for obj in material_objects(scene, material)]
    kept, left_out = lights.used_lights(lights.render_lights(scene, bpy.context.view_layer
                                                             if bpy.context.scene == scene else None), points)
    soft = int(material.chebdiff.soft_samples)
    return [(obj, lights.sample_layout(obj, points, soft)) for obj in kept], left_out


def table_set(material) -> tuple[dict, str]:
    """(the ``tables`` argument of :func:`.diffraction_group.build`, a problem or "").

    Missing or broken table images give an empty set (the term renders black), and the
    problem says why, so the panel and the console can tell.
    """
    record = table_images.tables_record(material)
    empty = {"meta": None, "L": 0, "images": [], "domain_image": None, "sampling": {}}
    if record is None:
        return empty, "not baked yet"
    found = table_images.table_images(material)
    if found is None:
        return empty, "the table images are missing (deleted?): the diffraction renders black; bake again"
    meta = table_lookup.lookup_meta(record)
    L = max(1, min(int(material.chebdiff.L), int(record["L"])))
    return {"meta": meta, "L": L, "images": found["tables"][:L], "domain_image": found["domain"],
            "sampling": found["sampling"]}, ""


def desired_record(material, scene) -> tuple[dict, dict, list, str]:
    """(build record, tables, light layouts, problem) of the group ``material`` should use in ``scene``."""
    tables, problem = table_set(material)
    world = world_light.captured(scene) if world_light.glossy_visible(scene) else None
    tables["world"] = world if world_light.lit(world) else None
    layouts, _ = light_layouts(scene, material)
    path, mode = render_path(scene)
    s = material.chebdiff
    record = diffraction_group.build_record(tables, layouts, path, mode, int(s.soft_samples))
    return record, tables, layouts, problem


def _group_with(record: dict):
    for group in bpy.data.node_groups:
        if group.name.startswith(contract.DIFFRACTION_GROUP) and diffraction_group.built_record(group) == record:
            return group
    return None


def _users_besides(group, material) -> int:
    count = 0
    for other in bpy.data.materials:
        if other == material or other.node_tree is None:
            continue
        count += sum(1 for node in other.node_tree.nodes if node.bl_idname == "ShaderNodeGroup"
                     and node.node_tree == group)
    return count


def group_node(material):
    """The material's owned group node, or None."""
    tree = material.node_tree
    node = tree.nodes.get(GROUP_NODE) if tree is not None else None
    return node if node is not None and node.bl_idname == "ShaderNodeGroup" else None


def refresh(material, scene=None, force: bool = False, capture_world: bool = False) -> bool:
    """Point the material's group node at a group built for its current tables, L, engine, lights and world.

    Reuses a group with the same build record (another material's), else rebuilds the
    material's own group in place when no other material uses it, else builds a new one.
    ``capture_world`` renders the world first when its capture is missing or stale (never from
    a handler). Returns True when anything was built. Writes a missing-tables problem to
    ``last_warning``.
    """
    node = group_node(material)
    if node is None:
        return False
    scene = scene if scene is not None else bpy.context.scene
    if capture_world and world_light.glossy_visible(scene):
        world_light.ensure_capture(scene)
    record, tables, layouts, problem = desired_record(material, scene)
    _note_problem(material, problem)
    current = node.node_tree
    if not force and current is not None and diffraction_group.built_record(current) == record:
        light_loop.link_material(material)
        return False
    shared = None if force else _group_with(record)
    if shared is not None:
        _point_at(node, shared)
        built = False
    else:
        group = current if current is not None and _users_besides(current, material) == 0 else None
        if group is None:
            group = bpy.data.node_groups.new(contract.DIFFRACTION_GROUP, "ShaderNodeTree")
        path, mode = record["path"], record["mode"]
        diffraction_group.build(group, tables, layouts, path, mode, record["soft_samples"])
        _point_at(node, group)
        built = True
    light_loop.link_material(material)
    update_values(material)
    remove_unused_groups()
    return built


def _point_at(node, group) -> None:
    """Set a group node's tree; assigning the tree it already has would re-create its sockets
    and drop their links, so only a different tree is assigned."""
    if node.node_tree != group:
        node.node_tree = group


def _note_problem(material, problem: str) -> None:
    s = material.chebdiff
    parts = [p for p in s.last_warning.split("; ") if p and "table images are missing" not in p]
    if problem and "missing" in problem:
        parts.append(problem)
        print(f"chebdiff: {material.name}: {problem}")
    text = "; ".join(parts)
    if text != s.last_warning:
        s.last_warning = text


def update_values(material) -> None:
    """Write the material's settings into the owned nodes' values (never their links)."""
    s = material.chebdiff
    node = group_node(material)
    if node is not None:
        for name, value in (("Strength", s.strength), ("F0", s.f0), ("Orientation", math.radians(s.orientation_deg))):
            if name in node.inputs:
                node.inputs[name].default_value = float(value)
    tangent = material.node_tree.nodes.get(TANGENT_NODE)
    if tangent is not None and tangent.bl_idname == "ShaderNodeTangent":
        tangent.uv_map = s.uv_map


def _new_node(tree, bl_idname: str, name: str, location):
    node = tree.nodes.new(bl_idname)
    node.name = name
    node.label = name.replace("chebdiff ", "")
    node.location = location
    return node


def _owned_support_nodes(material, x: float, y: float):
    """The owned group node and UV tangent at (x, y); links tangent → group."""
    tree = material.node_tree
    inside = bpy.data.node_groups.new(contract.DIFFRACTION_GROUP, "ShaderNodeTree")
    diffraction_group.build(inside, table_set(material)[0], [], *render_path(bpy.context.scene),
                            int(material.chebdiff.soft_samples))
    group = _new_node(tree, "ShaderNodeGroup", GROUP_NODE, (x, y))
    group.node_tree = inside  # after its interface exists, so the node's inputs take its defaults
    tangent = _new_node(tree, "ShaderNodeTangent", TANGENT_NODE, (x - 220.0, y))
    tangent.direction_type = "UV_MAP"
    tree.links.new(tangent.outputs["Tangent"], group.inputs["Tangent"])
    return group


def new_skin_tree(material) -> None:
    """Replace ``material``'s nodes with the ready Diffraction Skin layout (a new material only)."""
    tree = nodes.material_tree(material)
    tree.nodes.clear()
    base = _new_node(tree, "ShaderNodeBsdfPrincipled", BASE_NODE, (0.0, 300.0))
    base.inputs["Base Color"].default_value = (*material.chebdiff.base_color, 1.0)
    group = _owned_support_nodes(material, 0.0, -250.0)
    add = _new_node(tree, "ShaderNodeAddShader", ADD_NODE, (350.0, 100.0))
    output = _new_node(tree, "ShaderNodeOutputMaterial", OUTPUT_NODE, (550.0, 100.0))
    output.is_active_output = True
    tree.links.new(base.outputs[0], add.inputs[0])
    tree.links.new(group.outputs["Shader"], add.inputs[1])
    tree.links.new(add.outputs[0], output.inputs["Surface"])
    no_emission_sampling(material)


def insert_into_tree(material) -> None:
    """Add the group to an existing material: its Shader is added to what reaches the Surface output."""
    tree = nodes.material_tree(material)
    if group_node(material) is not None:
        return
    output = next((n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial" and n.is_active_output), None)
    if output is None:
        output = _new_node(tree, "ShaderNodeOutputMaterial", OUTPUT_NODE, (600.0, 0.0))
        output.is_active_output = True
    x, y = output.location.x - 250.0, output.location.y - 300.0
    group = _owned_support_nodes(material, x, y)
    add = _new_node(tree, "ShaderNodeAddShader", ADD_NODE, (output.location.x - 180.0, output.location.y))
    surface = output.inputs["Surface"]
    previous = surface.links[0].from_socket if surface.is_linked else None
    if previous is not None:
        tree.links.new(previous, add.inputs[0])
    tree.links.new(group.outputs["Shader"], add.inputs[1])
    tree.links.new(add.outputs[0], surface)
    output.location.x += 200.0
    no_emission_sampling(material)


def no_emission_sampling(material) -> None:
    """The diffraction emission is a BRDF term, not a lamp: Cycles must not sample it as a
    mesh light (other surfaces would 'see' it, which only adds noise and cost)."""
    material.cycles.emission_sampling = "NONE"


def is_skin(material) -> bool:
    return material is not None and material.node_tree is not None and group_node(material) is not None


def scene_skins(scene) -> list:
    """The diffraction materials worn by ``scene``'s objects."""
    found = {}
    for obj in scene.objects:
        for slot in getattr(obj, "material_slots", ()):
            if is_skin(slot.material):
                found[slot.material.name_full] = slot.material
    return list(found.values())


def refresh_scene(scene) -> int:
    """:func:`refresh` every diffraction material of ``scene``; returns how many were rebuilt."""
    return sum(int(refresh(material, scene)) for material in scene_skins(scene))


def remove_unused_groups() -> int:
    """Drop diffraction and lookup groups no material uses any more."""
    doomed = [g for g in bpy.data.node_groups if g.name.startswith(contract.DIFFRACTION_GROUP) and g.users == 0]
    for group in doomed:
        bpy.data.node_groups.remove(group)
    return len(doomed) + table_lookup.remove_unused()


def left_out_lights(scene, material) -> int:
    """How many of the render's lights the material's group leaves out (beyond the limit)."""
    return light_layouts(scene, material)[1]


def working_space_changed() -> bool:
    """True when the file's working space differs from the one the XYZ → RGB group was built for."""
    group = bpy.data.node_groups.get(diffraction_group.XYZ_GROUP)
    row = group.nodes.get("Row 0") if group is not None else None
    if row is None:
        return False
    return [round(x, 6) for x in row.inputs[1].default_value] != [round(float(x), 6)
                                                                  for x in colour.working_matrix()[0]]
