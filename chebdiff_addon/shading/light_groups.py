"""Lights as node groups: where a light is, how much of it arrives, and its samples.

Each group turns one light's driven data (:func:`.light_data.light_nodes`) and the shading
point's frame into what the diffraction group needs (ARCHITECTURE.md, "Lights");
``precompute.light_sampling`` computes the same numbers in NumPy (their specification).
Every group returns the same sockets:

- ``Light``: ωi, a unit direction in the local frame (T, B, N), drawn over the light's
  shape with ``Jitter`` (white noise of the shading position, new at every render sample);
  ``Light Density``: its solid-angle density; ``Radiance``: the light's L_e;
- ``Hit``: 1 when the BRDF's own draw (``BRDF Direction``, world space) meets the light;
  ``Hit Density``: the light's density for that direction;
- ``Irradiance``: E⊥ in W/m², what the light delivers facing it, for a light small enough
  to be evaluated at its centre (the lookup's factor C·(n·ωi) supplies the cosine);
- ``Shadow Ray``: the world-space segment from the shading point to the light's sample (to the
  centre of a point or spot light, :data:`contract.FAR_DISTANCE` long toward a sun), and
  ``Hit Ray`` the same along the BRDF's draw up to where it meets the light: what a shadow ray
  (:func:`.diffraction_group.visible`) tests for occluders.

A sun is a cone of half-angle a (its angle's half), a point or spot light a sphere, the cone
asin(r/d) toward its centre; an area light a rectangle, disk or ellipse. The diffraction group
combines a light draw and a BRDF draw by multiple importance sampling. The groups serve the
node path; ``shaders/osl/chebdiff_light.osl`` computes the same for Cycles with OSL, with the
shadow rays that nodes cannot cast.

Cycles conventions (checked against ``intern/cycles/scene/light.cpp``): a sun's radiance is
S/(π sin²a); point and spot lights have intensity P/(4π) (without ``normalize``: P·r², or P/π
at r = 0, over d²); a spot's cone is ``smoothstep((z − cos(size/2)) / ((1 − cos(size/2))·blend))``
with z the direction's −Z component in the light's scaled frame; an area light emits P/(π A)
toward its −Z axis (without ``normalize``: P/π), A = size_x·size_y (·π/4 for a disk or ellipse).
"""
from __future__ import annotations

import math

from .. import contract
from . import light_inputs, nodes

SUN_GROUP = "chebdiff Sun Light"
SPHERE_GROUP = "chebdiff Sphere Light"
AREA_GROUP = "chebdiff Area Light"
VERSION = 9

#: Every light group's inputs before the light's (:data:`.light_inputs.LIGHT_INPUTS`): the shading point's frame.
_FRAME = [("Tangent", "NodeSocketVector"), ("Bitangent", "NodeSocketVector"), ("Normal", "NodeSocketVector"),
          ("Position", "NodeSocketVector")]
#: And after them: the draw's random numbers and the BRDF's own draw (world space).
_DRAW = [("Jitter", "NodeSocketVector"), ("BRDF Direction", "NodeSocketVector")]
#: What every light group returns (see :func:`area_group` and :func:`_cone_outputs`).
_OUTPUTS = [("Light", "NodeSocketVector"), ("Light Density", "NodeSocketFloat"), ("Radiance", "NodeSocketFloat"),
            ("Hit", "NodeSocketFloat"), ("Hit Density", "NodeSocketFloat"), ("Irradiance", "NodeSocketFloat"),
            ("Shadow Ray", "NodeSocketVector"), ("Hit Ray", "NodeSocketVector")]


def light_group(light):
    """The group for a light datablock of this type (:func:`sun_group`, :func:`sphere_group`, :func:`area_group`)."""
    return {"SUN": sun_group, "SPHERE": sphere_group, "AREA": area_group}[light_inputs.GROUP_OF_TYPE[light.type]]()


