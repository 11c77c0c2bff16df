"""Scene analysis, Fit Tables to Scene, coverage check, Auto L, lazy imports, lab setup.

The scene: a 2 × 2 grid (20 × 20 quads, UV-mapped) at the origin, a sun, and a
perspective camera keyframed over frames 1…48 (linear), tracking the grid's centre.
Small bakes only (64² field, resolution ≤ 101).
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from analysis.scene_gain import measure_scene_gain

FIELD_PX = 64
RESOLUTION = 51
#: the scene fit's grid (exponent 2, the default): finer texels over the cropped extent
FIT_RESOLUTION = 101
MAX_L = 6
FRAMES = (1, 48)
CAMERA_START = (0.6, -3.2, 2.6)
CAMERA_END = (2.2, -2.4, 2.8)
SUN_ROTATION_DEG = (25.0, 0.0, 30.0)
ORIENTATION_DEG = 30.0
#: p95 of |ΔXYZ| against Method BR at the scene's own directions, relative to BR's p99.5 Y.
BR_TOLERANCE = 0.03


def _scene(bpy, orientation_deg=ORIENTATION_DEG):
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = FRAMES
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=20, y_subdivisions=20, size=2.0)
    grid = bpy.context.active_object
    grid.name = "Patch"
    material = bpy.data.materials.new("Skin")
    grid.data.materials.append(material)
    s = material.chebdiff
    s.builtin_size_px = FIELD_PX
    s.resolution = RESOLUTION
    s.max_L = MAX_L
    s.orientation_deg = orientation_deg

    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.rotation_euler = tuple(math.radians(a) for a in SUN_ROTATION_DEG)
    scene.collection.objects.link(sun)

    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.data.lens = 35.0
    scene.collection.objects.link(camera)
    scene.camera = camera
    for frame, location in zip(FRAMES, (CAMERA_START, CAMERA_END), strict=True):
        camera.location = location
        camera.keyframe_insert("location", frame=frame)
    for fcurve in _fcurves(camera):
        for key in fcurve.keyframe_points:
            key.interpolation = 'LINEAR'
    track = camera.constraints.new('TRACK_TO')
    track.target = grid
    track.track_axis = 'TRACK_NEGATIVE_Z'
    track.up_axis = 'UP_Y'
    scene.frame_set(1)
    return scene, grid, material, sun, camera


def _fcurves(obj):
    action = obj.animation_data.action
    if hasattr(action, "fcurves"):
        return list(action.fcurves)
    # Blender 5.0 layered actions
    out = []
    for layer in action.layers:
        for strip in layer.strips:
            for bag in strip.channelbags:
                out += list(bag.fcurves)
    return out


def _analysis(ext):
    return ext.chebdiff_addon.bake.scene_analysis


def _pc(ext, name):
    """A module of the extension's own copy of precompute (the code the add-on runs)."""
    import importlib

    return importlib.import_module(f"{ext.__name__}.precompute.{name}")


def test_analysis_matches_hand_computation(empty_scene, bpy_module):
    bpy = bpy_module
    ext = empty_scene
    scene, grid, material, sun, camera = _scene(bpy)
    scene.frame_set(7)
    samples = _analysis(ext).analyse_scene(scene, material, max_frames=12)
    assert scene.frame_current == 7  # restored
    assert samples.frames_analysed == [1, 5, 9, 13, 17, 21, 25, 29, 33, 37, 41, 45]
    assert samples.frame_step == 4 and samples.cameras == ["Camera"] and samples.lights == ["Sun"]
    assert samples.objects == ["Patch"] and samples.count > 1000
    meta = samples.meta()
    assert meta["frame_start"] == 1 and meta["frame_end"] == 45 and meta["samples"] == samples.count

    # One vertex, one frame, by hand: grid corner (1, 1, 0) at frame 1 (the first keyframe).
    P = np.array([1.0, 1.0, 0.0])
    pick = (samples.frames == 1) & np.all(np.abs(samples.positions - P) < 1e-5, axis=1)
    assert pick.any()
    sun_z = np.array(sun.matrix_world.to_3x3().col[2])  # the sun shines along −Z: ωi = +Z
    wv = np.array(CAMERA_START) - P
    wv /= np.linalg.norm(wv)
    a = math.radians(ORIENTATION_DEG)
    T = np.array([math.cos(a), math.sin(a), 0.0])  # T' = cos a·X + sin a·Y (B = N × T = Y)
    B = np.array([-math.sin(a), math.cos(a), 0.0])
    N = np.array([0.0, 0.0, 1.0])
    local = lambda d: np.array([d @ T, d @ B, d @ N])  # noqa: E731
    expected = -(local(sun_z) + local(wv))
    lit = samples.lit
    u, v, w = samples.uvw()
    index = np.flatnonzero(pick)[0]
    assert lit[index]
    k = np.count_nonzero(lit[:index])  # position among the lit pairs (scene_uvw's order)
    np.testing.assert_allclose([u[k], v[k], w[k]], expected, atol=2e-6)
    np.testing.assert_allclose(samples.wi[index], local(sun_z), atol=2e-6)
    np.testing.assert_allclose(samples.wv[index], local(wv), atol=2e-6)
    # visibility: every pair kept faces the camera
    assert np.all(samples.wv[:, 2] > 0)


