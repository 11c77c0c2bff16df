"""The diffraction node group as artists use it: physical brightness against Cycles' own glossy
reflection, user nodes that survive every rebuild, materials that share tables, and the Mask input.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_lighting import add_light, scene_without_sun  # noqa: E402
from test_material_render import (  # noqa: E402
    bake_tables,
    build_scene,
    eevee_engine,
    node_material,
    rec709_luminance,
    render_pixels,
    silence_base,
)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def tables(extension):
    return bake_tables(extension)


def flat_tables(pkg, sigma_s_um: float):
    """Physical tables of a mirror-flat field (heights of 10⁻⁶ µm: no diffraction, only the
    specular lobe of width λ/(2πσs))."""
    import importlib

    procedural = importlib.import_module(pkg.__name__ + ".precompute.procedural")
    chebyshev = importlib.import_module(pkg.__name__ + ".precompute.chebyshev")
    texgrid = importlib.import_module(pkg.__name__ + ".precompute.texgrid")
    field = procedural.finger_nanostructure(64, 0.1, height_um=1e-6)
    return chebyshev.bake_chebyshev(field, max_L=2, grid=texgrid.TexelGrid.from_size(101), units="physical",
                                    sigma_s_um=sigma_s_um)


def schlick_glossy(bpy, f0: float):
    """A Glossy BSDF of roughness 0 whose colour is Schlick's R(θ) = F0 + (1 − F0)(1 − n·ωv)⁵."""
    material = node_material(bpy, "Glossy")
    tree = material.node_tree
    tree.nodes.clear()
    geometry = tree.nodes.new("ShaderNodeNewGeometry")
    cosine = tree.nodes.new("ShaderNodeVectorMath")
    cosine.operation = "DOT_PRODUCT"
    tree.links.new(geometry.outputs["Normal"], cosine.inputs[0])
    tree.links.new(geometry.outputs["Incoming"], cosine.inputs[1])
    one_minus = tree.nodes.new("ShaderNodeMath")
    one_minus.operation = "SUBTRACT"
    one_minus.inputs[0].default_value = 1.0
    tree.links.new(cosine.outputs["Value"], one_minus.inputs[1])
    power = tree.nodes.new("ShaderNodeMath")
    power.operation = "POWER"
    power.inputs[1].default_value = 5.0
    tree.links.new(one_minus.outputs[0], power.inputs[0])
    fresnel = tree.nodes.new("ShaderNodeMath")
    fresnel.operation = "MULTIPLY_ADD"
    fresnel.inputs[1].default_value = 1.0 - f0
    fresnel.inputs[2].default_value = f0
    tree.links.new(power.outputs[0], fresnel.inputs[0])
    glossy = tree.nodes.new("ShaderNodeBsdfAnisotropic" if "ShaderNodeBsdfAnisotropic" in dir(bpy.types)
                            else "ShaderNodeBsdfGlossy")
    glossy.distribution = "SHARP" if "SHARP" in [i.identifier for i in glossy.bl_rna.properties["distribution"]
                                                .enum_items] else "GGX"
    glossy.inputs["Roughness"].default_value = 0.0
    tree.links.new(fresnel.outputs[0], glossy.inputs["Color"])
    output = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(glossy.outputs[0], output.inputs["Surface"])
    return material


def luminance_against_glossy(bpy, pkg, tmp_path, f0: float, samples: int):
    """(skin Y, Schlick glossy Y, the pixels the glossy lights to over 5 % of its peak): the scene
    rendered with the plane's skin, then with :func:`schlick_glossy` of ``f0`` in its place."""
    scene = bpy.context.scene
    scene.cycles.samples = samples
    pkg.chebdiff_addon.shading.material_sync.sync_scene(scene)
    skin = render_pixels(bpy, tmp_path / "skin.exr")
    bpy.data.objects["Plane"].data.materials[0] = schlick_glossy(bpy, f0)
    glossy = render_pixels(bpy, tmp_path / "glossy.exr")
    weights = rec709_luminance()
    y_skin, y_glossy = skin @ weights, glossy @ weights
    return y_skin, y_glossy, y_glossy > 0.05 * y_glossy.max()