def _input_values(light, data: dict) -> dict:
    """Light input name → socket or value, from the light's driven data."""
    values = {"Rotation": data["rotation"], "Power": data["power"]}
    if light.type == "SUN":
        return values | {"Angle": data["angle"]}
    values |= {"Location": data["location"], "Scale": data["scale"], "Normalize": data["normalize"]}
    if light.type in ("POINT", "SPOT"):
        spot = light.type == "SPOT"
        return values | {"Radius": data["radius"], "Is Spot": 1.0 if spot else 0.0,
                         "Spot Size": data["spot_size"] if spot else math.pi,
                         "Spot Blend": data["spot_blend"] if spot else 0.0}
    size_y = data["size_y"] if light.shape in ("RECTANGLE", "ELLIPSE") else data["size"]
    return values | {"Size X": data["size"], "Size Y": size_y,
                     "Is Ellipse": 1.0 if light.shape in ("DISK", "ELLIPSE") else 0.0}


def shape_inputs(obj, data: dict) -> list:
    """(input name, socket or value) of ``obj``'s light group beyond the frame, the jitter and the BRDF
    direction (:data:`.light_inputs.LIGHT_INPUTS`, in its order), from the light's driven data
    (:func:`.light_data.light_nodes`). The OSL light script takes the same values
    (:func:`.light_inputs.osl_name`)."""
    values = _input_values(obj.data, data)
    return [(name, values[name]) for name in light_inputs.input_names(obj.data.type)]


def _axis(b, rotation, axis):
    """The light's local ``axis`` in world space, from its XYZ Euler rotation."""
    return b.node("ShaderNodeVectorRotate", [(0, axis), ("Rotation", rotation)], rotation_type="EULER_XYZ").outputs[0]


def sun_axis(b, rotation):
    """The unit direction toward a sun: its +Z axis in world space, from its XYZ Euler rotation."""
    return b.vmath("NORMALIZE", _axis(b, rotation, (0.0, 0.0, 1.0)))


def _perpendiculars(b, d):
    """Two unit vectors p, q with (p, q, d) orthonormal."""
    helper = b.vselect(b.math("GREATER_THAN", b.math("ABSOLUTE", b.separate(d)[0]), 0.9), (0.0, 1.0, 0.0),
                       (1.0, 0.0, 0.0))
    p = b.vmath("NORMALIZE", b.vmath("CROSS_PRODUCT", d, helper))
    return p, b.vmath("CROSS_PRODUCT", d, p)


def _cone_outputs(b, group, gout, frame, axis, half_angle, sin_half, radiance, jitter, brdf, distance):
    """Link a cone light's outputs (``precompute.light_sampling.ConeLight``).

    Light: a direction drawn uniformly over the cone (ξ from ``Jitter``), density 1/(2π(1 − cos a));
    Hit: the BRDF's draw inside the cone; Irradiance: L_e · π sin²a, what the cone delivers facing
    it (∫ cos θ dω over the cone), for a cone small enough to be evaluated at its centre (``Light``
    then is the axis: a zero half-angle draws nothing else); the shadow rays run ``distance`` (m).
    """
    t, bt, n = frame
    # 1 − cos a as 2 sin²(a/2): exact in float32 down to the smallest cones (1 − cos 1e-6 rounds to 0).
    sin_quarter = b.math("SINE", b.math("MULTIPLY", half_angle, 0.5))
    one_minus_cos = b.math("MAXIMUM", b.math("MULTIPLY", b.math("MULTIPLY", sin_quarter, sin_quarter), 2.0), 1e-30)
    density = b.math("DIVIDE", 1.0, b.math("MULTIPLY", one_minus_cos, 2.0 * math.pi))
    jx, jy, _ = b.separate(jitter)
    cos_t = b.math("SUBTRACT", 1.0, b.math("MULTIPLY", jx, one_minus_cos))
    sin_t = b.math("SQRT", b.math("MAXIMUM", b.math("SUBTRACT", 1.0, b.math("MULTIPLY", cos_t, cos_t)), 0.0))
    phi = b.math("MULTIPLY", jy, 2.0 * math.pi)
    p, q = _perpendiculars(b, axis)
    drawn = b.vmath("ADD", b.vmath("SCALE", axis, scale=cos_t),
                    b.vmath("ADD", b.vmath("SCALE", p, scale=b.math("MULTIPLY", sin_t, b.math("COSINE", phi))),
                            b.vmath("SCALE", q, scale=b.math("MULTIPLY", sin_t, b.math("SINE", phi)))))
    hit = b.math("GREATER_THAN", b.vmath("DOT_PRODUCT", brdf, axis), b.math("COSINE", half_angle))
    group.links.new(b.local(drawn, t, bt, n), gout.inputs["Light"])
    group.links.new(density, gout.inputs["Light Density"])
    group.links.new(radiance, gout.inputs["Radiance"])
    group.links.new(hit, gout.inputs["Hit"])
    group.links.new(b.math("MULTIPLY", density, hit), gout.inputs["Hit Density"])
    group.links.new(b.math("MULTIPLY", radiance, b.math("MULTIPLY", b.math("MULTIPLY", sin_half, sin_half), math.pi)),
                    gout.inputs["Irradiance"])
    group.links.new(b.vmath("SCALE", drawn, scale=distance), gout.inputs["Shadow Ray"])
    group.links.new(b.vmath("SCALE", brdf, scale=distance), gout.inputs["Hit Ray"])
    b.finish(gout)


