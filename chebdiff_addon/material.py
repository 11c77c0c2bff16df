"""Diffraction Skin node material: a Principled base plus the diffraction term as emission.

The diffraction term is ARCHITECTURE.md's runtime function (``precompute.tables.Tables.evaluate``
is its executable specification) summed over up to four lights:

    emission = gain · Σ_k colour_k ⊙ M · (E_k · XYZ(ωi_k, ωv))

with M the XYZ(E) → working space matrix (:mod:`.colour`) and E_k the light's irradiance
(:mod:`.lights`). Two render paths, and only the one the scene uses is built:

- **nodes** (EEVEE, Cycles SVM): a node group ``chebdiff Diffraction`` (one per table set)
  maps local (ωi, ωv) to XYZ with Math/Vector Math nodes and Image Texture lookups; the
  generic group ``chebdiff Light Frame`` turns the driven world-space light data, the UV
  tangent, the Geometry node's Incoming vector and the orientation angle into local
  directions and irradiance. Cycles filters bilinearly with texel centres at (k + ½)/W,
  exactly as the specification, so it uses Linear lookups. EEVEE's Linear lookups are
  mip-mapped and anisotropic (they would blur the steep u^(1/5) mapping near the
  specular peak), so for EEVEE each table is read with four Closest lookups at texel
  centres and interpolated in nodes: the same bilinear filter, computed exactly.
- **OSL** (Cycles with Open Shading Language): ``shaders/chebdiff.osl``, embedded as an
  internal text datablock (its compiled bytecode is stored in the node, so a saved file
  renders without chebdiff installed). Cycles' OSL ``texture()`` cannot read packed
  Blender images, so each light uses two instances of the same script: stage 0 computes
  the texture coordinate, Blender Image Texture nodes (Linear, Extend) do the lookups,
  stage 1 combines the texels into XYZ · E.

Everything the render needs is plain Blender data (packed images, internal text,
non-scripted drivers): no Python runs at render time.
"""
from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import bpy

from . import colour, lights

GRAZING_EPS = 1e-4  # precompute.geometry.GRAZING_EPS (shared floor of the contract)
MAX_OSL_TABLES = 16
DIFFRACTION_GROUP = "chebdiff Diffraction"
FRAME_GROUP = "chebdiff Light Frame"
XYZ_GROUP = "chebdiff XYZ to RGB"
OSL_TEXT = "chebdiff.osl"
BUILD_KEY = "chebdiff_build"
GROUP_KEY = "chebdiff_tables"
FRAME_VERSION = 1
OSL_PATH = Path(__file__).resolve().parents[1] / "shaders" / "chebdiff.osl"

PRINCIPLED = "chebdiff Base"
EMISSION = "chebdiff Diffraction Emission"
GAIN = "Gain"
F0 = "F0"
ORIENT_COS = "Orientation Cos"
ORIENT_SIN = "Orientation Sin"
TANGENT = "chebdiff Tangent"


# --------------------------------------------------------------------------- node builder

class Builder:
    """Small helper: create nodes, feed sockets with links or constants, lay them out."""

    def __init__(self, tree, x0: float = 0.0):
        self.tree = tree
        self.depth = {}
        self.rows = defaultdict(int)
        self.x0 = x0

    def node(self, bl_idname: str, inputs=(), name: str | None = None, label: str | None = None, **props):
        node = self.tree.nodes.new(bl_idname)
        if name:
            node.name = name
        if label:
            node.label = label
        for key, value in props.items():
            setattr(node, key, value)
        depth = 0
        for index, value in inputs:
            socket = node.inputs[index]
            depth = max(depth, self.feed(socket, value))
        self.place(node, depth + 1)
        return node

    def place(self, node, depth: int):
        self.depth[node.name] = depth
        node.location = (self.x0 + depth * 190.0, -self.rows[depth] * 170.0)
        self.rows[depth] += 1

    def feed(self, socket, value) -> int:
        """Link a socket or set a constant; returns the depth of the source."""
        if value is None:
            return 0
        if isinstance(value, bpy.types.NodeSocket):
            self.tree.links.new(value, socket)
            return self.depth.get(value.node.name, 0)
        if isinstance(value, (int, float)) and hasattr(socket.default_value, "__len__"):
            value = [float(value)] * len(socket.default_value)
        if hasattr(socket.default_value, "__len__") and len(value) != len(socket.default_value):
            value = (list(value) + [1.0] * 4)[: len(socket.default_value)]
        socket.default_value = value
        return 0

    def math(self, op: str, a, b=None, c=None, clamp: bool = False):
        inputs = [(0, a)]
        if b is not None:
            inputs.append((1, b))
        if c is not None:
            inputs.append((2, c))
        return self.node("ShaderNodeMath", inputs, operation=op, use_clamp=clamp).outputs[0]

    def vmath(self, op: str, a, b=None, c=None, scale=None):
        node = self.tree.nodes.new("ShaderNodeVectorMath")
        node.operation = op
        depth = self.feed(node.inputs[0], a)
        if b is not None:
            depth = max(depth, self.feed(node.inputs[1], b))
        if c is not None:
            depth = max(depth, self.feed(node.inputs[2], c))
        if scale is not None:
            depth = max(depth, self.feed(node.inputs["Scale"], scale))
        self.place(node, depth + 1)
        if op in ("DOT_PRODUCT", "LENGTH", "DISTANCE"):
            return node.outputs["Value"]
        return node.outputs["Vector"]

    def separate(self, vector):
        node = self.node("ShaderNodeSeparateXYZ", [(0, vector)])
        return node.outputs[0], node.outputs[1], node.outputs[2]

    def combine(self, x, y, z=0.0, name=None, label=None):
        return self.node("ShaderNodeCombineXYZ", [(0, x), (1, y), (2, z)], name=name, label=label).outputs[0]

    def dot_local(self, vector, t, b, n):
        return self.combine(self.vmath("DOT_PRODUCT", vector, t), self.vmath("DOT_PRODUCT", vector, b),
                            self.vmath("DOT_PRODUCT", vector, n))


