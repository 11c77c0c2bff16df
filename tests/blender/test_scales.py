"""Per-scale variation of the diffraction group, in real renders.

The scene of ``test_material_render`` (a large flat plane of a finger nanostructure, whose ridges
make the term strongly anisotropic, under one sun, seen by a wide camera). With Orientation
Jitter and Strength Variation on, each pixel must equal ``Tables.evaluate`` in the frame turned
by Orientation + Jitter · (2r − 1) and × (1 + Variation · (2g − 1)), where (r, g) is the colour of
the Voronoi cell of the pixel's UV, rendered by Blender's own Voronoi texture on a plain emission
material. With Scale Bump on, each pixel must equal it in the frame of its scale's dome, from the
cell's centre Blender's Voronoi gives. With the variation off, the render must be the one of the
group with its cells cut out.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_material_render import (  # noqa: E402
    L_USED,
    ORIENTATION_DEG,
    bake_tables,
    build_scene,
    camera_pose,
    compare,
    eevee_engine,
    expected_pixels,
    pixel_geometry,
    render_pixels,
    sun_direction,
    to_pixels,
)

pytestmark = pytest.mark.slow

SIZE = 32
#: Scale Size in UV units: the plane's UV spans 400 m, so one scale is about 1.2 m, a few across the view.
SCALE_SIZE = 0.003
JITTER = 1.2
VARIATION = 0.5
CASES = ["cycles_nodes", "cycles_osl", "eevee"]
#: Tolerance of the comparison per case (share of the pixel's brightest channel): EEVEE's film holds
#: half floats, so the cells' colours it renders are off by up to 2.4e-4, which turns a scale by up
#: to 6e-4 rad, enough to move a pixel on a ridge's narrow diffraction order by 2 %.
TOLERANCE = {"cycles_nodes": 0.02, "cycles_osl": 0.02, "eevee": 0.04}


@pytest.fixture(scope="module")
def tables(extension):
    return bake_tables(extension)


def _scene(bpy, pkg, tables, case: str):
    engine = eevee_engine(bpy) if case == "eevee" else "CYCLES"
    material, _, _ = build_scene(bpy, pkg, tables, engine, osl=(case == "cycles_osl"), size=SIZE)
    node = material.node_tree.nodes["chebdiff Diffraction"]
    node.inputs["Scale Size"].default_value = SCALE_SIZE
    return material, node


def _cell_colours(bpy, material, path: Path, socket: str = "Color") -> np.ndarray:
    """The Voronoi texture's (F1, 2D, of UV / Scale Size) output ``socket`` at each pixel (the cell's (r, g, b),
    or its centre's Position in cells): a render of an emission material of Blender's Voronoi texture
    in place of ``material``."""
    cells = bpy.data.materials.new("Cells")
    if cells.node_tree is None:
        cells.use_nodes = True
    tree = cells.node_tree
    tree.nodes.clear()
    coordinate = tree.nodes.new("ShaderNodeTexCoord")
    divide = tree.nodes.new("ShaderNodeVectorMath")
    divide.operation = "DIVIDE"
    divide.inputs[1].default_value = (SCALE_SIZE, SCALE_SIZE, 1.0)
    voronoi = tree.nodes.new("ShaderNodeTexVoronoi")
    voronoi.voronoi_dimensions = "2D"
    voronoi.feature = "F1"
    voronoi.inputs["Scale"].default_value = 1.0
    emission = tree.nodes.new("ShaderNodeEmission")
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(coordinate.outputs["UV"], divide.inputs[0])
    tree.links.new(divide.outputs[0], voronoi.inputs["Vector"])
    tree.links.new(voronoi.outputs[socket], emission.inputs["Color"])
    tree.links.new(emission.outputs[0], output.inputs["Surface"])
    plane = bpy.data.objects["Plane"]
    plane.material_slots[0].material = cells
    try:
        return render_pixels(bpy, path)
    finally:
        plane.material_slots[0].material = material


def _expected(tables, cells: np.ndarray, jitter: float = JITTER, variation: float = VARIATION) -> np.ndarray:
    """Tables.evaluate per pixel in the frame of the pixel's scale, × its strength factor."""
    points, _, _, hit = pixel_geometry(SIZE)
    camera, _ = camera_pose()
    wv_world = camera - points
    wv_world /= np.linalg.norm(wv_world, axis=-1, keepdims=True)
    phi = math.radians(ORIENTATION_DEG) + jitter * (2.0 * cells[..., 0] - 1.0)
    c, s = np.cos(phi), np.sin(phi)
    zero, one = np.zeros_like(phi), np.ones_like(phi)
    frame = np.stack([np.stack([c, s, zero], -1), np.stack([-s, c, zero], -1), np.stack([zero, zero, one], -1)], -2)
    wi = np.einsum("...ij,j->...i", frame, sun_direction())
    wv = np.einsum("...ij,...j->...i", frame, wv_world)
    xyz = tables.evaluate(wi.reshape(-1, 3), wv.reshape(-1, 3), L=L_USED, f0=0.04).reshape(wi.shape)
    factor = 1.0 + variation * (2.0 * cells[..., 1] - 1.0)
    return to_pixels([(xyz, (1.0, 1.0, 1.0))], hit) * factor[..., None]


