"""EEVEE's light loop (Blender 5.3+): the diffraction term per light, shadowed by EEVEE.

The plane, sun, camera and tables of ``test_material_render``, rendered by EEVEE through the
owned Material Output with target EEVEE (the group's ``EEVEE Shader``), against:

- ``Tables.evaluate`` at the pixel centres' exact directions (the tolerance of the EEVEE
  render test), for one sun and for 16 point lights;
- a 0.5 m area light against the integral of ``Tables.evaluate`` over its shape (quadrature),
  in luminance as ``test_lighting`` compares sampled lights (256 render samples), and that
  test's tilted area light, 5° sun and 25 cm sphere against its references;
- an occluder between the light and the plane: under it at most 5 % of the open value,
  outside its shadow 0.9–1.1 of it, for a sun (open value: the NumPy reference) and for a
  0.5 m area light (open value: the same render without the occluder).

Below Blender 5.3 the group has no ``EEVEE Shader`` and the material no EEVEE output. EEVEE on
llvmpipe compiles each material for about 20–50 s, so the renders are few and tiny.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_lighting import SHAPED, add_light, geometry, luminance_error, shaped_reference  # noqa: E402
from test_material_render import (  # noqa: E402
    L_USED,
    bake_tables,
    build_scene,
    compare,
    diffraction_tree,
    eevee_engine,
    expected_pixels,
    pixel_geometry,
    rec709_luminance,
    render_pixels,
    sun_direction,
    to_pixels,
)

pytestmark = pytest.mark.slow

SIZE = 24
OCCLUDER_HEIGHT = 0.6
#: Render samples of the area light's renders (its shape is integrated by sampling).
AREA_SAMPLES = 256
AREA_FILTER_PX = 0.05
#: Render samples of the lights of visible size (p95 |ΔY| ≤ 0.5 % of p99.5 at 256; the bar is 3 %).
SHAPE_SAMPLES = 256
SHADOW_SAMPLES = 16
#: Pixels this far (m, on the plane) from the shadow's edge are left out of either side.
EDGE_MARGIN = 0.15


@pytest.fixture(scope="module")
def tables(extension):
    return bake_tables(extension)


@pytest.fixture
def loop_scene(empty_scene):
    """The empty scene, where EEVEE has the light loop (else the test is skipped)."""
    if not empty_scene.chebdiff_addon.shading.light_loop.available():
        pytest.skip("EEVEE's light-loop nodes (Light Accumulation, Shadow Raycast) exist from Blender 5.3")
    return empty_scene


def eevee_scene(bpy, pkg, tables):
    material, camera, sun = build_scene(bpy, pkg, tables, eevee_engine(bpy), size=SIZE)
    bpy.context.scene.eevee.light_threshold = 1e-4  # weak lights reach the whole plane
    return material, camera, sun


def occluder(bpy, x_min: float, half_y: float = 30.0, x_max: float = 30.0, height: float = OCCLUDER_HEIGHT):
    """A horizontal quad over x ∈ [x_min, x_max] at ``height``, unseen by the camera (it still casts shadows)."""
    mesh = bpy.data.meshes.new("Occluder")
    mesh.from_pydata([(x_min, -half_y, height), (x_max, -half_y, height), (x_max, half_y, height),
                      (x_min, half_y, height)], [], [(0, 1, 2, 3)])
    obj = bpy.data.objects.new("Occluder", mesh)
    obj.visible_camera = False
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.update()
    return obj


def shadow_sides(shadow_x: float, hit, margin: float = EDGE_MARGIN):
    """(under the occluder, outside its shadow): plane pixels with x beyond / before ``shadow_x`` ± margin."""
    x = pixel_geometry(SIZE)[0][..., 0]
    return hit & (x > shadow_x + margin), hit & (x < shadow_x - margin)


def luminance(pixels) -> np.ndarray:
    return pixels @ rec709_luminance()


def shadow_ratios(shadowed, open_, under, outside, expected_peak: float) -> tuple[float, float]:
    """(Σ Y under the occluder / open, Σ Y outside its shadow / open) where the open value is above
    5 % of the peak."""
    y_shadowed, y_open = luminance(shadowed), luminance(open_)
    lit = y_open > 0.05 * expected_peak
    assert (under & lit).sum() >= 4 and (outside & lit).sum() >= 4, "both sides should see diffraction"
    return (float(y_shadowed[under & lit].sum() / y_open[under & lit].sum()),
            float(y_shadowed[outside & lit].sum() / y_open[outside & lit].sum()))


def area_references(tables, area, steps: int = 16):
    """(the loop's model, the exact term) of a square area light at the pixels, by quadrature over it.

    The loop's model: ``Tables.evaluate`` toward the light's centre × E⊥, the irradiance on a
    plane facing the centre. The exact term (what the node path's samples converge to):
    ∫ ``Tables.evaluate``(ωi) L_e cos θl / d² dA over the light, L_e = P / (π A).
    """
    points, frame, wv, hit = pixel_geometry(SIZE)
    m = np.array(area.matrix_world)
    size = area.data.size
    offsets = (np.arange(steps) + 0.5) / steps * size - 0.5 * size
    su, sv = np.meshgrid(offsets, offsets)
    samples = m[:3, 3] + su.reshape(-1, 1) * m[:3, 0] + sv.reshape(-1, 1) * m[:3, 1]
    emit = -m[:3, 2]
    radiance = area.data.energy / (math.pi * size * size)
    d_area = (size / steps) ** 2
    flat_points, view = points.reshape(-1, 3), wv.reshape(-1, 3)
    to_local = frame[0, 0].T

    def evaluate(wi_world):
        return tables.evaluate(wi_world @ to_local, view, L=L_USED, f0=0.04)

    to_centre = m[:3, 3] - flat_points
    centre_dir = to_centre / np.linalg.norm(to_centre, axis=-1, keepdims=True)
    facing = np.zeros(len(flat_points))
    exact = np.zeros((len(flat_points), 3))
    for sample in samples:
        to_light = sample - flat_points
        d2 = (to_light**2).sum(-1)
        wi = to_light / np.sqrt(d2)[:, None]
        weight = radiance * np.clip(-(wi @ emit), 0.0, None) / d2 * d_area
        facing += weight * np.clip((wi * centre_dir).sum(-1), 0.0, None)
        exact += evaluate(wi) * weight[:, None]
    centre = evaluate(centre_dir) * facing[:, None]
    shape = exact.reshape(points.shape)
    return (to_pixels([(centre.reshape(points.shape), (1.0, 1.0, 1.0))], hit),
            to_pixels([(shape, (1.0, 1.0, 1.0))], hit))


# --------------------------------------------------------------------------- the material's outputs

def test_outputs_per_engine(empty_scene, bpy_module, tables):
    """EEVEE 5.3+: an owned EEVEE output (the group's EEVEE Shader + the artist's shading) beside
    the untouched output Cycles renders; Cycles and older Blender: neither the output nor the
    group socket."""
    bpy = bpy_module
    pkg = empty_scene
    material, _, _ = build_scene(bpy, pkg, tables, eevee_engine(bpy), size=8)
    tree = material.node_tree
    owned = pkg.chebdiff_addon.contract.OWNED_NODES
    group = tree.nodes[owned["group"]]
    cycles_output = tree.nodes[owned["output"]]
    assert cycles_output.target == "ALL"
    assert cycles_output.inputs["Surface"].links[0].from_node == tree.nodes[owned["add"]]
    assert tree.nodes[owned["add"]].inputs[1].links[0].from_socket == group.outputs["Shader"]
    if not pkg.chebdiff_addon.shading.light_loop.available():
        assert "EEVEE Shader" not in group.outputs
        assert owned["eevee_output"] not in tree.nodes and owned["eevee_add"] not in tree.nodes
        return
    eevee_output, eevee_add = tree.nodes[owned["eevee_output"]], tree.nodes[owned["eevee_add"]]
    assert eevee_output.target == "EEVEE"
    assert eevee_add.inputs[0].links[0].from_node == tree.nodes[owned["base"]]
    assert eevee_add.inputs[1].links[0].from_socket == group.outputs["EEVEE Shader"]
    kinds = {node.bl_idname for node in diffraction_tree(material).nodes}
    assert {"ShaderNodeLightAccumulation", "ShaderNodeShadowRaycast"} <= kinds
    # The artist's rewiring reaches the EEVEE output too, and a rebuild keeps the owned nodes in place.
    emission = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(emission.outputs[0], tree.nodes[owned["add"]].inputs[0])
    bpy.context.view_layer.update()
    pkg.chebdiff_addon.shading.material_sync.sync_scene(bpy.context.scene)
    assert eevee_add.inputs[0].links[0].from_node == emission
    pkg.chebdiff_addon.shading.skin_material.refresh(material, force=True)
    assert [n for n in tree.nodes if n.name.startswith(owned["eevee_output"])] == [eevee_output]
    assert eevee_add.inputs[1].links[0].from_socket == group.outputs["EEVEE Shader"]
    # Cycles' group is the node path alone, and the EEVEE output goes with the loop.
    bpy.context.scene.render.engine = "CYCLES"
    bpy.context.view_layer.update()
    pkg.chebdiff_addon.shading.material_sync.sync_scene(bpy.context.scene)
    assert "EEVEE Shader" not in group.outputs
    assert owned["eevee_output"] not in tree.nodes and owned["eevee_add"] not in tree.nodes
    assert "ShaderNodeLightAccumulation" not in {node.bl_idname for node in diffraction_tree(material).nodes}


# --------------------------------------------------------------------------- renders

def test_sun_matches_specification_and_is_shadowed(loop_scene, bpy_module, tables, tmp_path):
    """One sun: the open render against the NumPy evaluator, then an occluder's shadow."""
    bpy = bpy_module
    eevee_scene(bpy, loop_scene, tables)
    expected = expected_pixels(tables, size=SIZE)
    open_ = render_pixels(bpy, tmp_path / "open.exr")
    result = compare(open_, expected)
    print(f"eevee light loop, sun: {result}")
    assert result["peak"] > 0.05 and result["ok"], result

    d = sun_direction()
    edge = -0.1
    occluder(bpy, edge + OCCLUDER_HEIGHT * d[0] / d[2])  # its shadow covers x > edge
    shadowed = render_pixels(bpy, tmp_path / "shadowed.exr")
    under, outside = shadow_sides(edge, pixel_geometry(SIZE)[3])
    ratio_under, ratio_outside = shadow_ratios(shadowed, expected, under, outside, result["peak"])
    print(f"eevee light loop, sun shadow: under {ratio_under:.4f}, outside {ratio_outside:.4f}")
    assert ratio_under <= 0.05
    assert 0.9 <= ratio_outside <= 1.1


def test_area_light_is_shadowed(loop_scene, bpy_module, tables, tmp_path):
    """A 0.5 m square area light over the specular point: the open render against the integral over its
    shape (and how far its centre's direction alone is from it), then an occluder's shadow."""
    bpy = bpy_module
    _, _, sun = eevee_scene(bpy, loop_scene, tables)
    bpy.data.objects.remove(sun)
    bpy.context.scene.eevee.taa_render_samples = AREA_SAMPLES
    # A small pixel filter: EEVEE then moves each sample within the pixel, which gives the white
    # noise that jitters the light's samples a new value at every render sample.
    bpy.context.scene.render.filter_size = AREA_FILTER_PX
    d = sun_direction()
    data = bpy.data.lights.new("Area", "AREA")
    data.size, data.energy = 0.5, 100.0
    area = bpy.data.objects.new("Area", data)
    area.location = tuple(3.0 * d)
    area.rotation_euler = (0.0, math.radians(25.0), 0.0)  # −Z toward the plane's centre
    bpy.context.scene.collection.objects.link(area)
    bpy.context.view_layer.update()
    open_ = render_pixels(bpy, tmp_path / "open.exr")
    centre, shape = area_references(tables, area)
    hit = pixel_geometry(SIZE)[3]
    error, ratio = luminance_error(open_, shape, hit)
    centre_error, centre_ratio = luminance_error(centre, shape, hit)
    print(f"eevee light loop, area light against the integral over its shape: p95 |ΔY| {error:.2%} of the "
          f"99.5th percentile, total Y ratio {ratio:.4f} (its centre's direction alone: {centre_error:.2%}, "
          f"{centre_ratio:.4f}; max |Δ| {compare(centre, shape)['max_abs_rel_to_peak']:.1%} of the peak)")
    assert error <= 0.03 and abs(ratio - 1.0) <= 0.02
    peak = float(luminance(shape).max())
    edge = 0.0
    # The occluder's edge on the line from the light's centre to the plane's edge x = edge.
    x_edge = edge + (area.location.x - edge) * OCCLUDER_HEIGHT / area.location.z
    occluder(bpy, x_edge)
    bpy.context.scene.eevee.taa_render_samples = SHADOW_SAMPLES  # sums over many pixels: few samples do
    shadowed = render_pixels(bpy, tmp_path / "shadowed.exr")
    # The penumbra of a 0.5 m light 3 m away at 0.6 m: about 0.5 · 0.6 / 2.4 m on the plane.
    margin = EDGE_MARGIN + 0.5 * 0.5 * OCCLUDER_HEIGHT / (area.location.z - OCCLUDER_HEIGHT)
    under, outside = shadow_sides(edge, pixel_geometry(SIZE)[3], margin)
    ratio_under, ratio_outside = shadow_ratios(shadowed, open_, under, outside, peak)
    print(f"eevee light loop, area shadow: under {ratio_under:.4f}, outside {ratio_outside:.4f}")
    assert ratio_under <= 0.05
    assert 0.9 <= ratio_outside <= 1.1


def test_sixteen_point_lights(loop_scene, bpy_module, tables, tmp_path):
    """16 coloured point lights over the plane against the NumPy evaluator."""
    bpy = bpy_module
    _, _, sun = eevee_scene(bpy, loop_scene, tables)
    bpy.data.objects.remove(sun)
    rng = np.random.default_rng(7)
    lights = []
    for k in range(16):
        angle = 2.0 * math.pi * k / 16
        location = np.array([1.2 * math.cos(angle) + 1.0, 1.2 * math.sin(angle), 1.5 + 0.1 * k])
        colour = tuple(float(c) for c in rng.uniform(0.3, 1.0, 3))
        data = bpy.data.lights.new(f"Point {k}", "POINT")
        data.energy, data.color, data.shadow_soft_size = 60.0, colour, 0.0
        obj = bpy.data.objects.new(data.name, data)
        obj.location = tuple(location)
        bpy.context.scene.collection.objects.link(obj)
        lights.append(("POINT", location, 60.0, colour))
    bpy.context.view_layer.update()
    pixels = render_pixels(bpy, tmp_path / "sixteen.exr")
    result = compare(pixels, expected_pixels(tables, size=SIZE, lights=lights))
    print(f"eevee light loop, 16 point lights: {result}")
    assert result["peak"] > 0.05 and result["ok"], result


@pytest.mark.parametrize("case", sorted(SHAPED))
def test_lights_of_visible_size_converge_to_their_integral(case, loop_scene, bpy_module, tables, tmp_path):
    """``test_lighting``'s tilted area light, 5° sun and 25 cm sphere in EEVEE's loop: p95 of |ΔY| ≤ 3 %
    of p99.5 after SHAPE_SAMPLES render samples, total within 2 %."""
    bpy = bpy_module
    size = 16
    material, _, sun = build_scene(bpy, loop_scene, tables, eevee_engine(bpy), size=size)
    bpy.data.objects.remove(sun)
    scene = bpy.context.scene
    scene.eevee.light_threshold = 1e-4
    scene.eevee.taa_render_samples = SHAPE_SAMPLES
    scene.render.filter_size = AREA_FILTER_PX
    kind, location, rotation, settings = SHAPED[case]
    light = add_light(bpy, kind, location, rotation, **settings)
    material.chebdiff.soft_samples = 2
    assert any(n.name.startswith("Light Loop chebdiff") for n in diffraction_tree(material).nodes)
    pixels = render_pixels(bpy, tmp_path / f"{case}.exr")
    points, frame, view, hit = geometry(size)
    expected = to_pixels([(shaped_reference(tables, light, points, frame, view).reshape(hit.shape + (3,)),
                           (1.0, 1.0, 1.0))], hit)
    error, ratio = luminance_error(pixels, expected, hit)
    print(f"eevee light loop, {case}: p95 |ΔY| {error:.2%} of p99.5 after {SHAPE_SAMPLES} samples, "
          f"total Y ratio {ratio:.4f}")
    assert error <= 0.03 and abs(ratio - 1) <= 0.02