def sun_group():
    """A sun toward its +Z axis, of angle 2a: radiance S/(π sin²a), irradiance ≈ S (Cycles' sun)."""
    group, current = nodes.versioned_group(
        SUN_GROUP, VERSION, _FRAME + light_inputs.sockets("SUN") + _DRAW, _OUTPUTS)
    if current:
        return group
    b = nodes.Builder(group)
    gin, gout = nodes.group_io(group, b)
    t, bt, n, _, rotation, power, angle, jitter, brdf = (gin.outputs[i] for i in range(9))
    axis = sun_axis(b, rotation)
    half = b.math("MAXIMUM", b.math("MULTIPLY", b.math("MINIMUM", angle, 3.0), 0.5), 1e-6)
    sin_half = b.math("SINE", half)
    radiance = b.math("DIVIDE", power, b.math("MULTIPLY", b.math("MULTIPLY", sin_half, sin_half), math.pi))
    _cone_outputs(b, group, gout, (t, bt, n), axis, half, sin_half, radiance, jitter, brdf, contract.FAR_DISTANCE)
    return group


def sphere_group():
    """A point or spot light of radius r: the cone asin(r/d) toward its centre, radiance P/(4π²r²)
    (without ``normalize``: P/π), × the spot's cone."""
    group, current = nodes.versioned_group(
        SPHERE_GROUP, VERSION, _FRAME + light_inputs.sockets("SPHERE") + _DRAW, _OUTPUTS)
    if current:
        return group
    b = nodes.Builder(group)
    gin, gout = nodes.group_io(group, b)
    (t, bt, n, position, location, rotation, scale, power, radius, normalize, is_spot, spot_size, spot_blend,
     jitter, brdf) = (gin.outputs[i] for i in range(15))
    to_light = b.vmath("SUBTRACT", location, position)
    d2 = b.math("MAXIMUM", b.vmath("DOT_PRODUCT", to_light, to_light), 1e-12)
    distance = b.math("SQRT", d2)
    axis = b.vmath("SCALE", to_light, scale=b.math("INVERSE_SQRT", d2))
    # The sphere's radiance P/(4π r²·π), whatever the distance; a radius of 0 is a point of
    # intensity P/(4π), which a sphere of radius 1e-6 d and the same irradiance stands for.
    r = b.math("MAXIMUM", radius, b.math("MULTIPLY", distance, 1e-6))
    sin_half = b.math("MINIMUM", b.math("DIVIDE", r, distance), 0.999)
    half = b.math("ARCSINE", sin_half)
    # Without normalize, Cycles divides by 1 instead of the sphere area 4πr² (4 at r = 0).
    area = b.select(b.math("GREATER_THAN", radius, 0.0), b.math("MULTIPLY", b.math("MULTIPLY", radius, radius),
                                                                4.0 * math.pi), 4.0)
    radiance = b.math("DIVIDE", b.math("MULTIPLY", power, b.select(normalize, 1.0, area)),
                      b.math("MULTIPLY", b.math("MULTIPLY", r, r), 4.0 * math.pi * math.pi))
    # Spot cone in the light's scaled frame.
    ray = b.node("ShaderNodeVectorRotate", [(0, b.vmath("SCALE", axis, scale=-1.0)), ("Rotation", rotation)],
                 rotation_type="EULER_XYZ", invert=True).outputs[0]
    ray = b.vmath("NORMALIZE", b.vmath("DIVIDE", ray, b.vmath("MAXIMUM", b.vmath("ABSOLUTE", scale),
                                                                (1e-9, 1e-9, 1e-9))))
    z = b.math("MULTIPLY", b.separate(ray)[2], -1.0)
    cos_half = b.math("COSINE", b.math("MULTIPLY", spot_size, 0.5))
    width = b.math("MAXIMUM", b.math("MULTIPLY", b.math("SUBTRACT", 1.0, cos_half), spot_blend), 1e-9)
    ramp = b.math("DIVIDE", b.math("SUBTRACT", z, cos_half), width, clamp=True)
    smooth = b.math("MULTIPLY", b.math("MULTIPLY", ramp, ramp), b.math("MULTIPLY_ADD", ramp, -2.0, 3.0))
    radiance = b.math("MULTIPLY", radiance, b.select(is_spot, smooth, 1.0))
    _cone_outputs(b, group, gout, (t, bt, n), axis, half, sin_half, radiance, jitter, brdf, distance)
    return group


