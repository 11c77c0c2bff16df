"""The table lookup and the BRDF's importance sampling, as node groups.

``precompute.tables.Tables.evaluate`` and ``precompute.light_sampling`` (``brdf_sample``,
``brdf_density``) are the executable specifications; the groups built here compute the same
numbers per shading point:

- :func:`point_group`: inputs Light (ωi), View (ωv), both local, and F0; output XYZ =
  K · max(Σ_m scales[m] · table_m(s, t) · basis_m(w), 0), K the shading factor (physical
  tables: R(θd)·G/w²·(n·ωi); relative units: (F/F0)²·G/w²·(n·ωi));
- :func:`sample_group` and :func:`density_group`: a direction drawn by the BRDF strategy of
  :mod:`precompute.importance` from three exact texel lookups, and that strategy's density.

Two ways to filter the tables (``mode``): ``LINEAR`` (Cycles: its Linear lookups are
bilinear with texel centres at (k + ½)/W, as the specification) and ``MANUAL`` (EEVEE, whose
Linear lookups are mip-mapped and anisotropic and would blur the steep u^(1/p) mapping near
the specular peak): four Closest lookups at texel centres blended in nodes, the same filter.
The sampling images are always read at exact texels (Closest at their centres).
"""
from __future__ import annotations

import json
import math

import bpy

from .. import contract
from . import nodes

POINT_GROUP = "chebdiff Lookup"
#: The layout of the lookup groups' insides: a group of another layout is not reused.
LOOKUP_VERSION = 2


def lookup_meta(record: dict) -> dict:
    """The lookup parameters the node groups need, from a tables record (``table_images.describe``)."""
    return {
        "method": str(record["method"]),
        "units": str(record.get("units", "relative")),
        "scales": [float(s) for s in record["scales"]],
        "domain": str(record.get("domain", "paper")),
        "grid_half_count": int(record["grid_half_count"]),
        "grid_exponent": float(record["grid_exponent"]),
        "grid_extent": float(record.get("grid_extent", 2.0)),
        "row_slots": int(record["sampling"]["row_slots"]),
        "column_slots": int(record["sampling"]["column_slots"]),
        "hemisphere_share": float(record["sampling"]["hemisphere_share"]),
    }


class Sampler:
    """Bilinear lookups at one (s, t) in the given mode (see the module docstring)."""

    def __init__(self, b: nodes.Builder, s, t, size: int, mode: str):
        self.b, self.mode = b, mode
        if mode == "LINEAR":
            self.coords = [b.combine(s, t)]
            return
        corners, self.weights = [], []
        for c in (s, t):
            x = b.math("MULTIPLY_ADD", c, float(size), -0.5)
            x0 = b.math("FLOOR", x)
            frac = b.math("SUBTRACT", x, x0)
            lo = b.math("MULTIPLY_ADD", x0, 1.0 / size, 0.5 / size)
            hi = b.math("MULTIPLY_ADD", x0, 1.0 / size, 1.5 / size)
            corners.append((lo, hi))
            self.weights.append((b.math("SUBTRACT", 1.0, frac), frac))
        (sa, sb), (ta, tb) = corners
        self.coords = [b.combine(sa, ta), b.combine(sb, ta), b.combine(sa, tb), b.combine(sb, tb)]

    def lookup(self, image):
        """The bilinearly filtered value of ``image`` at (s, t), as a vector socket."""
        interpolation = "Linear" if self.mode == "LINEAR" else "Closest"
        values = [nodes.image_node(self.b, image, c, interpolation) for c in self.coords]
        if self.mode == "LINEAR":
            return values[0]
        b = self.b
        (wx0, wx1), (wy0, wy1) = self.weights
        c00, c10, c01, c11 = values
        bottom = b.vmath("MULTIPLY_ADD", c00, wx0, b.vmath("SCALE", c10, scale=wx1))
        top = b.vmath("MULTIPLY_ADD", c01, wx0, b.vmath("SCALE", c11, scale=wx1))
        return b.vmath("MULTIPLY_ADD", bottom, wy0, b.vmath("SCALE", top, scale=wy1))


