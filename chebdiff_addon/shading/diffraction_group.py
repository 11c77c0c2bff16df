"""The "Diffraction (chebdiff)" node group: the diffraction term of every light, as one shader.

Interface (what artists connect; documented in the README):

- inputs: ``Normal`` (unconnected: the shading normal), ``Tangent`` (the nanostructure's
  +x direction, usually a UV map's tangent; unconnected: the Geometry node's tangent),
  ``Strength`` (× the physical brightness, default 1), ``Mask`` (0…1, blends the term
  off), ``Reflectance`` (F0, Fresnel reflectance at normal incidence), ``Orientation`` (rotation of the
  nanostructure about the normal), and the per-scale variation (:mod:`.scales`: ``Scale Size``,
  ``Orientation Jitter``, ``Strength Variation``, ``Scale Bump``; off at 0);
- outputs: ``Shader`` (an emission to add to the material's base layer: seen by camera and
  glossy rays, not by diffuse rays, never sampled as a light) and ``Colour`` (the same
  radiance as a colour). For compositing, the term is the render's Emission pass; the
  Colour output into an AOV Output also works, but in Cycles without OSL an AOV is compiled
  in one piece, which more than a few lights of visible size overflow (see :class:`_Emissions`);
  built for EEVEE on Blender 5.3+ also ``EEVEE Shader`` (the term per light in EEVEE's light
  loop, shadowed, + the world's term: :mod:`.light_loop`), which an owned Material Output with
  target EEVEE renders.

Inside, for each light the render uses (:func:`.light_data.render_lights`, at most
``contract.MAX_LIGHTS``): the light's driven data, one light-sample group per sample
(:mod:`.light_groups`), the table lookup (:mod:`.table_lookup`) × the sample's irradiance,
converted from XYZ to the working space and multiplied by the light's colour; the world's
term through the BRDF's draws. Where Blender has the Raycast node (Cycles 5.2 and newer, SVM
on every device) each light sample, each BRDF draw that meets a light and each world draw is
tested for occluders by its own ray (:func:`visible`); EEVEE answers it from the screen only,
so there the term stays unshadowed. In Cycles with OSL the same function is built from script
nodes instead (:mod:`.osl_group`), which trace each sample's shadow ray themselves. Each term is
mapped into the working space's gamut (luminance kept, saturation lowered until no channel
is negative), × Strength × Mask, and emitted by its own closure.

The inside is the add-on's: :func:`build` rebuilds it in place, so the materials using
the group keep every node, link and value of their own.
"""
from __future__ import annotations

import json

import bpy

from ...precompute import light_sampling
from .. import contract
from . import colour_space, light_data, light_groups, light_loop, nodes, osl_group, scales, table_lookup, world_light

INPUTS = [
    ("Normal", "NodeSocketVector", (0.0, 0.0, 0.0),
     {"hide_value": True, "description": "Surface normal (link the base's Bump or Normal Map here); "
                                          "unlinked: the shading normal"}),
    ("Tangent", "NodeSocketVector", (0.0, 0.0, 0.0),
     {"hide_value": True, "description": "Direction the height field's x axis follows on the surface, "
                                          "usually a UV map's tangent; unlinked: the surface's own tangent"}),
    ("Strength", "NodeSocketFloat", contract.DEFAULT_STRENGTH,
     {"min_value": 0.0, "description": "Brightness of the diffraction colours (1: as bright as the real "
                                       "surface)"}),
    ("Mask", "NodeSocketFloat", 1.0,
     {"min_value": 0.0, "max_value": 1.0, "subtype": "FACTOR",
      "description": "Where the diffraction shows: 1 everywhere, 0 nowhere (link a texture to paint it)"}),
    ("Reflectance", "NodeSocketFloat", contract.DEFAULT_SKIN_F0,
     {"min_value": 0.0, "max_value": 1.0, "description": "Share of light the surface reflects straight back "
                                                         "(0.045 for snake scales and insect wings)"}),
    ("Orientation", "NodeSocketFloat", 0.0,
     {"subtype": "ANGLE", "description": "Rotation of the nanostructure about the surface normal"}),
] + scales.INPUTS
OUTPUTS = [("Shader", "NodeSocketShader"), ("Colour", "NodeSocketColor")]