def _new_group(name: str, inputs, outputs):
    group = bpy.data.node_groups.new(name, "ShaderNodeTree")
    for socket_name, socket_type in inputs:
        group.interface.new_socket(socket_name, in_out="INPUT", socket_type=socket_type)
    for socket_name, socket_type in outputs:
        group.interface.new_socket(socket_name, in_out="OUTPUT", socket_type=socket_type)
    return group


def versioned_group(name: str, version: int, inputs, outputs):
    """(group, current): the existing group when it was built by this ``version``, else a
    new empty one (an outdated group is renamed aside, so materials using it keep working)."""
    group = bpy.data.node_groups.get(name)
    if group is not None and group.get("chebdiff_version") == version:
        return group, True
    if group is not None:
        group.name = name + " (old)"
    group = _new_group(name, inputs, outputs)
    group["chebdiff_version"] = version
    return group, False


def _group_io(group, builder):
    gin = group.nodes.new("NodeGroupInput")
    gout = group.nodes.new("NodeGroupOutput")
    builder.place(gin, 0)
    return gin, gout


# --------------------------------------------------------------------------- metadata

def normalise_meta(tables_meta: dict, image_count: int) -> dict:
    """The lookup parameters the shaders need, from a table-image metadata dict."""
    meta = dict(tables_meta or {})
    scales = [float(s) for s in meta.get("scales", [1.0] * image_count)]
    domain_image = meta.get("domain_image") or meta.get("domain_image_name") or meta.get("w_range_image")
    if domain_image is not None and not isinstance(domain_image, str):
        domain_image = domain_image.name
    return {
        "method": str(meta.get("method", "chebyshev")),
        "scales": scales,
        "domain": str(meta.get("domain", "paper")),
        "grid_half_count": int(meta.get("grid_half_count", meta.get("half_count", 250))),
        "grid_exponent": float(meta.get("grid_exponent", meta.get("exponent", 5.0))),
        "grid_extent": float(meta.get("grid_extent", meta.get("extent", 2.0))),
        "domain_image": domain_image,
    }


def _setting(settings, name, default):
    if settings is None:
        return default
    if isinstance(settings, dict):
        return settings.get(name, default)
    return getattr(settings, name, default)


def table_count(settings, images) -> int:
    L = int(_setting(settings, "L", 0) or 0)
    return len(images) if L <= 0 else max(1, min(L, len(images)))


def render_path(scene, L: int = 1) -> tuple[str, str]:
    """('OSL'|'NODES', 'LINEAR'|'MANUAL') for a scene's engine and shading system.

    OSL takes at most MAX_OSL_TABLES tables; more fall back to the node path.
    """
    engine = scene.render.engine if scene is not None else "CYCLES"
    if engine == "CYCLES":
        use_osl = bool(getattr(scene.cycles, "shading_system", False)) and L <= MAX_OSL_TABLES
        return ("OSL" if use_osl else "NODES"), "LINEAR"
    return "NODES", "MANUAL"


# --------------------------------------------------------------------------- lookups

def _prepare_image(image):
    image.colorspace_settings.name = "Non-Color"
    if hasattr(image, "use_half_precision"):
        image.use_half_precision = False  # EEVEE: a 32-bit float GPU texture
    if getattr(image, "alpha_mode", None) is not None:
        try:
            image.alpha_mode = "CHANNEL_PACKED"
        except TypeError:
            pass


def _image_node(b: Builder, image, vector, interpolation: str):
    return b.node("ShaderNodeTexImage", [(0, vector)], image=image, interpolation=interpolation,
                  extension="EXTEND").outputs["Color"]


