"""EEVEE's light loop (Blender 5.3+): the diffraction term of every light, shadowed by EEVEE.

Blender 5.3 gives EEVEE materials a loop over the lights that reach a pixel: whatever feeds a
Light Accumulation node's Light inputs is evaluated once per light, with Light Evaluation
(direction, shape-integrated irradiance, spot cone and influence cut-off), Light Info (colour,
power) and Shadow Raycast (EEVEE's own shadow maps) for that light. Cycles has no such loop
(there these nodes render black), so the diffraction group keeps its node path for Cycles and
for older Blender, and when built for EEVEE on 5.3+ adds a second output, ``EEVEE Shader``:
the loop's term plus the world's term of the node path. The material carries both through two outputs, the
artist's (every engine, Cycles uses it) and an owned one with target EEVEE
(:func:`link_material`).

Per light, with ωi the direction to the light's centre (local frame of the group):

    RGB = gamut(M · XYZ(ωi, ωv, F0) · E⊥ · mask · shadow · colour) · Strength · Mask

XYZ per unit irradiance facing the light is ``Tables.evaluate`` (:func:`.table_lookup.point_group`);
E⊥ = π · Factor · Power, with Factor from Light Evaluation (mode DIFFUSE) at a normal pointed at
the light, so its cosine is 1 and what remains is the falloff or, for spheres and areas, the
shape's integral (Power is Light Info's intensity / π). In Cycles' units: a sun's strength,
P/(4π d²) for a point light, L_e·A·cos θl/d² for a small area light (:mod:`.light_groups`).
The light's specular factor and glossy visibility reach the term through the Glossy Light
input, which EEVEE scales by them. A light of visible size that the group knows is integrated
over its shape instead (:func:`.diffraction_group._loop_shapes`); any other is seen in the one
direction of its centre, where its shape only scales E⊥ (README, "Known limits").
"""
from __future__ import annotations

import math

import bpy

from .. import contract
from . import nodes, table_lookup

#: The diffraction group's output the EEVEE Material Output takes (Blender 5.3+ only).
OUTPUT = "EEVEE Shader"
LOOP_NODES = ("ShaderNodeLightAccumulation", "ShaderNodeLightEvaluation", "ShaderNodeLightInfo",
              "ShaderNodeShadowRaycast")
#: Shadow Raycast's softness: 1 follows the light's size (EEVEE's own penumbra).
SHADOW_SOFTNESS = 1.0

EEVEE_ADD_NODE = contract.OWNED_NODES["eevee_add"]
EEVEE_OUTPUT_NODE = contract.OWNED_NODES["eevee_output"]


def available() -> bool:
    """True on a Blender whose EEVEE has the light-loop nodes (5.3 and later)."""
    return bpy.app.version >= (5, 3, 0) and all(hasattr(bpy.types, name) for name in LOOP_NODES)


def wanted(mode: str) -> bool:
    """Whether a diffraction group built for this filter ``mode`` gets the ``EEVEE Shader``:
    'MANUAL' is the mode of every engine but Cycles (:func:`.skin_material.render_path`), so Cycles'
    groups stay as they are and an EEVEE group keeps its node path for Cycles and older EEVEE."""
    return mode == "MANUAL" and available()