def area_group():
    """An area light for multiple importance sampling (``precompute.light_sampling.AreaLight``).

    A point drawn uniformly on the light (``Jitter``; a disk or ellipse through the concentric
    map): Light (ωi, local), Light Density (its solid-angle density d²/(A cos θl), 0 if the
    light faces away). The BRDF's draw (``BRDF Direction``, world): Hit (1 if it meets the
    light's front) and Hit Density (the light's density there). Radiance: L_e = P/(π A) (without ``normalize``: P/π).
    """
    group, current = nodes.versioned_group(
        AREA_GROUP, VERSION, _FRAME + light_inputs.sockets("AREA") + _DRAW, _OUTPUTS)
    if current:
        return group
    b = nodes.Builder(group)
    gin, gout = nodes.group_io(group, b)
    (t, bt, n, position, location, rotation, scale, power, size_x, size_y, normalize, is_ellipse, jitter,
     brdf) = (gin.outputs[i] for i in range(14))
    sx, sy, _ = b.separate(b.vmath("ABSOLUTE", scale))
    width, height = b.math("MULTIPLY", sx, size_x), b.math("MULTIPLY", sy, size_y)
    axis_u = b.vmath("NORMALIZE", _axis(b, rotation, (1.0, 0.0, 0.0)))
    axis_v = b.vmath("NORMALIZE", _axis(b, rotation, (0.0, 1.0, 0.0)))
    emit = b.vmath("SCALE", b.vmath("NORMALIZE", b.vmath("CROSS_PRODUCT", axis_u, axis_v)), scale=-1.0)
    area = b.math("MULTIPLY", b.math("MULTIPLY", width, height), b.select(is_ellipse, math.pi / 4.0, 1.0))
    radiance = b.math("DIVIDE", power, b.math("MULTIPLY", b.select(normalize, b.math("MAXIMUM", area, 1e-12), 1.0),
                                              math.pi))
    half_u = b.vmath("SCALE", axis_u, scale=b.math("MULTIPLY", width, 0.5))
    half_v = b.vmath("SCALE", axis_v, scale=b.math("MULTIPLY", height, 0.5))
    # The light's sample: (s, t) uniform over the square, or the concentric map onto the disk.
    jx, jy, _ = b.separate(jitter)
    s_sq, t_sq = b.math("MULTIPLY_ADD", jx, 2.0, -1.0), b.math("MULTIPLY_ADD", jy, 2.0, -1.0)
    first = b.math("GREATER_THAN", b.math("ABSOLUTE", s_sq), b.math("ABSOLUTE", t_sq))
    radius = b.select(first, s_sq, t_sq)
    safe_s = b.select(b.math("COMPARE", s_sq, 0.0, 0.0), 1.0, s_sq)
    safe_t = b.select(b.math("COMPARE", t_sq, 0.0, 0.0), 1.0, t_sq)
    angle = b.select(first, b.math("MULTIPLY", b.math("DIVIDE", t_sq, safe_s), math.pi / 4.0),
                     b.math("SUBTRACT", math.pi / 2.0, b.math("MULTIPLY", b.math("DIVIDE", s_sq, safe_t),
                                                              math.pi / 4.0)))
    s = b.select(is_ellipse, b.math("MULTIPLY", radius, b.math("COSINE", angle)), s_sq)
    tt = b.select(is_ellipse, b.math("MULTIPLY", radius, b.math("SINE", angle)), t_sq)
    point = b.vmath("ADD", location, b.vmath("ADD", b.vmath("SCALE", half_u, scale=s), b.vmath("SCALE", half_v,
                                                                                                 scale=tt)))
    to_light = b.vmath("SUBTRACT", point, position)
    d2 = b.math("MAXIMUM", b.vmath("DOT_PRODUCT", to_light, to_light), 1e-12)
    d = b.vmath("SCALE", to_light, scale=b.math("INVERSE_SQRT", d2))
    cos_l = b.math("MULTIPLY", b.vmath("DOT_PRODUCT", d, emit), -1.0)
    light_density = b.math("MULTIPLY", b.math("DIVIDE", d2, b.math("MULTIPLY", area, b.math("MAXIMUM", cos_l, 1e-12))),
                           b.math("GREATER_THAN", cos_l, 0.0))
    # The BRDF's draw against the light's plane.
    facing = b.vmath("DOT_PRODUCT", brdf, emit)
    front = b.math("LESS_THAN", facing, 0.0)
    distance = b.math("DIVIDE", b.vmath("DOT_PRODUCT", b.vmath("SUBTRACT", location, position), emit),
                      b.select(front, facing, -1.0))
    hit_point = b.vmath("ADD", position, b.vmath("SCALE", brdf, scale=distance))
    rel = b.vmath("SUBTRACT", hit_point, location)
    hs = b.math("DIVIDE", b.vmath("DOT_PRODUCT", rel, axis_u), b.math("MAXIMUM", b.math("MULTIPLY", width, 0.5), 1e-12))
    ht = b.math("DIVIDE", b.vmath("DOT_PRODUCT", rel, axis_v), b.math("MAXIMUM", b.math("MULTIPLY", height, 0.5),
                                                                          1e-12))
    in_disk = b.math("LESS_THAN", b.math("ADD", b.math("MULTIPLY", hs, hs), b.math("MULTIPLY", ht, ht)), 1.0)
    in_square = b.math("MULTIPLY", b.math("LESS_THAN", b.math("ABSOLUTE", hs), 1.0),
                       b.math("LESS_THAN", b.math("ABSOLUTE", ht), 1.0))
    hit = b.math("MULTIPLY", b.math("MULTIPLY", front, b.math("GREATER_THAN", distance, 0.0)),
                 b.select(is_ellipse, in_disk, in_square))
    hit_density = b.math("MULTIPLY", b.math("DIVIDE", b.math("MULTIPLY", distance, distance),
                                            b.math("MULTIPLY", area, b.math("MAXIMUM", b.math("MULTIPLY", facing, -1.0),
                                                                            1e-12))), hit)
    group.links.new(b.local(d, t, bt, n), gout.inputs["Light"])
    group.links.new(light_density, gout.inputs["Light Density"])
    group.links.new(radiance, gout.inputs["Radiance"])
    group.links.new(hit, gout.inputs["Hit"])
    group.links.new(hit_density, gout.inputs["Hit Density"])
    # A small light seen at its centre: E⊥ = L_e A cos θl / d², 0 when it faces away.
    group.links.new(b.math("MULTIPLY", b.math("DIVIDE", radiance, b.math("MAXIMUM", light_density, 1e-30)),
                           b.math("GREATER_THAN", light_density, 0.0)), gout.inputs["Irradiance"])
    group.links.new(to_light, gout.inputs["Shadow Ray"])
    group.links.new(b.vmath("SCALE", brdf, scale=b.math("MULTIPLY", distance, hit)), gout.inputs["Hit Ray"])
    b.finish(gout)
    return group