class Sampler:
    """Bilinear lookups at (s, t) in one of two ways (see the module docstring)."""

    def __init__(self, b: Builder, s, t, size: int, mode: str):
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
        # order: (a, a), (b, a), (a, b), (b, b)  -- x fastest
        self.coords = [b.combine(sa, ta), b.combine(sb, ta), b.combine(sa, tb), b.combine(sb, tb)]

    def fetch(self, image):
        """The raw lookups (one per coordinate) of an image."""
        interpolation = "Linear" if self.mode == "LINEAR" else "Closest"
        return [_image_node(self.b, image, c, interpolation) for c in self.coords]

    def combine(self, corner_values):
        """Bilinear blend of per-corner vectors (LINEAR: the single filtered value)."""
        if self.mode == "LINEAR":
            return corner_values[0]
        b = self.b
        (wx0, wx1), (wy0, wy1) = self.weights
        c00, c10, c01, c11 = corner_values
        top = b.vmath("MULTIPLY_ADD", c00, wx0, b.vmath("SCALE", c10, scale=wx1))
        bottom = b.vmath("MULTIPLY_ADD", c01, wx0, b.vmath("SCALE", c11, scale=wx1))
        return b.vmath("MULTIPLY_ADD", top, wy0, b.vmath("SCALE", bottom, scale=wy1))


def texture_coordinate(b: Builder, x, half_count: int, exponent: float, extent: float):
    """s = (N + N·sign(x)·(min(|x|, E)/E)^(1/p) + 0.5) / (2N + 1)."""
    size = 2 * half_count + 1
    a = b.math("MINIMUM", b.math("ABSOLUTE", x), extent)
    r = b.math("POWER", b.math("DIVIDE", a, extent), 1.0 / exponent)
    signed = b.math("MULTIPLY", b.math("SIGN", x), r)
    return b.math("MULTIPLY_ADD", signed, half_count / size, (half_count + 0.5) / size)


def shading_factor(b: Builder, wi, wv, f0, u, v, w):
    """K = (F/F0)² ((u²+v²+w²)/2)² / (max(n·ωi,ε) max(n·ωv,ε) max(w²,ε²)) · n·ωi, 0 below the horizon."""
    nwi = b.separate(wi)[2]
    nwv = b.separate(wv)[2]
    h = b.combine(u, v, w)
    len2 = b.vmath("DOT_PRODUCT", h, h)
    cos_d = b.math("MULTIPLY", b.math("SQRT", len2), 0.5)
    one_minus = b.math("SUBTRACT", 1.0, cos_d, clamp=True)
    fresnel = b.math("MULTIPLY_ADD", b.math("POWER", one_minus, 5.0), b.math("SUBTRACT", 1.0, f0), f0)
    ratio = b.math("DIVIDE", fresnel, f0)
    ratio2 = b.math("MULTIPLY", ratio, ratio)
    half = b.math("MULTIPLY", len2, 0.5)
    numerator = b.math("MULTIPLY", half, half)
    d1 = b.math("MAXIMUM", nwi, GRAZING_EPS)
    d2 = b.math("MAXIMUM", nwv, GRAZING_EPS)
    d3 = b.math("MAXIMUM", b.math("MULTIPLY", w, w), GRAZING_EPS * GRAZING_EPS)
    geometry = b.math("DIVIDE", numerator, b.math("MULTIPLY", b.math("MULTIPLY", d1, d2), d3))
    visible = b.math("MULTIPLY", b.math("GREATER_THAN", nwi, 0.0), b.math("GREATER_THAN", nwv, 0.0))
    factor = b.math("MULTIPLY", b.math("MULTIPLY", ratio2, geometry), b.math("MAXIMUM", nwi, 0.0))
    return b.math("MULTIPLY", factor, visible)


def basis_weights(b: Builder, meta: dict, w, L: int, domain_value=None):
    """scales[m] · T_m(x(w)) (Chebyshev) or scales[p] · (w/2)^p (Taylor), m < L."""
    scales = meta["scales"]
    if meta["method"] == "taylor":
        z = b.math("MULTIPLY", w, 0.5)
        basis = [1.0]
        for _ in range(1, L):
            basis.append(z if basis[-1] == 1.0 else b.math("MULTIPLY", basis[-1], z))
    else:
        if domain_value is None:
            lo, span = -2.0, 2.0
            x = b.math("SUBTRACT", b.math("MULTIPLY", b.math("SUBTRACT", w, lo), 2.0 / span), 1.0)
        else:
            lo, hi, _ = b.separate(domain_value)
            span = b.math("MAXIMUM", b.math("SUBTRACT", hi, lo), 1e-12)
            x = b.math("SUBTRACT", b.math("DIVIDE", b.math("MULTIPLY", b.math("SUBTRACT", w, lo), 2.0), span), 1.0)
        x = b.math("MAXIMUM", b.math("MINIMUM", x, 1.0), -1.0)
        basis = [1.0, x]
        for _ in range(2, L):
            basis.append(b.math("SUBTRACT", b.math("MULTIPLY", b.math("MULTIPLY", x, 2.0), basis[-1]), basis[-2]))
        basis = basis[:L]
    weights = []
    for m in range(L):
        if isinstance(basis[m], float):
            weights.append(float(scales[m]) * basis[m])
        else:
            weights.append(b.math("MULTIPLY", basis[m], float(scales[m])))
    return weights