@pytest.mark.parametrize("case", CASES)
def test_each_scale_turns_and_brightens_its_nanostructure(case, empty_scene, bpy_module, tables, tmp_path):
    bpy = bpy_module
    material, node = _scene(bpy, empty_scene, tables, case)
    node.inputs["Orientation Jitter"].default_value = JITTER
    node.inputs["Strength Variation"].default_value = VARIATION
    pixels = render_pixels(bpy, tmp_path / f"{case}.exr")
    cells = _cell_colours(bpy, material, tmp_path / f"{case}_cells.exr")
    hit = pixel_geometry(SIZE)[3]
    angles = JITTER * (2.0 * cells[hit][:, 0] - 1.0)
    assert len(np.unique(np.round(angles, 6))) >= 4, "the view should hold several scales"
    assert np.ptp(angles) > 0.5 * JITTER, "neighbouring scales should turn apart"
    result = compare(pixels, _expected(tables, cells), TOLERANCE[case])
    print(f"{case}: {result}")
    assert result["peak"] > 0.05 and np.isfinite(pixels).all()
    assert result["ok"], result
    uniform = compare(pixels, expected_pixels(tables, size=SIZE))
    assert not uniform["ok"], "with the jitter on, the render should differ from one orientation everywhere"


def _cut_cells(tree) -> None:
    """Feed the group's own Orientation, Strength and normal where the scale's are read: the
    group as it is without the variation."""
    gin = next(n for n in tree.nodes if n.bl_idname == "NodeGroupInput")
    scale_normal = tree.nodes["Scale Normal"]
    sources = {"Scale Orientation": gin.outputs["Orientation"], "Scale Strength": gin.outputs["Strength"],
               "Scale Normal": scale_normal.inputs[2].links[0].from_socket}
    for link in list(tree.links):
        if link.from_node.name in sources:
            tree.links.new(sources[link.from_node.name], link.to_socket)


@pytest.mark.parametrize("case", CASES)
def test_variation_off_renders_the_group_without_it(case, empty_scene, bpy_module, tables, tmp_path):
    bpy = bpy_module
    material, node = _scene(bpy, empty_scene, tables, case)
    off = render_pixels(bpy, tmp_path / f"{case}_off.exr")
    _cut_cells(node.node_tree)
    without = render_pixels(bpy, tmp_path / f"{case}_without.exr")
    assert off.max() > 0.05
    assert np.abs(off - without).max() <= 1e-6, float(np.abs(off - without).max())