XYZ_GROUP = "chebdiff XYZ to RGB"
GAMUT_GROUP = "chebdiff Gamut"
GAMUT_VERSION = 2
#: The layout of a group's inside: a group built by another layout is rebuilt.
FORMAT_VERSION = 9
#: Scale of the shading position fed to the white noise that jitters light samples.
JITTER_SCALE = 1.0e4
#: The largest luminance throughput (f cos θi / p) of one BRDF draw (:func:`capped_throughput`): an
#: exact estimate is the albedo (≤ 1); the margin keeps the bias of a merely coarse density below
#: 0.5 % (a white world's total, measured) while a draw 10–1000× off is cut.
MAX_THROUGHPUT = 4.0
#: The white-noise seed of the light choice (the draws use 100 + j and 200 + j, lights k + 0.01 (j + 1)).
CHOICE_SEED = 300.0


def has_raycast() -> bool:
    """Whether this Blender has the Raycast shader node (Cycles 5.2 and newer)."""
    return hasattr(bpy.types, "ShaderNodeRaycast")


def traces_shadows(path: str, mode: str) -> bool:
    """Whether the node path casts shadow rays: in Cycles (the ``LINEAR`` lookups are Cycles') on a
    Blender with the Raycast node; EEVEE's Raycast sees only what is on screen."""
    return path == "NODES" and mode == "LINEAR" and has_raycast()


#: A shadow ray stops this fraction short of its light's own point.
SHADOW_RAY_SHORTFALL = 1.0e-5


def _stopped_short(b: nodes.Builder, ray):
    """How far a shadow ray along the segment ``ray`` looks: its length, just short of the light's point."""
    return b.math("MULTIPLY", b.vmath("LENGTH", ray), 1.0 - SHADOW_RAY_SHORTFALL)


def visible(b: nodes.Builder, origin, ray):
    """1 where the segment ``ray`` (world space, its length the distance) from ``origin`` meets no
    surface, else 0: a Raycast node, stopped just short of the light's own point."""
    hit = b.node("ShaderNodeRaycast", [("Position", origin), ("Direction", b.vmath("NORMALIZE", ray)),
                                       ("Length", _stopped_short(b, ray))]).outputs["Is Hit"]
    return b.math("SUBTRACT", 1.0, hit)


class _DrawRay:
    """The one ray a BRDF draw casts, from the shading point along the drawn direction to the world
    (``contract.FAR_DISTANCE``): its nearest surface decides both whether the world is open there
    and whether a light the draw meets is in view, as a ray of its own up to that light would."""

    def __init__(self, b: nodes.Builder, origin, direction):
        node = b.node("ShaderNodeRaycast", [("Position", origin), ("Direction", direction),
                                            ("Length", contract.FAR_DISTANCE * (1.0 - SHADOW_RAY_SHORTFALL))])
        self.b, self.is_hit, self.distance = b, node.outputs["Is Hit"], node.outputs["Hit Distance"]

    def open_sky(self):
        """1 where the ray meets no surface."""
        return self.b.math("SUBTRACT", 1.0, self.is_hit)

    def visible(self, ray):
        """1 where no surface lies before the end of ``ray`` (along this draw, its length the light's
        distance), stopped just short of it as :func:`visible`."""
        b = self.b
        nearer = b.math("LESS_THAN", self.distance, _stopped_short(b, ray))
        return b.math("SUBTRACT", 1.0, b.math("MULTIPLY", self.is_hit, nearer))


# --------------------------------------------------------------------------- colour

def xyz_group():
    """``chebdiff XYZ to RGB``: the file's XYZ (E) → working-space matrix as three dot products."""
    matrix = colour_space.working_matrix()
    group = bpy.data.node_groups.get(XYZ_GROUP)
    if group is None:
        group = nodes.new_group(XYZ_GROUP, [("XYZ", "NodeSocketVector")], [("RGB", "NodeSocketVector")])
        b = nodes.Builder(group)
        gin, gout = nodes.group_io(group, b)
        rows = [b.vmath("DOT_PRODUCT", gin.outputs[0], (0.0, 0.0, 0.0)) for _ in range(3)]
        for k, row in enumerate(rows):
            row.node.name = f"Row {k}"
        group.links.new(b.combine(*rows), gout.inputs[0])
        b.finish(gout)
    for k in range(3):
        group.nodes[f"Row {k}"].inputs[1].default_value = [float(x) for x in matrix[k]]
    return group


