"""The lights a render uses, and their data as node values driven without Python.

:func:`render_lights` finds every light the render of a view layer uses (not hidden from
render, not in an excluded or render-disabled collection); :func:`used_lights` keeps the
:data:`contract.MAX_LIGHTS` brightest at the objects wearing a material. :func:`light_nodes`
creates, inside a diffraction group, the named nodes that carry one light's data, each
driven by a ``SUM`` driver of one variable (:func:`nodes.drive`): world location, rotation
and scale, colour, power and the shape parameters. Drivers evaluate in C, so a saved file
follows animated, parented or edited lights on a Blender without chebdiff; adding,
deleting, hiding or retyping a light changes which nodes exist, which the add-on's
depsgraph handler rebuilds (:mod:`.handlers`).

Units are Blender's: a sun's strength is its irradiance (W/m²); a point or spot light of
power P has intensity P/(4π) W/sr; an area light of power P emits radiance P/(π·A) (with
``normalize``, else P/π), A its area. ``exposure`` scales by 2^exposure; the light's
``specular_factor`` scales what glossy surfaces see of it, and so the diffraction term;
an object with ``visible_glossy`` off is not seen by it either.
"""
from __future__ import annotations

import math

import numpy as np

from ...precompute import light_sampling
from .. import contract
from . import light_inputs, nodes

LIGHT_TYPES = ("POINT", "SUN", "SPOT", "AREA")
#: A light whose angular radius seen from the object stays below this (radians) is
#: evaluated as a point; larger ones are integrated over their shape.
POINT_LIKE_RAD = 0.005


def is_light(obj) -> bool:
    return obj is not None and obj.type == "LIGHT" and obj.data is not None and obj.data.type in LIGHT_TYPES


def _visible_collections(layer_collection, out: set) -> None:
    if layer_collection.exclude or layer_collection.collection.hide_render:
        return
    out.add(layer_collection.collection.name_full)
    for child in layer_collection.children:
        _visible_collections(child, out)


def render_lights(scene, view_layer=None) -> list:
    """The light objects a render of ``scene`` uses, sorted by name.

    A light counts when it is not ``hide_render`` and at least one collection holding it
    (the scene's master collection included) is neither excluded from the view layer nor
    disabled for rendering.
    """
    view_layer = view_layer if view_layer is not None else scene.view_layers[0]
    collections: set[str] = set()
    _visible_collections(view_layer.layer_collection, collections)
    found = {}
    for obj in scene.objects:
        if not is_light(obj) or obj.hide_render:
            continue
        if any(c.name_full in collections for c in obj.users_collection):
            found[obj.name_full] = obj
    return [found[name] for name in sorted(found)]


def effective_power(obj) -> float:
    """Energy × 2^exposure × specular factor (W, or W/m² for a sun)."""
    light = obj.data
    exposure = float(getattr(light, "exposure", 0.0))
    return float(light.energy) * 2.0**exposure * float(getattr(light, "specular_factor", 1.0))


def irradiance_at(obj, point) -> float:
    """A light's irradiance (W/m²) facing it at ``point`` (``precompute.light_sampling.falloff``): what
    ranks lights."""
    power, spread = effective_power(obj), light_sampling.falloff(obj.data.type)
    if not spread:
        return power
    d2 = max(float(np.sum((np.asarray(obj.matrix_world.translation) - np.asarray(point)) ** 2)), 1e-12)
    return power / (spread * d2)


def used_lights(lights: list, points: list) -> tuple[list, int]:
    """(the lights kept, how many were left out): the :data:`contract.MAX_LIGHTS` brightest.

    ``points`` are the centres of the objects wearing the material; a light's rank is its
    largest irradiance at any of them. The kept lights keep their name order.
    """
    if len(lights) <= contract.MAX_LIGHTS:
        return list(lights), 0
    points = points or [(0.0, 0.0, 0.0)]
    ranked = sorted(lights, key=lambda o: -max(irradiance_at(o, p) for p in points))
    kept = set(o.name_full for o in ranked[: contract.MAX_LIGHTS])
    return [o for o in lights if o.name_full in kept], len(lights) - contract.MAX_LIGHTS