def _expected_domed(tables, centres: np.ndarray, bump: float) -> np.ndarray:
    """Tables.evaluate per pixel in the frame of its scale's dome: N = normalize(z + bump (dx, dy, 0)),
    (dx, dy) the pixel's offset from its cell's centre in cells, T the UV's +x made perpendicular
    to N and turned by Orientation about it."""
    points, _, _, hit = pixel_geometry(SIZE)
    camera, _ = camera_pose()
    uv = (points[..., :2] + 200.0) / 400.0  # the plane's UV map: 400 m per unit
    offset = uv / SCALE_SIZE - centres[..., :2]
    n = np.concatenate([bump * offset, np.ones(offset.shape[:-1] + (1,))], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    t0 = np.array([1.0, 0.0, 0.0]) - n * n[..., :1]
    t0 /= np.linalg.norm(t0, axis=-1, keepdims=True)
    b0 = np.cross(n, t0)
    phi = math.radians(ORIENTATION_DEG)
    t, b = math.cos(phi) * t0 + math.sin(phi) * b0, math.cos(phi) * b0 - math.sin(phi) * t0
    frame = np.stack([t, b, n], axis=-2)
    wv_world = camera - points
    wv_world /= np.linalg.norm(wv_world, axis=-1, keepdims=True)
    wi = np.einsum("...ij,j->...i", frame, sun_direction())
    wv = np.einsum("...ij,...j->...i", frame, wv_world)
    xyz = tables.evaluate(wi.reshape(-1, 3), wv.reshape(-1, 3), L=L_USED, f0=0.04).reshape(wi.shape)
    return to_pixels([(xyz, (1.0, 1.0, 1.0))], hit)


@pytest.mark.parametrize("case", ["cycles_nodes", "cycles_osl"])
def test_scale_bump_domes_each_scale(case, empty_scene, bpy_module, tables, tmp_path):
    """Each scale's dome tilts the normal by Scale Bump × the offset from the cell's centre (the
    centre from Blender's Voronoi texture, rendered); the term follows that normal."""
    bpy = bpy_module
    material, node = _scene(bpy, empty_scene, tables, case)
    node.inputs["Scale Bump"].default_value = 0.3
    pixels = render_pixels(bpy, tmp_path / f"{case}_domed.exr")
    centres = _cell_colours(bpy, material, tmp_path / f"{case}_centres.exr", "Position")
    result = compare(pixels, _expected_domed(tables, centres, 0.3))
    print(f"{case}: {result}")
    assert result["peak"] > 0.05 and np.isfinite(pixels).all()
    assert result["ok"], result
    assert not compare(pixels, expected_pixels(tables, size=SIZE))["ok"], "the domes should move the term"


def test_panel_settings_are_the_node_values(empty_scene, bpy_module, tables):
    """The panel's scale settings read and write the group node's inputs (angles in degrees on the
    panel, radians on the node); a value typed on the node survives a rebuild; each socket has a tooltip."""
    bpy = bpy_module
    material, node = _scene(bpy, empty_scene, tables, "cycles_nodes")
    s = material.chebdiff
    s.orientation_jitter_deg = 30.0
    assert node.inputs["Orientation Jitter"].default_value == pytest.approx(math.radians(30.0))
    node.inputs["Strength Variation"].default_value = 0.25
    node.inputs["Scale Bump"].default_value = 0.1
    assert s.strength_variation == pytest.approx(0.25) and s.scale_size == pytest.approx(SCALE_SIZE)
    assert empty_scene.chebdiff_addon.shading.skin_material.refresh(material, bpy.context.scene, force=True)
    assert node.inputs["Strength Variation"].default_value == pytest.approx(0.25)
    assert node.inputs["Scale Bump"].default_value == pytest.approx(0.1)
    assert s.orientation_jitter_deg == pytest.approx(30.0)
    sockets = {item.name: item for item in node.node_tree.interface.items_tree if item.item_type == "SOCKET"}
    for name in ("Scale Size", "Orientation Jitter", "Strength Variation", "Scale Bump"):
        assert sockets[name].description, name
