#!/usr/bin/env python3
"""Render cost of Diffraction Skin: Cycles CPU time with the skin vs the Principled base alone.

    .venv/bin/python benchmarks/render_cost.py [--blend demo.blend] [--samples 16] [--repeats 2]
        [--width 320 --height 240] [--frame 16] [--json out.json]

For each Cycles shading path (SVM nodes, OSL) the demo's snake frame is rendered with
the full Diffraction Skin (Principled + diffraction emission) and with its output
relinked to the Principled base only (same scene, same lights, same samples); after
one warm-up render per configuration, the best of ``--repeats`` is kept. Prints the
seconds and the ratio skin / base (target ≤ 1.5×). The OSL path is built by the
add-on's own builder (``ensure_diffraction_material``) after switching the scene to
OSL; the base for it is the Principled alone, also rendered with OSL.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _render(bpy, scene, repeats: int) -> float:
    scene.render.filepath = os.path.join(tempfile.gettempdir(), "chebdiff_bench.png")
    bpy.ops.render.render(write_still=False, scene=scene.name)  # warm-up: sync, kernels, OSL compile
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        bpy.ops.render.render(write_still=False, scene=scene.name)
        best = min(best, time.perf_counter() - start)
    return best


def _set_output(material, base_only: bool) -> None:
    tree = material.node_tree
    out = tree.nodes["Material Output"]
    source = tree.nodes["chebdiff Base"] if base_only else tree.nodes["chebdiff Add"]
    tree.links.new(source.outputs[0], out.inputs["Surface"])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--blend", default=str(ROOT / "demo.blend"))
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=240)
    parser.add_argument("--frame", type=int, default=16)
    parser.add_argument("--json", default="")
    args = parser.parse_args(argv)

    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="chebdiff-bench-"))
    sys.path.insert(0, str(ROOT / "scripts"))
    import bpy
    import make_demo_blend

    pkg = make_demo_blend.load_package()
    material_module = make_demo_blend.submodule(pkg, "chebdiff_addon.material")
    table_images = make_demo_blend.submodule(pkg, "chebdiff_addon.table_images")
    bpy.ops.wm.open_mainfile(filepath=str(Path(args.blend).resolve()))
    scene = bpy.data.scenes["Snake"]
    if bpy.context.window is not None:
        bpy.context.window.scene = scene
    scene.frame_set(args.frame)
    scene.render.resolution_x, scene.render.resolution_y = args.width, args.height
    scene.cycles.samples = args.samples
    scene.cycles.device = "CPU"
    skin = bpy.data.materials[make_demo_blend.SKIN]
    results = {"samples": args.samples, "resolution": [args.width, args.height], "frame": args.frame,
               "threads": os.cpu_count()}
    views = {"demo": None, "closeup": ((-1.2, 0.12, 0.5), (-1.2, 0.3, 0.1))}
    camera = scene.camera
    for view, pose in views.items():
        if pose is not None:  # the body filling most of the frame: the skin's worst case
            camera.animation_data_clear()
            camera.location = pose[0]
            make_demo_blend.look_at(camera, pose[1])
        for path in ("nodes", "osl"):
            scene.cycles.shading_system = path == "osl"
            images = table_images.table_images(skin)
            record = table_images.tables_record(skin)
            material_module.ensure_diffraction_material(skin, images[: int(record["L"])], record, skin.chebdiff,
                                                        scene)
            make_demo_blend.tone_down_base(skin)
            _set_output(skin, base_only=True)
            base = _render(bpy, scene, args.repeats)
            _set_output(skin, base_only=False)
            full = _render(bpy, scene, args.repeats)
            results[f"{view}/{path}"] = {"base_s": base, "skin_s": full, "ratio": full / base}
            print(f"render_cost: {view:7s} {path:5s}: Principled only {base:6.2f} s, "
                  f"Diffraction Skin {full:6.2f} s, ratio {full / base:.2f}x (L = {skin.chebdiff.L}, "
                  f"{args.width}x{args.height}, {args.samples} samples)", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