@pytest.mark.parametrize("sigma_s_um", [5.0, 20.0])
def test_a_flat_skin_reflects_like_a_fresnel_mirror(sigma_s_um, empty_scene, bpy_module, tmp_path):
    """A flat field under a large uniform area light shows R(θ)·Le: within 5 % of a Glossy BSDF of
    roughness 0 coloured by the same Schlick Fresnel, in the same scene (over the plane; each pixel
    carries the skin's sampling noise at 64 samples: 98 % of them within 15 %)."""
    bpy = bpy_module
    pkg = empty_scene
    f0 = 0.045
    material, _ = scene_without_sun(bpy, pkg, flat_tables(pkg, sigma_s_um), size=16)
    material.chebdiff.strength = 1.0
    material.chebdiff.f0 = f0
    silence_base(material)
    add_light(bpy, "AREA", (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), energy=4000.0, size=40.0)
    y_skin, y_glossy, seen = luminance_against_glossy(bpy, pkg, tmp_path, f0, samples=64)
    ratio = y_skin[seen] / y_glossy[seen]
    total = y_skin[seen].sum() / y_glossy[seen].sum()
    print(f"flat skin σs {sigma_s_um} µm: Y ratio to Schlick glossy {total:.4f} over the plane, "
          f"median {np.median(ratio):.4f}, "
          f"p5 {np.quantile(ratio, 0.05):.4f}, p95 {np.quantile(ratio, 0.95):.4f} over {seen.sum()} pixels; "
          f"glossy Y {y_glossy[seen].min():.4g}…{y_glossy[seen].max():.4g}")
    assert seen.sum() > 100
    assert abs(total - 1.0) <= 0.05
    assert np.quantile(np.abs(ratio - 1.0), 0.98) <= 0.15


def user_state(material) -> tuple[set, dict]:
    """(links touching a node the add-on does not own, every such node's input values)."""
    owned = {name for name in material.node_tree.nodes.keys() if name.startswith("chebdiff ")}
    user = {n.name for n in material.node_tree.nodes} - owned
    links = {(link.from_node.name, link.from_socket.identifier, link.to_node.name, link.to_socket.identifier)
             for link in material.node_tree.links if link.from_node.name in user or link.to_node.name in user}
    values = {}
    for node in material.node_tree.nodes:
        for socket in node.inputs:
            if hasattr(socket, "default_value") and (node.name in user or node.name == "chebdiff Base"):
                value = socket.default_value
                values[(node.name, socket.identifier)] = tuple(value) if hasattr(value, "__len__") else value
    return links, values


def add_user_nodes(material):
    """Noise → Color Ramp → the base's colour, Roughness 0.3 on the base, a Value into the group's Mask."""
    tree = material.node_tree
    noise = tree.nodes.new("ShaderNodeTexNoise")
    noise.name = "Scales"
    noise.inputs["Scale"].default_value = 7.5
    ramp = tree.nodes.new("ShaderNodeValToRGB")
    ramp.name = "Scale Colours"
    base = tree.nodes["chebdiff Base"]
    tree.links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
    tree.links.new(ramp.outputs["Color"], base.inputs["Base Color"])
    base.inputs["Roughness"].default_value = 0.3
    weight = tree.nodes.new("ShaderNodeValue")
    weight.name = "Diffraction Weight"
    weight.outputs[0].default_value = 0.8
    tree.links.new(weight.outputs[0], tree.nodes["chebdiff Diffraction"].inputs["Mask"])


def test_user_nodes_survive_every_rebuild(empty_scene, bpy_module, tables):
    """Re-bake, a change of L, OSL on and off, an engine switch and lights added and removed each
    rebuild the group's inside; the artist's nodes, links and values stay."""
    bpy = bpy_module
    pkg = empty_scene
    sync = pkg.chebdiff_addon.shading.material_sync.sync_scene
    material, _, _ = build_scene(bpy, pkg, tables, "CYCLES", size=8)
    add_user_nodes(material)
    before = user_state(material)
    assert len(before[0]) == 3 and before[1][("chebdiff Base", "Roughness")] == pytest.approx(0.3)
    scene = bpy.context.scene
    group = material.node_tree.nodes["chebdiff Diffraction"]
    light = {}

    def add_lamp():
        light["obj"] = add_light(bpy, "POINT", (1.0, 0.5, 2.0), shadow_soft_size=0.0)

    actions = [
        ("re-bake", lambda: pkg.chebdiff_addon.bake.bake_results.apply_tables(material, tables)),
        ("L 2", lambda: setattr(material.chebdiff, "L", 2)),
        ("OSL on", lambda: setattr(scene.cycles, "shading_system", True)),
        ("OSL off", lambda: setattr(scene.cycles, "shading_system", False)),
        ("EEVEE", lambda: setattr(scene.render, "engine", eevee_engine(bpy))),
        ("Cycles", lambda: setattr(scene.render, "engine", "CYCLES")),
        ("light added", add_lamp),
        ("light removed", lambda: bpy.data.objects.remove(light["obj"])),
    ]
    for name, action in actions:
        group.node_tree.nodes.new("NodeFrame").name = "Before"  # gone once the inside is rebuilt
        action()
        bpy.context.view_layer.update()
        sync(scene)
        assert "Before" not in group.node_tree.nodes, f"{name}: nothing was rebuilt"
        assert user_state(material) == before, f"{name} changed the artist's nodes"
        assert group.inputs["Mask"].is_linked, name