def texture_coordinate(b: nodes.Builder, x, meta: dict):
    """s = (N + N·sign(x)·(min(|x|, E)/E)^(1/p) + 0.5) / (2N + 1)."""
    n, exponent, extent = meta["grid_half_count"], meta["grid_exponent"], meta["grid_extent"]
    size = 2 * n + 1
    a = b.math("MINIMUM", b.math("ABSOLUTE", x), extent)
    r = b.math("POWER", b.math("DIVIDE", a, extent), 1.0 / exponent)
    return b.math("MULTIPLY_ADD", b.math("MULTIPLY", b.math("SIGN", x), r), n / size, (n + 0.5) / size)


def cell_index(b: nodes.Builder, x, meta: dict):
    """The cell a with u_a ≤ x < u_{a+1}: floor of the texel coordinate N + N·sign(x)·(|x|/E)^(1/p)."""
    n, exponent, extent = meta["grid_half_count"], meta["grid_exponent"], meta["grid_extent"]
    a = b.math("MINIMUM", b.math("ABSOLUTE", x), extent)
    r = b.math("POWER", b.math("DIVIDE", a, extent), 1.0 / exponent)
    texel = b.math("MULTIPLY_ADD", b.math("MULTIPLY", b.math("SIGN", x), r), float(n), float(n))
    return b.math("MINIMUM", b.math("MAXIMUM", b.math("FLOOR", texel), 0.0), float(2 * n - 1))


def grid_sample(b: nodes.Builder, index, meta: dict):
    """u_i = E·sign(i − N)·(|i − N|/N)^p, the grid's sample i (a cell's lower edge)."""
    n, exponent, extent = meta["grid_half_count"], meta["grid_exponent"], meta["grid_extent"]
    offset = b.math("SUBTRACT", index, float(n))
    r = b.math("POWER", b.math("DIVIDE", b.math("ABSOLUTE", offset), float(n)), exponent)
    return b.math("MULTIPLY", b.math("MULTIPLY", b.math("SIGN", offset), r), extent)


def _texel(b: nodes.Builder, image, column, row, width: int, height: int):
    """The exact texel (column, row) of an image (Closest at its centre): (Color, Alpha) sockets."""
    coordinate = b.combine(b.math("DIVIDE", b.math("ADD", column, 0.5), float(width)),
                           b.math("DIVIDE", b.math("ADD", row, 0.5), float(height)))
    node = b.node("ShaderNodeTexImage", [(0, coordinate)], image=image, interpolation="Closest", extension="EXTEND")
    return node.outputs["Color"], node.outputs["Alpha"]


def shading_factor(b: nodes.Builder, wi, wv, f0, meta: dict):
    """K = ratio · ((u²+v²+w²)/2)² / (max(n·ωi,ε) max(n·ωv,ε) max(w²,ε²)) · n·ωi, 0 below the horizon.

    ratio = R(θd) (physical tables) or (R(θd)/F0)² (relative units), R Schlick's reflectance at
    cos θd = |ωi + ωv|/2.
    """
    eps = contract.GRAZING_EPS
    nwi, nwv = b.separate(wi)[2], b.separate(wv)[2]
    h = b.vmath("ADD", wi, wv)
    len2 = b.vmath("DOT_PRODUCT", h, h)
    w = b.separate(h)[2]
    cos_d = b.math("MULTIPLY", b.math("SQRT", len2), 0.5)
    one_minus = b.math("SUBTRACT", 1.0, cos_d, clamp=True)
    fresnel = b.math("MULTIPLY_ADD", b.math("POWER", one_minus, 5.0), b.math("SUBTRACT", 1.0, f0), f0)
    if meta["units"] == "physical":
        ratio = fresnel
    else:
        relative = b.math("DIVIDE", fresnel, f0)
        ratio = b.math("MULTIPLY", relative, relative)
    half = b.math("MULTIPLY", len2, 0.5)
    geometry = b.math("DIVIDE", b.math("MULTIPLY", half, half),
                      b.math("MULTIPLY", b.math("MULTIPLY", b.math("MAXIMUM", nwi, eps), b.math("MAXIMUM", nwv, eps)),
                             b.math("MAXIMUM", b.math("MULTIPLY", w, w), eps * eps)))
    visible = b.math("MULTIPLY", b.math("GREATER_THAN", nwi, 0.0), b.math("GREATER_THAN", nwv, 0.0))
    factor = b.math("MULTIPLY", b.math("MULTIPLY", ratio, geometry), b.math("MAXIMUM", nwi, 0.0))
    return b.math("MULTIPLY", factor, visible)


