"""Diffraction Skin materials: the "Diffraction (chebdiff)" group in a material, kept current.

"Add Diffraction Skin" builds a ready material: a Principled BSDF (the skin's pigment) plus
the group's Shader through an Add Shader, and a UV Tangent node feeding the group's Tangent
(:func:`new_skin_tree`). "Add Diffraction to Material" inserts the group and the tangent
into an existing material instead
(:func:`insert_into_tree`). From then on the add-on only ever touches the nodes it owns
(``contract.OWNED_NODES``, found by name) and the inside of the group: a bake, a change of L,
of the render engine or of the lights (:func:`refresh`) rebuilds the group's inside, keeping
the values typed on the group node; every other node, link and value of the material stays as
the artist left it. :func:`remove_from_tree` takes out exactly what was added.

One reflection: the diffraction term holds the surface's specular reflection (a flat field's
term is a Fresnel mirror), so the shader it is added to (the base) reflects no specular light of
its own: a Principled base's specular level is set to 0 (and given back by Remove) and keeps
its diffuse pigment. The term follows the base's normal: whatever feeds the base's Normal (a
Bump or Normal Map node) feeds the group's Normal too (:func:`follow_base_normal`).

Several materials can share one group: a group is reused by every material whose tables,
L, render path and lights give the same build record (:func:`.diffraction_group.build_record`).
"""
from __future__ import annotations

import json
import math

import bpy

from .. import contract
from . import diffraction_group, light_data, light_loop, nodes, table_images, table_lookup, world_light

#: Owned node names (contract.OWNED_NODES).
GROUP_NODE = contract.OWNED_NODES["group"]
BASE_NODE = contract.OWNED_NODES["base"]
ADD_NODE = contract.OWNED_NODES["add"]
TANGENT_NODE = contract.OWNED_NODES["tangent"]
OUTPUT_NODE = contract.OWNED_NODES["output"]
#: The Principled BSDF's own specular level (Blender 4.0 and newer; "Specular" before).
SPECULAR_INPUTS = ("Specular IOR Level", "Specular")
#: Settings that are the group node's own input values: setting → (socket, setting → socket value,
#: socket value → setting). The node holds them; the setting keeps its value only while the
#: material has no group node (``_kept_key``).
NODE_SETTINGS = {
    "strength": ("Strength", float, float),
    "f0": ("Reflectance", float, float),
    "orientation_deg": ("Orientation", math.radians, math.degrees),
    "scale_size": ("Scale Size", float, float),
    "orientation_jitter_deg": ("Orientation Jitter", math.radians, math.degrees),
    "strength_variation": ("Strength Variation", float, float),
    "scale_bump": ("Scale Bump", float, float),
}


def render_path(scene) -> tuple[str, str]:
    """('OSL' | 'NODES', 'LINEAR' | 'MANUAL') for the scene's engine and shading system."""
    if scene.render.engine == "CYCLES":
        return ("OSL" if scene.cycles.shading_system else "NODES"), "LINEAR"
    return "NODES", "MANUAL"


def objects_wearing(scene, material) -> list:
    """The scene's objects that wear ``material`` in a slot (hidden ones too: a driver may show them)."""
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


def material_lights(scene, material) -> tuple[list, int]:
    """(the lights the material's group evaluates in ``scene``, how many it leaves out beyond the limit): the
    render's lights (of the view layer being edited, when ``scene`` is the context's), the brightest at the
    objects wearing the material kept. The group, the viewport and the scene analysis all use these."""
    points = [tuple(obj.matrix_world.translation) for obj in objects_wearing(scene, material)]
    view_layer = bpy.context.view_layer if bpy.context.scene == scene else None
    return light_data.used_lights(light_data.render_lights(scene, view_layer), points)