def test_pure_helpers(extension):
    sa = extension.chebdiff_addon.bake.scene_analysis
    assert sa.frame_samples(1, 250, 24) == list(range(1, 251, 11))[:24]
    assert sa.frame_samples(1, 10, 24) == list(range(1, 11))
    assert sa.frame_samples(1, 10, 24, step=3) == [1, 4, 7, 10]
    assert len(sa.subset_indices(10000, 2000)) == 2000
    # orthographic camera: ωv is the camera's +Z axis everywhere
    m = np.eye(4)
    wv = sa.view_directions(np.random.default_rng(0).normal(size=(5, 3)), m, ortho=True)
    np.testing.assert_allclose(wv, np.tile([0, 0, 1.0], (5, 1)))
    # the frame convention of the node group (diffraction_group.py): B = N × T, rotation by +a
    T, B, N = sa.local_frames([[0, 0, 1.0]], [[1.0, 0, 0, -1.0]], math.radians(90))
    np.testing.assert_allclose(T[0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(B[0], [-1, 0, 0], atol=1e-12)


@pytest.fixture
def fitted(empty_scene, bpy_module):
    bpy = bpy_module
    scene, grid, material, sun, camera = _scene(bpy)
    material.chebdiff.error_tolerance = 0.02
    material.chebdiff.resolution = FIT_RESOLUTION
    assert bpy.ops.chebdiff.fit_to_scene(material=material.name) == {'FINISHED'}
    return scene, grid, material, sun, camera


def test_fit_to_scene(empty_scene, bpy_module, fitted):
    bpy = bpy_module
    ext = empty_scene
    scene, grid, material, sun, camera = fitted
    s = material.chebdiff
    assert s.status == 'DONE' and s.domain == 'SCENE', s.last_error
    record = json.loads(material["chebdiff_tables"])
    assert record["domain"] == "scene" and record["domain_image"]
    fit = record["meta"]["scene_fit"]
    assert fit["frame_start"] == 1 and fit["frame_end"] == 47 and fit["frame_step"] == 2
    assert fit["samples"] > 1000 and fit["cameras"] == ["Camera"] and fit["objects"] == ["Patch"]
    assert record["grid_extent"] == pytest.approx(fit["extent"]) and fit["extent"] < 2.0
    tables = ext.chebdiff_addon.shading.table_images.read_tables(material)
    width = tables.w_range[..., 1] - tables.w_range[..., 0]
    assert width.max() < 2.0 and fit["mean_w_width"] < 1.0
    # Fit picks the smallest L meeting the tolerance (precompute.errorbound.auto_L)
    errorbound = _pc(ext, "errorbound")
    auto_L, estimate_error_by_L = errorbound.auto_L, errorbound.estimate_error_by_L

    errors = estimate_error_by_L(tables)
    assert s.error_by_L() == pytest.approx(errors)
    assert s.L == auto_L(tables, 0.02) == next(L for L, e in enumerate(errors, 1) if e <= 0.02)
    # the node tree uses the scene domain
    assert any(n.bl_idname == "ShaderNodeTexImage" and n.image is not None and n.image.name == record["domain_image"]
               for tree in [material.node_tree] + [g for g in bpy.data.node_groups] for n in tree.nodes)
    # inside at an analysed frame, outside once the camera leaves the analysed range
    sa = _analysis(ext)
    scene.frame_set(9)
    assert sa.scene_outside_baked_domain(scene, material) < 0.01
    assert scene.frame_current == 9
    camera.animation_data_clear()
    camera.location = (-2.5, 2.5, 0.6)  # the other side, grazing
    assert sa.check_coverage(scene, material) > 0.2
    assert s.scene_outside > 0.2 and s.scene_outside_frame == 9
    assert bpy.ops.chebdiff.check_coverage(material=material.name) == {'FINISHED'}


def test_frame_change_check_is_throttled_and_cheap_only(empty_scene, bpy_module, fitted):
    bpy = bpy_module
    sa = _analysis(empty_scene)
    scene, grid, material, sun, camera = fitted
    s = material.chebdiff
    sa.on_frame_change(scene)  # background: arms nothing
    assert not bpy.app.timers.is_registered(sa._deferred_check)
    s.scene_outside, s.scene_check_seconds = -1.0, 0.0
    sa._Throttle.last = 0.0
    sa._deferred_check()  # what the timer armed by a frame change runs
    assert s.scene_outside >= 0.0 and 0.0 < s.scene_check_seconds < 5.0
    s.scene_outside = -1.0
    sa._deferred_check()  # within the throttle interval: re-armed, not run
    assert s.scene_outside == -1.0 and bpy.app.timers.is_registered(sa._deferred_check)
    bpy.app.timers.unregister(sa._deferred_check)
    sa._Throttle.armed = False
    sa._Throttle.last = 0.0
    s.scene_check_seconds = 10 * sa.CHECK_CHEAP_S  # too slow to run unasked
    sa._deferred_check()
    assert s.scene_outside == -1.0


def test_scene_tables_match_reference_and_save(empty_scene, bpy_module, fitted):
    """The add-on's scene bake against Method BR at the scene's own directions, and the
    gain over full-domain tables at equal error (analysis.scene_gain.measure_scene_gain)."""
    ext = empty_scene
    scene, grid, material, sun, camera = fitted
    metrics = _pc(ext, "error_metrics")
    reference_scale, relative_error = metrics.reference_scale, metrics.relative_error
    reference_xyz = _pc(ext, "reference").reference_xyz
    spectral_weights = _pc(ext, "spectra").spectral_weights

    samples = _analysis(ext).analyse_scene(scene, material, max_frames=24, max_vertices=400)
    lit = samples.lit
    wi, wv = samples.wi[lit], samples.wv[lit]
    rng = np.random.default_rng(0)
    pick = rng.choice(len(wi), size=min(600, len(wi)), replace=False)
    bake_settings = ext.chebdiff_addon.bake.bake_settings
    field, _ = bake_settings.load_field(bake_settings.settings_from_material(material))
    ref = reference_xyz(field.heights_um, field.pixel_size_um, wi[pick], wv[pick], spectral_weights("E"),
                        units="physical")
    tables = ext.chebdiff_addon.shading.table_images.read_tables(material)
    L = material.chebdiff.L
    error = relative_error(tables.evaluate(wi[pick], wv[pick], L), ref, reference_scale(ref))
    print(f"scene bake {tables.grid.size}², extent {tables.grid.extent:.2f}, L = {L}: p95 error vs BR "
          f"{np.percentile(error, 95):.2%} at {len(pick)} of the scene's pairs")
    assert np.percentile(error, 95) < BR_TOLERANCE, np.percentile(error, 95)

    gain = measure_scene_gain(field, samples.wi, samples.wv, full_resolution=101, sizes=(51, 101), max_L=MAX_L,
                              eval_wi=wi[pick], eval_wv=wv[pick])
    assert gain.best_scene is not None
    full = gain.best_full or gain.baseline
    print(f"equal error (p95 {gain.target_p95:.2%}): full {full.resolution}² L = {full.L} "
          f"{full.bytes_float32} B; scene {gain.best_scene.resolution}² L = {gain.best_scene.L} "
          f"{gain.best_scene.bytes_float32} B")
    assert (gain.best_scene.bytes_float32 < full.bytes_float32) or (gain.best_scene.L < full.L), gain


def test_auto_L_toggle(empty_scene, bpy_module):
    bpy = bpy_module
    ext = empty_scene
    scene, grid, material, sun, camera = _scene(bpy)
    s = material.chebdiff
    assert bpy.ops.chebdiff.bake(material=material.name) == {'FINISHED'}
    errors = s.error_by_L()
    assert len(errors) == MAX_L and errors == sorted(errors, reverse=True)
    s.L = MAX_L
    tolerance = errors[2] * 1.01  # the documented rule: smallest L whose estimate is within the tolerance
    s.error_tolerance = tolerance
    assert s.L == MAX_L  # Auto off: nothing changes
    s.auto_L = True
    assert s.L == 3
    s.error_tolerance = errors[0] * 1.01
    assert s.L == 1
    s.error_tolerance = 1e-6 * errors[-1]  # unreachable: all tables, and a warning
    assert s.L == MAX_L and "no quality meets the tolerance" in s.last_warning
    auto_L = _pc(ext, "errorbound").auto_L
    tables = ext.chebdiff_addon.shading.table_images.read_tables(material)
    s.error_tolerance = errors[1] * 1.001  # (a float32 property)
    assert s.L == auto_L(tables, s.error_tolerance) == 2 and "no quality meets" not in s.last_warning
    memory = ext.chebdiff_addon.bake.bake_worker.table_memory(json.loads(material["chebdiff_tables"]), 2)
    assert memory["float32"] == tables.nbytes(4, 2) and memory["float16"] == tables.nbytes(2, 2)


def test_paper_tables_are_never_outside(empty_scene, bpy_module):
    bpy = bpy_module
    scene, grid, material, sun, camera = _scene(bpy)
    assert bpy.ops.chebdiff.bake(material=material.name) == {'FINISHED'}
    assert _analysis(empty_scene).scene_outside_baked_domain(scene, material) == 0.0


def test_eevee_material_has_no_osl_and_no_viewport_shader_in_background(empty_scene, bpy_module):
    bpy = bpy_module
    ext = empty_scene
    scene, grid, material, sun, camera = _scene(bpy)
    items = bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items.keys()
    scene.render.engine = "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in items else "BLENDER_EEVEE"
    scene.cycles.shading_system = True  # would choose OSL in Cycles
    material.chebdiff.max_L = 2
    assert bpy.ops.chebdiff.bake(material=material.name) == {'FINISHED'}
    trees = [material.node_tree] + list(bpy.data.node_groups)
    assert not [n for tree in trees for n in tree.nodes if n.bl_idname == "ShaderNodeScript"]
    assert not [text for text in bpy.data.texts if text.name.startswith("chebdiff")]
    viewport = ext.chebdiff_addon.shading.viewport
    scene.chebdiff.viewport_preview = True
    assert bpy.app.background and not viewport.is_active() and viewport._state.shader is None


REGISTER_SCRIPT = r"""
import json, sys
import bpy
heavy = ("scipy", "colour", "OpenEXR", "Imath")
before = sorted(m for m in heavy if m in sys.modules)
result = bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default", enable_on_install=True)
after = sorted(m for m in heavy if m in sys.modules)
print("RESULT", json.dumps({"result": sorted(result), "before": before, "after": after,
                            "enabled": "bl_ext.user_default.chebdiff" in bpy.context.preferences.addons}))
sys.stdout.flush()
import os
os._exit(0)
"""


def test_register_does_not_import_heavy_modules(extension_zip, tmp_path):
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path))
    run = subprocess.run([sys.executable, "-c", REGISTER_SCRIPT, str(extension_zip)], capture_output=True,
                         text=True, env=env, timeout=300)
    line = next((text for text in run.stdout.splitlines() if text.startswith("RESULT ")), None)
    assert line is not None, run.stdout + run.stderr
    out = json.loads(line[7:])
    assert out["result"] == ["FINISHED"] and out["enabled"] and out["before"] == []
    assert out["after"] == [], f"registering imported {out['after']}"