def gamut_group():
    """``chebdiff Gamut``: rgb → Y + s (rgb − Y), s = Y / (Y − min(rgb, 0)) ≤ 1, then ≥ 0.

    Y is the luminance (the working space's Y row); a colour with a negative channel is
    desaturated toward its own grey until that channel is 0, which keeps its luminance.
    """
    group, current = nodes.versioned_group(GAMUT_GROUP, GAMUT_VERSION, [("RGB", "NodeSocketVector"),
                                                                        ("Luminance", "NodeSocketVector")],
                                           [("RGB", "NodeSocketVector")])
    if not current:
        b = nodes.Builder(group)
        gin, gout = nodes.group_io(group, b)
        rgb, weights = gin.outputs[0], gin.outputs[1]
        y = b.math("MAXIMUM", b.vmath("DOT_PRODUCT", rgb, weights), 0.0)
        r, g, bl = b.separate(rgb)
        lowest = b.math("MINIMUM", b.math("MINIMUM", b.math("MINIMUM", r, g), bl), 0.0)
        s = b.math("DIVIDE", y, b.math("MAXIMUM", b.math("SUBTRACT", y, lowest), 1e-30), clamp=True)
        grey = b.combine(y, y, y)
        mapped = b.vmath("MULTIPLY_ADD", b.vmath("SUBTRACT", rgb, grey), s, grey)
        group.links.new(b.vmath("MAXIMUM", mapped, (0.0, 0.0, 0.0)), gout.inputs[0])
        b.finish(gout)
    return group


# --------------------------------------------------------------------------- the group

def _frame(b: nodes.Builder, gin, scale: scales.Variation):
    """(T, B, N, P, ωv_world): the inputs' frame at the shading point's scale, rotated about N by
    the scale's orientation angle."""
    geometry = b.node("ShaderNodeNewGeometry")
    tangent_in, orientation = gin.outputs["Tangent"], scale.orientation
    n = b.vmath("NORMALIZE", scale.normal)
    has_tangent = b.math("GREATER_THAN", b.vmath("LENGTH", tangent_in), 0.0)
    tangent = b.vselect(has_tangent, tangent_in, geometry.outputs["Tangent"])
    t0 = b.vmath("NORMALIZE", b.vmath("SUBTRACT", tangent, b.vmath("SCALE", n, scale=b.vmath("DOT_PRODUCT", n,
                                                                                               tangent))))
    b0 = b.vmath("CROSS_PRODUCT", n, t0)
    cos_o, sin_o = b.math("COSINE", orientation), b.math("SINE", orientation)
    t = b.vmath("ADD", b.vmath("SCALE", t0, scale=cos_o), b.vmath("SCALE", b0, scale=sin_o))
    bt = b.vmath("SUBTRACT", b.vmath("SCALE", b0, scale=cos_o), b.vmath("SCALE", t0, scale=sin_o))
    return t, bt, n, geometry.outputs["Position"], b.vmath("NORMALIZE", geometry.outputs["Incoming"])


def _jitter(b: nodes.Builder, position, seed: float):
    noise = b.node("ShaderNodeTexWhiteNoise", [(0, b.vmath("SCALE", position, scale=JITTER_SCALE)), ("W", seed)],
                   noise_dimensions="4D")
    return noise.outputs["Color"]