def weighted_sum(b: Builder, values, weights):
    """Σ_m weights[m] · values[m] (vectors), in the specification's order."""
    total = None
    for value, weight in zip(values, weights):
        if total is None:
            total = b.vmath("SCALE", value, scale=weight)
        else:
            total = b.vmath("MULTIPLY_ADD", value, weight, total)
    return total


# --------------------------------------------------------------------------- groups

def _tables_key(images, meta, L, mode) -> str:
    return json.dumps({"images": [im.name for im in images[:L]], "meta": meta, "L": L, "mode": mode},
                      sort_keys=True)


def diffraction_group(images, meta: dict, L: int, mode: str):
    """The ``chebdiff Diffraction`` group for these tables (reused when it exists).

    Inputs: Light Direction (ωi, local), View Direction (ωv, local), F0. Output: XYZ =
    K · max(Σ, 0), the table sum without light, gain or colour conversion.
    """
    key = _tables_key(images, meta, L, mode)
    for group in bpy.data.node_groups:
        if group.get(GROUP_KEY) == key and group.name.startswith(DIFFRACTION_GROUP):
            return group
    group = _new_group(DIFFRACTION_GROUP, [("Light Direction", "NodeSocketVector"),
                                           ("View Direction", "NodeSocketVector"),
                                           ("F0", "NodeSocketFloat")], [("XYZ", "NodeSocketVector")])
    group[GROUP_KEY] = key
    b = Builder(group)
    gin, gout = _group_io(group, b)
    wi, wv, f0 = gin.outputs[0], gin.outputs[1], gin.outputs[2]
    h = b.vmath("SCALE", b.vmath("ADD", wi, wv), scale=-1.0)
    u, v, w = b.separate(h)
    factor = shading_factor(b, wi, wv, f0, u, v, w)
    half = meta["grid_half_count"]
    s = texture_coordinate(b, u, half, meta["grid_exponent"], meta["grid_extent"])
    t = texture_coordinate(b, v, half, meta["grid_exponent"], meta["grid_extent"])
    sampler = Sampler(b, s, t, 2 * half + 1, mode)
    domain_value = None
    if meta["method"] == "chebyshev" and meta["domain"] != "paper":
        domain_image = bpy.data.images.get(meta["domain_image"] or "")
        if domain_image is None:
            raise ValueError(f"tables with domain {meta['domain']!r} need their domain image "
                             f"({meta['domain_image']!r} not found)")
        _prepare_image(domain_image)
        domain_value = sampler.combine(sampler.fetch(domain_image))
    weights = basis_weights(b, meta, w, L, domain_value)
    per_table = [sampler.fetch(image) for image in images[:L]]
    corners = [weighted_sum(b, [table[c] for table in per_table], weights) for c in range(len(sampler.coords))]
    total = sampler.combine(corners)
    clamped = b.vmath("MAXIMUM", total, (0.0, 0.0, 0.0))
    xyz = b.vmath("SCALE", clamped, scale=factor)
    group.links.new(xyz, gout.inputs[0])
    b.place(gout, max(b.depth.values()) + 1)
    return group


def light_incidence(b: Builder, position, location, direction, is_sun, energy):
    """World-space ωi at ``position`` and the irradiance E there, as node sockets.

    ωi is a sun's +Z axis (``direction``), or the normalised vector to a point light;
    E is a sun's strength, or P / (4π d²) for a point light. ``is_sun`` is 1 or 0.
    """
    to_light = b.vmath("SUBTRACT", location, position)
    d2 = b.math("MAXIMUM", b.vmath("DOT_PRODUCT", to_light, to_light), 1e-12)
    point_dir = b.vmath("SCALE", to_light, scale=b.math("INVERSE_SQRT", d2))
    not_sun = b.math("SUBTRACT", 1.0, is_sun)
    wi_world = b.vmath("ADD", b.vmath("SCALE", b.vmath("NORMALIZE", direction), scale=is_sun),
                       b.vmath("SCALE", point_dir, scale=not_sun))
    falloff = b.math("DIVIDE", 1.0, b.math("MULTIPLY", d2, 4.0 * math.pi))
    irradiance = b.math("MULTIPLY", energy, b.math("ADD", is_sun, b.math("MULTIPLY", not_sun, falloff)))
    return wi_world, irradiance