def basis(b: nodes.Builder, meta: dict, w, L: int, domain_value=None) -> list:
    """T_m(x(w)) (Chebyshev) or (w/2)^m (Taylor), m < L, as sockets or floats."""
    if meta["method"] == "taylor":
        z = b.math("MULTIPLY", w, 0.5)
        out = [1.0, z]
        while len(out) < L:
            out.append(b.math("MULTIPLY", out[-1], z))
        return out[:L]
    if domain_value is None:
        x = b.math("ADD", w, 1.0)  # 2 (w + 2)/2 − 1 on the paper's [−2, 0]
    else:
        lo, hi, _ = b.separate(domain_value)
        span = b.math("MAXIMUM", b.math("SUBTRACT", hi, lo), 1e-12)
        x = b.math("SUBTRACT", b.math("DIVIDE", b.math("MULTIPLY", b.math("SUBTRACT", w, lo), 2.0), span), 1.0)
    x = b.math("MAXIMUM", b.math("MINIMUM", x, 1.0), -1.0)
    out = [1.0, x]
    while len(out) < L:
        out.append(b.math("SUBTRACT", b.math("MULTIPLY", b.math("MULTIPLY", x, 2.0), out[-1]), out[-2]))
    return out[:L]


def weighted_sum(b: nodes.Builder, values, weights):
    """Σ_m weights[m] · values[m] (vectors), in the specification's order."""
    total = None
    for value, weight in zip(values, weights, strict=True):
        if total is None:
            total = b.vmath("SCALE", value, scale=weight)
        else:
            total = b.vmath("MULTIPLY_ADD", value, weight, total)
    return total


def _scaled(b, basis_values, scales):
    """scales[m] · basis_m for the L basis values (``scales`` lists every table of the set)."""
    return [float(s) * x if isinstance(x, float) else b.math("MULTIPLY", x, float(s))
            for x, s in zip(basis_values, scales, strict=False)]


def _key(kind: str, images, meta: dict, L: int, mode: str) -> str:
    return json.dumps({"kind": kind, "images": [image.name for image in images], "meta": meta, "L": L,
                       "mode": mode, "version": LOOKUP_VERSION}, sort_keys=True)


def _find(key: str):
    for group in bpy.data.node_groups:
        if group.get(contract.GROUP_PROPERTY) == key:
            return group
    return None


def _begin(name: str, key: str):
    inputs = [("Light", "NodeSocketVector"), ("View", "NodeSocketVector"), ("F0", "NodeSocketFloat")]
    group = nodes.new_group(name, inputs, [("XYZ", "NodeSocketVector")])
    group[contract.GROUP_PROPERTY] = key
    b = nodes.Builder(group)
    gin, gout = nodes.group_io(group, b)
    return group, b, gin, gout


def _domain(b, meta, domain_image, u, v, mode):
    if meta["method"] != "chebyshev" or meta["domain"] == "paper":
        return None
    size = 2 * meta["grid_half_count"] + 1
    sampler = Sampler(b, texture_coordinate(b, u, meta), texture_coordinate(b, v, meta), size, mode)
    return sampler.lookup(domain_image)


def point_group(images, domain_image, meta: dict, L: int, mode: str):
    """The point lookup for these tables (reused when it exists): XYZ = K · max(series, 0)."""
    key = _key("point", images[:L], meta, L, mode)
    group = _find(key)
    if group is not None:
        return group
    group, b, gin, gout = _begin(POINT_GROUP, key)
    wi, wv, f0 = gin.outputs[0], gin.outputs[1], gin.outputs[2]
    u, v, w = b.separate(b.vmath("SCALE", b.vmath("ADD", wi, wv), scale=-1.0))
    factor = shading_factor(b, wi, wv, f0, meta)
    size = 2 * meta["grid_half_count"] + 1
    sampler = Sampler(b, texture_coordinate(b, u, meta), texture_coordinate(b, v, meta), size, mode)
    weights = _scaled(b, basis(b, meta, w, L, _domain(b, meta, domain_image, u, v, mode)), meta["scales"])
    total = weighted_sum(b, [sampler.lookup(image) for image in images[:L]], weights)
    xyz = b.vmath("SCALE", b.vmath("MAXIMUM", total, (0.0, 0.0, 0.0)), scale=factor)
    group.links.new(xyz, gout.inputs[0])
    b.finish(gout)
    return group


