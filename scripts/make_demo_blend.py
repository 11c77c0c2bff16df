#!/usr/bin/env python3
"""Build ``demo.blend``: a snake wearing Diffraction Skin, and the paper's Figure 1 lab.

    .venv/bin/python scripts/make_demo_blend.py [--out demo.blend] [--resolution 251]
        [--max-L 5] [--L 4] [--field-size 256] [--no-bake]

Scene "Snake": a tapered, S-curved tube (UV U runs along the body, so the UV tangent,
and with it the finger ridges, follows the body) wearing the "Diffraction Skin"
material (built-in finger field baked with the add-on's own bake, physical units) on a
dark ground, lit by eight lights — a rectangular area key light that circles over it, a
disk fill, a rim spot, a low sun and four small coloured points — and an HDRI-like world
(a packed equirectangular sky with a bright window); Cycles with OSL, so the skin is
shadowed by the body and casts its shadow on the ground. The camera sweeps past it
(keyframed over 48 frames). Scene "Lab": the Figure 1 setup (patch + beam + Diffraction
Screen) lit by a sun beam, with its own camera, sharing the snake's tables.

It runs with the venv's ``bpy``. The add-on is used as installed
(``bl_ext.user_default.chebdiff``) when present, else imported straight from this
repository (``load_package``), and registered. The saved file packs the tables, so it
opens and renders on a Blender without chebdiff.
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEV_PACKAGE = "chebdiff_dev"
FRAMES = 48
SKIN = "Diffraction Skin"


def load_package():
    """The chebdiff package: the installed extension if enabled, else this repository."""
    import bpy  # noqa: F401

    for name in ("bl_ext.user_default.chebdiff",):
        if name in sys.modules:
            return sys.modules[name]
    if DEV_PACKAGE in sys.modules:
        return sys.modules[DEV_PACKAGE]
    spec = importlib.util.spec_from_file_location(DEV_PACKAGE, ROOT / "__init__.py",
                                                  submodule_search_locations=[str(ROOT)])
    package = importlib.util.module_from_spec(spec)
    sys.modules[DEV_PACKAGE] = package
    spec.loader.exec_module(package)
    package.register()
    return package


def submodule(pkg, name):
    return importlib.import_module(f"{pkg.__name__}.{name}")


# --------------------------------------------------------------------------- geometry

def snake_mesh(name: str = "Snake", length: float = 4.0, radius: float = 0.13, along: int = 200,
               around: int = 40):
    """A tapered tube along an S-curve lying on z = 0; U runs head → tail, V around."""
    import bpy

    s = np.linspace(0.0, 1.0, along)
    x = (s - 0.5) * length
    y = 0.45 * np.sin(2.0 * math.pi * 1.2 * s) * (0.6 + 0.4 * s)
    head = np.sqrt(np.clip(s / 0.04, 0.0, 1.0))
    taper = (1.0 - s) ** 0.7 * 0.85 + 0.15 * (1.0 - s)
    r = radius * np.maximum(head * taper, 1e-3)
    r[0] = r[-1] = 1e-3
    z = r * 0.92  # resting on the ground, slightly flattened by the bottom
    centre = np.stack([x, y, z], axis=-1)
    tangent = np.gradient(centre, axis=0)
    tangent /= np.linalg.norm(tangent, axis=-1, keepdims=True)
    up = np.array([0.0, 0.0, 1.0])
    normal = up - tangent * (tangent @ up)[:, None]
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    binormal = np.cross(tangent, normal)
    theta = np.linspace(0.0, 2.0 * math.pi, around + 1)[:-1]
    ring = np.cos(theta)[None, :, None] * normal[:, None, :] + np.sin(theta)[None, :, None] * binormal[:, None, :]
    ring[..., 2] *= 0.85  # a slightly flat belly and back
    verts = centre[:, None, :] + r[:, None, None] * ring
    faces, uvs = [], []
    for i in range(along - 1):
        for j in range(around):
            a, b = i * around + j, i * around + (j + 1) % around
            c, d = (i + 1) * around + (j + 1) % around, (i + 1) * around + j
            faces.append((a, d, c, b))
            v0, v1 = j / around, (j + 1) / around
            uvs.extend([(s[i], v0), (s[i + 1], v0), (s[i + 1], v1), (s[i], v1)])
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts.reshape(-1, 3).tolist(), [], faces)
    uv = mesh.uv_layers.new(name="UVMap")
    uv.data.foreach_set("uv", np.asarray(uvs, dtype=np.float32).ravel())
    for polygon in mesh.polygons:
        polygon.use_smooth = True
    mesh.update()
    return mesh


def ground_material():
    import bpy

    material = bpy.data.materials.new("Ground")
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True
    bsdf = material.node_tree.nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = (0.02, 0.02, 0.022, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.9
    if "Specular IOR Level" in bsdf.inputs:  # a matte ground: no glossy path to the bright lobes
        bsdf.inputs["Specular IOR Level"].default_value = 0.0
    return material


def configure_render(scene, width: int = 320, height: int = 240, samples: int = 16, osl: bool = False) -> None:
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.shading_system = osl
    scene.cycles.samples = samples
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.use_denoising = False
    scene.cycles.max_bounces = 2
    scene.cycles.sample_clamp_indirect = 0.5  # the ground sees the bright diffraction lobes: no fireflies
    scene.render.resolution_x = width
    scene.render.resolution_y = height
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.view_settings.view_transform = "AgX" if "AgX" in [
        item.identifier for item in scene.view_settings.bl_rna.properties["view_transform"].enum_items
    ] else "Filmic"
    scene.frame_start, scene.frame_end = 1, FRAMES


def dim_world(name: str, value: float = 0.02):
    import bpy

    world = bpy.data.worlds.new(name)
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs[0].default_value = (value, value, value * 1.1, 1.0)
    return world


def sky_image(name: str = "Demo Sky", width: int = 256, height: int = 128):
    """A packed float equirectangular sky: blue zenith to a pale horizon, a dark ground, and a
    bright window (radiance 40) low in the sky, the skin's sharpest reflection."""
    import bpy

    v = (np.arange(height) + 0.5) / height  # 0 at the nadir, 1 at the zenith
    u = (np.arange(width) + 0.5) / width
    elevation = (v - 0.5) * math.pi
    up = np.clip(np.sin(elevation), 0.0, 1.0)[:, None, None]
    horizon = np.array([1.0, 0.95, 0.85]) * 0.8
    zenith = np.array([0.25, 0.42, 0.9]) * 0.6
    sky = np.broadcast_to(horizon + (zenith - horizon) * up ** 0.5, (height, width, 3)).copy()
    sky[v < 0.5] = np.array([0.12, 0.10, 0.08])
    window = ((np.abs(u - 0.3)[None, :] < 0.04) & (np.abs(v - 0.62)[:, None] < 0.06))
    sky[window] = 40.0
    pixels = np.concatenate([sky, np.ones((height, width, 1))], axis=-1).astype(np.float32)
    image = bpy.data.images.new(name, width, height, float_buffer=True)
    image.pixels.foreach_set(pixels.ravel())
    image.pack()
    return image