def frame_group():
    """``chebdiff Light Frame``: world-space light data → local ωi, ωv and irradiance E."""
    group, current = versioned_group(
        FRAME_GROUP, FRAME_VERSION,
        [("Tangent", "NodeSocketVector"), ("Orientation Cos", "NodeSocketFloat"),
         ("Orientation Sin", "NodeSocketFloat"), ("Light Location", "NodeSocketVector"),
         ("Light Direction", "NodeSocketVector"), ("Is Sun", "NodeSocketFloat"), ("Energy", "NodeSocketFloat")],
        [("Light Direction", "NodeSocketVector"), ("View Direction", "NodeSocketVector"),
         ("Irradiance", "NodeSocketFloat")])
    if current:
        return group
    b = Builder(group)
    gin, gout = _group_io(group, b)
    tangent, cos_o, sin_o, location, direction, is_sun, energy = (gin.outputs[i] for i in range(7))
    geometry = b.node("ShaderNodeNewGeometry")
    position, normal, incoming = geometry.outputs["Position"], geometry.outputs["Normal"], geometry.outputs["Incoming"]
    n = b.vmath("NORMALIZE", normal)
    t0 = b.vmath("NORMALIZE", b.vmath("SUBTRACT", tangent, b.vmath("SCALE", n, scale=b.vmath("DOT_PRODUCT", n, tangent))))
    b0 = b.vmath("CROSS_PRODUCT", n, t0)
    t_r = b.vmath("ADD", b.vmath("SCALE", t0, scale=cos_o), b.vmath("SCALE", b0, scale=sin_o))
    b_r = b.vmath("SUBTRACT", b.vmath("SCALE", b0, scale=cos_o), b.vmath("SCALE", t0, scale=sin_o))
    wi_world, irradiance = light_incidence(b, position, location, direction, is_sun, energy)
    wv_world = b.vmath("NORMALIZE", incoming)
    group.links.new(b.dot_local(wi_world, t_r, b_r, n), gout.inputs[0])
    group.links.new(b.dot_local(wv_world, t_r, b_r, n), gout.inputs[1])
    group.links.new(irradiance, gout.inputs[2])
    b.place(gout, max(b.depth.values()) + 1)
    return group


def xyz_group(matrix=None):
    """``chebdiff XYZ to RGB``: the working-space matrix as three dot products."""
    matrix = colour.working_matrix() if matrix is None else matrix
    group = bpy.data.node_groups.get(XYZ_GROUP)
    if group is None:
        group = _new_group(XYZ_GROUP, [("XYZ", "NodeSocketVector")], [("RGB", "NodeSocketVector")])
        b = Builder(group)
        gin, gout = _group_io(group, b)
        rows = [b.vmath("DOT_PRODUCT", gin.outputs[0], (0.0, 0.0, 0.0)) for _ in range(3)]
        for k, row in enumerate(rows):
            row.node.name = f"Row {k}"
        group.links.new(b.combine(*rows), gout.inputs[0])
        b.place(gout, max(b.depth.values()) + 1)
    for k in range(3):
        group.nodes[f"Row {k}"].inputs[1].default_value = [float(x) for x in matrix[k]]
    group["chebdiff_space"] = colour.scene_working_space()
    return group


def group_node(b: Builder, group, inputs, name=None, label=None):
    return b.node("ShaderNodeGroup", inputs, name=name, label=label or group.name, node_tree=group)


# --------------------------------------------------------------------------- OSL

def ensure_osl_path() -> None:
    """Make Cycles' ``oslquery`` importable (bpy as a module lacks Blender's site-packages)."""
    import sys

    try:
        import oslquery  # noqa: F401
        return
    except ImportError:
        pass
    base = Path(bpy.utils.resource_path("LOCAL")) / "python" / "lib"
    for candidate in sorted(base.glob("python3*/site-packages")):
        if (candidate / "oslquery").exists() and str(candidate) not in sys.path:
            sys.path.append(str(candidate))


def osl_text():
    """The internal text datablock holding ``shaders/chebdiff.osl`` (refreshed from disk)."""
    source = OSL_PATH.read_text() if OSL_PATH.is_file() else None
    text = bpy.data.texts.get(OSL_TEXT)
    if text is None:
        if source is None:
            raise FileNotFoundError(f"{OSL_PATH} is missing")
        text = bpy.data.texts.new(OSL_TEXT)
        text.from_string(source)
    elif source is not None and text.as_string().rstrip() != source.rstrip():
        text.clear()
        text.from_string(source)
    text.use_fake_user = False
    return text


