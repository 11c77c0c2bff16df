#!/usr/bin/env python3
"""Render cost of Diffraction Skin: Cycles CPU time with the skin vs the Principled base alone.

    .venv/bin/python benchmarks/render_cost.py [--blend demo.blend] [--samples 16] [--repeats 2]
        [--width 320 --height 240] [--frame 16] [--lights 1,8,32] [--paths svm,svm-sampled,osl,osl-sampled]
        [--json out.json]

The demo's snake scene (eight lights of every kind, the HDRI-like world) is rendered for each
Cycles shading path — SVM nodes and OSL, each with every light at every sample and with *Sampled*
light sampling (``-sampled``) — once with the full skin (Principled base + the diffraction group) and once with the
material output relinked to the Principled base alone (same scene, lights, samples and shading
path; shadows wherever the path casts them). ``--lights`` sets the scene's light count: the key
light alone, the demo's eight, or the eight and copies of its glints around the snake. After one
warm-up render per configuration (scene sync, kernels, OSL compilation) the best of
``--repeats`` is kept. One line per case:

    render_cost: view=<demo|close-up> lights=<N> path=<svm|svm-sampled|osl|osl-sampled> ratio=<skin/base>
        cpu_ratio=<skin/base in CPU time> ...

for the demo's camera and for a close-up where the body fills most of the frame. ``ratio`` is of
wall-clock time; ``cpu_ratio`` of the CPU time of the render threads, which other jobs on a shared
machine disturb far less.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VIEWS = {"demo": None, "close-up": ((-1.2, 0.12, 0.5), (-1.2, 0.3, 0.1))}


def open_demo(blend: str, frame: int, width: int, height: int):
    """(bpy, make_demo_blend, the add-on package, the "Snake" scene) of ``blend`` opened at ``frame``,
    ``width`` × ``height``, on the CPU, in a throw-away Blender user folder."""
    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="chebdiff-bench-"))
    sys.path.insert(0, str(ROOT / "scripts"))
    import bpy
    import make_demo_blend

    pkg = make_demo_blend.load_package()
    bpy.ops.wm.open_mainfile(filepath=str(Path(blend).resolve()))
    scene = bpy.data.scenes["Snake"]
    if bpy.context.window is not None:
        bpy.context.window.scene = scene
    scene.frame_set(frame)
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.cycles.device = "CPU"
    return bpy, make_demo_blend, pkg, scene


def timed_render(bpy, scene) -> tuple[float, float]:
    """(wall-clock s, CPU s of every thread of this process) of one render: on a machine shared with
    other jobs the CPU time still measures the render's own work."""
    wall, cpu = time.perf_counter(), time.process_time()
    bpy.ops.render.render(write_still=False, scene=scene.name)
    return time.perf_counter() - wall, time.process_time() - cpu


def _render(bpy, scene, repeats: int) -> tuple[float, float]:
    """The best (wall, CPU) seconds of ``repeats`` renders after a warm-up."""
    scene.render.filepath = os.path.join(tempfile.gettempdir(), "chebdiff_bench.png")
    bpy.ops.render.render(write_still=False, scene=scene.name)  # warm-up
    times = [timed_render(bpy, scene) for _ in range(repeats)]
    return min(t[0] for t in times), min(t[1] for t in times)


def _set_output(material, owned: dict, base_only: bool) -> None:
    """The skin, or its Principled base alone."""
    tree = material.node_tree
    source = tree.nodes[owned["base"] if base_only else owned["add"]]
    tree.links.new(source.outputs[0], tree.nodes[owned["output"]].inputs["Surface"])


def set_light_count(bpy, scene, count: int) -> int:
    """Hide all but the key light (1), show the demo's eight (8), or add copies of its glints on a ring
    around the snake up to ``count``; returns the lights the render uses."""
    demo = sorted((o for o in scene.objects if o.type == "LIGHT" and not o.name.startswith("Extra")),
                  key=lambda o: o.name != "Key Light")
    for obj in [o for o in scene.objects if o.name.startswith("Extra")]:
        bpy.data.objects.remove(obj)
    for k, obj in enumerate(demo):
        obj.hide_render = k >= count
    glint = next(o for o in demo if o.data.type == "POINT")
    for k in range(max(0, count - len(demo))):
        angle = 2.0 * math.pi * k / max(1, count - len(demo))
        extra = glint.copy()
        extra.data = glint.data.copy()
        extra.data.energy = glint.data.energy * 0.5
        extra.name = f"Extra {k}"
        extra.location = (2.0 * math.cos(angle), 2.0 * math.sin(angle), 0.3 + 0.6 * (k % 3))
        scene.collection.objects.link(extra)
    bpy.context.view_layer.update()
    return sum(1 for o in scene.objects if o.type == "LIGHT" and not o.hide_render)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--blend", default=str(ROOT / "demo.blend"))
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument("--frame", type=int, default=16)
    parser.add_argument("--lights", default="8", help="comma-separated light counts (1, 8, or more)")
    parser.add_argument("--paths", default="svm,svm-sampled,osl,osl-sampled",
                        help="comma-separated: svm, svm-sampled, osl, osl-sampled")
    parser.add_argument("--views", default="demo,close-up")
    parser.add_argument("--json", default="")
    args = parser.parse_args(argv)

    bpy, make_demo_blend, pkg, scene = open_demo(args.blend, args.frame, args.width, args.height)
    sync_scene = make_demo_blend.submodule(pkg, "chebdiff_addon.shading.material_sync").sync_scene
    owned = make_demo_blend.submodule(pkg, "chebdiff_addon.contract").OWNED_NODES
    scene.cycles.samples = args.samples
    skin = bpy.data.materials[make_demo_blend.SKIN]
    results = {"blender": bpy.app.version_string, "samples": args.samples, "resolution": [args.width, args.height],
               "frame": args.frame, "threads": os.cpu_count(), "cases": []}
    camera = scene.camera
    for view in args.views.split(","):
        pose = VIEWS[view]
        if pose is not None:  # the body filling most of the frame: the skin's worst case
            camera.animation_data_clear()
            camera.location = pose[0]
            make_demo_blend.look_at(camera, pose[1])
        for count in (int(c) for c in args.lights.split(",")):
            used = set_light_count(bpy, scene, count)
            for path in args.paths.split(","):
                scene.cycles.shading_system = path.startswith("osl")
                skin.chebdiff.light_sampling = "SAMPLED" if path.endswith("-sampled") else "ALL"
                sync_scene(scene)
                _set_output(skin, owned, base_only=True)
                base, base_cpu = _render(bpy, scene, args.repeats)
                _set_output(skin, owned, base_only=False)
                full, full_cpu = _render(bpy, scene, args.repeats)
                results["cases"].append({"view": view, "lights": used, "path": path, "base_s": base,
                                         "skin_s": full, "ratio": full / base, "base_cpu_s": base_cpu,
                                         "skin_cpu_s": full_cpu, "cpu_ratio": full_cpu / base_cpu})
                print(f"render_cost: view={view} lights={used} path={path} ratio={full / base:.2f} "
                      f"cpu_ratio={full_cpu / base_cpu:.2f} (Principled only {base:.2f} s, {base_cpu:.2f} s CPU; "
                      f"Diffraction Skin {full:.2f} s, {full_cpu:.2f} s CPU; L = {skin.chebdiff.L}, "
                      f"{args.width}x{args.height}, {args.samples} samples, Blender {bpy.app.version_string})",
                      flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
