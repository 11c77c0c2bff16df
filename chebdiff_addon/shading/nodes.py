"""A small toolkit for building shader node trees from Python.

Every node builder of the add-on (the diffraction group, the light samples, the skin and
screen materials) uses it: :class:`Builder` creates nodes, feeds their sockets with links
or constants and lays them out left to right by depth; :func:`versioned_group` and
:func:`rebuild_group` give node groups whose inside the add-on owns and may rebuild
without touching the trees that use them; :func:`drive` binds a socket to a property of
another datablock with a driver that needs no Python (``SUM`` of one variable), so that a
saved file keeps following its lights on a Blender without chebdiff.
"""
from __future__ import annotations

from collections import defaultdict

import bpy

from .. import contract

#: Socket types :meth:`Builder.exact` converts between.
_CONVERTIBLE = ("VALUE", "VECTOR", "RGBA")
#: Input socket types by node kind and properties (see :meth:`Builder._input_types`).
_INPUT_TYPES: dict[tuple, dict] = {}
#: Horizontal and vertical spacing of the automatic layout, in node-editor units.
COLUMN_WIDTH = 190.0
ROW_HEIGHT = 170.0


class Builder:
    """Create nodes in ``tree``, feed sockets with links or constants, lay them out by depth."""

    def __init__(self, tree, x0: float = 0.0, y0: float = 0.0):
        self.tree = tree
        self.depth: dict[str, int] = {}
        self.rows: dict[int, int] = defaultdict(int)
        self.x0, self.y0 = x0, y0

    def node(self, bl_idname: str, inputs=(), name: str | None = None, label: str | None = None, **props):
        """A new node; ``inputs`` is a list of (socket index or name, socket or constant).

        A linked socket of another type is converted by explicit nodes made before this one
        (:meth:`exact`): Cycles' SVM compiles nodes in creation order, and the nodes it inserts
        itself (conversions, a Math node's clamp) come after all others, which would hold every
        light's early values on its 255-slot stack at once ("out of SVM stack space": a black
        material).
        """
        types = self._input_types(bl_idname, props)
        inputs = [(key, self.exact(value, types[key])) for key, value in inputs]
        node = self.tree.nodes.new(bl_idname)
        if name:
            node.name = name
        if label:
            node.label = label
        for key, value in props.items():
            setattr(node, key, value)
        depth = 0
        for index, value in inputs:
            depth = max(depth, self.feed(node.inputs[index], value))
        self.place(node, depth + 1)
        return node

    def _input_types(self, bl_idname: str, props: dict) -> dict:
        """{socket index and name: socket type} of a node with these properties (a prototype,
        made once per kind and removed)."""
        key = (bl_idname, tuple(sorted((k, v.name_full if isinstance(v, bpy.types.ID) else v)
                                       for k, v in props.items())))
        types = _INPUT_TYPES.get(key)
        if types is None:
            prototype = self.tree.nodes.new(bl_idname)
            for prop, value in props.items():
                setattr(prototype, prop, value)
            types = {}
            for index, socket in enumerate(prototype.inputs):
                types[index] = socket.type
                types.setdefault(socket.name, socket.type)
            self.tree.nodes.remove(prototype)
            if bl_idname != "ShaderNodeGroup":  # a group's interface can change between builds
                _INPUT_TYPES[key] = types
        return types

    def exact(self, value, socket_type: str):
        """``value`` as a socket of ``socket_type`` (VALUE, VECTOR or RGBA), by explicit nodes.

        A colour and a vector are the same three floats to Cycles (its conversion between them
        is no node and no stack slot): only a single value spread to three needs a node.
        """
        if not isinstance(value, bpy.types.NodeSocket) or value.type == socket_type or socket_type not in _CONVERTIBLE:
            return value
        if socket_type == "VALUE":
            raise TypeError(f"{value.node.name}.{value.name}: a {value.type} where a single value is expected")
        if value.type != "VALUE":
            return value
        combine = "ShaderNodeCombineXYZ" if socket_type == "VECTOR" else "ShaderNodeCombineColor"
        return self.node(combine, [(0, value), (1, value), (2, value)]).outputs[0]

    def place(self, node, depth: int) -> None:
        self.depth[node.name] = depth
        node.location = (self.x0 + depth * COLUMN_WIDTH, self.y0 - self.rows[depth] * ROW_HEIGHT)
        self.rows[depth] += 1

    def feed(self, socket, value) -> int:
        """Link ``value`` (a socket) into ``socket`` or set it as a constant; returns the source's depth."""
        if value is None:
            return 0
        if isinstance(value, bpy.types.NodeSocket):
            self.tree.links.new(value, socket)
            return self.depth.get(value.node.name, 0)
        width = len(socket.default_value) if hasattr(socket.default_value, "__len__") else 0
        if isinstance(value, (int, float)) and width:
            value = [float(value)] * width
        elif width and len(value) != width:
            value = (list(value) + [1.0] * 4)[:width]
        socket.default_value = value
        return 0

    def math(self, op: str, a, b=None, c=None, clamp: bool = False):
        """A Math node; ``clamp`` to [0, 1] by explicit Maximum and Minimum nodes (Cycles expands a
        node's own clamp into a node made after every other, see :meth:`node`)."""
        inputs = [(0, a)] + [(i, x) for i, x in ((1, b), (2, c)) if x is not None]
        result = self.node("ShaderNodeMath", inputs, operation=op).outputs[0]
        return self.math("MINIMUM", self.math("MAXIMUM", result, 0.0), 1.0) if clamp else result

    def vmath(self, op: str, a, b=None, c=None, scale=None):
        inputs = [(0, a)] + [(i, x) for i, x in ((1, b), (2, c)) if x is not None]
        if scale is not None:
            inputs.append(("Scale", scale))
        node = self.node("ShaderNodeVectorMath", inputs, operation=op)
        return node.outputs["Value" if op in ("DOT_PRODUCT", "LENGTH", "DISTANCE") else "Vector"]

    def separate(self, vector):
        node = self.node("ShaderNodeSeparateXYZ", [(0, vector)])
        return node.outputs[0], node.outputs[1], node.outputs[2]

    def combine(self, x, y, z=0.0, name: str | None = None, label: str | None = None):
        return self.node("ShaderNodeCombineXYZ", [(0, x), (1, y), (2, z)], name=name, label=label).outputs[0]

    def value(self, name: str, value: float = 0.0, label: str | None = None):
        """A named Value node (drivers and the add-on's updates find it by name)."""
        node = self.node("ShaderNodeValue", name=name, label=label or name)
        node.outputs[0].default_value = float(value)
        return node.outputs[0]

    def rgb(self, name: str, colour=(1.0, 1.0, 1.0)):
        node = self.node("ShaderNodeRGB", name=name, label=name)
        node.outputs[0].default_value = (*colour[:3], 1.0)
        return node.outputs[0]

    def group(self, group_tree, inputs=(), name: str | None = None, label: str | None = None):
        return self.node("ShaderNodeGroup", inputs, name=name, label=label or group_tree.name, node_tree=group_tree)

    def select(self, condition, if_true, if_false):
        """``condition ? if_true : if_false`` for floats, with a condition of 0 or 1."""
        return self.math("MULTIPLY_ADD", condition, self.math("SUBTRACT", if_true, if_false), if_false)

    def vselect(self, condition, if_true, if_false):
        """``condition ? if_true : if_false`` for vectors, with a condition of 0 or 1."""
        return self.vmath("MULTIPLY_ADD", self.vmath("SUBTRACT", if_true, if_false), condition, if_false)

    def local(self, vector, t, b, n):
        """(vector·T, vector·B, vector·N): a world-space vector in the frame (T, B, N)."""
        return self.combine(self.vmath("DOT_PRODUCT", vector, t), self.vmath("DOT_PRODUCT", vector, b),
                            self.vmath("DOT_PRODUCT", vector, n))

    def finish(self, output_node) -> None:
        """Place a group's output node right of everything else."""
        self.place(output_node, max(self.depth.values(), default=0) + 1)


