"""The diffraction group's inside for Cycles with Open Shading Language.

Cycles runs each node of an OSL material as a shader layer of its own, so the Math-node
network of the node path (thousands of nodes for eight lights) would cost several times
its price in SVM. Here the same function is a few script nodes (``shaders/osl``), with only
the table lookups left as Image Texture nodes between them: OSL cannot read an image packed
into a .blend, so a script ends where a lookup must happen and the next one starts from its
result.

- The frame: ``chebdiff_frame`` (T, B, N and the view, from the group's inputs and the
  Geometry node).
- Each BRDF draw j: ``chebdiff_brdf_row`` → rows texel → ``chebdiff_brdf_column`` →
  columns texel → ``chebdiff_brdf_direction`` → the tables and the density texel there →
  ``chebdiff_series`` → ``chebdiff_term`` (the draw's Lookup and Density).
- Each light k: per draw (or once, at its centre) ``chebdiff_light`` (the sample, its shadow
  rays, the BRDF draw's hit) → the tables and the density texel → ``chebdiff_series`` →
  ``chebdiff_term``, whose XYZ the next draw's term continues; the last one's RGB is the term.
- The world: per draw its radiance (:class:`.world_light.Radiance`) → ``chebdiff_world``, chained likewise.
- *Light Sampling: Sampled*: per light ``chebdiff_light_estimate`` → the density image's coarse texel
  toward it →
  ``chebdiff_light_weight`` (the sum of the estimates and the largest), then a chain of
  ``chebdiff_light_choice`` that reads only the evaluated lights' terms; the world's draws are tested
  against each light by ``chebdiff_light_hit`` instead of through the light scripts.

Every term comes out in the working space's gamut, × Strength × Mask. The scripts' bytecode
is stored in their nodes and their sources in internal texts (the shared ``chebdiff.h``
inlined), so a saved file renders on a Blender without chebdiff.
"""
from __future__ import annotations

import functools
import hashlib
import importlib.util
import sys
from pathlib import Path

import bpy

from ...precompute import light_sampling
from . import colour_space, light_data, light_groups, light_inputs, nodes, world_light

SHADER_DIR = Path(__file__).resolve().parents[2] / "shaders" / "osl"
HEADER = "chebdiff.h"
#: Seeds of the random numbers: BRDF draw j hashes DRAW_SEED + DRAW_STRIDE·j (+ 0…4), light k's
#: sample j hashes LIGHT_SEED + DRAW_STRIDE·k + j (+ 0.5), *Sampled* light sampling's choice CHOICE_SEED.
DRAW_SEED, LIGHT_SEED, DRAW_STRIDE, CHOICE_SEED = 100.0, 1000.0, 10.0, 300.0
#: Tables one series script sums (more tables chain more of them).
SERIES_TABLES = 8
#: The light script's Type for each light type.
LIGHT_TYPE_CODES = {"SUN": 0, "POINT": 1, "SPOT": 1, "AREA": 2}


def ensure_osl_path() -> None:
    """Make Cycles' ``oslquery`` importable (bpy as a module lacks Blender's site-packages)."""
    if importlib.util.find_spec("oslquery") is not None:
        return
    base = Path(bpy.utils.resource_path("LOCAL")) / "python" / "lib"
    for candidate in sorted(base.glob("python3*/site-packages")):
        if (candidate / "oslquery").exists() and str(candidate) not in sys.path:
            sys.path.append(str(candidate))


@functools.cache
def shader_source(name: str) -> str:
    """``shaders/osl/<name>.osl`` with the shared header inlined where it is included."""
    header = (SHADER_DIR / HEADER).read_text(encoding="utf-8")
    source = (SHADER_DIR / f"{name}.osl").read_text(encoding="utf-8")
    return source.replace(f'#include "{HEADER}"', header.rstrip())


def shader_names() -> list[str]:
    return sorted(path.stem for path in SHADER_DIR.glob("*.osl"))


@functools.cache
def digest() -> str:
    """Which shaders a group was built with (an updated add-on rebuilds its groups)."""
    sha = hashlib.sha256()
    for name in shader_names():
        sha.update(shader_source(name).encode("utf-8"))
    return sha.hexdigest()[:16]


def script_text(name: str):
    """The internal text ``<name>.osl`` holding the shader's source (refreshed from the add-on's copy)."""
    source = shader_source(name)
    text = bpy.data.texts.get(f"{name}.osl")
    if text is None:
        text = bpy.data.texts.new(f"{name}.osl")
        text.from_string(source)
    elif text.as_string().rstrip() != source.rstrip():
        text.clear()
        text.from_string(source)
    return text