class _NodePathBuild:
    """The pieces one node-path build shares: frame, view, lookups, the BRDF's draws."""

    def __init__(self, b: nodes.Builder, gin, scale: scales.Variation, tables: dict, mode: str, pairs: int,
                 shadows: bool):
        self.b, self.gin, self.tables, self.mode = b, gin, tables, mode
        self.t, self.bt, self.n, self.position, view_world = _frame(b, gin, scale)
        self.view = b.local(view_world, self.t, self.bt, self.n)
        #: Where shadow rays start (None: no shadow rays).
        self.origin = b.vmath("MULTIPLY_ADD", self.n, (contract.SHADOW_RAY_OFFSET,) * 3,
                              self.position) if shadows else None
        self.f0 = gin.outputs["Reflectance"]
        self.pairs = pairs
        self._groups: dict[str, object] = {}
        self._draws = None
        self._draw_rays: list[_DrawRay] = []
        #: per BRDF draw: the Hit sockets of the area lights it may meet (they hide the world behind).
        self.hits: list[list] = [[] for _ in range(pairs)]

    def _group(self, kind: str):
        if kind not in self._groups:
            t, meta, L, mode = self.tables, self.tables["meta"], self.tables["L"], self.mode
            self._groups[kind] = {
                "point": lambda: table_lookup.point_group(t["images"], t["domain_image"], meta, L, mode),
                "density": lambda: table_lookup.density_group(t["sampling"], meta),
                "sample": lambda: table_lookup.sample_group(t["sampling"], meta),
            }[kind]()
        return self._groups[kind]

    def lookup(self, light):
        """XYZ per unit irradiance facing the light: ``Tables.evaluate``."""
        return self.b.group(self._group("point"), [(0, light), (1, self.view), (2, self.f0)]).outputs[0]

    def density(self, light):
        return self.b.group(self._group("density"), [(0, light), (1, self.view)]).outputs[0]

    def choice_density(self, light):
        """``precompute.light_sampling.choice_density``: the density image's coarse channel (G) at the
        equal cell of (u, v) = −(ωi + ωv)_xy, × max(n·ωi, 0); one texel where :meth:`density` takes
        the grid's power law."""
        b, half = self.b, 0.5 / self.tables["meta"]["grid_extent"]
        coordinate = b.vmath("MULTIPLY_ADD", b.vmath("ADD", light, self.view), (-half, -half, 0.0), (0.5, 0.5, 0.0))
        coarse = b.separate(nodes.image_node(b, self.tables["sampling"]["pdf"], coordinate, "Closest"))[1]
        return b.math("MULTIPLY", coarse, b.math("MAXIMUM", b.separate(light)[2], 0.0))

    def visible(self, ray):
        """:func:`visible` from this shading point, or 1 without shadow rays."""
        return visible(self.b, self.origin, ray) if self.origin is not None else 1.0

    def draw_visible(self, j: int, ray):
        """Whether draw ``j`` sees the end of ``ray``, a segment along it (:class:`_DrawRay`); 1 without
        shadow rays."""
        return self._draw_rays[j].visible(ray) if self.origin is not None else 1.0

    def open_sky(self, j: int):
        """Whether draw ``j`` meets no surface (:class:`_DrawRay`); 1 without shadow rays."""
        return self._draw_rays[j].open_sky() if self.origin is not None else 1.0

    def world(self, local):
        b = self.b
        x, y, z = b.separate(local)
        return b.vmath("ADD", b.vmath("ADD", b.vmath("SCALE", self.t, scale=x), b.vmath("SCALE", self.bt, scale=y)),
                       b.vmath("SCALE", self.n, scale=z))

    def draws(self) -> list:
        """The BRDF's draws of this render sample, one per pair: (Light local, Light world, Density, XYZ),
        the XYZ's luminance throughput capped for physical tables (:func:`capped_throughput`)."""
        if self._draws is None:
            b, self._draws = self.b, []
            for j in range(self.pairs):
                node = b.group(self._group("sample"), [(0, self.view), (1, _jitter(b, self.position, 100.0 + j)),
                                                       (2, _jitter(b, self.position, 200.0 + j))],
                               name=f"BRDF Draw {j}")
                light, density = node.outputs["Light"], node.outputs["Density"]
                xyz = self.lookup(light)
                if self.tables["meta"]["units"] == "physical":  # relative units bound no throughput
                    xyz = capped_throughput(b, xyz, density)
                direction = self.world(light)
                if self.origin is not None:
                    self._draw_rays.append(_DrawRay(b, self.origin, direction))
                self._draws.append((light, direction, density, xyz))
        return self._draws


def capped_throughput(b: nodes.Builder, xyz, density):
    """A BRDF draw's XYZ (f cos θi per unit radiance) scaled so that its luminance throughput
    Y / density is at most :data:`MAX_THROUGHPUT`.

    A reflection returns at most the light it receives, so a draw whose estimate f cos θi / p is
    several times 1 only comes from a density too coarse for the lobe (a narrow specular peak
    inside one cell of the sampling images): capping it removes the fireflies at the cost of a
    small bias where the estimate could not be trusted anyway."""
    luminance = b.math("MAXIMUM", b.separate(xyz)[1], 1e-30)
    scale = b.math("MINIMUM", b.math("DIVIDE", b.math("MULTIPLY", density, MAX_THROUGHPUT), luminance), 1.0)
    return b.vmath("SCALE", xyz, scale=scale)


def _light_group(term: _NodePathBuild, group, inputs: list, jitter, brdf, name: str):
    """A light group node (:mod:`.light_groups`) with these shape inputs, for one draw."""
    common = [("Tangent", term.t), ("Bitangent", term.bt), ("Normal", term.n), ("Position", term.position)]
    return term.b.group(group, common + inputs + [("Jitter", jitter), ("BRDF Direction", brdf)], name=name)


def _power_weight(b: nodes.Builder, density, other):
    """density / (density² + other²): a sample's power-heuristic weight divided by its density."""
    denominator = b.math("MAXIMUM", b.math("ADD", b.math("MULTIPLY", density, density), b.math("MULTIPLY", other,
                                                                                                   other)), 1e-30)
    return b.math("DIVIDE", density, denominator)


