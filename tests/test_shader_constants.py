"""The constants every render path shares: the shader sources' copies equal the Python ones.

The OSL header (``shaders/osl/chebdiff.h``), the viewport GLSL (``shaders/chebdiff_functions.glsl``)
and the OSL light script carry their own copies of numbers the Python side defines (the NumPy
specification's ε, the shadow rays' far distance, the jitter's position scale, the light-type
codes). Read from the files as text (no bpy), so a constant changed in one place only fails here.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

from precompute import geometry

ROOT = Path(__file__).resolve().parents[1]
OSL_HEADER = ROOT / "shaders" / "osl" / "chebdiff.h"
OSL_LIGHT = ROOT / "shaders" / "osl" / "chebdiff_light.osl"
GLSL = ROOT / "shaders" / "chebdiff_functions.glsl"


def defines(path: Path) -> dict[str, float]:
    """The numeric ``#define NAME value`` lines of a shader source."""
    text = path.read_text(encoding="utf-8")
    return {name: float(value) for name, value in re.findall(r"^#define (\w+) ([-+0-9.eE]+)\s*$", text, re.M)}


def module_constant(path: Path, name: str):
    """A module-level ``NAME = literal`` of a Python file, read without importing it (the add-on's
    modules import bpy)."""
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f"{path.name} defines no {name}")


def test_the_grazing_clamp_is_the_specifications_everywhere():
    assert defines(OSL_HEADER)["CHEBDIFF_EPS"] == geometry.GRAZING_EPS
    assert defines(GLSL)["CHEBDIFF_EPS"] == geometry.GRAZING_EPS


def test_shadow_rays_and_jitter_match_the_node_path():
    osl = defines(OSL_HEADER)
    contract = ROOT / "chebdiff_addon" / "contract.py"
    assert osl["CHEBDIFF_FAR"] == module_constant(contract, "FAR_DISTANCE")
    group = ROOT / "chebdiff_addon" / "shading" / "diffraction_group.py"
    assert osl["CHEBDIFF_JITTER_SCALE"] == module_constant(group, "JITTER_SCALE")
    assert osl["CHEBDIFF_MAX_THROUGHPUT"] == module_constant(group, "MAX_THROUGHPUT")


def test_light_type_codes_are_the_light_scripts():
    """The OSL light script branches on Type 2 (area) and Type 0 (sun); every other code is a sphere."""
    codes = module_constant(ROOT / "chebdiff_addon" / "shading" / "osl_group.py", "LIGHT_TYPE_CODES")
    text = OSL_LIGHT.read_text(encoding="utf-8")
    branches = {int(code) for code in re.findall(r"Type == (\d+)", text)}
    assert branches == {codes["AREA"], codes["SUN"]}
    assert codes["POINT"] == codes["SPOT"] and codes["POINT"] not in branches
    assert set(codes) == {"SUN", "POINT", "SPOT", "AREA"}


def light_script_parameters() -> dict[str, tuple[str, bool]]:
    """``shader chebdiff_light(...)``'s parameters: name → (OSL type, whether it is an output)."""
    text = OSL_LIGHT.read_text(encoding="utf-8")
    signature = re.search(r"^shader chebdiff_light\((.*?)\)\s*\{", text, re.M | re.S).group(1)
    found = re.findall(r"^\s*(output\s+)?(int|float|vector|point|color|string)\s+(\w+)\s*=", signature, re.M)
    return {name: (kind, bool(output)) for output, kind, name in found}


def test_the_light_script_takes_the_light_inputs_table():
    """Every row of shading/light_inputs.py is a parameter of the OSL light script, named without spaces and
    of the socket's type; the script's other inputs are its own (type, mode, frame, draw, grid)."""
    table = module_constant(ROOT / "chebdiff_addon" / "shading" / "light_inputs.py", "LIGHT_INPUTS")
    osl_type = {"NodeSocketFloat": "float", "NodeSocketVector": "vector"}
    light = {name.replace(" ", ""): (osl_type[socket], False) for name, socket, *_ in table}
    parameters = light_script_parameters()
    assert {name: parameters.get(name) for name in light} == light
    own = {"Type", "Centre", "Tangent", "Bitangent", "Normal", "View", "Seed", "BRDFDirection", "BRDFDensity",
           "Pairs", "OpenSkyIn", "GridHalfCount", "GridExponent", "GridExtent"}
    inputs = {name for name, (_, output) in parameters.items() if not output}
    assert inputs - set(light) == own, "the light script has inputs the light inputs' table lacks"
    assert parameters["Irradiance"] == ("float", True) and parameters["Radiance"] == ("float", True)


def test_the_reader_sees_every_define():
    """The parser finds the constants it checks (a renamed or reformatted #define would hide one)."""
    assert {"CHEBDIFF_EPS", "CHEBDIFF_FAR", "CHEBDIFF_JITTER_SCALE", "CHEBDIFF_MAX_THROUGHPUT"} <= set(
        defines(OSL_HEADER))
    assert "CHEBDIFF_EPS" in defines(GLSL)
