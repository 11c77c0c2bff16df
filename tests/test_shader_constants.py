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


def test_the_reader_sees_every_define():
    """The parser finds the constants it checks (a renamed or reformatted #define would hide one)."""
    assert {"CHEBDIFF_EPS", "CHEBDIFF_FAR", "CHEBDIFF_JITTER_SCALE", "CHEBDIFF_MAX_THROUGHPUT"} <= set(
        defines(OSL_HEADER))
    assert "CHEBDIFF_EPS" in defines(GLSL)