def _shape_integral(term: _NodePathBuild, group, inputs: list, seed: float, name: str, hits=None):
    """XYZ of a light of visible size by multiple importance sampling: per BRDF draw, one point drawn
    on the light and the draw itself, power heuristic. ``hits``: per draw, where the draw's Hit goes."""
    b = term.b
    total = None
    for j, (_, draw_world, draw_density, draw_xyz) in enumerate(term.draws()):
        node = _light_group(term, group, inputs, _jitter(b, term.position, seed + 0.01 * (j + 1)), draw_world,
                            f"{name} {j}")
        if hits is not None:
            hits[j].append(node.outputs["Hit"])
        radiance = b.math("DIVIDE", node.outputs["Radiance"], float(term.pairs))
        light_weight = b.math("MULTIPLY", _power_weight(b, node.outputs["Light Density"],
                                                        term.density(node.outputs["Light"])),
                              b.math("MULTIPLY", radiance, term.visible(node.outputs["Shadow Ray"])))
        hit = b.math("MULTIPLY", node.outputs["Hit"], term.draw_visible(j, node.outputs["Hit Ray"]))
        hit_weight = b.math("MULTIPLY", _power_weight(b, draw_density, node.outputs["Hit Density"]),
                            b.math("MULTIPLY", radiance, hit))
        xyz = b.vmath("ADD", b.vmath("SCALE", term.lookup(node.outputs["Light"]), scale=light_weight),
                      b.vmath("SCALE", draw_xyz, scale=hit_weight))
        total = xyz if total is None else b.vmath("ADD", total, xyz)
    return total


def _light(term: _NodePathBuild, k: int, obj, layout: str, data: dict):
    """XYZ of light ``k``: its centre (layout POINT), or multiple importance sampling of its shape."""
    b = term.b
    group, inputs = light_groups.light_group(obj.data), light_groups.shape_inputs(obj, data)
    if layout == "POINT":
        centre = (0.5, 0.5, 0.0) if obj.data.type == "AREA" else (0.0, 0.0, 0.0)
        node = _light_group(term, group, inputs, centre, (0.0, 0.0, 0.0), f"Light {k} Sample")
        irradiance = b.math("MULTIPLY", node.outputs["Irradiance"], term.visible(node.outputs["Shadow Ray"]))
        return b.vmath("SCALE", term.lookup(node.outputs["Light"]), scale=irradiance)
    return _shape_integral(term, group, inputs, float(k), f"Light {k} Sample", term.hits)


#: Light Info's Position and a light's driven location closer than this (m) are the same light.
SAME_POSITION = 1.0e-4


def _matched(b: nodes.Builder, matches: list, values: list):
    """Σ_k match_k · value_k: the value of the light that matched (floats, or vector sockets)."""
    total = None
    for match, value in zip(matches, values, strict=True):
        vector = isinstance(value, bpy.types.NodeSocket) and value.type == "VECTOR"
        part = b.vmath("SCALE", value, scale=match) if vector else b.math("MULTIPLY", value, match)
        total = part if total is None else (b.vmath("ADD", total, part) if vector else b.math("ADD", total, part))
    return total


def _loop_shapes(term: _NodePathBuild, shaped: list):
    """For the light loop: ``shape(position)`` → (XYZ, is shaped), the integral over the shape
    (:func:`_shape_integral`) of the loop's light where it is one of ``shaped`` [(light object,
    driven data)], recognised by its position (Light Info's), else (0, 0).

    The loop knows a light's centre but not its shape, so the shape inputs of the light that sits
    there are picked from the node path's driven data, one chain per kind of light group. The
    power is the light's before its specular factor: EEVEE scales the loop's Glossy Light by it.
    """
    def shape(position):
        b = term.b
        kinds: dict[str, list] = {}
        for obj, data in shaped:
            kinds.setdefault(light_groups.light_group(obj.data).name, []).append((obj, data))
        xyz, found = None, 0.0
        for index, name in enumerate(sorted(kinds)):
            members = kinds[name]
            matches = [b.math("LESS_THAN", b.vmath("DISTANCE", position, data["location"]), SAME_POSITION)
                       for _, data in members]
            inputs = [light_groups.shape_inputs(obj, dict(data, power=data["emitted"])) for obj, data in members]
            chosen = [(key, _matched(b, matches, [entry[i][1] for entry in inputs]))
                      for i, (key, _) in enumerate(inputs[0])]
            group = light_groups.light_group(members[0][0].data)
            part = _shape_integral(term, group, chosen, 50.0 + index, f"Light Loop {name}")
            xyz = part if xyz is None else b.vmath("ADD", xyz, part)
            found = b.math("ADD", found, _matched(b, matches, [1.0] * len(matches)))
        return xyz, b.math("MINIMUM", found, 1.0)

    return shape if shaped else None