def shader(b: nodes.Builder, frame, tables: dict, to_rgb, gamut, luminance, weight, shape=None):
    """The Light Accumulation's shader: every light's RGB term (module docstring) as Glossy Light.

    ``frame``: (T, B, N, P, ωv local, F0) sockets of the group; ``tables`` as for
    :func:`.diffraction_group.build`; ``to_rgb``, ``gamut``: the XYZ → working-space and gamut
    groups; ``luminance``: the working space's Y row; ``weight``: Strength × Mask; ``shape``:
    None, or ``shape(light position)`` → (XYZ, is shaped): a light of visible size integrated over
    its shape, which then replaces the centre's term (its spot cone included).
    """
    t, bt, n, position, view, f0 = frame
    # The direction first (an evaluation whose Factor is unused skips EEVEE's shape integral), then
    # the irradiance at a normal along it: the shape's integral facing the light.
    centre = b.node("ShaderNodeLightEvaluation", [("Position", position)], name="Light Loop Direction")
    direction = centre.outputs["Direction"]
    facing = b.node("ShaderNodeLightEvaluation", [("Position", position), ("Normal", direction)],
                    name="Light Loop Irradiance", mode="DIFFUSE")
    info = b.node("ShaderNodeLightInfo", name="Light Loop Light")
    shadow = b.node("ShaderNodeShadowRaycast", [("Position", position), ("Softness", SHADOW_SOFTNESS)],
                    name="Light Loop Shadow")
    lookup = table_lookup.point_group(tables["images"], tables["domain_image"], tables["meta"], tables["L"],
                                      "MANUAL")
    xyz = b.group(lookup, [(0, b.local(direction, t, bt, n)), (1, view), (2, f0)]).outputs[0]
    irradiance = b.math("MULTIPLY", b.math("MULTIPLY", facing.outputs["Factor"], info.outputs["Power"]),
                        b.math("MULTIPLY", facing.outputs["Mask"], math.pi))
    xyz = b.vmath("SCALE", xyz, scale=irradiance)
    if shape is not None:
        shaped_xyz, is_shaped = shape(info.outputs["Position"])
        xyz = b.vmath("MULTIPLY_ADD", xyz, b.math("SUBTRACT", 1.0, is_shaped), shaped_xyz)
    rgb = b.group(to_rgb, [(0, xyz)]).outputs[0]
    lit = b.vmath("MULTIPLY", b.vmath("MULTIPLY", rgb, info.outputs["Color"]), shadow.outputs["Color"])
    mapped = b.vmath("SCALE", b.group(gamut, [(0, lit), (1, luminance)]).outputs[0], scale=weight)
    accumulation = b.node("ShaderNodeLightAccumulation", [("Glossy Light", mapped)], name="Light Loop")
    return accumulation.outputs["Shader"]


# --------------------------------------------------------------------------- the material

def _surface_source(material):
    """What the artist's shading reaches the diffraction Add Shader with (None: nothing)."""
    add = material.node_tree.nodes.get(contract.OWNED_NODES["add"])
    if add is None or add.bl_idname != "ShaderNodeAddShader" or not add.inputs[0].is_linked:
        return None
    return add.inputs[0].links[0].from_socket


def _owned(tree, bl_idname: str, name: str, location):
    node = tree.nodes.get(name)
    if node is not None and node.bl_idname != bl_idname:
        tree.nodes.remove(node)
        node = None
    if node is None:
        node = tree.nodes.new(bl_idname)
        node.name = name
        node.label = name.replace("chebdiff ", "")
        node.location = location
    return node


def _link(tree, source, target) -> None:
    """Link ``source`` → ``target`` (or unlink it for None), only where that changes anything,
    so that a depsgraph handler calling this does not trigger itself again."""
    current = target.links[0].from_socket if target.is_linked else None
    if current == source:
        return
    for link in list(target.links):
        tree.links.remove(link)
    if source is not None:
        tree.links.new(source, target)


def link_material(material) -> None:
    """Give ``material`` the owned EEVEE output (Blender 5.3+), or take it away.

    With a group that has the ``EEVEE Shader`` output: an Add Shader of the artist's shading
    (what feeds the diffraction Add Shader) and that output, into a Material Output with target
    EEVEE. EEVEE prefers an output of its own target over one for every engine, Cycles never
    reads it, and the artist's output is left as it is. Without that output (older Blender, no
    group) the two owned nodes are removed. Safe to call after every depsgraph update: it only
    writes what differs.
    """
    tree = material.node_tree
    group = tree.nodes.get(contract.OWNED_NODES["group"]) if tree is not None else None
    if group is None or OUTPUT not in group.outputs:
        for name in (EEVEE_ADD_NODE, EEVEE_OUTPUT_NODE):
            if tree is not None and name in tree.nodes:
                tree.nodes.remove(tree.nodes[name])
        return
    x, y = group.location.x + 400.0, group.location.y - 250.0
    add = _owned(tree, "ShaderNodeAddShader", EEVEE_ADD_NODE, (x, y))
    output = _owned(tree, "ShaderNodeOutputMaterial", EEVEE_OUTPUT_NODE, (x + 200.0, y))
    if output.target != "EEVEE":
        output.target = "EEVEE"
    _link(tree, _surface_source(material), add.inputs[0])
    _link(tree, group.outputs[OUTPUT], add.inputs[1])
    _link(tree, add.outputs[0], output.inputs["Surface"])