def light_layouts(scene, material) -> tuple[list, int]:
    """([(light, 'POINT' | 'SHAPE')] for the group, lights left out beyond the limit)."""
    points = [tuple(obj.matrix_world.translation) for obj in objects_wearing(scene, material)]
    kept, left_out = material_lights(scene, material)
    soft = int(material.chebdiff.soft_samples)
    return [(obj, light_data.sample_layout(obj, points, soft)) for obj in kept], left_out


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
    world = world_light.source(scene)
    tables["world"] = None if world_light.is_dark(world) else world
    layouts, _ = light_layouts(scene, material)
    path, mode = render_path(scene)
    s = material.chebdiff
    record = diffraction_group.build_record(tables, layouts, path, mode, int(s.soft_samples),
                                            s.light_sampling == 'SAMPLED')
    return record, tables, layouts, problem


def _group_with(record: dict):
    for group in bpy.data.node_groups:
        if group.name.startswith(contract.DIFFRACTION_GROUP) and diffraction_group.stored_build_record(group) == record:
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
    if capture_world:
        world_light.ensure_capture(scene)
    table_images.add_choice_density(material)
    record, tables, layouts, problem = desired_record(material, scene)
    _note_problem(material, problem)
    follow_base_normal(material)
    current = node.node_tree
    if not force and current is not None and diffraction_group.stored_build_record(current) == record:
        light_loop.link_material(material)
        return False
    typed = _input_values(node)
    shared = None if force else _group_with(record)
    if shared is not None:
        _point_at(node, shared)
        built = False
    else:
        group = current if current is not None and _users_besides(current, material) == 0 else None
        if group is None:
            group = bpy.data.node_groups.new(contract.DIFFRACTION_GROUP, "ShaderNodeTree")
        path, mode = record["path"], record["mode"]
        diffraction_group.build(group, tables, layouts, path, mode, record["soft_samples"], record["sampled_lights"])
        _point_at(node, group)
        built = True
    _restore_input_values(node, typed)
    light_loop.link_material(material)
    update_values(material)
    remove_unused_groups()
    return built


def _input_values(node) -> dict:
    """{socket name: value} of the group node's unlinked inputs with a value (what the artist typed)."""
    values = {}
    for socket in node.inputs:
        if hasattr(socket, "default_value") and not socket.is_linked:
            value = socket.default_value
            values[socket.name] = tuple(value) if hasattr(value, "__len__") else value
    return values


def _restore_input_values(node, values: dict) -> None:
    """Write back values a rebuilt or re-pointed group node may have lost (a changed interface
    re-creates its sockets with the group's defaults)."""
    for socket in node.inputs:
        if socket.name in values and hasattr(socket, "default_value") and not socket.is_linked:
            socket.default_value = values[socket.name]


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


def _kept_key(setting: str) -> str:
    return "kept_" + setting


def setting_value(settings, setting: str) -> float:
    """A :data:`NODE_SETTINGS` setting of ``material.chebdiff``: the group node's input value (what
    the artist typed on the node), else the value kept for a material without a group node."""
    socket_name, _, from_socket = NODE_SETTINGS[setting]
    material = settings.id_data
    node = group_node(material) if isinstance(material, bpy.types.Material) else None
    if node is not None and socket_name in node.inputs:
        return float(from_socket(node.inputs[socket_name].default_value))
    return float(settings.get(_kept_key(setting), settings.bl_rna.properties[setting].default))


def set_setting_value(settings, setting: str, value: float) -> None:
    """Set a :data:`NODE_SETTINGS` setting: on the group node when the material has one."""
    socket_name, to_socket, _ = NODE_SETTINGS[setting]
    settings[_kept_key(setting)] = float(value)
    material = settings.id_data
    node = group_node(material) if isinstance(material, bpy.types.Material) else None
    if node is not None and socket_name in node.inputs:
        node.inputs[socket_name].default_value = float(to_socket(value))


def _write_kept_values(material, node) -> None:
    """A new group node takes the values the settings kept while there was none."""
    s = material.chebdiff
    for setting, (socket_name, to_socket, _) in NODE_SETTINGS.items():
        if socket_name in node.inputs:
            value = s.get(_kept_key(setting), s.bl_rna.properties[setting].default)
            node.inputs[socket_name].default_value = float(to_socket(value))


def _keep_node_values(material, node) -> None:
    """Before the group node goes: its values become the settings' kept values."""
    s = material.chebdiff
    for setting, (socket_name, _, from_socket) in NODE_SETTINGS.items():
        if socket_name in node.inputs:
            s[_kept_key(setting)] = float(from_socket(node.inputs[socket_name].default_value))