def angular_radius(obj, points: list) -> float:
    """The largest angular radius (radians) of the light's shape seen from ``points``."""
    light = obj.data
    if light.type == "SUN":
        return 0.5 * float(light.angle)
    scale = np.abs(np.asarray(obj.matrix_world.to_scale()))
    if light.type == "AREA":
        size_y = light.size_y if light.shape in ("RECTANGLE", "ELLIPSE") else light.size
        radius = 0.5 * math.hypot(light.size * scale[0], size_y * scale[1])
    else:
        radius = float(light.shadow_soft_size)
    location = np.asarray(obj.matrix_world.translation)
    nearest = min((float(np.linalg.norm(location - np.asarray(p))) for p in points or [(0.0, 0.0, 0.0)]),
                  default=1.0)
    return math.atan2(radius, max(nearest, 1e-9))


def sample_layout(obj, points: list, soft_samples: int) -> str:
    """'POINT' for a light small enough to be a point, else 'SHAPE' (integrated over its shape)."""
    return "SHAPE" if soft_samples > 0 and angular_radius(obj, points) > POINT_LIKE_RAD else "POINT"


def signature(obj, layout: str) -> list:
    """What a light's nodes depend on (a change means a rebuild; anything else is driven)."""
    light = obj.data
    return [obj.name_full, light.type, layout, getattr(light, "shape", ""),
            bool(getattr(light, "use_temperature", False))]


def _driven_value(b: nodes.Builder, name: str, target_id, data_path: str, id_type: str, default: float):
    socket = b.value(name, default)
    nodes.drive(socket, None, target_id, data_path=data_path, id_type=id_type)
    return socket


def light_nodes(b: nodes.Builder, k: int, obj) -> dict:
    """Driven nodes carrying light ``k``'s data inside the tree of ``b``; returns their sockets.

    Keys: ``location``, ``rotation`` (XYZ Euler), ``scale``, ``colour`` (RGB: colour ×
    temperature colour), ``power`` (energy × 2^exposure × specular factor × visibility),
    ``emitted`` (the same without the specular factor),
    and per type ``radius``, ``spot_size``, ``spot_blend``, ``size``, ``size_y``,
    ``angle``, ``normalize``.
    """
    light = obj.data
    prefix = f"Light {k}"
    out = {}
    for key, kind in (("location", "LOC"), ("rotation", "ROT"), ("scale", "SCALE")):
        node = b.node("ShaderNodeCombineXYZ", name=f"{prefix} {key.title()}", label=f"{prefix} {key.title()}")
        nodes.drive_transform(b.tree, node, obj, kind)
        out[key] = node.outputs[0]
    colour = b.rgb(f"{prefix} Colour", tuple(light.color))
    for index in range(3):
        nodes.drive(colour, index, light, data_path=f"color[{index}]", id_type="LIGHT")
    if getattr(light, "use_temperature", False):
        temperature = b.rgb(f"{prefix} Temperature Colour", tuple(light.temperature_color))
        for index in range(3):
            nodes.drive(temperature, index, light, data_path=f"temperature_color[{index}]", id_type="LIGHT")
        colour = b.vmath("MULTIPLY", colour, temperature)
    out["colour"] = colour
    power = _driven_value(b, f"{prefix} Energy", light, "energy", "LIGHT", light.energy)
    if hasattr(light, "exposure"):
        exposure = _driven_value(b, f"{prefix} Exposure", light, "exposure", "LIGHT", light.exposure)
        power = b.math("MULTIPLY", power, b.math("POWER", 2.0, exposure))
    specular = _driven_value(b, f"{prefix} Specular", light, "specular_factor", "LIGHT", light.specular_factor)
    hidden = _driven_value(b, f"{prefix} Hidden", obj, "hide_render", "OBJECT", float(obj.hide_render))
    glossy = _driven_value(b, f"{prefix} Glossy", obj, "visible_glossy", "OBJECT", float(obj.visible_glossy))
    visible = b.math("MULTIPLY", b.math("SUBTRACT", 1.0, hidden), glossy)
    out["emitted"] = b.math("MULTIPLY", power, visible)
    out["power"] = b.math("MULTIPLY", out["emitted"], specular)
    names = {"shadow_soft_size": "radius"}
    for field in light_inputs.driven_properties(light.type):
        if field == "normalize" or not hasattr(light, field):  # normalize below; a point light has no spot
            continue
        key = names.get(field, field)
        out[key] = _driven_value(b, f"{prefix} {key.replace('_', ' ').title()}", light, field, "LIGHT",
                                 float(getattr(light, field)))
    if light.type != "SUN":
        out["normalize"] = (_driven_value(b, f"{prefix} Normalize", light, "normalize", "LIGHT",
                                          float(light.normalize)) if hasattr(light, "normalize") else 1.0)
    return out