def compile_script_node(node) -> None:
    """Compile the node's internal script and create its sockets (what Script Update does)."""
    ensure_osl_path()
    import cycles.osl  # the Cycles add-on module (always present in Blender)

    errors = []

    def report(kind, message):
        if "ERROR" in kind:
            errors.append(message)

    ok = cycles.osl.update_script_node(node, report)
    if not ok or errors:
        raise RuntimeError(f"OSL compilation of {OSL_TEXT} failed: {'; '.join(errors) or 'see console'}")


def _osl_node(b: Builder, text, stage: int, inputs: dict, name: str):
    ensure_osl_path()  # before assigning the script: its RNA update asks Cycles to compile it
    node = b.tree.nodes.new("ShaderNodeScript")
    node.name = name
    node.label = f"chebdiff OSL stage {stage}"
    node.mode = "INTERNAL"
    node.script = text
    if not len(node.inputs):
        compile_script_node(node)
    node.inputs["Stage"].default_value = stage
    depth = 0
    for socket_name, value in inputs.items():
        depth = max(depth, b.feed(node.inputs[socket_name], value))
    b.place(node, depth + 1)
    return node


def _osl_common_inputs(meta, L, tangent, cos_o, sin_o, location, direction, is_sun, energy, f0):
    return {
        "Tangent": tangent, "OrientationCos": cos_o, "OrientationSin": sin_o,
        "LightLocation": location, "LightDirection": direction, "LightIsSun": is_sun,
        "LightEnergy": energy, "F0": f0,
        "Method": 1 if meta["method"] == "taylor" else 0, "Count": L,
        "HalfCount": meta["grid_half_count"], "Exponent": meta["grid_exponent"], "Extent": meta["grid_extent"],
        "UseDomain": 1 if (meta["method"] == "chebyshev" and meta["domain"] != "paper") else 0,
    }


# --------------------------------------------------------------------------- material

def no_emission_sampling(material) -> None:
    """The diffraction emission is a BRDF term, not a lamp: Cycles must not sample it as a
    mesh light (that would only add noise and cost: every other surface would "see" it)."""
    cycles = getattr(material, "cycles", None)
    if cycles is not None and hasattr(cycles, "emission_sampling"):
        cycles.emission_sampling = "NONE"


def _clear(tree):
    if tree.animation_data is not None:
        for fcurve in list(tree.animation_data.drivers):
            tree.animation_data.drivers.remove(fcurve)
    tree.nodes.clear()


def _value_node(b: Builder, name: str, value: float):
    node = b.node("ShaderNodeValue", name=name, label=name)
    node.outputs[0].default_value = float(value)
    return node.outputs[0]


def _light_nodes(b: Builder, k: int):
    names = lights.slot_names(k)
    location = b.node("ShaderNodeCombineXYZ", name=names["location"], label=names["location"]).outputs[0]
    rotation = b.node("ShaderNodeCombineXYZ", name=names["rotation"], label=names["rotation"]).outputs[0]
    direction = b.node("ShaderNodeVectorRotate", [(0, (0.0, 0.0, 1.0)), ("Rotation", rotation)],
                       rotation_type="EULER_XYZ", name=f"Light {k} Direction", label=f"Light {k} Direction").outputs[0]
    colour_node = b.node("ShaderNodeRGB", name=names["colour"], label=names["colour"])
    energy = _value_node(b, names["energy"], 0.0)
    is_sun = _value_node(b, names["is_sun"], 0.0)
    return location, direction, colour_node.outputs[0], energy, is_sun


def _base_colour(settings):
    value = _setting(settings, "base_color", (0.2, 0.2, 0.2, 1.0))
    value = list(value)
    return (value + [1.0])[:4] if len(value) == 3 else value[:4]


def orientation(settings) -> float:
    return math.radians(float(_setting(settings, "orientation_deg", 0.0)))


def light_list(settings, scene):
    """The material's light slots; with none set, the scene's first ``light_count`` lights."""
    found = lights.light_objects(settings) if settings is not None else []
    if not any(found) and scene is not None:
        count = int(_setting(settings, "light_count", 1) or 1)
        found = lights.scene_lights(scene, min(count, lights.MAX_LIGHTS))
    return found