def new_group(name: str, inputs, outputs):
    """A new shader node group with the given (name, socket type[, default]) inputs and outputs."""
    group = bpy.data.node_groups.new(name, "ShaderNodeTree")
    _add_interface(group, inputs, outputs)
    return group


def _add_interface(group, inputs, outputs) -> None:
    for in_out, sockets in (("INPUT", inputs), ("OUTPUT", outputs)):
        for entry in sockets:
            socket_name, socket_type = entry[0], entry[1]
            item = group.interface.new_socket(socket_name, in_out=in_out, socket_type=socket_type)
            if len(entry) > 2 and hasattr(item, "default_value"):
                item.default_value = entry[2]
            if len(entry) > 3:
                for key, value in entry[3].items():
                    setattr(item, key, value)


def group_io(group, builder: Builder):
    """The Group Input and Group Output nodes of a group being built."""
    group_input = group.nodes.new("NodeGroupInput")
    group_output = group.nodes.new("NodeGroupOutput")
    builder.place(group_input, 0)
    return group_input, group_output


def versioned_group(name: str, version: int, inputs, outputs):
    """(group, current): the existing group when this ``version`` built it, else a new empty one.

    An outdated group is renamed aside, so materials that still use it keep rendering.
    """
    group = bpy.data.node_groups.get(name)
    if group is not None and group.get(contract.VERSION_PROPERTY) == version:
        return group, True
    if group is not None:
        group.name = name + " (old)"
    group = new_group(name, inputs, outputs)
    group[contract.VERSION_PROPERTY] = version
    return group, False