def _world(term: _NodePathBuild, world: dict, to_rgb):
    """RGB of the world seen through the BRDF's draws: L_world(ωi) (f cos θi) / p(ωi), where no area
    light is met and no surface is in the way."""
    b = term.b
    radiance_of = world_light.Radiance(b, world)
    total = None
    for j, (_, draw_world, draw_density, draw_xyz) in enumerate(term.draws()):
        open_sky = term.open_sky(j)
        for hit in term.hits[j]:
            open_sky = b.math("MULTIPLY", open_sky, b.math("SUBTRACT", 1.0, hit))
        valid = b.math("GREATER_THAN", draw_density, 0.0)
        weight = b.math("DIVIDE", b.math("MULTIPLY", valid, open_sky),
                        b.math("MULTIPLY", b.math("MAXIMUM", draw_density, 1e-30), term.pairs))
        radiance = radiance_of.at(draw_world, j)
        rgb = b.vmath("MULTIPLY", b.group(to_rgb, [(0, b.vmath("SCALE", draw_xyz, scale=weight))]).outputs[0], radiance)
        total = rgb if total is None else b.vmath("ADD", total, rgb)
    return total


def _choice_estimate(term: _NodePathBuild, obj, data: dict, luminance):
    """What the light choice weights a light by (``precompute.light_sampling.choice_estimate``): its
    irradiance facing it at the shading point × its colour's luminance × the BRDF strategy's coarse
    density toward its centre (:meth:`_NodePathBuild.choice_density`)."""
    b = term.b
    spread = light_sampling.falloff(obj.data.type)
    estimate = data["power"]
    if spread:
        to_light = b.vmath("SUBTRACT", data["location"], term.position)
        d2 = b.math("MAXIMUM", b.vmath("DOT_PRODUCT", to_light, to_light), 1e-12)
        estimate = b.math("DIVIDE", estimate, b.math("MULTIPLY", d2, spread))
        direction = b.vmath("SCALE", to_light, scale=b.math("INVERSE_SQRT", d2))
    else:  # a sun: no distance, and its axis for the direction
        direction = light_groups.sun_axis(b, data["rotation"])
    lobe = term.choice_density(b.local(direction, term.t, term.bt, term.n))
    return b.math("MULTIPLY", b.math("MULTIPLY", b.math("MAXIMUM", estimate, 0.0), lobe),
                  b.math("MAXIMUM", b.vmath("DOT_PRODUCT", data["colour"], luminance), 0.0))


def _total(b: nodes.Builder, values: list):
    total = values[0]
    for value in values[1:]:
        total = b.math("ADD", total, value)
    return total


def light_choice(term: _NodePathBuild, lights_data: list, luminance) -> list:
    """The lights each render sample evaluates: [(chosen, weight)] per light, ``chosen`` exactly 0 or 1,
    by ``precompute.light_sampling.light_choice`` of the estimates (:func:`_choice_estimate`).

    A light above ``ALWAYS_SHARE`` of the estimates' sum is chosen at every sample, weight 1;
    of the others, the pool, a white-noise ξ of the shading position picks the light whose share of
    [0, 1) holds it, weight 1/probability. A Mix Shader whose factor is exactly 0 lets Cycles' SVM
    skip the nodes of the lights not chosen.
    """
    b, n = term.b, len(lights_data)
    estimates = [_choice_estimate(term, obj, data, luminance) for obj, data in lights_data]
    above = b.math("MULTIPLY", _total(b, estimates), light_sampling.ALWAYS_SHARE)
    always = [b.math("GREATER_THAN", estimate, above) for estimate in estimates]
    pooled = [b.math("SUBTRACT", 1.0, a) for a in always]
    pool_total = _total(b, [b.math("MULTIPLY", e, k) for e, k in zip(estimates, pooled, strict=True)])
    pool_count = b.math("MAXIMUM", _total(b, pooled), 1.0)
    lit = b.math("GREATER_THAN", pool_total, 0.0)
    safe_total = b.math("MAXIMUM", pool_total, 1e-30)
    even = b.math("DIVIDE", light_sampling.EVEN_CHOICE_SHARE, pool_count)
    xi = b.separate(_jitter(b, term.position, CHOICE_SEED))[0]
    choice, lower = [], 0.0
    for k, estimate in enumerate(estimates):
        share = b.math("MULTIPLY", b.math("DIVIDE", estimate, safe_total), 1.0 - light_sampling.EVEN_CHOICE_SHARE)
        probability = b.select(lit, b.math("ADD", share, even), b.math("DIVIDE", 1.0, pool_count))
        upper = b.math("ADD", lower, b.math("MULTIPLY", probability, pooled[k]))
        # ξ in [lower, upper), the light's share, empty outside the pool; the last one's runs to 1.
        at_or_above = b.math("SUBTRACT", 1.0, b.math("LESS_THAN", xi, lower)) if k else 1.0
        picked = b.math("MULTIPLY", at_or_above, b.math("LESS_THAN", xi, upper) if k < n - 1 else pooled[k])
        chosen = b.math("MAXIMUM", always[k], picked)
        choice.append((chosen, b.select(always[k], 1.0, b.math("DIVIDE", 1.0, probability))))
        lower = upper
    return choice