def test_add_diffraction_to_an_existing_material(empty_scene, bpy_module, tables, tmp_path):
    """"Add Diffraction to Material" keeps the material's own shader and adds the term to it."""
    bpy = bpy_module
    pkg = empty_scene
    material, _, _ = build_scene(bpy, pkg, tables, "CYCLES", size=8)
    term_alone = render_pixels(bpy, tmp_path / "term.exr")
    own = node_material(bpy, "Own")
    tree = own.node_tree
    principled = tree.nodes["Principled BSDF"]
    principled.inputs["Base Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    principled.inputs["Roughness"].default_value = 0.35
    for name in ("Specular IOR Level", "Specular"):
        if name in principled.inputs:
            principled.inputs[name].default_value = 0.0
    checker = tree.nodes.new("ShaderNodeTexChecker")
    tree.links.new(checker.outputs["Fac"], principled.inputs["Metallic"])
    plane = bpy.data.objects["Plane"]
    plane.data.materials[0] = own
    bpy.context.view_layer.objects.active = plane
    before = {(link.from_node.name, link.to_node.name, link.to_socket.identifier) for link in tree.links}
    assert bpy.ops.chebdiff.add_to_material(material=own.name, bake=False) == {"FINISHED"}
    pkg.chebdiff_addon.bake.bake_results.apply_tables(own, tables)
    own.chebdiff.strength, own.chebdiff.f0 = material.chebdiff.strength, material.chebdiff.f0
    own.chebdiff.orientation_deg, own.chebdiff.L = material.chebdiff.orientation_deg, material.chebdiff.L
    after = {(link.from_node.name, link.to_node.name, link.to_socket.identifier) for link in tree.links}
    assert {("Checker Texture", "Principled BSDF", "Metallic")} <= after
    assert before - after == {("Principled BSDF", "Material Output", "Surface")}  # now through the Add Shader
    assert principled.inputs["Roughness"].default_value == pytest.approx(0.35)
    added = render_pixels(bpy, tmp_path / "added.exr")
    assert term_alone.max() > 0.05
    np.testing.assert_allclose(added, term_alone, rtol=1e-4, atol=1e-5)  # a black base adds nothing


def test_two_materials_share_one_table_set(empty_scene, bpy_module, tables, tmp_path):
    """A duplicated material uses the same tables and the same group until its settings differ;
    then it gets its own group and the original renders as before."""
    bpy = bpy_module
    pkg = empty_scene
    skin = pkg.chebdiff_addon.shading.skin_material
    material, _, _ = build_scene(bpy, pkg, tables, "CYCLES", size=8)
    original = render_pixels(bpy, tmp_path / "original.exr")
    copy = material.copy()
    plane = bpy.data.objects["Plane"]
    twin = plane.copy()
    twin.data = plane.data.copy()
    twin.data.materials[0] = copy
    twin.location.z = -50.0  # out of view
    bpy.context.scene.collection.objects.link(twin)
    bpy.context.view_layer.update()
    pkg.chebdiff_addon.shading.material_sync.sync_scene(bpy.context.scene)
    assert skin.group_node(copy).node_tree == skin.group_node(material).node_tree
    records = pkg.chebdiff_addon.shading.table_images.tables_record
    assert records(copy) == records(material)
    copy.chebdiff.L = 2
    assert skin.group_node(copy).node_tree != skin.group_node(material).node_tree
    np.testing.assert_array_equal(render_pixels(bpy, tmp_path / "again.exr"), original)
    plane.data.materials[0] = copy
    fewer = render_pixels(bpy, tmp_path / "copy.exr")
    assert fewer.max() > 0 and not np.array_equal(fewer, original)


@pytest.mark.every_version
def test_a_file_without_the_choice_density_gets_it_from_its_own_tables(empty_scene, bpy_module, tables, tmp_path):
    """A file saved when the BRDF density image had no light-choice channel (G = 0, a record without
    ``choice_density``) gets the channel when it is opened: G is the specification's coarse
    density of the material's own tables (``importance.build(...).choice``), R the exact one as
    before, and the record says so."""
    import importlib

    bpy = bpy_module
    pkg = empty_scene
    importance = importlib.import_module(pkg.__name__ + ".precompute.importance")
    table_images = pkg.chebdiff_addon.shading.table_images
    material, _, _ = build_scene(bpy, pkg, tables, "CYCLES", size=8)
    record = table_images.tables_record(material)
    pdf_name = record["sampling_images"]["pdf"]

    def pdf_pixels():
        image = bpy.data.images[pdf_name]
        flat = np.empty(image.size[0] * image.size[1] * 4, dtype=np.float32)
        image.pixels.foreach_get(flat)
        return flat.reshape(image.size[1], image.size[0], 4)

    fresh = pdf_pixels()
    expected = importance.build(table_images.read_tables(material))
    np.testing.assert_allclose(fresh[..., 0], expected.pdf, rtol=1e-6)
    np.testing.assert_allclose(fresh[..., 1], expected.choice, rtol=1e-6)
    old = fresh.copy()
    old[..., 1] = 0.0
    bpy.data.images[pdf_name].pixels.foreach_set(old.ravel())
    bpy.data.images[pdf_name].pack()
    del record["sampling"]["choice_density"]
    text = json.dumps(record)
    material[pkg.chebdiff_addon.contract.TABLES_PROPERTY] = text
    bpy.data.images[record["images"][0]][pkg.chebdiff_addon.contract.TABLES_PROPERTY] = text
    path = tmp_path / "older.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    name = material.name
    bpy.ops.wm.open_mainfile(filepath=str(path))
    opened = pdf_pixels()
    np.testing.assert_allclose(opened[..., 0], fresh[..., 0], rtol=1e-6)
    np.testing.assert_allclose(opened[..., 1], fresh[..., 1], rtol=1e-6)
    assert table_images.tables_record(bpy.data.materials[name])["sampling"]["choice_density"] is True


def test_the_mask_blends_the_diffraction_off(empty_scene, bpy_module, tables, tmp_path):
    """Mask = (x > 0) over the plane: no diffraction where it is 0, the full term where it is 1."""
    bpy = bpy_module
    pkg = empty_scene
    size = 32
    material, _, _ = build_scene(bpy, pkg, tables, "CYCLES", size=size)
    full = render_pixels(bpy, tmp_path / "full.exr")
    tree = material.node_tree
    coordinates = tree.nodes.new("ShaderNodeTexCoord")
    separate = tree.nodes.new("ShaderNodeSeparateXYZ")
    positive = tree.nodes.new("ShaderNodeMath")
    positive.operation = "GREATER_THAN"
    positive.inputs[1].default_value = 0.0
    tree.links.new(coordinates.outputs["Object"], separate.inputs[0])
    tree.links.new(separate.outputs["X"], positive.inputs[0])
    tree.links.new(positive.outputs[0], tree.nodes["chebdiff Diffraction"].inputs["Mask"])
    masked = render_pixels(bpy, tmp_path / "masked.exr")
    from test_material_render import pixel_geometry

    points, _, _, hit = pixel_geometry(size)
    spacing = np.abs(np.diff(points[..., 0], axis=1)).max()
    off, on = hit & (points[..., 0] < -spacing), hit & (points[..., 0] > spacing)
    print(f"mask: {off.sum()} pixels off (max {masked[off].max():.3g}), {on.sum()} on; full max {full.max():.3g}")
    assert full[off].max() > 0.01 and full[on].max() > 0.01  # the term is there on both sides
    assert masked[off].max() == 0.0
    np.testing.assert_allclose(masked[on], full[on], rtol=1e-5, atol=1e-7)


def test_rotated_uv_islands_are_warned_about(empty_scene, bpy_module):
    """A grid unwrapped in one piece orients the structure consistently; Smart UV Project on a
    sphere (islands at many angles) turns it across its seams, and the check says so."""
    bpy = bpy_module
    uv_check = empty_scene.chebdiff_addon.ui.uv_check
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=12, y_subdivisions=12, size=2.0)
    grid = bpy.context.active_object
    assert uv_check.check_object(grid) == 0.0
    assert uv_check.warning(grid) == ""
    bpy.ops.mesh.primitive_uv_sphere_add(segments=24, ring_count=12)
    sphere = bpy.context.active_object
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    bpy.ops.uv.smart_project(angle_limit=math.radians(30.0))
    bpy.ops.object.mode_set(mode="OBJECT")
    share = uv_check.check_object(sphere)
    print(f"smart-projected sphere: the tangent turns across {share:.1%} of the interior edges")
    assert share > uv_check.WARN_SHARE
    assert "rotated" in uv_check.warning(sphere)