def remove_unused() -> int:
    """Drop lookup groups no tree uses any more (after a re-bake or an L change)."""
    doomed = [g for g in bpy.data.node_groups
              if g.name.startswith((POINT_GROUP, PDF_GROUP, SAMPLE_GROUP)) and contract.GROUP_PROPERTY in g
              and g.users == 0]
    for group in doomed:
        bpy.data.node_groups.remove(group)
    return len(doomed)


PDF_GROUP = "chebdiff BRDF Density"
SAMPLE_GROUP = "chebdiff BRDF Sample"


def density_group(sampling_images: dict, meta: dict):
    """Solid-angle density of the BRDF strategy (``precompute.light_sampling.brdf_density``).

    Inputs Light (ωi), View (ωv), local; output Density = ((1 − α)·pdf[cell] (inside the
    grid) + α/π) · max(n·ωi, 0), α = ``HEMISPHERE_SHARE``.
    """
    key = _key("density", [sampling_images["pdf"]], meta, 0, "")
    group = _find(key)
    if group is not None:
        return group
    group = nodes.new_group(PDF_GROUP, [("Light", "NodeSocketVector"), ("View", "NodeSocketVector")],
                            [("Density", "NodeSocketFloat")])
    group[contract.GROUP_PROPERTY] = key
    b = nodes.Builder(group)
    gin, gout = nodes.group_io(group, b)
    density = _density(b, gin.outputs[0], gin.outputs[1], sampling_images, meta)
    group.links.new(density, gout.inputs[0])
    b.finish(gout)
    return group


def _density(b, light, view, sampling_images, meta):
    share = meta["hemisphere_share"]
    cells = 2 * meta["grid_half_count"]
    lx, ly, lz = b.separate(light)
    vx, vy, _ = b.separate(view)
    u = b.math("MULTIPLY", b.math("ADD", lx, vx), -1.0)
    v = b.math("MULTIPLY", b.math("ADD", ly, vy), -1.0)
    extent = meta["grid_extent"]
    inside = b.math("MULTIPLY", b.math("LESS_THAN", b.math("ABSOLUTE", u), extent + 1e-9),
                    b.math("LESS_THAN", b.math("ABSOLUTE", v), extent + 1e-9))
    colour, _ = _texel(b, sampling_images["pdf"], cell_index(b, u, meta), cell_index(b, v, meta), cells, cells)
    table = b.math("MULTIPLY", b.separate(colour)[0], inside)
    mixed = b.math("MULTIPLY_ADD", table, 1.0 - share, share / math.pi)
    return b.math("MULTIPLY", mixed, b.math("MAXIMUM", lz, 0.0))