def script_node(b: nodes.Builder, name: str, inputs=(), label: str | None = None):
    """A script node running shader ``name`` (compiled when its text is assigned; the bytecode
    stays in the node), its inputs fed from (socket name, socket or constant) pairs."""
    import cycles.osl  # the Cycles add-on, always present in Blender

    ensure_osl_path()  # before assigning the script: its RNA update asks Cycles to compile it
    node = b.tree.nodes.new("ShaderNodeScript")
    node.label = label or name
    if label:
        node.name = label
    node.mode = "INTERNAL"
    node.script = script_text(name)
    if not len(node.outputs):
        errors = []
        ok = cycles.osl.update_script_node(node, lambda kind, message: errors.append(message) if "ERROR" in kind
                                           else None)
        if not ok or errors:
            raise RuntimeError(f"OSL compilation of {name}.osl failed: {'; '.join(errors) or 'see the console'}")
    depth = 0
    for key, value in inputs:
        depth = max(depth, b.feed(node.inputs[key], value))
    b.place(node, depth + 1)
    return node


class _Builder:
    """What every script of one group shares: the frame, the grid, the colour conversion."""

    def __init__(self, b: nodes.Builder, gin, scale, tables: dict):
        self.b, self.gin, self.tables = b, gin, tables
        meta = self.meta = tables["meta"]
        geometry = b.node("ShaderNodeNewGeometry")
        frame = script_node(b, "chebdiff_frame", [
            ("NormalIn", scale.normal), ("TangentIn", gin.outputs["Tangent"]),
            ("Orientation", scale.orientation), ("GeometryNormal", geometry.outputs["Normal"]),
            ("GeometryTangent", geometry.outputs["Tangent"]), ("Incoming", geometry.outputs["Incoming"])])
        self.frame = [(key, frame.outputs[key]) for key in ("Tangent", "Bitangent", "Normal")]
        self.view = frame.outputs["View"]
        self.grid = [("GridHalfCount", int(meta["grid_half_count"])), ("GridExponent", float(meta["grid_exponent"])),
                     ("GridExtent", float(meta["grid_extent"]))]
        matrix = colour_space.working_matrix()
        strength = b.math("MULTIPLY", scale.strength, gin.outputs["Mask"])
        self.colour = [(f"Row{k}", [float(x) for x in matrix[k]]) for k in range(3)] + [
            ("Luminance", [float(x) for x in colour_space.working_luminance()]), ("Strength", strength)]

    def texel(self, image, coordinate):
        return self.b.node("ShaderNodeTexImage", [(0, coordinate)], image=image, interpolation="Closest",
                           extension="EXTEND")

    def series(self, light, coordinate):
        """Σ_m scales[m] table_m(s, t) basis_m(w) at the tables' coordinate of direction ``light``."""
        b, meta, tables = self.b, self.meta, self.tables
        images = tables["images"][: tables["L"]]
        fitted = meta["method"] == "chebyshev" and meta["domain"] != "paper"
        common = [("Light", light), ("View", self.view), ("Method", 1 if meta["method"] == "taylor" else 0),
                  ("FittedDomain", int(fitted))]
        if fitted:
            common.append(("Domain", nodes.image_node(b, tables["domain_image"], coordinate, "Linear")))
        total = None
        for first in range(0, len(images), SERIES_TABLES):
            chunk = images[first:first + SERIES_TABLES]
            inputs = common + [("First", first), ("Count", len(chunk)), ("Partial", total)]
            inputs += [(f"Table{i}", nodes.image_node(b, image, coordinate, "Linear")) for i, image in enumerate(chunk)]
            inputs += [(f"Scale{i}", float(meta["scales"][first + i])) for i in range(len(chunk))]
            total = script_node(b, "chebdiff_series", inputs).outputs["Sum"]
        return total

    def term(self, light, coordinate, pdf_coordinate=None, weighting=(), label=None):
        """The term script for direction ``light``: its Lookup, Density, XYZ and RGB outputs."""
        meta = self.meta
        inputs = [("Light", light), ("View", self.view), ("F0", self.gin.outputs["Reflectance"]),
                  ("Physical", int(meta["units"] == "physical")), ("Sum", self.series(light, coordinate)),
                  ("HemisphereShare", float(meta["hemisphere_share"])), ("GridExtent", float(meta["grid_extent"]))]
        if pdf_coordinate is not None:
            inputs.append(("Pdf", self.texel(self.tables["sampling"]["pdf"], pdf_coordinate).outputs["Color"]))
        return script_node(self.b, "chebdiff_term", inputs + list(weighting) + self.colour, label)

    def draw(self, j: int):
        """BRDF draw ``j``: (its direction node, its term node)."""
        b, meta, sampling = self.b, self.meta, self.tables["sampling"]
        seed = DRAW_SEED + DRAW_STRIDE * j
        row = script_node(b, "chebdiff_brdf_row", [("Seed", seed), ("RowSlots", int(meta["row_slots"]))])
        row_texel = self.texel(sampling["rows"], row.outputs["Coordinate"]).outputs["Color"]
        column = script_node(b, "chebdiff_brdf_column", [
            ("Seed", seed), ("RowTexel", row_texel), ("ColumnSlots", int(meta["column_slots"])), self.grid[0]])
        columns = self.texel(sampling["columns"], column.outputs["Coordinate"])
        direction = script_node(b, "chebdiff_brdf_direction", [
            ("Seed", seed), ("RowTexel", row_texel), ("Columns", columns.outputs["Color"]),
            ("ColumnsAlpha", columns.outputs["Alpha"]), ("ColumnSlots", int(meta["column_slots"])),
            *self.frame, ("View", self.view), ("HemisphereShare", float(meta["hemisphere_share"])), *self.grid],
            label=f"BRDF Draw {j}")
        term = self.term(direction.outputs["Light"], direction.outputs["Coordinate"],
                         direction.outputs["PdfCoordinate"], label=f"BRDF Draw {j} Lookup")
        return direction, term