def sky_world(name: str):
    """A world whose Background is :func:`sky_image` through an Environment Texture."""
    import bpy

    world = bpy.data.worlds.new(name)
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    tree = world.node_tree
    environment = tree.nodes.new("ShaderNodeTexEnvironment")
    environment.image = sky_image()
    environment.location = (-300.0, 300.0)
    tree.links.new(environment.outputs["Color"], tree.nodes["Background"].inputs["Color"])
    tree.nodes["Background"].inputs["Strength"].default_value = 0.08
    return world


def add_light(scene, name: str, kind: str, location, target, colour=(1.0, 1.0, 1.0), **settings):
    import bpy

    data = bpy.data.lights.new(name, kind)
    data.color = colour
    for key, value in settings.items():
        setattr(data, key, value)
    obj = bpy.data.objects.new(name, data)
    obj.location = location
    look_at(obj, target)
    scene.collection.objects.link(obj)
    return obj


def demo_lights(scene) -> list:
    """The eight lights of the snake scene: every kind the skin integrates, each with its shape."""
    centre = (-0.2, 0.0, 0.05)
    return [
        add_light(scene, "Key Light", "AREA", (2.2, 1.8, 2.6), centre, energy=300.0, shape="RECTANGLE",
                  size=1.2, size_y=0.6),
        add_light(scene, "Fill Light", "AREA", (-2.5, -2.0, 1.5), centre, (0.75, 0.85, 1.0), energy=150.0,
                  shape="DISK", size=0.8),
        add_light(scene, "Rim Spot", "SPOT", (-1.0, 3.0, 1.2), centre, (1.0, 0.85, 0.7), energy=400.0,
                  spot_size=math.radians(40.0), spot_blend=0.3, shadow_soft_size=0.1),
        add_light(scene, "Low Sun", "SUN", (0.0, 0.0, 5.0), (3.0, -1.0, 4.0), (1.0, 0.9, 0.75), energy=1.0,
                  angle=math.radians(2.0)),
        *[add_light(scene, f"Glint {k}", "POINT", (1.6 * math.cos(a), 1.6 * math.sin(a), 0.5), centre, colour,
                    energy=15.0, shadow_soft_size=0.04)
          for k, (a, colour) in enumerate(zip([0.3, 1.9, 3.4, 4.8],
                                              [(1.0, 0.4, 0.3), (0.4, 1.0, 0.5), (0.4, 0.5, 1.0), (1.0, 0.9, 0.4)],
                                              strict=True))],
    ]


def look_at(obj, target) -> None:
    from mathutils import Vector

    direction = Vector(target) - obj.location
    obj.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()


# --------------------------------------------------------------------------- scenes