def sample_group(sampling_images: dict, meta: dict):
    """A direction drawn by the BRDF strategy (``precompute.light_sampling.brdf_sample``).

    Inputs View (ωv, local), Random A, Random B (each three numbers in [0, 1)); outputs Light
    (ωi, local; zero when the draw leaves the hemisphere) and Density (solid angle; 0 then).
    """
    key = _key("sample", [sampling_images[k] for k in ("rows", "columns", "pdf")], meta, 0, "")
    group = _find(key)
    if group is not None:
        return group
    group = nodes.new_group(SAMPLE_GROUP, [("View", "NodeSocketVector"), ("Random A", "NodeSocketVector"),
                                           ("Random B", "NodeSocketVector")],
                            [("Light", "NodeSocketVector"), ("Density", "NodeSocketFloat")])
    group[contract.GROUP_PROPERTY] = key
    b = nodes.Builder(group)
    gin, gout = nodes.group_io(group, b)
    view, random_a, random_b = gin.outputs[0], gin.outputs[1], gin.outputs[2]
    xi1, xi2, xi3 = b.separate(random_a)
    xi4, xi5, _ = b.separate(random_b)
    rows, row_slots, column_slots = 2 * meta["grid_half_count"], meta["row_slots"], meta["column_slots"]
    # The table: a row from its slots, a column from that row's, a point inside the cell.
    slot = b.math("MINIMUM", b.math("FLOOR", b.math("MULTIPLY", xi1, float(row_slots))), float(row_slots - 1))
    row = b.separate(_texel(b, sampling_images["rows"], slot, 0.0, row_slots, 1)[0])[0]
    slot = b.math("MINIMUM", b.math("FLOOR", b.math("MULTIPLY", xi2, float(column_slots))), float(column_slots - 1))
    texel = b.math("FLOOR", b.math("DIVIDE", slot, 4.0))
    channel = b.math("SUBTRACT", slot, b.math("MULTIPLY", texel, 4.0))
    colour, alpha = _texel(b, sampling_images["columns"], texel, row, column_slots // 4, rows)
    r, g, bl = b.separate(colour)
    column = b.math("ADD", b.math("ADD", b.math("MULTIPLY", r, b.math("COMPARE", channel, 0.0, 0.25)),
                                  b.math("MULTIPLY", g, b.math("COMPARE", channel, 1.0, 0.25))),
                    b.math("ADD", b.math("MULTIPLY", bl, b.math("COMPARE", channel, 2.0, 0.25)),
                           b.math("MULTIPLY", alpha, b.math("COMPARE", channel, 3.0, 0.25))))

    def inside_cell(index, xi):
        low = grid_sample(b, index, meta)
        return b.math("MULTIPLY_ADD", xi, b.math("SUBTRACT", grid_sample(b, b.math("ADD", index, 1.0), meta), low), low)

    u_table, v_table = inside_cell(column, xi3), inside_cell(row, xi4)
    # The hemisphere: the concentric map of (ξ3, ξ4) onto the unit disk of ωi's (x, y).
    a = b.math("MULTIPLY_ADD", xi3, 2.0, -1.0)
    c = b.math("MULTIPLY_ADD", xi4, 2.0, -1.0)
    first = b.math("GREATER_THAN", b.math("ABSOLUTE", a), b.math("ABSOLUTE", c))
    radius = b.select(first, a, c)
    safe_a = b.select(b.math("COMPARE", a, 0.0, 0.0), 1.0, a)
    safe_c = b.select(b.math("COMPARE", c, 0.0, 0.0), 1.0, c)
    angle = b.select(first, b.math("MULTIPLY", b.math("DIVIDE", c, safe_a), math.pi / 4.0),
                     b.math("SUBTRACT", math.pi / 2.0, b.math("MULTIPLY", b.math("DIVIDE", a, safe_c), math.pi / 4.0)))
    disk_x = b.math("MULTIPLY", radius, b.math("COSINE", angle))
    disk_y = b.math("MULTIPLY", radius, b.math("SINE", angle))
    vx, vy, _ = b.separate(view)
    table_x = b.math("SUBTRACT", b.math("MULTIPLY", u_table, -1.0), vx)
    table_y = b.math("SUBTRACT", b.math("MULTIPLY", v_table, -1.0), vy)
    hemisphere = b.math("LESS_THAN", xi5, meta["hemisphere_share"])
    x, y = b.select(hemisphere, disk_x, table_x), b.select(hemisphere, disk_y, table_y)
    z2 = b.math("SUBTRACT", 1.0, b.math("ADD", b.math("MULTIPLY", x, x), b.math("MULTIPLY", y, y)))
    valid = b.math("GREATER_THAN", z2, 0.0)
    light = b.vmath("SCALE", b.combine(x, y, b.math("SQRT", b.math("MAXIMUM", z2, 0.0))), scale=valid)
    density = b.math("MULTIPLY", _density(b, light, view, sampling_images, meta), valid)
    group.links.new(light, gout.inputs["Light"])
    group.links.new(density, gout.inputs["Density"])
    b.finish(gout)
    return group
