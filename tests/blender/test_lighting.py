"""The diffraction term lit by the scene as a material is: every light, its shape, shadows, the world.

Real Cycles and EEVEE renders of the plane of ``test_material_render`` against NumPy
references of docs/MODEL.md §6: ``Tables.evaluate`` times each light's irradiance computed here
from Blender's light conventions, or its integral over the light's exact shape (stratified
quadrature, no importance sampling). Lights of visible size and the world are integrated by
sampling, so their renders use many samples and compare luminance (the gamut map acts per
render sample, so noisy saturated colours converge slightly desaturated).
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
    STRENGTH,
    SUN_THETA_DEG,
    bake_tables,
    build_scene,
    compare,
    diffraction_tree,
    eevee_engine,
    into_gamut,
    node_material,
    pixel_geometry,
    rec709,
    rec709_luminance,
    render_pixels,
    silence_base,
    to_pixels,
)

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def tables(extension):
    return bake_tables(extension)


def light_names(material) -> list[str]:
    return sorted(n.name[: -len(" Energy")] for n in diffraction_tree(material).nodes if n.name.endswith(" Energy"))


def add_light(bpy, kind: str, location=(0.0, 0.0, 3.0), rotation=(0.0, 0.0, 0.0), update: bool = True, **settings):
    """A light object in the scene; ``update`` the view layer (which rebuilds the materials' lights) at once."""
    data = bpy.data.lights.new(f"{kind.title()} Light", kind)
    for key, value in settings.items():
        if key == "exposure" and not hasattr(data, key):
            continue  # Blender 4.2 lights have no exposure
        setattr(data, key, value)
    obj = bpy.data.objects.new(data.name, data)
    obj.location, obj.rotation_euler = location, rotation
    bpy.context.scene.collection.objects.link(obj)
    if update:
        bpy.context.view_layer.update()
    return obj


def scene_without_sun(bpy, pkg, tables, engine="CYCLES", osl=False, size=16):
    material, camera, sun = build_scene(bpy, pkg, tables, engine, osl=osl, size=size)
    bpy.data.objects.remove(sun)
    bpy.context.view_layer.update()
    return material, camera


def geometry(size):
    points, frame, view, hit = pixel_geometry(size)
    return points.reshape(-1, 3), frame.reshape(-1, 3, 3), view.reshape(-1, 3), hit


def luminance_error(actual, expected, hit) -> tuple[float, float]:
    """(p95 of |ΔY| over the plane relative to the reference's 99.5th-percentile Y, total Y ratio)."""
    weights = rec709_luminance()
    ya, ye = actual[hit] @ weights, expected[hit] @ weights
    return float(np.quantile(np.abs(ya - ye), 0.95) / np.quantile(ye, 0.995)), float(ya.sum() / ye.sum())


# --------------------------------------------------------------------------- every light, automatically

def test_every_render_light_is_used_and_follows_the_scene(empty_scene, bpy_module, tables):
    bpy = bpy_module
    pkg = empty_scene
    material, _, sun = build_scene(bpy, pkg, tables, "CYCLES", size=8)
    point = add_light(bpy, "POINT", (1.0, 0.0, 2.0), shadow_soft_size=0.0)
    add_light(bpy, "SPOT", (0.0, 1.0, 2.0), spot_size=0.8)
    add_light(bpy, "AREA", (0.0, -1.0, 2.0), shape="DISK", size=0.5)
    add_light(bpy, "AREA", (-1.0, 0.0, 2.0), shape="RECTANGLE", size=0.5, size_y=0.2)
    assert light_names(material) == [f"Light {k}" for k in range(5)]
    bpy.data.objects.remove(point)
    bpy.context.view_layer.update()
    assert len(light_names(material)) == 4
    sun.hide_render = True
    bpy.context.view_layer.update()
    assert len(light_names(material)) == 3
    hidden = bpy.data.collections.new("Hidden")
    bpy.context.scene.collection.children.link(hidden)
    lamp = add_light(bpy, "POINT", (2.0, 2.0, 2.0))
    bpy.context.scene.collection.objects.unlink(lamp)
    hidden.objects.link(lamp)
    bpy.context.view_layer.layer_collection.children["Hidden"].exclude = True
    bpy.context.view_layer.update()
    assert len(light_names(material)) == 3
    spot = next(o for o in bpy.data.objects if o.name.startswith("Spot"))
    spot.data.type = "AREA"
    bpy.context.view_layer.update()
    groups = {n.node_tree.name for n in diffraction_tree(material).nodes if n.name.startswith("Light")
              and n.bl_idname == "ShaderNodeGroup"}
    assert groups == {"chebdiff Area Light"}, groups
    # Beyond the limit the brightest at the object are used, and the material says how many are left out.
    skin = pkg.chebdiff_addon.shading.skin_material
    limit = pkg.chebdiff_addon.contract.MAX_LIGHTS
    for k in range(limit):
        add_light(bpy, "POINT", (0.2 * k, 0.0, 2.0), energy=100.0)
    dim = add_light(bpy, "POINT", (0.0, 0.0, 50.0), energy=1e-3)
    kept, left_out = skin.light_layouts(bpy.context.scene, material)
    assert len(kept) == limit and left_out == 3 + 1 and dim not in [obj for obj, _ in kept]
    assert len(light_names(material)) == limit


# --------------------------------------------------------------------------- light by light

def irradiance_of(obj, points) -> np.ndarray:
    """E⊥ at the points by Blender's conventions, computed here: sun S; point P/(4π d²); spot × the
    smoothstep cone; area P cos θl / (π d²) (a small light); times 2^exposure × specular factor."""
    light = obj.data
    scale = light.energy * 2.0 ** getattr(light, "exposure", 0.0) * light.specular_factor
    m = np.array(obj.matrix_world)
    if light.type == "SUN":
        return np.full(len(points), scale)
    to_light = m[:3, 3] - points
    d2 = (to_light**2).sum(-1)
    if light.type == "AREA":
        emit = -m[:3, 2] / np.linalg.norm(m[:3, 2])
        cos_l = np.clip(-(to_light / np.sqrt(d2)[:, None]) @ emit, 0.0, None)
        return scale * cos_l / (math.pi * d2)
    irradiance = scale / (4.0 * math.pi * d2)
    return irradiance * spot_cone(obj, points) if light.type == "SPOT" else irradiance


def spot_cone(obj, points) -> np.ndarray:
    """A spot light's cone factor at the points: 1 inside, the smoothstep across its blend, 0 outside."""
    m = np.array(obj.matrix_world)
    to_light = m[:3, 3] - points
    z = (-to_light / np.linalg.norm(to_light, axis=-1, keepdims=True)) @ (-m[:3, 2] / np.linalg.norm(m[:3, 2]))
    cos_half = math.cos(obj.data.spot_size / 2)
    ramp = np.clip((z - cos_half) / ((1 - cos_half) * obj.data.spot_blend), 0.0, 1.0)
    return ramp * ramp * (3 - 2 * ramp)


def direction_to(obj, points) -> np.ndarray:
    m = np.array(obj.matrix_world)
    if obj.data.type == "SUN":
        return np.broadcast_to(m[:3, 2] / np.linalg.norm(m[:3, 2]), points.shape)
    d = m[:3, 3] - points
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


POINT_LIKE = {
    "point": ("POINT", (0.7, -0.3, 1.6), (0.0, 0.0, 0.0), {"energy": 40.0, "shadow_soft_size": 0.0}),
    "spot": ("SPOT", (0.3, -0.2, 1.8), (0.35, -0.2, 0.0), {"energy": 40.0, "shadow_soft_size": 0.0,
                                                          "spot_size": math.radians(40.0), "spot_blend": 0.6}),
    "sun": ("SUN", (0.0, 0.0, 2.0), (0.0, math.radians(30.0), 0.3), {"energy": 1.5, "angle": 0.0}),
    "area": ("AREA", (0.4, 0.3, 1.9), (0.3, 0.2, 0.1), {"energy": 40.0, "size": 0.002}),
    # Low and turned 80° from facing the plane: the plane sees it nearly edge-on (cos θl ≤ 0.17 under it).
    "area-edge-on": ("AREA", (0.0, 0.0, 0.6), (math.radians(80.0), 0.0, 0.0), {"energy": 400.0, "size": 0.002}),
}


def add_point_like_lights(bpy) -> None:
    """The point, spot, sun and area light of :data:`POINT_LIKE`, with one rebuild of the materials' lights."""
    for case in ("point", "spot", "sun", "area"):
        kind, location, rotation, settings = POINT_LIKE[case]
        add_light(bpy, kind, location, rotation, update=False, **settings)
    bpy.context.view_layer.update()


@pytest.mark.every_version
@pytest.mark.parametrize("osl", [False, True], ids=["nodes", "osl"])
@pytest.mark.parametrize("case", sorted(POINT_LIKE))
def test_point_like_lights_match_the_specification(case, osl, empty_scene, bpy_module, tables, tmp_path):
    """Each light type at its centre: cone, units, colour, exposure and specular factor, pixel for pixel
    (the spot's image holds pixels inside, across and outside its cone; an area light seen nearly edge-on)."""
    bpy = bpy_module
    material, _ = scene_without_sun(bpy, empty_scene, tables, osl=osl, size=32)
    kind, location, rotation, settings = POINT_LIKE[case]
    light = add_light(bpy, kind, location, rotation, color=(1.0, 0.6, 0.3), exposure=0.5, specular_factor=0.8,
                      **settings)
    silence_base(material)
    pixels = render_pixels(bpy, tmp_path / f"{case}.exr")
    points, frame, view, hit = geometry(32)
    if kind == "SPOT":
        cone = spot_cone(light, points)[hit.ravel()]
        assert min((cone == 1.0).sum(), ((cone > 0.0) & (cone < 1.0)).sum(), (cone == 0.0).sum()) >= 5, cone
    xyz = tables.evaluate(np.einsum("kij,kj->ki", frame, direction_to(light, points)), view, L_USED, 0.04)
    expected = to_pixels([((xyz * irradiance_of(light, points)[:, None]).reshape(hit.shape + (3,)),
                           (1.0, 0.6, 0.3))], hit)
    result = compare(pixels, expected)
    print(f"{case} light/{'osl' if osl else 'nodes'}: {result}")
    assert result["peak"] > 0.01 and result["ok"], result


@pytest.mark.every_version
@pytest.mark.parametrize("osl", [False, True], ids=["nodes", "osl"])
def test_sampled_lights_converge_to_every_light(osl, empty_scene, bpy_module, tables, tmp_path):
    """Light Sampling "Sampled": each render sample evaluates some of four point-like lights (nodes:
    their terms behind Mix Shaders whose factors are exactly 0 or 1; OSL: inside choice scripts'
    branches), the one of the pool weighted by 1/probability; over many samples the render converges
    to the "Every Light" render, which is exact in one sample."""
    bpy = bpy_module
    pkg = empty_scene
    material, _ = scene_without_sun(bpy, pkg, tables, osl=osl, size=16)
    silence_base(material)
    scene = bpy.context.scene
    add_point_like_lights(bpy)
    pkg.chebdiff_addon.shading.material_sync.sync_scene(scene)
    every = render_pixels(bpy, tmp_path / "every.exr")
    material.chebdiff.light_sampling = "SAMPLED"
    pkg.chebdiff_addon.shading.material_sync.sync_scene(scene)
    tree = diffraction_tree(material)
    if osl:
        gates = [n for n in tree.nodes if n.label.endswith(" Choice") and n.inputs["RGB"].is_linked]
    else:
        gates = [n for n in tree.nodes if n.bl_idname == "ShaderNodeMixShader"
                 and n.inputs[0].is_linked and n.inputs[2].is_linked and not n.inputs[1].is_linked]
    assert len(gates) == 4
    scene.cycles.samples = 1
    one_sample = render_pixels(bpy, tmp_path / "one-sample.exr")
    scene.cycles.samples = 1024
    converged = render_pixels(bpy, tmp_path / "one.exr")
    _, _, _, hit = geometry(16)
    weights = rec709_luminance()
    y_every, y_one = every[hit] @ weights, converged[hit] @ weights
    error = np.quantile(np.abs(y_one - y_every), 0.95) / np.quantile(y_every, 0.995)
    ratio = y_one.sum() / y_every.sum()
    print(f"sampled lights ({'osl' if osl else 'nodes'}): p95 |ΔY| {error:.2%} of p99.5, total ratio "
          f"{ratio:.4f}; one sample: total ratio {(one_sample[hit] @ weights).sum() / y_every.sum():.3f}")
    assert not np.allclose(one_sample, every, rtol=1e-3, atol=1e-6)  # one sample leaves lights out
    assert np.isfinite(converged).all() and abs(ratio - 1) <= 0.02 and error <= 0.03


#: A script in light k's chain that leaves a message when OSL runs it, and one after the chains whose
#: colour is how many of those messages it finds: the number of light chains run per shading sample.
#: (max(In, −1e30) rather than In: OSL bypasses a layer that only copies an input to an output, and
#: reading In inside the condition runs the chains before the messages are looked up.)
LIGHT_PROBE = """shader chebdiff_light_probe(color In = color(0.0), int Index = 0, output color Out = color(0.0))
{
    setmessage(format("chebdiff_probe_%d", Index), 1.0);
    Out = max(In, color(-1e30));
}
"""
COUNT_PROBE = """shader chebdiff_count_probe(color In = color(0.0), int Lights = 0, output color Out = color(0.0))
{
    float runs = 0.0;
    if (In[1] > -1e30) {
        for (int k = 0; k < Lights; k++) {
            float ran = 0.0;
            if (getmessage(format("chebdiff_probe_%d", k), ran))
                runs += ran;
        }
    }
    Out = color(runs);
}
"""


def insert_probe(bpy, tree, socket, source: str, **values) -> None:
    """The script ``source`` between the input ``socket`` and its link, with these input values."""
    import cycles.osl

    name = source.split("(")[0].split()[-1]
    text = bpy.data.texts.get(name) or bpy.data.texts.new(name)
    text.from_string(source)
    probe = tree.nodes.new("ShaderNodeScript")
    probe.mode, probe.script = "INTERNAL", text
    assert cycles.osl.update_script_node(probe, lambda *_: None)
    for key, value in values.items():
        probe.inputs[key].default_value = value
    tree.links.new(socket.links[0].from_socket, probe.inputs["In"])
    tree.links.new(probe.outputs["Out"], socket)


def chains_per_sample(ext, tables, lights, points, frame, view) -> np.ndarray:
    """How many light chains *Sampled* runs per shading sample by ``precompute.light_sampling``: the
    lights always evaluated, and one of the others if there are any."""
    ls = ext.precompute.light_sampling
    sampling = ext.precompute.importance.build(tables)
    estimates = []
    for obj in lights:
        light = obj.data
        power = light.energy * 2.0 ** getattr(light, "exposure", 0.0) * light.specular_factor
        local = np.einsum("kij,kj->ki", frame, direction_to(obj, points))
        d2 = ((np.array(obj.matrix_world)[:3, 3] - points) ** 2).sum(-1)
        estimates.append(ls.choice_estimate(power, light.type, d2, np.asarray(light.color) @ rec709_luminance(),
                                            ls.choice_density(sampling, local, view)))
    always, _ = ls.light_choice(np.stack(estimates, axis=-1))
    return always.sum(axis=-1) + (~always).any(axis=-1)


@pytest.mark.every_version
def test_sampled_lights_run_only_their_chains_with_osl(empty_scene, bpy_module, extension, tables, tmp_path):
    """With OSL and *Sampled* light sampling, the scripts of the lights the specification evaluates
    run per shading sample and no others: a probe script in each light's chain, before its choice
    script, leaves a message when OSL runs it, and the term's colour is replaced by the number of
    messages found after the choice (4 if every chain ran)."""
    bpy = bpy_module
    pkg = empty_scene
    material, _ = scene_without_sun(bpy, pkg, tables, osl=True, size=8)
    silence_base(material)
    scene = bpy.context.scene
    add_point_like_lights(bpy)
    scene.cycles.samples = 4
    material.chebdiff.light_sampling = "SAMPLED"
    pkg.chebdiff_addon.shading.material_sync.sync_scene(scene)
    tree = diffraction_tree(material)
    choices = [n for n in tree.nodes if n.label.endswith(" Choice")]
    assert len(choices) == 4
    for k, choice in enumerate(choices):
        insert_probe(bpy, tree, choice.inputs["RGB"], LIGHT_PROBE, Index=k)
    emission = next(link.to_node for link in choices[-1].outputs["Sum"].links
                    if link.to_node.bl_idname == "ShaderNodeEmission")
    insert_probe(bpy, tree, emission.inputs["Color"], COUNT_PROBE, Lights=4)
    points, frame, view, hit = geometry(8)
    lights = sorted((o for o in scene.objects if o.type == "LIGHT"), key=lambda o: o.name)
    expected = chains_per_sample(extension, tables, lights, points, frame, view).reshape(hit.shape)[hit]
    runs = render_pixels(bpy, tmp_path / "runs.exr")[hit][:, 0]
    print(f"light chains run per shading sample, Sampled with OSL: {np.unique(runs.round(4))}, mean "
          f"{runs.mean():.2f}; by the specification at the pixel centres: mean {expected.mean():.2f}")
    # A pixel's four samples may fall on both sides of a light's threshold: its mean lies between.
    assert expected.mean() < 3.0 and abs(runs.mean() - expected.mean()) < 0.2
    assert (np.abs(runs - expected) < 0.5).mean() >= 0.9


def shaped_reference(tables, light, points, frame, view, n=96):
    """∫ L_e (f cos θi) dω over the light's exact shape (stratified points; a cone by equal solid angle)."""
    m = np.array(light.matrix_world)
    data = light.data
    total = np.zeros(points.shape)
    grid = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    if data.type == "AREA":
        axis_u, axis_v = m[:3, 0] / np.linalg.norm(m[:3, 0]), m[:3, 1] / np.linalg.norm(m[:3, 1])
        emit = -m[:3, 2] / np.linalg.norm(m[:3, 2])
        sx, sy = data.size, data.size_y if data.shape in ("RECTANGLE", "ELLIPSE") else data.size
        radiance = data.energy / (math.pi * sx * sy)
        for s in grid:
            for t in grid:
                q = m[:3, 3] + 0.5 * sx * s * axis_u + 0.5 * sy * t * axis_v
                d = q - points
                dist = np.linalg.norm(d, axis=-1)
                d = d / dist[:, None]
                solid = np.clip(-(d @ emit), 0, None) * sx * sy / n**2 / dist**2
                total += tables.evaluate(np.einsum("kij,kj->ki", frame, d), view, L_USED, 0.04) \
                    * (radiance * solid)[:, None]
        return total
    if data.type == "SUN":
        axis = np.broadcast_to(m[:3, 2] / np.linalg.norm(m[:3, 2]), points.shape)
        half = np.full(len(points), data.angle / 2)
        radiance = data.energy / (math.pi * math.sin(data.angle / 2) ** 2)
    else:
        to = m[:3, 3] - points
        dist = np.linalg.norm(to, axis=-1)
        axis = to / dist[:, None]
        half = np.arcsin(data.shadow_soft_size / dist)
        radiance = data.energy / (4 * math.pi**2 * data.shadow_soft_size**2)
    helper = np.where(np.abs(axis[:, :1]) > 0.9, [0.0, 1.0, 0.0], [1.0, 0.0, 0.0])
    p = np.cross(axis, helper)
    p /= np.linalg.norm(p, axis=-1, keepdims=True)
    q = np.cross(axis, p)
    for i in range(n // 2):
        cos_t = 1 - (i + 0.5) / (n // 2) * (1 - np.cos(half))
        sin_t = np.sqrt(1 - cos_t**2)
        for j in range(n):
            phi = 2 * math.pi * (j + 0.5) / n
            d = cos_t[:, None] * axis + (sin_t * math.cos(phi))[:, None] * p + (sin_t * math.sin(phi))[:, None] * q
            total += tables.evaluate(np.einsum("kij,kj->ki", frame, d), view, L_USED, 0.04)
    return total * (radiance * 2 * math.pi * (1 - np.cos(half)) / (n * (n // 2)))[:, None]


SHAPED = {
    "area": ("AREA", (1.0, 0.3, 1.8), (0.4, 0.6, 0.2), {"energy": 150.0, "shape": "RECTANGLE", "size": 1.2,
                                                        "size_y": 0.8}),
    "sun": ("SUN", (0.0, 0.0, 2.0), (0.0, math.radians(28.0), 0.3), {"energy": 1.5, "angle": math.radians(5.0)}),
    "sphere": ("POINT", (0.8, -0.2, 1.5), (0.0, 0.0, 0.0), {"energy": 60.0, "shadow_soft_size": 0.25}),
}


@pytest.mark.parametrize("osl", [False, True], ids=["nodes", "osl"])
@pytest.mark.parametrize("case", sorted(SHAPED))
def test_lights_of_visible_size_converge_to_their_integral(case, osl, empty_scene, bpy_module, tables, tmp_path):
    """A large tilted area light, a 5° sun, a 25 cm sphere: p95 of |ΔY| ≤ 3 % of p99.5 after 1024 samples."""
    bpy = bpy_module
    size = 16
    material, _ = scene_without_sun(bpy, empty_scene, tables, osl=osl, size=size)
    kind, location, rotation, settings = SHAPED[case]
    light = add_light(bpy, kind, location, rotation, **settings)
    material.chebdiff.soft_samples = 2
    silence_base(material)
    scene = bpy.context.scene
    scene.cycles.samples = 1024
    assert any(n.name == "BRDF Draw 0" for n in diffraction_tree(material).nodes), "not integrated over its shape"
    pixels = render_pixels(bpy, tmp_path / f"{case}.exr")
    points, frame, view, hit = geometry(size)
    expected = to_pixels([(shaped_reference(tables, light, points, frame, view).reshape(hit.shape + (3,)),
                           (1.0, 1.0, 1.0))], hit)
    error, ratio = luminance_error(pixels, expected, hit)
    print(f"{case}/{'osl' if osl else 'nodes'}: p95 |ΔY| {error:.2%} of p99.5 after 1024 samples, "
          f"total Y ratio {ratio:.4f}")
    assert error <= 0.03 and abs(ratio - 1) <= 0.02


@pytest.mark.parametrize("osl", [False, True], ids=["nodes", "osl"])
def test_sampled_lights_of_visible_size_and_the_world(osl, empty_scene, bpy_module, tables, tmp_path):
    """Sampled light sampling where the lights are integrated over their shape and the world is seen
    behind them (a large area light in the mirror direction, as bright as the uniform world, and a
    sphere): after 1024 samples it agrees with Every Light, so the world stays hidden behind the
    lights not evaluated (seen through the area light, it would double the highlight)."""
    bpy = bpy_module
    pkg = empty_scene
    material, _ = scene_without_sun(bpy, pkg, tables, osl=osl, size=12)
    scene = bpy.context.scene
    scene.world.node_tree.nodes["Background"].inputs["Color"].default_value = (5.0, 5.0, 5.0, 1.0)
    theta = math.radians(SUN_THETA_DEG)
    add_light(bpy, "AREA", (2.0 * math.sin(theta), 0.0, 2.0 * math.cos(theta)), (0.0, theta, 0.0),
              size=4.0, energy=5.0 * math.pi * 16.0)  # radiance P/(πA) = 5, over much of the lobe
    kind, location, rotation, settings = SHAPED["sphere"]
    add_light(bpy, kind, location, rotation, **settings)
    material.chebdiff.soft_samples = 2
    silence_base(material)
    scene.cycles.samples = 1024
    renders = {}
    for mode in ("ALL", "SAMPLED"):
        material.chebdiff.light_sampling = mode
        pkg.chebdiff_addon.shading.skin_material.refresh(material, scene)
        assert any(n.name == "BRDF Draw 0" for n in diffraction_tree(material).nodes)
        renders[mode] = render_pixels(bpy, tmp_path / f"{mode}.exr")
    _, _, _, hit = geometry(12)
    error, ratio = luminance_error(renders["SAMPLED"], renders["ALL"], hit)
    print(f"sampled lights, shapes and world ({'osl' if osl else 'nodes'}): p95 |ΔY| {error:.2%} of p99.5, "
          f"total ratio {ratio:.4f}")
    assert np.isfinite(renders["SAMPLED"]).all() and abs(ratio - 1) <= 0.02 and error <= 0.03


# --------------------------------------------------------------------------- the world

def equirect_lookup(image: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Blender's Environment Texture (equirectangular, Linear) at unit directions: bilinear, wrapping in u."""
    height, width = image.shape[:2]
    u = 0.5 - np.arctan2(directions[..., 1], directions[..., 0]) / (2 * math.pi)
    v = np.arctan2(directions[..., 2], np.hypot(directions[..., 0], directions[..., 1])) / math.pi + 0.5
    x, y = u * width - 0.5, np.clip(v * height - 0.5, 0, height - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    xa, xb = x0 % width, (x0 + 1) % width
    ya, yb = np.clip(y0, 0, height - 1), np.clip(y0 + 1, 0, height - 1)
    return ((image[ya, xa] * (1 - fx) + image[ya, xb] * fx) * (1 - fy)
            + (image[yb, xa] * (1 - fx) + image[yb, xb] * fx) * fy)


def world_reference(tables, radiance_of, frame, view, n: int = 400):
    """Linear Rec.709 per point: Σ over (u, v) cells (uniform in the tables' texture coordinate: fine at
    the mirror direction) of L_world(ωi) (f cos θi) / cos θi du dv, docs/MODEL.md §6 with du dv = cos θi dωi;
    the term's XYZ is converted to RGB before it meets the world's RGB radiance."""
    grid = tables.grid
    s = (np.arange(n) + 0.5) / n
    x = s * grid.size - 0.5
    r = (x - grid.half_count) / grid.half_count
    u = grid.extent * np.sign(r) * np.abs(r) ** grid.exponent
    du = grid.extent * grid.exponent * np.abs(r) ** (grid.exponent - 1) / grid.half_count * grid.size / n
    U, V = np.meshgrid(u, u)
    W = np.outer(du, du)
    out = []
    for k in range(len(view)):
        wx, wy = -U - view[k, 0], -V - view[k, 1]
        z2 = 1 - wx**2 - wy**2
        ok = z2 > 0
        wi = np.stack([wx[ok], wy[ok], np.sqrt(z2[ok])], -1)
        values = rec709(tables.evaluate(wi, np.broadcast_to(view[k], wi.shape), L_USED, 0.04) / wi[:, 2:3])
        radiance = radiance_of(np.einsum("ji,nj->ni", frame[k], wi))
        out.append((values * radiance * W[ok][:, None]).sum(0))
    return np.array(out)


def sky_pixels(height: int = 64, width: int = 128, window: float = 20.0) -> np.ndarray:
    """An HDR-like equirectangular sky (RGBA, row 0 at the bottom): a gradient and a bright window."""
    v = (np.arange(height) + 0.5) / height
    sky = np.zeros((height, width, 4), np.float32)
    sky[..., 0] = 0.2 + 0.8 * v[:, None]
    sky[..., 1] = 0.3 + 0.6 * v[:, None]
    sky[..., 2] = 1.0
    sky[..., 3] = 1.0
    sky[40:48, 20:36, :3] = window
    return sky


def packed_image(bpy, name: str, pixels: np.ndarray):
    image = bpy.data.images.new(name, pixels.shape[1], pixels.shape[0], float_buffer=True)
    image.pixels.foreach_set(pixels.ravel())
    image.pack()
    return image


def world_render(bpy, material, tables, tmp_path, name: str, radiance_of):
    """(render, reference) of the world term alone, the reference integrated over the hemisphere."""
    size = bpy.context.scene.render.resolution_x
    pixels = render_pixels(bpy, tmp_path / f"{name}.exr")
    _, frame, view, hit = geometry(size)
    rgb = into_gamut(world_reference(tables, radiance_of, frame, view), rec709_luminance())
    return pixels, STRENGTH * np.where(hit[..., None], rgb.reshape(hit.shape + (3,)), 0.0), hit


@pytest.mark.parametrize("osl", [False, True], ids=["nodes", "osl"])
@pytest.mark.parametrize("world", ["uniform", "image", "procedural"])
def test_world_lights_the_skin(world, osl, empty_scene, bpy_module, tables, tmp_path):
    """A uniform white world: every pixel within 10 % of the hemisphere's integral. An HDR-like image
    (a sky gradient and a bright patch), read directly, and a procedural world, read through its
    capture: p95 of |ΔY| ≤ 5 % of p99.5 against the same radiance's integral."""
    bpy = bpy_module
    pkg = empty_scene
    material, _ = scene_without_sun(bpy, pkg, tables, osl=osl, size=8)
    scene = bpy.context.scene
    tree = scene.world.node_tree
    background = tree.nodes["Background"]
    kinds = {"uniform": "COLOUR", "image": "ENVIRONMENT", "procedural": "CAPTURE"}
    if world == "uniform":
        background.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    elif world == "image":
        environment = tree.nodes.new("ShaderNodeTexEnvironment")
        environment.image = packed_image(bpy, "Sky", sky_pixels())
        tree.links.new(environment.outputs["Color"], background.inputs["Color"])
    else:
        gradient = tree.nodes.new("ShaderNodeTexGradient")  # along the view's x: bright toward +x
        ramp = tree.nodes.new("ShaderNodeMath")
        ramp.operation = "MULTIPLY_ADD"
        ramp.inputs[1].default_value, ramp.inputs[2].default_value = 1.5, 0.25
        tree.links.new(gradient.outputs["Fac"], ramp.inputs[0])
        tree.links.new(ramp.outputs[0], background.inputs["Color"])
        background.inputs["Strength"].default_value = 2.0
    capture = pkg.chebdiff_addon.shading.world_light.ensure_capture(scene)
    assert pkg.chebdiff_addon.shading.world_light.source(scene)["kind"] == kinds[world]
    assert (capture is not None) == (world == "procedural")
    pkg.chebdiff_addon.shading.skin_material.refresh(material, scene)
    assert any(n.name == "World Radiance 0" for n in diffraction_tree(material).nodes) == (world != "uniform")
    material.chebdiff.soft_samples = 2
    silence_base(material)
    scene.cycles.samples = 2048
    if world == "uniform":
        radiance_of = lambda d: np.ones(d.shape[:-1] + (3,))  # noqa: E731
    elif world == "image":
        radiance_of = lambda d: equirect_lookup(sky_pixels()[..., :3].astype(np.float64), d)  # noqa: E731
    else:
        captured = np.array(capture.pixels[:], dtype=np.float64).reshape(capture.size[1], capture.size[0], 4)
        radiance_of = lambda d: 2.0 * equirect_lookup(captured[..., :3], d)  # noqa: E731  (captured at Strength 1)
    pixels, expected, hit = world_render(bpy, material, tables, tmp_path, world, radiance_of)
    error, ratio = luminance_error(pixels, expected, hit)
    weights = rec709_luminance()
    per_pixel = np.abs(pixels[hit] @ weights / (expected[hit] @ weights) - 1)
    print(f"{world} world/{'osl' if osl else 'nodes'}: p95 |ΔY| {error:.2%} of p99.5, "
          f"worst pixel {per_pixel.max():.2%}, total ratio {ratio:.4f}")
    if world == "uniform":
        assert per_pixel.max() <= 0.10
    else:
        assert error <= 0.05


@pytest.mark.every_version
def test_a_world_changed_after_the_bake_reaches_the_skin(empty_scene, bpy_module, tables, tmp_path):
    """In a background session, without a rebake: the world's strength (from 0), colour and image
    (another image, and new pixels in the same one), and its mapping's rotation reach the skin's world
    term (total luminance within 3 % of the new world's integral)."""
    bpy = bpy_module
    pkg = empty_scene
    material, _ = scene_without_sun(bpy, pkg, tables, size=8)
    scene = bpy.context.scene
    material.chebdiff.soft_samples = 2
    silence_base(material)
    scene.cycles.samples = 256
    background = scene.world.node_tree.nodes["Background"]
    background.inputs["Color"].default_value = (1.0, 0.5, 0.25, 1.0)
    background.inputs["Strength"].default_value = 0.0
    bpy.context.view_layer.update()
    dark = render_pixels(bpy, tmp_path / "dark.exr")
    assert dark.max() == 0.0

    def follows(name, radiance_of):
        bpy.context.view_layer.update()
        pixels, expected, hit = world_render(bpy, material, tables, tmp_path, name, radiance_of)
        ratio = luminance_error(pixels, expected, hit)[1]
        print(f"world {name}: total luminance ratio {ratio:.4f}")
        assert abs(ratio - 1) <= 0.03, name

    background.inputs["Strength"].default_value = 1.0
    follows("strength", lambda d: np.broadcast_to([1.0, 0.5, 0.25], d.shape[:-1] + (3,)))
    background.inputs["Color"].default_value = (0.25, 0.5, 1.0, 1.0)
    background.inputs["Strength"].default_value = 2.0
    follows("colour", lambda d: np.broadcast_to([0.5, 1.0, 2.0], d.shape[:-1] + (3,)))
    tree = scene.world.node_tree
    environment = tree.nodes.new("ShaderNodeTexEnvironment")
    environment.image = packed_image(bpy, "Sky A", sky_pixels(window=20.0))
    tree.links.new(environment.outputs["Color"], background.inputs["Color"])
    follows("image", lambda d: 2.0 * equirect_lookup(sky_pixels(window=20.0)[..., :3].astype(np.float64), d))
    environment.image = packed_image(bpy, "Sky B", sky_pixels(window=60.0)[::-1].copy())
    follows("another image", lambda d: 2.0 * equirect_lookup(sky_pixels(window=60.0)[::-1, :, :3].astype(np.float64),
                                                             d))
    environment.image.pixels.foreach_set(sky_pixels(window=5.0).ravel())
    environment.image.pack()
    follows("new pixels", lambda d: 2.0 * equirect_lookup(sky_pixels(window=5.0)[..., :3].astype(np.float64), d))
    coordinates, mapping = tree.nodes.new("ShaderNodeTexCoord"), tree.nodes.new("ShaderNodeMapping")
    tree.links.new(coordinates.outputs["Generated"], mapping.inputs["Vector"])
    tree.links.new(mapping.outputs["Vector"], environment.inputs["Vector"])
    bpy.context.view_layer.update()
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.radians(120.0))
    turn = np.array([[math.cos(math.radians(120.0)), -math.sin(math.radians(120.0)), 0.0],
                     [math.sin(math.radians(120.0)), math.cos(math.radians(120.0)), 0.0], [0.0, 0.0, 1.0]])
    follows("rotated", lambda d: 2.0 * equirect_lookup(sky_pixels(window=5.0)[..., :3].astype(np.float64),
                                                       d @ turn.T))
    assert pkg.chebdiff_addon.shading.world_light.source(scene)["kind"] == "ENVIRONMENT"


@pytest.mark.parametrize("kind, osl", [("POINT", False), ("AREA", False), ("POINT", True)],
                         ids=["point-nodes", "area-nodes", "point-osl"])
def test_sixteen_lights_of_visible_size_render_in_cycles(kind, osl, empty_scene, bpy_module, tables, tmp_path):
    """Sixteen sphere or area lights (each integrated over its shape) render in Cycles' SVM, whose
    shader stack is 255 slots (a shader past it renders black), and with OSL (each sample traced):
    the term is there, and nowhere darker than any one light alone."""
    bpy = bpy_module
    pkg = empty_scene
    material, _ = scene_without_sun(bpy, pkg, tables, osl=osl, size=8)
    scene = bpy.context.scene
    settings = {"shadow_soft_size": 0.2} if kind == "POINT" else {"size": 0.5}
    lamps = [add_light(bpy, kind, (math.cos(k), math.sin(k), 2.0), (0.2 * math.sin(k), 0.2 * math.cos(k), 0.0),
                       update=False, energy=10.0, **settings) for k in range(16)]
    bpy.context.view_layer.update()  # one rebuild for the sixteen
    assert len(light_names(material)) == 16
    together = render_pixels(bpy, tmp_path / "all.exr")
    alone = []
    for lamp in lamps[:2]:
        for other in lamps:
            other.hide_render = other is not lamp
        bpy.context.view_layer.update()
        pkg.chebdiff_addon.shading.material_sync.sync_scene(scene)
        alone.append(render_pixels(bpy, tmp_path / f"{lamp.name}.exr"))
    print(f"16 {kind.lower()} lights: max {together.max():.3g}; two alone: {alone[0].max():.3g}, {alone[1].max():.3g}")
    assert together.max() > 0.0 and np.isfinite(together).all()
    assert np.all(together >= np.maximum(alone[0], alone[1]) - 1e-6)  # every light adds light


# --------------------------------------------------------------------------- shadows, gamut, passes, noise

def _shadow_renders(bpy, pkg, tables, tmp_path, kind: str, osl: bool, size: int):
    """(skin unoccluded, skin with an occluder, white diffuse Principled with it, hit) under one
    light of ``kind``: a sun, or a 0.5 m square area light 6 m up the sun's direction."""
    material, _, sun = build_scene(bpy, pkg, tables, "CYCLES", osl=osl, size=size)
    silence_base(material)
    to_sun = np.array(sun.matrix_world)[:3, 2]
    scene = bpy.context.scene
    if kind == "AREA":
        add_light(bpy, "AREA", tuple(6.0 * to_sun), tuple(sun.rotation_euler), size=0.5, energy=3000.0)
        bpy.data.objects.remove(sun)
        bpy.context.view_layer.update()
        material.chebdiff.soft_samples = 1
        scene.cycles.samples = 64
    pkg.chebdiff_addon.shading.material_sync.sync_scene(scene)
    lit_skin = render_pixels(bpy, tmp_path / "lit.exr")
    # A cube six pixels wide, 1 m up the light's direction from the brightest pixel's point.
    points, _, _, hit = pixel_geometry(size)
    brightest = np.unravel_index(np.argmax(np.where(hit, lit_skin.max(-1), 0.0)), hit.shape)
    spacing = np.linalg.norm(points[brightest] - points[brightest[0], brightest[1] + 1])
    bpy.ops.mesh.primitive_cube_add(size=6 * spacing, location=tuple(points[brightest] + to_sun / to_sun[2]))
    bpy.context.active_object.visible_camera = False  # it only casts its shadow
    bpy.context.view_layer.update()
    shadowed_skin = render_pixels(bpy, tmp_path / "skin.exr")
    principled = node_material(bpy, "Reference")
    principled.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (1, 1, 1, 1)
    bpy.data.objects["Plane"].data.materials[0] = principled
    diffuse = render_pixels(bpy, tmp_path / "diffuse.exr")
    return material, lit_skin, shadowed_skin, diffuse, hit


@pytest.mark.every_version
@pytest.mark.parametrize("osl", [False, True], ids=["nodes", "osl"])
@pytest.mark.parametrize("kind", ["SUN", "AREA"])
def test_shadows_where_a_principled_surface_is_shadowed(kind, osl, empty_scene, bpy_module, tables, tmp_path):
    """An occluder between the light and the highlight: the diffraction vanishes where a white diffuse
    Principled plane is in shadow (≤ 5 % of its unoccluded value) and stays where it is lit (0.9–1.1):
    with OSL (its own traced rays) and, on Blender 5.2+, in Cycles' SVM (Raycast nodes)."""
    bpy = bpy_module
    pkg = empty_scene
    if not osl and not pkg.chebdiff_addon.shading.diffraction_group.has_raycast():
        pytest.skip(f"Blender {bpy.app.version_string} has no Raycast node: Cycles without OSL is unshadowed")
    size = 32
    material, lit_skin, shadowed_skin, diffuse, hit = _shadow_renders(bpy, pkg, tables, tmp_path, kind, osl, size)
    shadow = hit & (diffuse.max(-1) < 0.02 * np.quantile(diffuse[hit].max(-1), 0.9))
    # Lit: well away from the shadow (the diffuse plane fully lit), where the skin is bright.
    fully_lit = diffuse.max(-1) > 0.9 * np.quantile(diffuse[hit].max(-1), 0.9)
    lit = hit & fully_lit & (lit_skin.max(-1) > 0.05 * lit_skin.max())
    under = shadowed_skin[shadow].sum() / lit_skin[shadow].sum()
    outside = shadowed_skin[lit].sum() / lit_skin[lit].sum()
    print(f"{kind.lower()} shadow/{'osl' if osl else 'nodes'}: {shadow.sum()} shadowed pixels, {lit.sum()} lit; "
          f"skin under the occluder {under:.4f} of its open value, outside {outside:.4f}")
    assert shadow.sum() >= 4 and lit.sum() >= 4
    assert lit_skin[shadow].max() > 0.05 * lit_skin.max()  # the shadow falls on diffraction
    assert under <= 0.05
    assert 0.9 <= outside <= 1.1
    if kind == "SUN":  # a hard shadow: zero inside, unchanged outside
        assert (shadowed_skin[shadow].max(-1) == 0).mean() >= 0.95
        assert np.allclose(shadowed_skin[lit], lit_skin[lit], rtol=1e-4, atol=1e-6)


@pytest.mark.every_version
def test_cycles_without_raycast_builds_no_shadow_rays(empty_scene, bpy_module, tables):
    """The node path casts shadow rays exactly where Blender has the Raycast node, and never for EEVEE."""
    bpy = bpy_module
    pkg = empty_scene
    material, _, _ = build_scene(bpy, pkg, tables, "CYCLES", size=8)
    rays = [n for n in diffraction_tree(material).nodes if n.bl_idname == "ShaderNodeRaycast"]
    assert bool(rays) == pkg.chebdiff_addon.shading.diffraction_group.has_raycast()
    assert bool(rays) == (tuple(bpy.app.version) >= (5, 2, 0))
    bpy.context.scene.render.engine = eevee_engine(bpy)
    pkg.chebdiff_addon.shading.material_sync.sync_scene(bpy.context.scene)
    assert not [n for n in diffraction_tree(material).nodes if n.bl_idname == "ShaderNodeRaycast"]


@pytest.mark.every_version
def test_each_brdf_draw_casts_one_shadow_ray(empty_scene, bpy_module, tables):
    """In the node path a BRDF draw's one Raycast, to the world's distance, serves the world and every
    light the draw may meet (its nearest surface against the light's distance): one ray per light
    sample and one per draw, not one more per light of visible size."""
    bpy = bpy_module
    pkg = empty_scene
    if not pkg.chebdiff_addon.shading.diffraction_group.has_raycast():
        pytest.skip("Blender before 5.2 has no Raycast node: no shadow rays in the node path")
    material, _ = scene_without_sun(bpy, pkg, tables, size=8)
    for kind in ("area", "sphere"):
        light_kind, location, rotation, settings = SHAPED[kind]
        add_light(bpy, light_kind, location, rotation, **settings)
    material.chebdiff.soft_samples = 2
    pkg.chebdiff_addon.shading.skin_material.refresh(material, bpy.context.scene)
    tree = diffraction_tree(material)
    draws = [n for n in tree.nodes if n.name.startswith("BRDF Draw ")]
    light_samples = [n for n in tree.nodes if n.name.startswith("Light ") and " Sample" in n.name]
    rays = [n for n in tree.nodes if n.bl_idname == "ShaderNodeRaycast"]
    far = pkg.chebdiff_addon.contract.FAR_DISTANCE
    draw_rays = [n for n in rays if not n.inputs["Length"].is_linked and n.inputs["Length"].default_value > 0.5 * far]
    assert len(draws) == 2 and len(light_samples) == 4  # two lights of visible size, two draws each
    assert len(draw_rays) == len(draws)
    assert len(rays) == len(light_samples) + len(draws)


@pytest.mark.parametrize("engine", ["cycles", "eevee"])
def test_a_saturated_laser_emits_no_negative_light(engine, empty_scene, bpy_module, tmp_path):
    """A 450 nm laser line's colour lies outside Rec.709: mapped into the gamut, no pixel is negative."""
    bpy = bpy_module
    pkg = empty_scene
    laser = tmp_path / "laser.csv"
    laser.write_text("449.99, 0\n450, 1\n450.01, 0\n")
    import importlib

    chebyshev = importlib.import_module(pkg.__name__ + ".precompute.chebyshev")
    procedural = importlib.import_module(pkg.__name__ + ".precompute.procedural")
    texgrid = importlib.import_module(pkg.__name__ + ".precompute.texgrid")
    tables = chebyshev.bake_chebyshev(procedural.finger_nanostructure(64, 0.1), max_L=4,
                                      grid=texgrid.TexelGrid.from_size(51), illuminant=str(laser), units="physical")
    size = 16 if engine == "eevee" else 32
    material, _, _ = build_scene(bpy, pkg, tables, eevee_engine(bpy) if engine == "eevee" else "CYCLES", size=size)
    silence_base(material)
    pixels = render_pixels(bpy, tmp_path / "laser.exr")
    xyz = tables.evaluate(np.array([[0.3, 0.0, 0.954]]), np.array([[-0.3, 0.0, 0.954]]))[0]
    assert (xyz @ pkg.precompute.working_space.XYZ_E_TO_REC709.T).min() < 0  # out of gamut before the map
    print(f"laser ({engine}): min {pixels.min():.3g}, max {pixels.max():.3g}, {(pixels < 0).sum()} negative")
    assert pixels.max() > 0 and (pixels < 0).sum() == 0


#: Render-layer outputs named otherwise before Blender 5.0.
PASS_NAMES_BEFORE_5 = {"Emission": "Emit"}


def show_pass(bpy, name: str) -> None:
    """Route the view layer's pass ``name`` to the compositor's output: the render is that pass."""
    scene = bpy.context.scene
    scene.render.use_compositing = True
    properties = scene.bl_rna.properties  # looked up here: a deprecated property warns when read
    if "compositing_node_group" in properties:  # Blender 5.0: the compositor is a node group
        tree = bpy.data.node_groups.new("Passes", "CompositorNodeTree")
        tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
        output = tree.nodes.new("NodeGroupOutput")
        if "compositor_effects" in properties:  # 5.3: the node group is one of the scene's effects
            scene.compositor_effects.clear()
            scene.compositor_effects.new("Passes").node_group = tree
        else:
            scene.compositing_node_group = tree
    else:
        scene.use_nodes = True
        tree = scene.node_tree
        tree.nodes.clear()  # the default Composite shows Combined
        output = tree.nodes.new("CompositorNodeComposite")
    layers = tree.nodes.new("CompositorNodeRLayers")
    layers.scene = scene
    tree.links.new(layers.outputs[name if name in layers.outputs else PASS_NAMES_BEFORE_5[name]], output.inputs[0])


@pytest.mark.every_version
@pytest.mark.parametrize("engine", ["cycles", "eevee"])
def test_the_emission_pass_is_the_term(engine, empty_scene, bpy_module, tables, tmp_path):
    """The render's Emission pass holds the diffraction term alone, for compositing: the whole
    image with a black base, nothing of a lit grey base. EEVEE's light loop (5.3+) accumulates the
    lights' term as glossy light: there it is Glossy Direct × Glossy Color (the base has no specular)."""
    bpy = bpy_module
    pkg = empty_scene
    material, _, _ = build_scene(bpy, pkg, tables, eevee_engine(bpy) if engine == "eevee" else "CYCLES", size=16)
    silence_base(material)
    term = render_pixels(bpy, tmp_path / "term.exr")
    material.node_tree.nodes["chebdiff Base"].inputs["Base Color"].default_value = (0.5, 0.5, 0.5, 1.0)
    if engine == "eevee" and pkg.chebdiff_addon.shading.light_loop.available():
        bpy.context.view_layer.use_pass_glossy_direct = True
        bpy.context.view_layer.use_pass_glossy_color = True
        show_pass(bpy, "Glossy Direct")
        direct = render_pixels(bpy, tmp_path / "direct.exr")
        show_pass(bpy, "Glossy Color")
        emission = direct * render_pixels(bpy, tmp_path / "colour.exr")  # EEVEE: light = direct × colour
        name = "Glossy Direct × Glossy Color"
    else:
        bpy.context.view_layer.use_pass_emit = True
        name = "Emission"
        show_pass(bpy, name)
        emission = render_pixels(bpy, tmp_path / "emission.exr")
    print(f"{name} pass ({engine}): max {emission.max():.3g}, term max {term.max():.3g}, "
          f"max |difference| {np.abs(emission - term).max():.2g}")
    assert term.max() > 0.05
    np.testing.assert_allclose(emission, term, rtol=1e-4, atol=1e-5)


def floor_noise(bpy, path: Path) -> float:
    """Mean squared difference of two renders with different seeds over the floor's pixels (half the
    variance of one render)."""
    scene = bpy.context.scene
    images = []
    for seed in (1, 2):
        scene.cycles.seed = seed
        images.append(render_pixels(bpy, path.with_name(f"{path.stem}_{seed}.exr")))
    floor = slice(0, images[0].shape[0] // 3)  # the bottom third of the image: the floor beside the sphere
    return float(((images[0][floor] - images[1][floor]) ** 2).mean())


def test_the_floor_beside_the_skin_is_no_noisier_than_beside_principled(empty_scene, bpy_module, tables,
                                                                         tmp_path):
    """Diffuse rays do not see the term and it is never sampled as a light: the floor's noise at 16
    samples is within 1.5× of the same scene with the skin's Principled base alone."""
    bpy = bpy_module
    pkg = empty_scene
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 16
    scene.cycles.use_denoising = False
    scene.render.resolution_x = scene.render.resolution_y = 48
    bpy.ops.mesh.primitive_plane_add(size=8.0)
    floor_material = node_material(bpy, "Floor")
    bpy.context.active_object.data.materials.append(floor_material)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.6, location=(0.0, 0.0, 0.6))
    bpy.ops.object.shade_smooth()
    sphere = bpy.context.active_object
    add_light(bpy, "AREA", (1.5, -1.0, 2.5), (0.6, 0.3, 0.0), energy=300.0, size=1.0)
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    camera.location = (0.0, -4.0, 1.6)
    camera.rotation_euler = (math.radians(75.0), 0.0, 0.0)
    scene.collection.objects.link(camera)
    scene.camera = camera
    skin = bpy.data.materials.new("Skin")
    sphere.data.materials.append(skin)
    pkg.chebdiff_addon.bake.bake_results.apply_tables(skin, tables)
    with_skin = floor_noise(bpy, tmp_path / "skin.exr")
    plain = skin.copy()  # the skin's own Principled base, straight to the output
    plain.node_tree.links.new(plain.node_tree.nodes["chebdiff Base"].outputs[0],
                              plain.node_tree.nodes["chebdiff Output"].inputs["Surface"])
    sphere.data.materials[0] = plain
    with_principled = floor_noise(bpy, tmp_path / "plain.exr")
    print(f"floor noise: skin {with_skin:.3e}, Principled {with_principled:.3e}, "
          f"ratio {with_skin / with_principled:.2f}")
    assert skin.cycles.emission_sampling == "NONE"
    assert with_skin <= 1.5 * with_principled
