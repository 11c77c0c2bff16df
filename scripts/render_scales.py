#!/usr/bin/env python3
"""The demo's snake with its scales on: each scale's nanostructure turned its own way, a little
brighter or dimmer, slightly domed.

    .venv/bin/python scripts/render_scales.py [--blend demo.blend] [--out docs/images/demo_scales.png]

Opens the demo file (``scripts/make_demo_blend.py``), sets the skin's scale inputs on its group
node and renders a close-up of one frame with Cycles at 160×120; prints the render time with the scales off and on.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

#: Scale Size (UV units: the snake's U runs 4 m head to tail, V once around), jitter (rad), variation, bump.
SCALES = {"Scale Size": 0.01, "Orientation Jitter": 1.0, "Strength Variation": 0.6, "Scale Bump": 0.4}
#: The camera's focal length is × this: a close-up, where the scales are a few pixels across.
ZOOM = 3.0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--blend", default=str(ROOT / "demo.blend"))
    parser.add_argument("--out", default=str(ROOT / "docs" / "images" / "demo_scales.png"))
    parser.add_argument("--frame", type=int, default=1)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--keep-off", action="store_true", help="also keep the render with the scales off")
    args = parser.parse_args(argv)
    import make_demo_blend
    from demo import render

    pkg = make_demo_blend.load_package()
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(Path(args.blend).resolve()))
    scene = bpy.data.scenes["Snake"]
    skin = bpy.data.objects["Snake"].data.materials[0]
    make_demo_blend.submodule(pkg, "chebdiff_addon.shading.skin_material").refresh(skin, scene)
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 160, 120, 100
    out = Path(args.out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    scene.camera.data.lens *= ZOOM
    off = render(scene, args.frame, out.with_name(out.stem + "_off.png") if args.keep_off else out, args.samples)
    node = skin.node_tree.nodes["chebdiff Diffraction"]
    for name, value in SCALES.items():
        node.inputs[name].default_value = value
    on = render(scene, args.frame, out, args.samples)
    print(f"render_scales: {out} (scales off {off:.1f} s, on {on:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