def _light_inputs(obj, data: dict) -> list:
    """The light script's inputs: its Type and the node path's light-group inputs
    (:func:`.light_groups.shape_inputs`) under their OSL names (:func:`.light_inputs.osl_name`)."""
    return [("Type", LIGHT_TYPE_CODES[obj.data.type])] + [
        (light_inputs.osl_name(name), value) for name, value in light_groups.shape_inputs(obj, data)]


def _light_term(s: _Builder, k: int, obj, layout: str, data: dict, draws: list, open_sky: list):
    """Light ``k``'s RGB term: its centre (layout POINT), or per BRDF draw its sample and the draw
    by multiple importance sampling. ``open_sky``: per draw, where the world is not hidden by a
    light so far; None leaves the light's scripts out of it (*Sampled*, :func:`_open_sky`)."""
    b = s.b
    common = [*s.frame, ("View", s.view), *_light_inputs(obj, data), *s.grid]
    if layout == "POINT":
        sample = script_node(b, "chebdiff_light", common + [("Centre", 1)], label=f"Light {k} Sample")
        term = s.term(sample.outputs["Light"], sample.outputs["Coordinate"],
                      weighting=[("Radiance", sample.outputs["Irradiance"]), ("Colour", data["colour"])],
                      label=f"Light {k} Term")
        return term.outputs["RGB"]
    xyz, pairs = None, float(len(draws))
    for j, (direction, draw_term) in enumerate(draws):
        sample = script_node(b, "chebdiff_light", common + [
            ("Centre", 0), ("Seed", LIGHT_SEED + DRAW_STRIDE * k + j), ("BRDFDirection", direction.outputs["World"]),
            ("BRDFDensity", draw_term.outputs["Density"]), ("Pairs", pairs),
            ("OpenSkyIn", open_sky[j] if open_sky is not None else 1.0)], label=f"Light {k} Sample {j}")
        if open_sky is not None:
            open_sky[j] = sample.outputs["OpenSky"]
        term = s.term(sample.outputs["Light"], sample.outputs["Coordinate"], sample.outputs["PdfCoordinate"],
                      weighting=[("Mis", 1), ("LightDensity", sample.outputs["LightDensity"]),
                                 ("Radiance", sample.outputs["Radiance"]),
                                 ("Addition", draw_term.outputs["CappedLookup"]),
                                 ("AdditionWeight", sample.outputs["HitWeight"]), ("Partial", xyz),
                                 ("Colour", data["colour"])],
                      label=f"Light {k} Term {j}")
        xyz = term.outputs["XYZ"]
    return term.outputs["RGB"]


#: The light script's inputs that say where its shape is (``chebdiff_light_hit``'s).
SHAPE_INPUTS = {"Type", "Location", "Rotation", "Scale", "Radius", "Angle", "SizeX", "SizeY", "IsEllipse"}


def _open_sky(b: nodes.Builder, shaped: list, draws: list) -> list:
    """Per BRDF draw, 0 where it meets one of the lights ``shaped`` [(k, light, driven data)], else 1:
    ``chebdiff_light_hit`` per light, which tests the shape alone, without a light's sample."""
    open_sky = [1.0] * len(draws)
    for k, obj, data in shaped:
        shape = [(key, value) for key, value in _light_inputs(obj, data) if key in SHAPE_INPUTS]
        for j, (direction, _) in enumerate(draws):
            open_sky[j] = script_node(b, "chebdiff_light_hit", shape + [
                ("BRDFDirection", direction.outputs["World"]), ("OpenSkyIn", open_sky[j])],
                label=f"Light {k} Hit {j}").outputs["OpenSky"]
    return open_sky