def test_add_lab_setup(empty_scene, bpy_module, tmp_path):
    bpy = bpy_module
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_plane_add()
    material = bpy.data.materials.new("Skin")
    bpy.context.active_object.data.materials.append(material)
    s = material.chebdiff
    s.builtin_size_px, s.resolution, s.max_L, s.L = FIELD_PX, RESOLUTION, 2, 2
    with pytest.raises(RuntimeError, match="baked tables"):  # not baked yet: an error report
        bpy.ops.chebdiff.add_lab_setup(material=material.name)
    assert bpy.ops.chebdiff.bake(material=material.name) == {'FINISHED'}
    scene.cursor.location = (5.0, 0.0, 0.0)
    assert bpy.ops.chebdiff.add_lab_setup(material=material.name, incidence_deg=20.0) == {'FINISHED'}
    patch, beam, screen = (bpy.data.objects[n] for n in ("Diffraction Patch", "Beam", "Diffraction Screen"))
    assert tuple(patch.location) == pytest.approx((5.0, 0.0, 0.0)) and beam.data.type == 'SUN'
    assert bpy.context.view_layer.objects.active == screen
    screen_material = screen.active_material
    assert screen_material.name == "Diffraction Screen"
    tree = screen_material.node_tree
    output = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    assert output.inputs["Surface"].is_linked
    assert json.loads(screen_material["chebdiff_screen"])["patch"] == patch.name
    # a tiny Cycles render from below the screen, at the patch, looking up: not black
    scene.render.engine = 'CYCLES'
    scene.cycles.device = 'CPU'
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.render.resolution_x = scene.render.resolution_y = 24
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    camera = bpy.data.objects.new("Lab Camera", bpy.data.cameras.new("Lab Camera"))
    camera.data.lens = 12.0
    camera.location = (5.0, 0.0, 0.01)
    camera.rotation_euler = (math.pi, 0.0, 0.0)  # a camera looks along its −Z: turned over, it looks up
    scene.collection.objects.link(camera)
    scene.camera = camera
    path = tmp_path / "lab.png"
    scene.render.filepath = str(path)
    scene.render.image_settings.file_format = 'PNG'
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    pixels = np.empty(image.size[0] * image.size[1] * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    assert pixels.reshape(-1, 4)[:, :3].max() > 0.05


class _DirectionRecorder:
    """Stands in for Tables in test_material_render.expected_pixels to collect its directions."""

    def __init__(self):
        self.wi, self.wv = [], []

    def evaluate(self, wi, wv, L=None, f0=None):
        self.wi.append(np.array(wi))
        self.wv.append(np.array(wv))
        return np.zeros_like(np.asarray(wi, dtype=np.float64))


@pytest.mark.parametrize("osl", [False, True], ids=["nodes", "osl"])
def test_scene_domain_renders_like_the_evaluator(osl, empty_scene, bpy_module, tmp_path):
    """Cycles (nodes and OSL) with scene-fitted tables (cropped extent, exponent 2, per-texel w)
    against Tables.evaluate, pixel by pixel (the harness of test_material_render)."""
    import test_material_render as harness

    bpy = bpy_module
    ext = empty_scene
    recorder = _DirectionRecorder()
    harness.expected_pixels(recorder)
    wi, wv = np.concatenate(recorder.wi), np.concatenate(recorder.wv)
    scene_domain = _pc(ext, "scene_domain")
    field = _pc(ext, "procedural").finger_nanostructure(FIELD_PX, 0.1, height_um=0.08)
    domain = scene_domain.fit_scene_domain(*scene_domain.scene_uvw(wi, wv), 51, exponent=2.0, w_margin=0.05,
                                           dilate=2)
    assert domain.extent < 2.0 and domain.mean_w_width < 1.0
    tables = domain.bake(field, 6, units="physical")
    assert tables.domain == "scene" and tables.grid.extent == domain.extent
    material, _, _ = harness.build_scene(bpy, ext, tables, "CYCLES", osl=osl)
    harness.silence_base(material)
    pixels = harness.render_pixels(bpy, tmp_path / "scene.exr")
    result = harness.compare(pixels, harness.expected_pixels(tables))
    print(f"scene domain/{'osl' if osl else 'nodes'}: {result}")
    assert result["peak"] > 0.05 and result["ok"], result


def test_batch_fit_scene(empty_scene, bpy_module, capsys):
    bpy = bpy_module
    scene, grid, material, sun, camera = _scene(bpy)
    batch = empty_scene.chebdiff_addon.bake.batch
    code = batch.main(["bake", "--object", "Patch", "--fit-scene", "--resolution", "51", "--max-L", "4",
                       "--tolerance", "0.05"])
    out = capsys.readouterr().out
    assert code == 0, out
    s = material.chebdiff
    assert s.domain == 'SCENE' and s.error_tolerance == pytest.approx(0.05)
    assert "fitted to frames 1…47 (step 2)" in out and f"L = {s.L}, estimated error" in out
    errors = s.error_by_L()
    assert s.L == next(L for L, e in enumerate(errors, 1) if e <= s.error_tolerance)