@pytest.mark.every_version
@pytest.mark.parametrize("osl", [False, True], ids=["nodes", "osl"])
@pytest.mark.parametrize("height_r", [1.2, 2.0, 10.0], ids=["1.2r", "2r", "10r"])
def test_a_flat_skin_reflects_a_sphere_light_like_a_fresnel_mirror(height_r, osl, empty_scene, bpy_module,
                                                                      tmp_path):
    """A sphere light of radius r whose centre is 1.2 r, 2 r or 10 r above the plane, in the mirror
    direction: the flat skin's reflection of it is within 3 % of the Schlick-coloured Glossy BSDF's
    (its radiance P/(4π²r²) however near the light is)."""
    bpy = bpy_module
    pkg = empty_scene
    f0, radius = 0.045, 0.3
    material, camera = scene_without_sun(bpy, pkg, flat_tables(pkg, 20.0), osl=osl, size=32)
    camera.data.lens = 50.0
    material.chebdiff.strength = 1.0
    material.chebdiff.f0 = f0
    silence_base(material)
    theta = math.radians(25.0)  # the camera's, from test_material_render.camera_pose
    # Across the normal from the camera, so that the mirror shows the light at the plane's centre.
    centre = height_r * radius / math.cos(theta) * np.array([math.sin(theta), 0.0, math.cos(theta)])
    light = add_light(bpy, "POINT", tuple(centre), energy=100.0 * height_r**2, shadow_soft_size=radius)
    light.visible_camera = False
    y_skin, y_glossy, seen = luminance_against_glossy(bpy, pkg, tmp_path, f0, samples=256)
    total = y_skin[seen].sum() / y_glossy[seen].sum()
    print(f"sphere light at {height_r} r/{'osl' if osl else 'nodes'}: Y ratio to Schlick glossy {total:.4f} over "
          f"{seen.sum()} pixels")
    assert seen.sum() >= 10
    assert abs(total - 1.0) <= 0.03