def update_values(material) -> None:
    """Write the material's UV Map setting into the owned tangent node (never its links)."""
    tangent = material.node_tree.nodes.get(TANGENT_NODE)
    if tangent is not None and tangent.bl_idname == "ShaderNodeTangent":
        tangent.uv_map = material.chebdiff.uv_map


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
    _write_kept_values(material, group)
    tangent = _new_node(tree, "ShaderNodeTangent", TANGENT_NODE, (x - 220.0, y))
    tangent.direction_type = "UV_MAP"
    tangent.uv_map = material.chebdiff.uv_map
    tree.links.new(tangent.outputs["Tangent"], group.inputs["Tangent"])
    return group


def new_skin_tree(material) -> None:
    """Replace ``material``'s nodes with the ready Diffraction Skin layout (a new material only):
    a Principled base of the Base Color setting with no specular of its own, plus the term."""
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
    silence_base_specular(group, base)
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
    for shader in base_shaders(material):
        silence_base_specular(group, shader)
    follow_base_normal(material)
    no_emission_sampling(material)


def base_shaders(material) -> list:
    """The shader nodes the term is added to: those upstream of the owned Add Shader's first input
    through shader sockets (Mix and Add Shaders, reroutes), nearest first."""
    tree = material.node_tree
    add = tree.nodes.get(ADD_NODE) if tree is not None else None
    if add is None or add.bl_idname != "ShaderNodeAddShader" or not add.inputs[0].is_linked:
        return []
    queue, found = [add.inputs[0].links[0].from_node], []
    while queue:
        node = queue.pop(0)
        if node in found or node.name == GROUP_NODE:
            continue
        found.append(node)
        queue += [socket.links[0].from_node for socket in node.inputs
                  if socket.type == 'SHADER' and socket.is_linked]
    return found


def base_bsdf(material):
    """The shader whose normal the term follows: the nearest of :func:`base_shaders` with a Normal input."""
    return next((node for node in base_shaders(material)
                 if "Normal" in node.inputs and node.outputs and node.outputs[0].type == 'SHADER'), None)


def _base_record(node) -> dict:
    """The group node's ``contract.BASE_PROPERTY``: {"normal": [node, socket identifier] of the link
    the add-on made into the group's Normal, "specular": [[base node, input, former value], …]}."""
    try:
        record = json.loads(node.get(contract.BASE_PROPERTY, "{}"))
    except (TypeError, ValueError):
        return {}
    return record if isinstance(record, dict) else {}


def _store_base_record(node, record: dict) -> None:
    node[contract.BASE_PROPERTY] = json.dumps(record, sort_keys=True)


def _socket_key(socket) -> list:
    return [socket.node.name, socket.identifier]


def silence_base_specular(group, base) -> None:
    """Set a Principled base's own specular level to 0 (the term reflects the specular light once),
    remembering the former value on the group node for :func:`remove_from_tree`. A linked level,
    or another kind of shader, is left as it is."""
    name = next((n for n in SPECULAR_INPUTS if n in base.inputs), None)
    if base.bl_idname != "ShaderNodeBsdfPrincipled" or name is None or base.inputs[name].is_linked:
        return
    record = _base_record(group)
    record["specular"] = record.get("specular", []) + [[base.name, name, float(base.inputs[name].default_value)]]
    base.inputs[name].default_value = 0.0
    _store_base_record(group, record)


def follow_base_normal(material) -> bool:
    """Feed the group's Normal from whatever feeds the base's Normal (a Bump or Normal Map node), or
    leave it unlinked (the shading normal) when the base's is. A link the artist made into the
    group's Normal themselves stays. Returns True when a link changed."""
    node = group_node(material)
    if node is None or "Normal" not in node.inputs:
        return False
    base = base_bsdf(material)
    target = node.inputs["Normal"]
    source = base.inputs["Normal"].links[0].from_socket if base is not None and base.inputs["Normal"].is_linked \
        else None
    current = target.links[0].from_socket if target.is_linked else None
    record = _base_record(node)
    if current is not None and _socket_key(current) != record.get("normal"):
        return False  # the artist's own link
    if (current and _socket_key(current)) == (source and _socket_key(source)):
        return False
    tree = material.node_tree
    if current is not None:
        tree.links.remove(target.links[0])
    if source is not None:
        tree.links.new(source, target)
        record["normal"] = _socket_key(source)
    else:
        record.pop("normal", None)
    _store_base_record(node, record)
    return True