def build_snake_scene(pkg, scene, resolution: int, max_L: int, L: int, field_size: int, bake: bool):
    import bpy

    configure_render(scene, osl=True)
    scene.world = sky_world("Snake World")
    snake = bpy.data.objects.new("Snake", snake_mesh())
    scene.collection.objects.link(snake)
    ground_mesh = bpy.data.meshes.new("Ground")
    g = 6.0
    ground_mesh.from_pydata([(-g, -g, 0), (g, -g, 0), (g, g, 0), (-g, g, 0)], [], [(0, 1, 2, 3)])
    ground = bpy.data.objects.new("Ground", ground_mesh)
    ground.data.materials.append(ground_material())
    scene.collection.objects.link(ground)

    light = demo_lights(scene)[0]
    camera_data = bpy.data.cameras.new("Camera")
    camera_data.lens = 32.0
    camera = bpy.data.objects.new("Camera", camera_data)
    scene.collection.objects.link(camera)
    scene.camera = camera
    for frame in range(1, FRAMES + 1, 6):
        phase = (frame - 1) / (FRAMES - 1)
        angle = math.radians(-60.0 + 120.0 * phase)
        light.location = (2.2 * math.sin(angle), 1.8 * math.cos(angle), 2.6)
        look_at(light, (-0.2, 0.0, 0.05))
        light.keyframe_insert("location", frame=frame)
        light.keyframe_insert("rotation_euler", frame=frame)
        cam_angle = math.radians(200.0 + 50.0 * phase)
        camera.location = (3.4 * math.cos(cam_angle) + 0.3, 3.4 * math.sin(cam_angle), 1.7)
        look_at(camera, (-0.2, 0.0, 0.05))
        camera.keyframe_insert("location", frame=frame)
        camera.keyframe_insert("rotation_euler", frame=frame)

    material = bpy.data.materials.new(SKIN)
    snake.data.materials.append(material)
    s = material.chebdiff
    s.source = "BUILTIN"
    s.builtin_size_px = field_size
    s.pixel_size_um = 0.1
    s.height_um = 0.3
    s.method = "CHEBYSHEV"
    s.max_L = max_L
    s.resolution = resolution
    if bake:
        bake_results = submodule(pkg, "chebdiff_addon.bake.bake_results")
        start = time.perf_counter()
        level, message = bake_results.bake_material(material)
        print(f"make_demo_blend: {message} ({time.perf_counter() - start:.1f} s)", flush=True)
        if level == "ERROR":
            raise RuntimeError(message)
        s.L = L
    return snake, material, light, camera


def build_lab_scene(pkg, lab, skin):
    import bpy

    configure_render(lab)
    lab.world = dim_world("Lab World", 0.005)
    screen_module = submodule(pkg, "chebdiff_addon.shading.diffraction_screen")
    patch, beam, screen, material = screen_module.make_lab_setup(
        lab, skin, incidence_deg=20.0, screen_height=1.0, screen_size=3.0, strength=0.3, L=int(skin.chebdiff.L))
    beam.data.energy = 1.0
    # The physical patch: a small dark square at the patch, so the render shows where it is.
    mesh = bpy.data.meshes.new("Patch Plane")
    p = 0.08
    mesh.from_pydata([(-p, -p, 0), (p, -p, 0), (p, p, 0), (-p, p, 0)], [], [(0, 1, 2, 3)])
    plane = bpy.data.objects.new("Patch Plane", mesh)
    plane.parent = patch
    lab.collection.objects.link(plane)
    camera = bpy.data.objects.new("Lab Camera", bpy.data.cameras.new("Lab Camera"))
    camera.data.lens = 16.0
    camera.location = (0.0, -0.35, -0.9)
    look_at(camera, (0.0, 0.0, 1.0))
    lab.collection.objects.link(camera)
    lab.camera = camera
    return screen


def build_demo(pkg=None, out: Path = ROOT / "demo.blend", resolution: int = 251, max_L: int = 5, L: int = 4,
               field_size: int = 256, bake: bool = True) -> Path:
    import bpy

    pkg = pkg or load_package()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon = sys.modules.get("bl_ext.user_default.chebdiff")
    if addon is not None and "bl_ext.user_default.chebdiff" not in bpy.context.preferences.addons:
        import addon_utils

        addon_utils.enable("bl_ext.user_default.chebdiff", default_set=True)
    scene = bpy.context.scene
    scene.name = "Snake"
    _, skin, _, _ = build_snake_scene(pkg, scene, resolution, max_L, L, field_size, bake)
    lab = bpy.data.scenes.new("Lab")
    if bake:
        build_lab_scene(pkg, lab, skin)
    bpy.context.window_manager.windows[0].scene = scene if bpy.context.window_manager.windows else None
    out = Path(out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=str(out), compress=True, check_existing=False)
    print(f"make_demo_blend: saved {out} ({out.stat().st_size / 1e6:.2f} MB)", flush=True)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(ROOT / "demo.blend"))
    parser.add_argument("--resolution", type=int, default=251)
    parser.add_argument("--max-L", type=int, default=5)
    parser.add_argument("--L", type=int, default=4)
    parser.add_argument("--field-size", type=int, default=256)
    parser.add_argument("--no-bake", action="store_true")
    args = parser.parse_args(argv)
    build_demo(out=Path(args.out), resolution=args.resolution, max_L=args.max_L, L=args.L,
               field_size=args.field_size, bake=not args.no_bake)
    return 0


if __name__ == "__main__":
    sys.exit(main())
