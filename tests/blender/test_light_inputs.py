"""The light groups and the OSL light script take the inputs of ``shading/light_inputs.py``'s table.

The groups are built and the script compiled by the installed add-on (OSL through Cycles' own
compiler), then their sockets are read back: a socket or parameter added, renamed, retyped or
dropped in one of them and not in the table fails here.
"""
from __future__ import annotations

import pytest

#: The light groups' inputs around the light's own: the shading point's frame, then the draw's.
FRAME = [("Tangent", "NodeSocketVector"), ("Bitangent", "NodeSocketVector"), ("Normal", "NodeSocketVector"),
         ("Position", "NodeSocketVector")]
DRAW = [("Jitter", "NodeSocketVector"), ("BRDF Direction", "NodeSocketVector")]
#: The light script's own inputs beside the light's: its type and mode, the frame and view, the draw,
#: the BRDF draw it is tested against and the texel grid.
SCRIPT_OWN = {"Type", "Centre", "Tangent", "Bitangent", "Normal", "View", "Seed", "BRDFDirection", "BRDFDensity",
              "Pairs", "OpenSkyIn", "GridHalfCount", "GridExponent", "GridExtent"}


def _inputs(group):
    return [(item.name, item.socket_type) for item in group.interface.items_tree
            if item.item_type == 'SOCKET' and item.in_out == 'INPUT']


@pytest.mark.parametrize("kind", ["SUN", "SPHERE", "AREA"])
def test_every_light_group_takes_the_tables_inputs(kind, empty_scene):
    shading = empty_scene.chebdiff_addon.shading
    schema = shading.light_inputs
    group = {"SUN": shading.light_groups.sun_group, "SPHERE": shading.light_groups.sphere_group,
             "AREA": shading.light_groups.area_group}[kind]()
    rows = schema.group_rows(kind)
    assert rows and all(kind in row[2] for row in rows)
    assert _inputs(group) == FRAME + [(name, socket) for name, socket, *_ in rows] + DRAW
    normalize = next((item for item in group.interface.items_tree if item.name == "Normalize"), None)
    assert (normalize is not None) == (kind != "SUN")
    if normalize is not None:
        assert normalize.default_value == 1.0


@pytest.mark.parametrize("light_type", ["SUN", "POINT", "SPOT", "AREA"])
def test_every_light_type_feeds_each_input_of_its_group(light_type, empty_scene, bpy_module):
    """shape_inputs gives a value for every row of the light's group, in the table's order."""
    bpy = bpy_module
    shading = empty_scene.chebdiff_addon.shading
    light = bpy.data.objects.new("Light", bpy.data.lights.new("Light", light_type))
    bpy.context.scene.collection.objects.link(light)
    group = bpy.data.node_groups.new("light inputs", "ShaderNodeTree")
    data = shading.light_data.light_nodes(shading.nodes.Builder(group), 0, light)
    names = [name for name, _ in shading.light_groups.shape_inputs(light, data)]
    assert names == shading.light_inputs.input_names(light_type)
    kind = shading.light_inputs.GROUP_OF_TYPE[light_type]
    assert names == [row[0] for row in shading.light_inputs.LIGHT_INPUTS if kind in row[2]]


def test_the_osl_light_script_takes_the_tables_inputs(empty_scene, bpy_module):
    bpy = bpy_module
    shading = empty_scene.chebdiff_addon.shading
    group = bpy.data.node_groups.new("light script", "ShaderNodeTree")
    node = shading.osl_group.script_node(shading.nodes.Builder(group), "chebdiff_light")
    parameters = {socket.name: socket.bl_idname for socket in node.inputs}
    light = {shading.light_inputs.osl_name(name): socket for name, socket, *_ in shading.light_inputs.LIGHT_INPUTS}
    assert set(parameters) == set(light) | SCRIPT_OWN, "the script's inputs differ from the light inputs' table"
    assert {name: parameters[name] for name in light} == light  # an OSL float is a float socket, a vector a vector
    outputs = {socket.name for socket in node.outputs}
    assert {"Radiance", "Irradiance", "LightDensity", "HitWeight"} <= outputs