@pytest.mark.parametrize("engine", ["nodes", "osl", "eevee"])
def test_no_fireflies_under_a_white_world(engine, empty_scene, bpy_module, tmp_path):
    """A skin as created (a mirror-flat field: the narrowest lobe the BRDF's sampling images must
    find) under a uniform white world of radiance 1: at 16 samples and at 256 no pixel exceeds 1
    (nothing here can be brighter than the world; a rare huge draw shows up as more samples are
    taken) and the 99.9th percentile at 16 stays within 3× the converged render's."""
    bpy = bpy_module
    pkg = empty_scene
    material, _ = scene_without_sun(bpy, pkg, flat_tables(pkg, 20.0), osl=engine == "osl", size=32)
    material.chebdiff.strength = 1.0
    scene = bpy.context.scene
    if engine == "eevee":
        scene.render.engine = eevee_engine(bpy)
        scene.eevee.use_shadows = False  # no light casts one; on llvmpipe its shadow maps cost ≈ 1.5 s a sample
    scene.world.node_tree.nodes["Background"].inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    pkg.chebdiff_addon.shading.material_sync.sync_scene(scene)
    weights = rec709_luminance()

    def render(samples: int, name: str):
        if engine == "eevee":
            scene.eevee.taa_render_samples = samples
        else:
            scene.cycles.samples = samples
        return render_pixels(bpy, tmp_path / f"{name}.exr") @ weights

    quick, converged = render(16, "quick"), render(256, "converged")
    print(f"white world/{engine}: 16 samples max {quick.max():.3f}, p99.9 {np.quantile(quick, 0.999):.3f}; "
          f"converged p99.9 {np.quantile(converged, 0.999):.3f}, mean {converged.mean():.4f}")
    assert np.isfinite(quick).all() and quick.max() <= 1.0 and converged.max() <= 1.0
    assert np.quantile(quick, 0.999) <= 3.0 * np.quantile(converged, 0.999)