def ensure_diffraction_material(material, images, tables_meta, settings, scene=None) -> None:
    """(Re)build ``material``'s node tree in place: Principled base + diffraction emission.

    ``images``: the float table images (table m = images[m]); ``tables_meta``: method,
    scales, domain, grid_half_count, grid_exponent, grid_extent (+ domain_image);
    ``settings``: ``material.chebdiff`` (L, gain_ru, f0, orientation_deg, light_count,
    lights, base_color), or a dict with those keys. ``scene`` picks the render path
    (default: the context scene).
    """
    scene = scene if scene is not None else bpy.context.scene
    images = [im if not isinstance(im, str) else bpy.data.images[im] for im in images]
    meta = normalise_meta(tables_meta, len(images))
    # Tolerate a list that ends with the domain image, or holds more images than tables.
    images = [im for im in images if im.name != meta["domain_image"]]
    if tables_meta and tables_meta.get("L"):
        images = images[: int(tables_meta["L"])]
    if not images:
        raise ValueError("ensure_diffraction_material needs at least one table image")
    L = table_count(settings, images)
    path, mode = render_path(scene, L)
    for image in images[:L]:
        _prepare_image(image)
    if bpy.app.version < (5, 0, 0) and not material.use_nodes:
        material.use_nodes = True
    no_emission_sampling(material)
    tree = material.node_tree
    _clear(tree)
    found_lights = light_list(settings, scene)

    b = Builder(tree)
    gain = _value_node(b, GAIN, float(_setting(settings, "gain_ru", 1000.0)))
    f0 = _value_node(b, F0, float(_setting(settings, "f0", 0.04)))
    angle = orientation(settings)
    cos_o = _value_node(b, ORIENT_COS, math.cos(angle))
    sin_o = _value_node(b, ORIENT_SIN, math.sin(angle))
    uv_map = str(_setting(settings, "uv_map", "") or "")
    tangent = b.node("ShaderNodeTangent", name=TANGENT, direction_type="UV_MAP", uv_map=uv_map).outputs["Tangent"]
    to_rgb = xyz_group()

    total = None
    text = osl_text() if path == "OSL" else None
    core = frame = None
    if path == "NODES":
        core = diffraction_group(images, meta, L, mode)
        frame = frame_group()
    for k, obj in enumerate(found_lights):
        location, direction, light_colour, energy, is_sun = _light_nodes(b, k)
        if path == "NODES":
            fr = group_node(b, frame, [(0, tangent), (1, cos_o), (2, sin_o), (3, location), (4, direction),
                                       (5, is_sun), (6, energy)], name=f"Light {k} Frame")
            diff = group_node(b, core, [(0, fr.outputs[0]), (1, fr.outputs[1]), (2, f0)], name=f"Light {k} Diffraction")
            xyz = b.vmath("SCALE", diff.outputs[0], scale=fr.outputs[2])
        else:
            common = _osl_common_inputs(meta, L, tangent, cos_o, sin_o, location, direction, is_sun, energy, f0)
            stage0 = _osl_node(b, text, 0, common, f"Light {k} OSL Coordinates")
            coord = stage0.outputs["Coord"]
            stage1_inputs = dict(common)
            for m in range(L):
                stage1_inputs[f"T{m}"] = _image_node(b, images[m], coord, "Linear")
                stage1_inputs[f"S{m}"] = float(meta["scales"][m])
            if common["UseDomain"]:
                domain_image = bpy.data.images[meta["domain_image"]]
                _prepare_image(domain_image)
                stage1_inputs["Domain"] = _image_node(b, domain_image, coord, "Linear")
            stage1 = _osl_node(b, text, 1, stage1_inputs, f"Light {k} OSL Diffraction")
            xyz = stage1.outputs["XYZ"]
        rgb = group_node(b, to_rgb, [(0, xyz)], name=f"Light {k} XYZ to RGB").outputs[0]
        rgb = b.vmath("MULTIPLY", rgb, light_colour)
        total = rgb if total is None else b.vmath("ADD", total, rgb)
        lights.bind_light(tree, k, obj)
    if total is None:
        total = (0.0, 0.0, 0.0)
    scaled = b.vmath("SCALE", total, scale=gain)
    emission = b.node("ShaderNodeEmission", [(0, scaled), (1, 1.0)], name=EMISSION)
    base = b.node("ShaderNodeBsdfPrincipled", [("Base Color", _base_colour(settings))], name=PRINCIPLED)
    add = b.node("ShaderNodeAddShader", [(0, base.outputs[0]), (1, emission.outputs[0])], name="chebdiff Add")
    out = b.node("ShaderNodeOutputMaterial", [("Surface", add.outputs[0])], name="Material Output")
    out.is_active_output = True
    tree[BUILD_KEY] = json.dumps({
        "images": [im.name for im in images], "meta": meta, "L": L, "path": path, "mode": mode,
        "lights": [o.name if o is not None else "" for o in found_lights],
        "suns": [bool(o is not None and o.data.type == "SUN") for o in found_lights],
        "uv_map": uv_map,
    })
    remove_unused_groups()


def remove_unused_groups() -> int:
    """Drop ``chebdiff Diffraction`` groups no material uses any more (e.g. after a re-bake)."""
    doomed = [g for g in bpy.data.node_groups
              if g.name.startswith(DIFFRACTION_GROUP) and GROUP_KEY in g and g.users == 0]
    for group in doomed:
        bpy.data.node_groups.remove(group)
    return len(doomed)


def build_info(material) -> dict | None:
    tree = getattr(material, "node_tree", None)
    if tree is None or BUILD_KEY not in tree:
        return None
    return json.loads(tree[BUILD_KEY])