def normal_state(material) -> str:
    """What feeds the base's Normal ("" when nothing): a change makes :mod:`.material_sync` refresh."""
    base = base_bsdf(material)
    if base is None or not base.inputs["Normal"].is_linked:
        return ""
    return "/".join(_socket_key(base.inputs["Normal"].links[0].from_socket))


def is_untouched_skin(material) -> bool:
    """True for a material as Add Diffraction Skin made it: only the add-on's nodes, linked only to
    each other (values typed on them do not count)."""
    tree = material.node_tree
    if tree is None or tree.nodes.get(BASE_NODE) is None or tree.nodes.get(OUTPUT_NODE) is None:
        return False
    owned = set(contract.OWNED_NODES.values())
    return all(node.name in owned for node in tree.nodes) and \
        all(link.from_node.name in owned and link.to_node.name in owned for link in tree.links)


def remove_from_tree(material) -> None:
    """Take out what :func:`insert_into_tree` or :func:`new_skin_tree` added, and nothing else: the
    group node and its links; the Add Shader, its first input linked again to where it fed; EEVEE's
    output nodes; the tangent (unless the artist uses it elsewhere); an output made for a material that had none,
    when nothing reaches it. A base whose specular level is still 0 gets its former value back. The
    values typed on the group node stay in the settings (a later Add uses them)."""
    tree = material.node_tree
    node = group_node(material)
    if tree is None or node is None:
        return
    record = _base_record(node)
    _keep_node_values(material, node)
    add = tree.nodes.get(ADD_NODE)
    if add is not None and add.bl_idname == "ShaderNodeAddShader":
        previous = add.inputs[0].links[0].from_socket if add.inputs[0].is_linked else None
        targets = [link.to_socket for link in add.outputs[0].links]
        tree.nodes.remove(add)
        for socket in targets if previous is not None else ():
            tree.links.new(previous, socket)
    tree.nodes.remove(node)
    for name in (contract.OWNED_NODES["eevee_add"], contract.OWNED_NODES["eevee_output"]):
        if tree.nodes.get(name) is not None:  # EEVEE's output (5.3+): nothing of the artist's is in it
            tree.nodes.remove(tree.nodes[name])
    tangent = tree.nodes.get(TANGENT_NODE)
    if tangent is not None and not any(link.to_node.name not in contract.OWNED_NODES.values()
                                       for link in tangent.outputs[0].links):
        tree.nodes.remove(tangent)
    output = tree.nodes.get(OUTPUT_NODE)
    if output is not None and tree.nodes.get(BASE_NODE) is None and not any(s.is_linked for s in output.inputs):
        tree.nodes.remove(output)
    for base_name, level_name, former in record.get("specular", []):
        base = tree.nodes.get(base_name)
        if base is not None and level_name in base.inputs and base.inputs[level_name].default_value == 0.0:
            base.inputs[level_name].default_value = former
    remove_unused_groups()


def take_out(material) -> None:
    """The diffraction out of ``material``: the add-on's nodes (:func:`remove_from_tree`), the
    table images no other material uses, the tables record and the bake's outcome."""
    remove_from_tree(material)
    table_images.remove_material_images(material)
    if contract.TABLES_PROPERTY in material:
        del material[contract.TABLES_PROPERTY]
    s = material.chebdiff
    s.status, s.error_by_L_json, s.last_warning, s.last_note = 'NONE', "", "", ""


def delete_if_unused(name: str) -> bool:
    """Delete the named material and its table images when no object uses it; True if deleted."""
    material = bpy.data.materials.get(name)
    if material is None or material.users > 0:
        return False
    table_images.remove_material_images(material)
    bpy.data.materials.remove(material)
    remove_unused_groups()
    return True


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
