"""Lights → node inputs through drivers that need no Python at render time.

Every light slot of a Diffraction material owns a few plain nodes in the material's
node tree whose values are driven:

- ``Light k Location``  (Combine XYZ): world-space location, TRANSFORMS LOC_X/Y/Z;
- ``Light k Rotation``  (Combine XYZ): world-space rotation as XYZ Euler, TRANSFORMS
  ROT_X/Y/Z (``rotation_mode='XYZ'``, so quaternion or axis-angle lights work too); a
  Vector Rotate node turns (0, 0, 1) by it into the light's +Z axis, i.e. ωi of a sun
  (the sun shines along its −Z axis);
- ``Light k Colour``    (RGB): SINGLE_PROP ``color[0..2]`` of the light datablock;
- ``Light k Energy``    (Value): SINGLE_PROP ``energy`` of the light datablock;
- ``Light k Is Sun``    (Value): 1 for a sun, 0 for point, spot and area lights (an
  area light counts as a point at its centre); written when the slot is bound.

The drivers are of type SUM with one TRANSFORMS or SINGLE_PROP variable: no scripted
expression, so they evaluate in C, with auto-run of scripts off, on a Blender without
chebdiff, and they follow animated, constrained or parented lights (world space).

Irradiance (radiometric, what Cycles gives a white diffuse surface as E/π): a sun of
strength S gives E = S; a point, spot or area light of power P at distance d gives
E = P / (4π d²) (spot cones and area shapes are ignored). Shadows are not traced: the
diffraction term sees every light in its slots.
"""
from __future__ import annotations

MAX_LIGHTS = 4
LIGHT_TYPES = ("POINT", "SUN", "SPOT", "AREA")

LOCATION = "Light {k} Location"
ROTATION = "Light {k} Rotation"
COLOUR = "Light {k} Colour"
ENERGY = "Light {k} Energy"
IS_SUN = "Light {k} Is Sun"


def slot_names(k: int) -> dict:
    return {key: pattern.format(k=k) for key, pattern in (
        ("location", LOCATION), ("rotation", ROTATION), ("colour", COLOUR), ("energy", ENERGY),
        ("is_sun", IS_SUN))}


def is_light(obj) -> bool:
    return obj is not None and getattr(obj, "type", None) == "LIGHT" and obj.data is not None


def light_objects(settings, count: int | None = None) -> list:
    """The light objects of a material's settings, ``count`` (default: ``light_count``) slots.

    Accepts the layouts a PropertyGroup may use: ``light_0``…``light_3`` or ``light_1``…,
    a collection ``lights`` with ``.object`` items, or a list of objects (tests).
    """
    if isinstance(settings, (list, tuple)):
        found = list(settings)
    else:
        found = []
        lights = getattr(settings, "lights", None)
        if lights is not None and not isinstance(lights, str):
            for item in lights:
                found.append(getattr(item, "object", item))
        else:
            for base in (0, 1):
                names = [f"light_{i}" for i in range(base, base + MAX_LIGHTS)]
                if hasattr(settings, names[0]):
                    found = [getattr(settings, n, None) for n in names]
                    break
            if not found:
                single = getattr(settings, "light", None)
                found = [single] if single is not None else []
    if count is None:
        count = getattr(settings, "light_count", len(found)) if not isinstance(settings, (list, tuple)) else len(found)
    count = max(0, min(int(count), MAX_LIGHTS))
    found = (found + [None] * MAX_LIGHTS)[:count]
    return [obj if is_light(obj) else None for obj in found]


def scene_lights(scene, count: int = MAX_LIGHTS) -> list:
    """Fallback: the scene's first lights (by name) when a material names none."""
    lights = sorted((o for o in scene.objects if is_light(o)), key=lambda o: o.name)
    return lights[:count]


# --------------------------------------------------------------------------- drivers

def _socket_path(socket) -> str:
    return socket.path_from_id("default_value")


def remove_socket_drivers(tree, socket) -> None:
    anim = tree.animation_data
    if anim is None:
        return
    path = _socket_path(socket)
    for fcurve in list(anim.drivers):
        if fcurve.data_path == path:
            anim.drivers.remove(fcurve)


def _new_driver(socket, index: int | None):
    fcurve = socket.driver_add("default_value", index) if index is not None else socket.driver_add("default_value")
    driver = fcurve.driver
    driver.type = "SUM"
    for var in list(driver.variables):
        driver.variables.remove(var)
    for modifier in list(fcurve.modifiers):  # driver_add may add a Generator; keep the value exact
        fcurve.modifiers.remove(modifier)
    return driver


def add_transform_driver(socket, index, obj, transform_type: str) -> None:
    driver = _new_driver(socket, index)
    var = driver.variables.new()
    var.name = "v"
    var.type = "TRANSFORMS"
    target = var.targets[0]
    target.id = obj
    target.transform_type = transform_type
    target.transform_space = "WORLD_SPACE"
    if transform_type.startswith("ROT"):
        target.rotation_mode = "XYZ"


def add_property_driver(socket, index, id_type: str, id_block, data_path: str) -> None:
    driver = _new_driver(socket, index)
    var = driver.variables.new()
    var.name = "v"
    var.type = "SINGLE_PROP"
    target = var.targets[0]
    target.id_type = id_type
    target.id = id_block
    target.data_path = data_path


def bind_object_transform(tree, location_node, rotation_node, obj) -> None:
    """Drive two Combine XYZ nodes with ``obj``'s world location and XYZ Euler rotation."""
    for node, kind in ((location_node, "LOC"), (rotation_node, "ROT")):
        if node is None:
            continue
        for index, axis in enumerate("XYZ"):
            socket = node.inputs[index]
            remove_socket_drivers(tree, socket)
            if obj is not None:
                add_transform_driver(socket, None, obj, f"{kind}_{axis}")
            else:
                socket.default_value = 0.0


def bind_light(tree, k: int, obj) -> None:
    """(Re)bind light slot ``k`` of ``tree`` to ``obj`` (None: a dark slot)."""
    names = slot_names(k)
    nodes = tree.nodes
    location, rotation = nodes.get(names["location"]), nodes.get(names["rotation"])
    colour, energy, is_sun = nodes.get(names["colour"]), nodes.get(names["energy"]), nodes.get(names["is_sun"])
    bind_object_transform(tree, location, rotation, obj if is_light(obj) else None)
    if colour is not None:
        socket = colour.outputs[0]
        remove_socket_drivers(tree, socket)
        if is_light(obj):
            socket.default_value = (*obj.data.color, 1.0)
            for index in range(3):
                add_property_driver(socket, index, "LIGHT", obj.data, f"color[{index}]")
        else:
            socket.default_value = (0.0, 0.0, 0.0, 1.0)
    if energy is not None:
        socket = energy.outputs[0]
        remove_socket_drivers(tree, socket)
        if is_light(obj):
            socket.default_value = float(obj.data.energy)
            add_property_driver(socket, None, "LIGHT", obj.data, "energy")
        else:
            socket.default_value = 0.0
    if is_sun is not None:
        is_sun.outputs[0].default_value = 1.0 if is_light(obj) and obj.data.type == "SUN" else 0.0