def _sampled_lights(b: nodes.Builder, s: _Builder, lights_data: list, rgb_of):
    """*Light Sampling: Sampled*: the RGB of the lights each render sample evaluates, with the
    choice of :func:`.diffraction_group.light_choice`: per light ``chebdiff_light_estimate`` → the
    density image's coarse texel → ``chebdiff_light_weight`` (the sum of the estimates and the largest), then a
    chain of ``chebdiff_light_choice``. ``rgb_of(k)`` builds light k's term, which runs only when it
    is evaluated."""
    if light_sampling.ALWAYS_SHARE < 0.5:
        raise ValueError("chebdiff_light_choice evaluates at most one light at every sample")
    luminance = [float(x) for x in colour_space.working_luminance()]
    estimates, total, largest, largest_index = [], None, None, -1
    for index, (k, obj, data) in enumerate(lights_data):
        estimate = script_node(b, "chebdiff_light_estimate", [
            ("Location", data["location"]), ("Rotation", data["rotation"]), ("Power", data["power"]),
            ("Falloff", light_sampling.falloff(obj.data.type)), ("Colour", data["colour"]), ("Luminance", luminance),
            *s.frame, ("View", s.view), ("GridExtent", float(s.meta["grid_extent"]))], label=f"Light {k} Estimate")
        pdf = s.texel(s.tables["sampling"]["pdf"], estimate.outputs["ChoiceCoordinate"]).outputs["Color"]
        node = script_node(b, "chebdiff_light_weight", [
            ("Irradiance", estimate.outputs["Irradiance"]), ("Pdf", pdf), ("Index", index), ("TotalIn", total),
            ("LargestIn", largest), ("LargestIndexIn", largest_index)], label=f"Light {k} Weight")
        estimates.append(node.outputs["Estimate"])
        total, largest, largest_index = node.outputs["Total"], node.outputs["Largest"], node.outputs["LargestIndex"]
    lower = picked = None
    for index, (k, _, _) in enumerate(lights_data):
        node = script_node(b, "chebdiff_light_choice", [
            ("Seed", CHOICE_SEED), ("Index", index), ("Count", len(lights_data)), ("Estimate", estimates[index]),
            ("Total", total), ("Largest", largest), ("LargestIndex", largest_index),
            ("AlwaysShare", light_sampling.ALWAYS_SHARE), ("EvenShare", light_sampling.EVEN_CHOICE_SHARE),
            ("Lower", lower if lower is not None else 0.0), ("Last", int(index == len(lights_data) - 1)),
            ("RGB", rgb_of(k)), ("Partial", picked)], label=f"Light {k} Choice")
        lower, picked = node.outputs["Upper"], node.outputs["Sum"]
    return picked


def terms(b: nodes.Builder, gin, scale, tables: dict, light_layouts: list, pairs: int,
          sampled_lights: bool = False) -> list:
    """The RGB sockets of every light's term and the world's, each into the gamut × Strength × Mask.

    ``scale``: the shading point's scale (:func:`.scales.variation`: its orientation, strength and
    normal stand in for the group's); ``pairs``: the BRDF draws per render sample
    (:func:`.diffraction_group.pairs_needed`); ``sampled_lights``: the lights each render sample
    evaluates chosen per sample (:func:`_sampled_lights`), whose term stands for all of them.
    """
    s = _Builder(b, gin, scale, tables)
    draws = [s.draw(j) for j in range(pairs)]
    lights_data = [(k, obj, light_data.light_nodes(b, k, obj)) for k, (obj, _) in enumerate(light_layouts)]
    layouts = [layout for _, layout in light_layouts]
    if sampled_lights and len(lights_data) > 1:
        shaped = [entry for entry, layout in zip(lights_data, layouts, strict=True) if layout == "SHAPE"]
        open_sky = _open_sky(b, shaped, draws) if tables.get("world") is not None else [1.0] * pairs
        out = [_sampled_lights(b, s, lights_data, lambda k: _light_term(s, k, lights_data[k][1], layouts[k],
                                                                    lights_data[k][2], draws, None))]
    else:
        open_sky = [1.0] * pairs
        out = [_light_term(s, k, obj, layout, data, draws, open_sky)
               for (k, obj, data), layout in zip(lights_data, layouts, strict=True)]
    world = tables.get("world")
    if world is not None:
        total = None
        radiance_of = world_light.Radiance(b, world)
        for j, (direction, draw_term) in enumerate(draws):
            radiance = radiance_of.at(direction.outputs["World"], j)
            node = script_node(b, "chebdiff_world", [
                ("World", direction.outputs["World"]), ("Lookup", draw_term.outputs["CappedLookup"]),
                ("Density", draw_term.outputs["Density"]), ("OpenSky", open_sky[j]), ("Pairs", float(pairs)),
                ("Radiance", radiance), ("Partial", total)] + s.colour, label=f"World {j}")
            total = node.outputs["RGBSum"]
        out.append(node.outputs["RGB"])
    return out

