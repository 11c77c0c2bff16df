"""Real renders of the Diffraction Skin material against the NumPy specification.

A small finger-nanostructure field (64², 0.1 µm pixels) is baked in physical units at
table resolution 51 with the extension's own precompute and stored with
``bake_results.apply_tables`` (packed float images + metadata), which gives the material its
"Diffraction (chebdiff)" group; the scene's lights reach it automatically. A large plane
under a sun is seen by a wide perspective camera (so that every pixel has its own ωv,
across the specular peak and the first diffraction orders); each render is compared per
pixel with ``Tables.evaluate`` for the exact pixel-centre directions, converted to
Linear Rec.709, mapped into the gamut (``working_space.into_gamut``) and × strength:

- Cycles + OSL, Cycles + node path, EEVEE (node path with exact in-node bilinear lookups);
- within 2 % of the image maximum everywhere, and 2 % per pixel where the value is
  above 5 % of the maximum.

The helpers here are shared with ``test_saved_file.py``.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))



def into_gamut(rgb: np.ndarray, weights) -> np.ndarray:
    """The gamut map's definition (ARCHITECTURE.md): Y + s (rgb − Y), s = min(1, Y / (Y − min(rgb, 0)))."""
    y = np.maximum(rgb @ np.asarray(weights), 0.0)[..., None]
    lowest = np.minimum(rgb.min(axis=-1, keepdims=True), 0.0)
    s = np.clip(y / np.maximum(y - lowest, 1e-30), 0.0, 1.0)
    return np.maximum(y + s * (rgb - y), 0.0)


def rec709_luminance() -> np.ndarray:
    """Y of the Linear Rec.709 primaries for XYZ of white E (colour-science, Bradford)."""
    import colour as cs

    illuminant = cs.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["E"]
    return cs.RGB_to_XYZ(np.eye(3), "sRGB", illuminant=illuminant, chromatic_adaptation_transform="Bradford")[:, 1]


def rec709(xyz: np.ndarray) -> np.ndarray:
    """The independent oracle: colour-science's XYZ (E) → Linear Rec.709 (Bradford)."""
    import colour as cs

    illuminant = cs.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["E"]
    return cs.XYZ_to_RGB(xyz, "sRGB", illuminant=illuminant, chromatic_adaptation_transform="Bradford")


SIZE = 32
STRENGTH = 0.5
SUN_THETA_DEG = 25.0
ORIENTATION_DEG = 20.0
L_USED = 6
TOL = 0.02

pytestmark = pytest.mark.slow


# --------------------------------------------------------------------------- helpers

def eevee_engine(bpy) -> str:
    items = bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items.keys()
    return "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in items else "BLENDER_EEVEE"


def node_material(bpy, name: str):
    """A new material with Blender's default nodes (Principled BSDF → Material Output), in 4.2 as in 5.0."""
    material = bpy.data.materials.new(name)
    if material.node_tree is None:
        material.use_nodes = True
    return material


def bake_tables(pkg):
    """Method M tables of a small finger field (the extension's own precompute)."""
    import importlib

    procedural = importlib.import_module(pkg.__name__ + ".precompute.procedural")
    chebyshev = importlib.import_module(pkg.__name__ + ".precompute.chebyshev")
    texgrid = importlib.import_module(pkg.__name__ + ".precompute.texgrid")
    field = procedural.finger_nanostructure(64, 0.1)
    return chebyshev.bake_chebyshev(field, max_L=8, grid=texgrid.TexelGrid.from_size(51), units="physical")


def sun_direction(theta_deg: float = SUN_THETA_DEG) -> np.ndarray:
    """ωi (world, toward the sun): the sun's +Z axis after a rotation about Y by θ."""
    t = math.radians(theta_deg)
    return np.array([math.sin(t), 0.0, math.cos(t)])


def camera_pose(theta_deg: float = SUN_THETA_DEG, distance: float = 4.0):
    """Camera on the mirror direction of the sun, looking at the origin."""
    t = math.radians(theta_deg)
    location = np.array([-math.sin(t), 0.0, math.cos(t)]) * distance
    # rotate the camera's −Z onto −location: rotation about Y by −θ (camera looks along −Z)
    rotation = (0.0, -t, 0.0)
    return location, rotation


