#!/usr/bin/env python3
"""Noise at equal render time: Light Sampling *Every Light* against *One Light* on the demo.

    .venv/bin/python benchmarks/light_sampling_noise.py [--blend demo.blend] [--samples 16]
        [--reference-samples 512] [--width 160 --height 120] [--frame 16] [--view demo|close-up]
        [--path svm|osl]

The demo's snake scene (Cycles on the CPU, SVM nodes or OSL) is rendered once converged (*Every Light*,
``--reference-samples``), then with *Every Light* at ``--samples`` and with *One Light* at the
sample count that takes the same time (measured: its time per sample scaled to *Every Light*'s
time). Times are CPU seconds of the render threads, which other jobs on a shared machine disturb
far less than the wall clock. Prints each render's time and its RMSE against the converged render
over the image, and the ratio (target ≤ 1: no more noise at equal time).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from render_cost import VIEWS, open_demo  # noqa: E402


def _render(bpy, scene, samples: int) -> tuple[np.ndarray, float]:
    scene.cycles.samples = samples
    path = os.path.join(tempfile.mkdtemp(prefix="chebdiff-noise-"), "frame.exr")
    scene.render.filepath = path
    start = time.process_time()
    bpy.ops.render.render(write_still=True, scene=scene.name)
    elapsed = time.process_time() - start
    image = bpy.data.images.load(path)
    pixels = np.array(image.pixels[:], dtype=np.float64).reshape(image.size[1], image.size[0], 4)[..., :3]
    bpy.data.images.remove(image)
    os.remove(path)
    return pixels, elapsed


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--blend", default=str(ROOT / "demo.blend"))
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--reference-samples", type=int, default=512)
    parser.add_argument("--width", type=int, default=160)
    parser.add_argument("--height", type=int, default=120)
    parser.add_argument("--frame", type=int, default=16)
    parser.add_argument("--view", default="demo", choices=sorted(VIEWS))
    parser.add_argument("--path", default="svm", choices=("svm", "osl"))
    args = parser.parse_args(argv)

    bpy, make_demo_blend, pkg, scene = open_demo(args.blend, args.frame, args.width, args.height)
    sync_scene = make_demo_blend.submodule(pkg, "chebdiff_addon.shading.material_sync").sync_scene
    if VIEWS[args.view] is not None:
        location, target = VIEWS[args.view]
        scene.camera.animation_data_clear()
        scene.camera.location = location
        make_demo_blend.look_at(scene.camera, target)
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.cycles.shading_system = args.path == "osl"
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    skin = bpy.data.materials[make_demo_blend.SKIN]

    def setting(mode: str) -> None:
        skin.chebdiff.light_sampling = mode
        sync_scene(scene)

    setting("ALL")
    _render(bpy, scene, 1)  # warm-up: scene sync and kernels
    reference, _ = _render(bpy, scene, args.reference_samples)
    every, every_s = _render(bpy, scene, args.samples)
    setting("ONE")
    _render(bpy, scene, 1)
    _, probe_s = _render(bpy, scene, args.samples)
    samples_one = max(1, round(args.samples * every_s / probe_s))
    one, one_s = _render(bpy, scene, samples_one)
    def rmse(image):
        return float(np.sqrt(np.mean((image - reference) ** 2)))

    print(f"light_sampling_noise: view={args.view} path={args.path} every-light {args.samples} spp {every_s:.2f} s CPU "
          f"rmse={rmse(every):.5f}; one-light {samples_one} spp {one_s:.2f} s CPU rmse={rmse(one):.5f}; "
          f"noise ratio one/every at equal time={rmse(one) / rmse(every):.3f} "
          f"({args.width}x{args.height}, reference {args.reference_samples} spp, Blender {bpy.app.version_string})",
          flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