def update_material_settings(material, scene=None) -> None:
    """Cheap update after a setting changed: values in place, rebuild only when the structure changed.

    Gain, F0, orientation and base colour are node values; L, the light slots (count,
    objects, types), the UV map and the render path (engine, OSL) change the structure
    and rebuild from the images and metadata recorded at the last build.
    """
    info = build_info(material)
    if info is None:
        return
    settings = getattr(material, "chebdiff", None)
    scene = scene if scene is not None else bpy.context.scene
    images = [bpy.data.images.get(name) for name in info["images"]]
    if any(im is None for im in images):
        return
    found = light_list(settings, scene)
    structure_now = (
        table_count(settings, images), render_path(scene, table_count(settings, images)),
        [o.name if o is not None else "" for o in found],
        [bool(o is not None and o.data.type == "SUN") for o in found],
        str(_setting(settings, "uv_map", "") or ""),
    )
    structure_built = (info["L"], (info["path"], info["mode"]), info["lights"], info["suns"], info.get("uv_map", ""))
    if structure_now != structure_built:
        ensure_diffraction_material(material, images, info["meta"], settings, scene)
        return
    nodes = material.node_tree.nodes
    nodes[GAIN].outputs[0].default_value = float(_setting(settings, "gain_ru", nodes[GAIN].outputs[0].default_value))
    nodes[F0].outputs[0].default_value = float(_setting(settings, "f0", nodes[F0].outputs[0].default_value))
    angle = orientation(settings)
    nodes[ORIENT_COS].outputs[0].default_value = math.cos(angle)
    nodes[ORIENT_SIN].outputs[0].default_value = math.sin(angle)
    if settings is not None and PRINCIPLED in nodes:
        nodes[PRINCIPLED].inputs["Base Color"].default_value = _base_colour(settings)


# --------------------------------------------------------------------------- keeping the path current

def _stale(material, scene) -> bool:
    """True when a material's build no longer fits the scene (engine/OSL switched, light type changed)."""
    info = build_info(material)
    if info is None:
        return False
    if tuple(render_path(scene, int(info["L"]))) != (info["path"], info["mode"]):
        return True
    for name, was_sun in zip(info["lights"], info["suns"]):
        obj = bpy.data.objects.get(name) if name else None
        if lights.is_light(obj) and (obj.data.type == "SUN") != bool(was_sun):
            return True
    return False


def refresh_scene_materials(scene) -> int:
    """Rebuild the Diffraction materials of ``scene`` whose render path or light types are stale.

    Called by a depsgraph handler (so switching Cycles ↔ EEVEE or toggling OSL picks the
    right path before the next render) and usable by hand; returns the number rebuilt.
    """
    used = set()
    for obj in scene.objects:
        for slot in getattr(obj, "material_slots", ()):
            if slot.material is not None:
                used.add(slot.material.name)
    rebuilt = 0
    for name in used:
        material = bpy.data.materials.get(name)
        if material is None:
            continue
        if material.node_tree is not None and BUILD_KEY in material.node_tree and _stale(material, scene):
            update_material_settings(material, scene)
            rebuilt += 1
        elif "chebdiff_screen" in material:
            from . import screen

            rebuilt += int(screen.refresh_screen_material(material, scene))
    return rebuilt


_STATE: dict = {}


def _scene_state(scene):
    return (scene.render.engine, bool(getattr(getattr(scene, "cycles", None), "shading_system", False)),
            tuple(o.data.type for o in scene.objects if o.type == "LIGHT" and o.data is not None))


def _on_depsgraph_update(scene, depsgraph=None):
    try:
        if hasattr(bpy.app, "is_job_running") and bpy.app.is_job_running("RENDER"):
            return
        state = _scene_state(scene)
        if _STATE.get(scene.name_full if hasattr(scene, "name_full") else scene.name) == state:
            return
        _STATE[scene.name_full if hasattr(scene, "name_full") else scene.name] = state
        refresh_scene_materials(scene)
    except Exception as exc:  # noqa: BLE001 (a handler must never break Blender)
        print(f"chebdiff: material refresh skipped: {exc}")


def _on_load(*_args):
    _STATE.clear()


def register():
    from bpy.app.handlers import persistent

    global _persistent_update, _persistent_load
    _persistent_update = persistent(_on_depsgraph_update)
    _persistent_load = persistent(_on_load)
    bpy.app.handlers.depsgraph_update_post.append(_persistent_update)
    bpy.app.handlers.load_post.append(_persistent_load)


def unregister():
    for handlers, name in ((bpy.app.handlers.depsgraph_update_post, "_persistent_update"),
                           (bpy.app.handlers.load_post, "_persistent_load")):
        fn = globals().get(name)
        if fn is not None and fn in handlers:
            handlers.remove(fn)
    _STATE.clear()