def pairs_needed(light_layouts: list, soft_samples: int, world: bool) -> int:
    """The BRDF draws per render sample: ``soft_samples`` (at least one) when a light is integrated
    over its shape or the world is seen."""
    shaped = any(layout == "SHAPE" for _, layout in light_layouts)
    return max(1, soft_samples) if shaped or world else 0


class _Emissions:
    """The light's and the world's RGB terms, each into the gamut, × Strength × Mask, as one
    Emission closure each, summed by Add Shader nodes.

    One closure per term keeps Cycles' SVM stack bounded: it compiles each closure's inputs on
    their own, while a single sum of every light would be compiled all at once and, beyond a
    few lights, run out of its 255 slots (which renders the material black)."""

    def __init__(self, b: nodes.Builder, weight, luminance):
        self.b, self.weight, self.luminance = b, weight, luminance
        self.shader = self.colour = None

    def add(self, rgb, choice=None):
        """Add a term in the working space; returns it into the gamut × Strength × Mask. ``choice``
        (chosen, 1/probability) of :func:`light_choice` makes it a branch Cycles' SVM skips unless it
        is chosen, weighted by 1/probability."""
        b = self.b
        weight = self.weight if choice is None else b.math("MULTIPLY", self.weight, choice[1])
        mapped = b.vmath("SCALE", b.group(gamut_group(), [(0, rgb), (1, self.luminance)]).outputs[0],
                         scale=weight)
        self.add_mapped(mapped, None if choice is None else choice[0])
        return mapped

    def add_mapped(self, mapped, chosen=None) -> None:
        """Add a term already in the gamut and × Strength × Mask (× ``chosen``, exactly 0 or 1)."""
        b = self.b
        emission = b.node("ShaderNodeEmission", [(0, mapped), (1, 1.0)]).outputs[0]
        if chosen is not None:
            emission = b.node("ShaderNodeMixShader", [(0, chosen), (2, emission)]).outputs[0]
            mapped = b.vmath("SCALE", mapped, scale=chosen)
        self.shader = emission if self.shader is None else b.node("ShaderNodeAddShader",
                                                                  [(0, self.shader), (1, emission)]).outputs[0]
        self.colour = mapped if self.colour is None else b.vmath("ADD", self.colour, mapped)

    def outputs(self):
        """(the summed shader, the summed colour); black without any term."""
        if self.shader is None:
            self.add(self.b.combine(0.0, 0.0, 0.0))
        return self.shader, self.colour


def _gate(b: nodes.Builder, shader):
    """``shader`` for every ray but diffuse ones (the term is a BRDF's glossy reflection)."""
    light_path = b.node("ShaderNodeLightPath")
    return b.node("ShaderNodeMixShader", [(0, light_path.outputs["Is Diffuse Ray"]), (1, shader)]).outputs[0]


def _eevee_shader(term: _NodePathBuild, luminance, weight, world_mapped, shaped: list):
    """The ``EEVEE Shader`` output's closure: the light loop's term (:mod:`.light_loop`), lights of
    visible size (``shaped``: [(light object, driven data)]) integrated over their shape, + the
    world's term of the node path (``world_mapped``, None without a world)."""
    b = term.b
    frame = (term.t, term.bt, term.n, term.position, term.view, term.f0)
    shader = light_loop.shader(b, frame, term.tables, xyz_group(), gamut_group(), luminance, weight,
                               _loop_shapes(term, shaped))
    if world_mapped is not None:
        world = b.node("ShaderNodeEmission", [(0, world_mapped), (1, 1.0)]).outputs[0]
        shader = b.node("ShaderNodeAddShader", [(0, shader), (1, world)]).outputs[0]
    return _gate(b, shader)