def uv_plane(bpy, scene):
    """A 400 m square "Plane" at z = 0 whose UV map spans it once (U along +x), linked to ``scene``."""
    mesh = bpy.data.meshes.new("Plane")
    half = 200.0
    mesh.from_pydata([(-half, -half, 0), (half, -half, 0), (half, half, 0), (-half, half, 0)], [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UVMap")
    for loop, (u, v) in zip(uv.data, [(0, 0), (1, 0), (1, 1), (0, 1)], strict=True):
        loop.uv = (u, v)
    plane = bpy.data.objects.new("Plane", mesh)
    scene.collection.objects.link(plane)
    return plane


def build_scene(bpy, pkg, tables, engine: str, osl: bool = False, size: int = SIZE):
    """Plane + sun + camera + Diffraction Skin; returns (material, camera, sun)."""
    scene = bpy.context.scene
    scene.render.engine = engine
    if engine == "CYCLES":
        scene.cycles.shading_system = osl
        scene.cycles.device = "CPU"
        scene.cycles.samples = 1
        scene.cycles.use_adaptive_sampling = False
        scene.cycles.use_denoising = False
        # Every sample at the pixel centre, where the reference is evaluated (Cycles' box
        # filter is always one pixel wide; a narrow Gaussian honours its width).
        scene.cycles.pixel_filter_type = "GAUSSIAN"
        scene.cycles.filter_width = 0.01
        scene.cycles.max_bounces = 0
        scene.cycles.seed = 0
    else:
        scene.eevee.taa_render_samples = 1
        scene.render.filter_size = 0.0
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    world = bpy.data.worlds.new("Black")
    world.color = (0.0, 0.0, 0.0)
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs[0].default_value = (0.0, 0.0, 0.0, 1.0)
    scene.world = world

    plane = uv_plane(bpy, scene)

    sun_data = bpy.data.lights.new("Sun", "SUN")
    sun_data.energy = 1.0
    sun_data.angle = 0.0
    sun = bpy.data.objects.new("Sun", sun_data)
    sun.rotation_euler = (0.0, math.radians(SUN_THETA_DEG), 0.0)
    scene.collection.objects.link(sun)

    cam_data = bpy.data.cameras.new("Camera")
    cam_data.lens = 18.0
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = 36.0
    cam_data.clip_end = 5000.0
    camera = bpy.data.objects.new("Camera", cam_data)
    location, rotation = camera_pose()
    camera.location = location
    camera.rotation_euler = rotation
    scene.collection.objects.link(camera)
    scene.camera = camera

    material = bpy.data.materials.new("Skin")
    plane.data.materials.append(material)
    s = material.chebdiff
    s.strength = STRENGTH
    s.f0 = 0.04
    s.orientation_deg = ORIENTATION_DEG
    s.base_color = (0.0, 0.0, 0.0)
    pkg.chebdiff_addon.bake.bake_results.apply_tables(material, tables)
    s.L = L_USED
    silence_base(material)
    return material, camera, sun


def diffraction_tree(material):
    """The node tree inside the material's diffraction group."""
    return material.node_tree.nodes["chebdiff Diffraction"].node_tree


def silence_base(material):
    """Black base with no specular: the render is the diffraction emission alone."""
    node = material.node_tree.nodes.get("chebdiff Base")
    node.inputs["Base Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    for name in ("Specular IOR Level", "Specular"):
        if name in node.inputs:
            node.inputs[name].default_value = 0.0


def render_pixels(bpy, path: Path) -> np.ndarray:
    """Render the scene to a 32-bit EXR and read it back: (H, W, 3), row 0 at the bottom."""
    scene = bpy.context.scene
    settings = scene.render.image_settings
    settings.file_format = "OPEN_EXR"
    settings.color_depth = "32"
    settings.exr_codec = "ZIP"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return read_exr(path)


def read_exr(path) -> np.ndarray:
    import OpenEXR

    with OpenEXR.File(str(path)) as exr:
        channels = exr.channels()
        if "RGBA" in channels:
            rgb = np.asarray(channels["RGBA"].pixels, dtype=np.float64)[..., :3]
        elif "RGB" in channels:
            rgb = np.asarray(channels["RGB"].pixels, dtype=np.float64)
        else:
            rgb = np.stack([np.asarray(channels[c].pixels, dtype=np.float64) for c in ("R", "G", "B")], axis=-1)
    return rgb[::-1]  # EXR rows run top-down; flip so that row 0 is the bottom


def pixel_geometry(size: int = SIZE):
    """(points, frame, ωv local, hit) at the test camera's pixel centres on the plane z = 0.

    ``frame``: rows T, B, N of the UV tangent turned by the orientation; arrays (size, size, …),
    row 0 at the bottom of the image.
    """
    location, rotation = camera_pose()
    cam_data_lens, sensor = 18.0, 36.0
    half_width = 0.5 * sensor / cam_data_lens
    centres = ((np.arange(size) + 0.5) / size * 2.0 - 1.0) * half_width
    x, y = np.meshgrid(centres, centres)  # row 0 = bottom (y < 0)
    rays_cam = np.stack([x, y, -np.ones_like(x)], axis=-1)
    ry = rotation[1]
    rot = np.array([[math.cos(ry), 0.0, math.sin(ry)], [0.0, 1.0, 0.0], [-math.sin(ry), 0.0, math.cos(ry)]])
    rays = rays_cam @ rot.T
    hit = rays[..., 2] < -1e-9
    tpar = np.where(hit, -location[2] / np.where(hit, rays[..., 2], -1.0), 0.0)
    points = location + tpar[..., None] * rays
    wv_world = location - points
    wv_world /= np.linalg.norm(wv_world, axis=-1, keepdims=True)
    phi = math.radians(ORIENTATION_DEG)
    tangent = np.array([math.cos(phi), math.sin(phi), 0.0])
    bitangent = np.array([-math.sin(phi), math.cos(phi), 0.0])
    frame = np.stack([tangent, bitangent, np.array([0.0, 0.0, 1.0])])
    return points, np.broadcast_to(frame, points.shape[:-1] + (3, 3)), wv_world @ frame.T, hit


def to_pixels(xyz_by_colour, hit) -> np.ndarray:
    """Σ over the lights of Linear Rec.709 (XYZ) × light colour, each into the gamut, × strength;
    black off the plane."""
    rgb = sum(into_gamut(rec709(xyz) * np.asarray(colour, dtype=np.float64), rec709_luminance())
              for xyz, colour in xyz_by_colour)
    return STRENGTH * np.where(hit[..., None], rgb, 0.0)


def expected_pixels(tables, size: int = SIZE, L: int = L_USED, lights=None) -> np.ndarray:
    """Tables.evaluate at each pixel centre's exact directions, in Linear Rec.709, into the gamut, × strength.

    ``lights``: [(kind, vector, energy, colour)], kind 'SUN' (vector = ωi) or 'POINT'
    (vector = location; ωi = normalize(location − P), E = energy / (4π d²)); default: the
    test's unit white sun.
    """
    points, frame, wv, hit = pixel_geometry(size)
    parts = []
    for kind, vector, energy, colour in (lights or [("SUN", sun_direction(), 1.0, (1.0, 1.0, 1.0))]):
        if kind == "SUN":
            wi_world = np.broadcast_to(np.asarray(vector, dtype=np.float64), points.shape)
            irradiance = np.full(points.shape[:-1], float(energy))
        else:
            to_light = np.asarray(vector, dtype=np.float64) - points
            d2 = (to_light**2).sum(axis=-1)
            wi_world = to_light / np.sqrt(d2)[..., None]
            irradiance = energy / (4.0 * math.pi * d2)
        wi = wi_world @ frame[0, 0].T
        xyz = tables.evaluate(wi.reshape(-1, 3), wv.reshape(-1, 3), L=L, f0=0.04).reshape(wi.shape)
        parts.append((xyz * irradiance[..., None], colour))
    return to_pixels(parts, hit)


def compare(actual: np.ndarray, expected: np.ndarray, tol: float = TOL) -> dict:
    """Within ``tol`` of the image peak everywhere, and of the pixel's brightest channel where that
    is above 5 % of the peak (the gamut map takes saturated colours to a channel of exactly 0, so a
    channel alone is no scale)."""
    peak = float(np.abs(expected).max())
    diff = np.abs(actual - expected).max(axis=-1)
    brightest = np.abs(expected).max(axis=-1)
    significant = brightest > 0.05 * peak
    rel = diff[significant] / brightest[significant]
    return {
        "peak": peak,
        "max_abs_rel_to_peak": float(diff.max() / peak),
        "max_rel_significant": float(rel.max()) if rel.size else 0.0,
        "p99_rel_significant": float(np.quantile(rel, 0.99)) if rel.size else 0.0,
        "significant_pixels": int(significant.sum()),
        "ok": bool(diff.max() <= tol * peak and (rel.size == 0 or rel.max() <= tol)),
    }


# --------------------------------------------------------------------------- tests

@pytest.fixture(scope="module")
def tables(extension):
    return bake_tables(extension)


@pytest.mark.every_version
@pytest.mark.parametrize("case", ["cycles_osl", "cycles_nodes", "eevee"])
def test_render_matches_specification(case, empty_scene, bpy_module, tables, tmp_path):
    bpy = bpy_module
    pkg = empty_scene
    engine = eevee_engine(bpy) if case == "eevee" else "CYCLES"
    material, _, _ = build_scene(bpy, pkg, tables, engine, osl=(case == "cycles_osl"))
    kinds = {node.bl_idname for node in diffraction_tree(material).nodes}
    assert ("ShaderNodeScript" in kinds) == (case == "cycles_osl")
    pixels = render_pixels(bpy, tmp_path / f"{case}.exr")
    expected = expected_pixels(tables)
    result = compare(pixels, expected)
    print(f"{case}: {result}")
    assert result["peak"] > 0.05, "the test view should see diffraction"
    assert np.isfinite(pixels).all()
    assert result["ok"], result


def test_light_drivers_follow_the_sun(empty_scene, bpy_module, tables, tmp_path):
    """Moving the sun changes ωi through drivers only (no rebuild)."""
    bpy = bpy_module
    material, _, sun = build_scene(bpy, empty_scene, tables, "CYCLES", size=8)
    nodes = diffraction_tree(material).nodes
    names = {n.name for n in nodes}
    sun.rotation_euler = (0.3, 0.5, 0.1)
    sun.data.energy = 3.5
    bpy.context.view_layer.update()
    rotation = nodes["Light 0 Rotation"]
    got = [rotation.inputs[i].default_value for i in range(3)]
    assert np.allclose(got, [0.3, 0.5, 0.1], atol=1e-5), got
    assert abs(nodes["Light 0 Energy"].outputs[0].default_value - 3.5) < 1e-6
    assert {n.name for n in diffraction_tree(material).nodes} == names  # driven, not rebuilt
    drivers = diffraction_tree(material).animation_data.drivers
    assert all(fc.driver.type == "SUM" for fc in drivers)
    assert all(v.type in {"TRANSFORMS", "SINGLE_PROP"} for fc in drivers for v in fc.driver.variables)


def test_cheap_update_changes_values_in_place(empty_scene, bpy_module, tables):
    bpy = bpy_module
    material, _, _ = build_scene(bpy, empty_scene, tables, "CYCLES", size=8)
    group_node = material.node_tree.nodes["chebdiff Diffraction"]
    inside = {n.name for n in group_node.node_tree.nodes}
    material.chebdiff.strength = 2.5
    material.chebdiff.orientation_deg = 90.0
    assert group_node.inputs["Strength"].default_value == pytest.approx(2.5)
    assert group_node.inputs["Orientation"].default_value == pytest.approx(math.pi / 2)
    assert {n.name for n in group_node.node_tree.nodes} == inside
    material.chebdiff.L = 3
    lookups = [n.node_tree for n in group_node.node_tree.nodes if n.bl_idname == "ShaderNodeGroup"
               and n.node_tree.name.startswith("chebdiff Lookup")]
    images = {n.image.name for g in lookups for n in g.nodes if n.bl_idname == "ShaderNodeTexImage"}
    assert len(images) == 3
    groups = [g.name for g in bpy.data.node_groups if g.name.startswith("chebdiff Lookup")]
    assert len(groups) == 1, groups  # the L = 6 lookup was dropped


def test_screen_matches_specification(empty_scene, bpy_module, tables, tmp_path):
    """Diffraction Screen: pixel = BRDF for ωv = P − patch, ωi = beam, in a rotated patch frame, into
    the gamut."""
    bpy = bpy_module
    pkg = empty_scene
    scene = bpy.context.scene
    build_scene(bpy, pkg, tables, "CYCLES", size=SIZE)  # render settings, world; the skin plane is hidden below
    bpy.data.objects["Plane"].hide_render = True
    skin = bpy.data.materials["Skin"]
    screen_mod = pkg.chebdiff_addon.shading.diffraction_screen
    patch, beam, screen, material = screen_mod.make_lab_setup(
        scene, skin, incidence_deg=15.0, screen_height=1.0, screen_size=3.0, strength=STRENGTH, L=L_USED)
    patch.rotation_euler = (0.05, -0.1, 0.4)
    camera = scene.camera
    camera.data.type = "ORTHO"
    camera.data.ortho_scale = 3.0
    camera.location = (0.0, 0.0, 3.0)
    camera.rotation_euler = (0.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    pixels = render_pixels(bpy, tmp_path / "screen.exr")

    centres = ((np.arange(SIZE) + 0.5) / SIZE - 0.5) * 3.0
    x, y = np.meshgrid(centres, centres)
    points = np.stack([x, y, np.full_like(x, 1.0)], axis=-1)
    rot = np.array(patch.matrix_world.to_3x3())  # columns: the patch axes in world space
    wv = points - np.array(patch.matrix_world.translation)
    wv /= np.linalg.norm(wv, axis=-1, keepdims=True)
    wi_world = np.array(beam.matrix_world.to_3x3())[:, 2]
    wv_local = wv.reshape(-1, 3) @ rot
    wi_local = np.broadcast_to(wi_world @ rot, wv_local.shape)
    xyz = tables.evaluate(wi_local, wv_local, L=L_USED, f0=0.04).reshape(points.shape)
    expected = into_gamut(rec709(xyz), rec709_luminance()) * STRENGTH
    result = compare(pixels, expected)
    print(f"screen: {result}")
    assert result["peak"] > 0.05
    assert result["ok"], result


@pytest.mark.parametrize("osl", [False, True], ids=["nodes", "osl"])
def test_point_light_and_two_lights(osl, empty_scene, bpy_module, tables, tmp_path):
    """A coloured point light (ωi = normalize(light − P), E = P/(4πd²)) beside the sun, summed."""
    bpy = bpy_module
    material, _, sun = build_scene(bpy, empty_scene, tables, "CYCLES", osl=osl)
    point_data = bpy.data.lights.new("Point", "POINT")
    point_data.energy = 60.0
    point_data.color = (1.0, 0.5, 0.25)
    point_data.shadow_soft_size = 0.0
    point = bpy.data.objects.new("Point", point_data)
    point.location = (0.6, -0.4, 1.3)
    bpy.context.scene.collection.objects.link(point)
    bpy.context.view_layer.update()  # the handler adds the new light to the group
    silence_base(material)
    assert {"Light 0 Energy", "Light 1 Energy"} <= {n.name for n in diffraction_tree(material).nodes}
    pixels = render_pixels(bpy, tmp_path / "two.exr")
    expected = expected_pixels(tables, lights=[("SUN", sun_direction(), 1.0, (1.0, 1.0, 1.0)),
                                               ("POINT", (0.6, -0.4, 1.3), 60.0, (1.0, 0.5, 0.25))])
    result = compare(pixels, expected)
    print(f"two lights/{'osl' if osl else 'nodes'}: {result}")
    assert result["ok"], result


@pytest.fixture(scope="module")
def variant_tables(extension):
    """Method B (Taylor, L = 5) and Method M with the per-texel 'reachable' w domain."""
    import importlib

    procedural = importlib.import_module(extension.__name__ + ".precompute.procedural")
    chebyshev = importlib.import_module(extension.__name__ + ".precompute.chebyshev")
    taylor = importlib.import_module(extension.__name__ + ".precompute.taylor")
    texgrid = importlib.import_module(extension.__name__ + ".precompute.texgrid")
    field = procedural.finger_nanostructure(64, 0.1, height_um=0.08)
    grid = texgrid.TexelGrid.from_size(51)
    return {
        "taylor": taylor.bake_taylor(field, 5, grid, units="physical"),
        "reachable": chebyshev.bake_chebyshev(field, max_L=8, grid=grid, domain="reachable", units="physical"),
    }


@pytest.mark.parametrize("osl", [False, True], ids=["nodes", "osl"])
@pytest.mark.parametrize("variant", ["taylor", "reachable"])
def test_method_and_domain_variants(variant, osl, empty_scene, bpy_module, variant_tables, tmp_path):
    bpy = bpy_module
    tables = variant_tables[variant]
    L = min(L_USED, tables.count)
    material, _, _ = build_scene(bpy, empty_scene, tables, "CYCLES", osl=osl)
    material.chebdiff.L = L
    silence_base(material)
    if variant == "reachable":
        assert any(n.bl_idname == "ShaderNodeTexImage" and n.image.name.endswith(".domain")
                   for tree in [material.node_tree] + [g for g in bpy.data.node_groups]
                   for n in tree.nodes)
    pixels = render_pixels(bpy, tmp_path / f"{variant}.exr")
    expected = expected_pixels(tables, L=L)
    result = compare(pixels, expected)
    print(f"{variant}/{'osl' if osl else 'nodes'}: {result}")
    assert result["peak"] > 0.05
    assert result["ok"], result


@pytest.mark.every_version
def test_switching_engine_rebuilds_the_right_path(empty_scene, bpy_module, tables):
    """Cycles SVM → OSL → EEVEE, and a retyped light: the handler rebuilds the group's inside."""
    bpy = bpy_module
    material, _, sun = build_scene(bpy, empty_scene, tables, "CYCLES", size=8)
    scene = bpy.context.scene

    def kinds():
        tree = diffraction_tree(material)
        lookups = [n.node_tree for n in tree.nodes if n.bl_idname == "ShaderNodeGroup"
                   and n.node_tree.name.startswith("chebdiff Lookup")]
        interp = {n.interpolation for g in lookups for n in g.nodes if n.bl_idname == "ShaderNodeTexImage"}
        return any(n.bl_idname == "ShaderNodeScript" for n in tree.nodes), interp

    assert kinds() == (False, {"Linear"})
    scene.cycles.shading_system = True
    bpy.context.view_layer.update()
    assert kinds()[0] is True
    scene.render.engine = eevee_engine(bpy)
    bpy.context.view_layer.update()
    assert kinds() == (False, {"Closest"})
    sun.data.type = "POINT"
    bpy.context.view_layer.update()
    samples = [n.node_tree.name for n in diffraction_tree(material).nodes if n.name.startswith("Light 0 Sample")]
    assert samples == ["chebdiff Sphere Light"], samples


@pytest.mark.parametrize("osl", [False, True], ids=["nodes", "osl"])
def test_grazing_and_below_horizon_are_finite(osl, empty_scene, bpy_module, tables, tmp_path):
    """Sun at grazing incidence, then below the horizon: finite, non-negative XYZ (black below)."""
    bpy = bpy_module
    _, camera, sun = build_scene(bpy, empty_scene, tables, "CYCLES", osl=osl, size=16)
    camera.location = (-6.0, 0.0, 0.02)
    camera.rotation_euler = (math.radians(89.9), 0.0, math.radians(-90.0))
    for theta in (89.999, 90.0, 120.0):
        sun.rotation_euler = (0.0, math.radians(theta), 0.0)
        bpy.context.view_layer.update()
        pixels = render_pixels(bpy, tmp_path / f"grazing_{theta}.exr")
        assert np.isfinite(pixels).all(), theta
        if theta > 90.0:
            assert np.abs(pixels).max() == 0.0, theta