def material_tree(material):
    """``material``'s node tree, created first where Blender 4.x made the material without one."""
    if material.node_tree is None:
        material.use_nodes = True
    return material.node_tree


def clear_tree(tree) -> None:
    """Remove every node and driver of ``tree`` (a group the add-on owns, before a rebuild)."""
    if tree.animation_data is not None:
        for fcurve in list(tree.animation_data.drivers):
            tree.animation_data.drivers.remove(fcurve)
    tree.nodes.clear()


def rebuild_group(group, inputs, outputs) -> None:
    """Empty ``group`` and give it exactly this interface; the nodes using it keep their links
    and values for the sockets that stay (the same name at the same place, and every one before
    it on its side)."""
    clear_tree(group)
    for side, entries in (("INPUT", inputs), ("OUTPUT", outputs)):
        # Names, not socket types: a subtype (FACTOR, ANGLE) changes the stored type name.
        items = [item for item in group.interface.items_tree if item.item_type == 'SOCKET' and item.in_out == side]
        names, wanted = [item.name for item in items], [entry[0] for entry in entries]
        kept = 0
        while kept < min(len(names), len(wanted)) and names[kept] == wanted[kept]:
            kept += 1
        for item in items[kept:]:
            group.interface.remove(item)
        _add_interface(group, entries[kept:] if side == "INPUT" else [], entries[kept:] if side == "OUTPUT" else [])


def remove_socket_drivers(tree, data_path: str) -> None:
    anim = tree.animation_data
    if anim is None:
        return
    for fcurve in list(anim.drivers):
        if fcurve.data_path == data_path:
            anim.drivers.remove(fcurve)


def drive(socket, index: int | None, target_id, data_path: str = "", transform: str = "",
          id_type: str = "OBJECT") -> None:
    """Drive ``socket.default_value[index]`` by one property of ``target_id``.

    ``data_path`` names a property (SINGLE_PROP variable); ``transform`` (``LOC_X`` …
    ``SCALE_Z``) a world-space transform channel of an object instead. The driver is a
    ``SUM`` of that single variable: evaluated in C, with auto-run of scripts off.
    """
    fcurve = socket.driver_add("default_value", index) if index is not None else socket.driver_add("default_value")
    driver = fcurve.driver
    driver.type = "SUM"
    for var in list(driver.variables):
        driver.variables.remove(var)
    for modifier in list(fcurve.modifiers):  # driver_add may add a Generator; keep the value exact
        fcurve.modifiers.remove(modifier)
    var = driver.variables.new()
    var.name = "v"
    target = var.targets[0]
    if transform:
        var.type = "TRANSFORMS"
        target.id = target_id
        target.transform_type = transform
        target.transform_space = "WORLD_SPACE"
        if transform.startswith("ROT"):
            target.rotation_mode = "XYZ"
    else:
        var.type = "SINGLE_PROP"
        target.id_type = id_type
        target.id = target_id
        target.data_path = data_path


def drive_transform(tree, vector_socket_node, obj, kind: str) -> None:
    """Drive the three inputs of a Combine XYZ node with ``obj``'s world LOC, ROT (XYZ Euler) or SCALE."""
    for index, axis in enumerate("XYZ"):
        socket = vector_socket_node.inputs[index]
        remove_socket_drivers(tree, socket.path_from_id("default_value"))
        drive(socket, None, obj, transform=f"{kind}_{axis}")


def image_node(b: Builder, image, vector, interpolation: str):
    """An Image Texture lookup of a table image at ``vector`` (clamp to edge)."""
    return b.node("ShaderNodeTexImage", [(0, vector)], image=image, interpolation=interpolation,
                  extension="EXTEND").outputs["Color"]