def build(group, tables: dict, light_layouts: list, path: str, mode: str, soft_samples: int,
          sampled_lights: bool = False) -> None:
    """(Re)build ``group``'s inside for ``tables`` and ``light_layouts``.

    ``tables``: {"meta": table_lookup.lookup_meta(record), "L", "images", "domain_image",
    "sampling", "world"} (images as datablocks, "world" :func:`.world_light.source` or None; an empty
    ``images`` list builds a black term); ``light_layouts``: [(light object, 'POINT' | 'SHAPE')];
    ``path``: 'OSL' (:mod:`.osl_group`: script nodes, shadows traced) or 'NODES'; ``mode`` (the
    node path's): 'LINEAR' or 'MANUAL' (:mod:`.table_lookup`);
    ``soft_samples``: the light and BRDF draws per render sample for lights of visible size;
    ``sampled_lights``: the lights each render sample evaluates chosen per sample (:func:`light_choice`;
    with OSL its scripts' own choice, :func:`.osl_group.terms`).
    Built for EEVEE where it has the light loop (:func:`.light_loop.wanted`), the group also has
    the ``EEVEE Shader`` output.
    """
    loop = light_loop.wanted(mode)
    nodes.rebuild_group(group, INPUTS, OUTPUTS + ([(light_loop.OUTPUT, "NodeSocketShader")] if loop else []))
    b = nodes.Builder(group)
    gin, gout = nodes.group_io(group, b)
    scale = scales.variation(b, gin)
    weight = b.math("MULTIPLY", scale.strength, gin.outputs["Mask"])
    luminance = [float(x) for x in colour_space.working_luminance()]
    emissions = _Emissions(b, weight, luminance)
    world = tables.get("world")
    pairs = pairs_needed(light_layouts, soft_samples, world is not None)
    eevee = None
    if tables["images"] and path == "OSL":
        for mapped in osl_group.terms(b, gin, scale, tables, light_layouts, pairs, sampled_lights):
            emissions.add_mapped(mapped)
    elif tables["images"]:
        to_rgb = xyz_group()
        term = _NodePathBuild(b, gin, scale, tables, mode, pairs, traces_shadows(path, mode))
        lights_data = [(obj, light_data.light_nodes(b, k, obj)) for k, (obj, _) in enumerate(light_layouts)]
        choice = light_choice(term, lights_data, luminance) if sampled_lights and len(lights_data) > 1 else None
        shaped = []
        for k, ((obj, layout), (_, data)) in enumerate(zip(light_layouts, lights_data, strict=True)):
            light_xyz = _light(term, k, obj, layout, data)
            emissions.add(b.vmath("MULTIPLY", b.group(to_rgb, [(0, light_xyz)]).outputs[0], data["colour"]),
                      choice[k] if choice is not None else None)
            if layout == "SHAPE":
                shaped.append((obj, data))
        world_mapped = emissions.add(_world(term, world, to_rgb)) if world is not None else None
        eevee = _eevee_shader(term, luminance, weight, world_mapped, shaped) if loop else None
    shader, colour_total = emissions.outputs()
    group.links.new(_gate(b, shader), gout.inputs["Shader"])
    group.links.new(colour_total, gout.inputs["Colour"])
    if eevee is not None:
        group.links.new(eevee, gout.inputs[light_loop.OUTPUT])
    b.finish(gout)
    group[contract.GROUP_PROPERTY] = json.dumps(build_record(tables, light_layouts, path, mode, soft_samples,
                                                             sampled_lights))


def build_record(tables: dict, light_layouts: list, path: str, mode: str, soft_samples: int,
                 sampled_lights: bool = False) -> dict:
    """What a group's inside depends on: a different record means a rebuild."""
    return {
        "images": [image.name for image in tables["images"]],
        "domain_image": tables["domain_image"].name if tables["domain_image"] is not None else None,
        "sampling": {k: image.name for k, image in (tables.get("sampling") or {}).items()},
        "world": world_light.source_signature(tables.get("world")),
        "meta": tables["meta"], "L": tables["L"], "path": path, "mode": mode, "soft_samples": soft_samples,
        "format": FORMAT_VERSION, "osl": osl_group.digest() if path == "OSL" else None,
        "shadows": traces_shadows(path, mode), "sampled_lights": bool(sampled_lights),
        "light_loop": light_loop.wanted(mode),
        "space": colour_space.scene_working_space(),
        "lights": [light_data.signature(obj, layout) for obj, layout in light_layouts],
    }


def stored_build_record(group) -> dict | None:
    """The build record :func:`build` stored on ``group`` (None: no group, no record or an unreadable one)."""
    text = group.get(contract.GROUP_PROPERTY) if group is not None else None
    try:
        return json.loads(text) if text else None
    except (TypeError, ValueError):
        return None
