#!/usr/bin/env python3
"""Noise at equal render time: Light Sampling *Every Light* against *Sampled* on the demo.

    .venv/bin/python benchmarks/light_sampling_noise.py [--blend demo.blend] [--samples 16]
        [--reference-samples 512] [--timing-samples 32] [--repeats 3] [--width 160 --height 120]
        [--frame 16] [--view demo|close-up] [--path svm|osl]

The demo's snake scene (Cycles on the CPU, SVM nodes or OSL) is rendered once converged (*Every Light*,
``--reference-samples``), then ``--repeats`` times (one seed each) at ``--samples`` with *Every Light*
and with *Sampled*. The time is each setting's CPU seconds per render sample, from renders of one and
of ``--timing-samples`` samples (``render_cost.render_costs``, the two settings in turn: what a
production render pays, without a render's fixed part), their ratio the median of the repeats'; the RMSE
against the converged render over the image is the root of the repeats' mean squared error. RMSE falls
as 1/√time, so the ratio at equal time is (RMSE·√time of Sampled) / (the same of Every Light) (target ≤ 1).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from render_cost import VIEWS, median_ratio, open_demo, render_costs, set_view  # noqa: E402

#: Rounds of the two settings' timed renders (``render_costs``' repeats), apart from the seeds' renders.
TIMING_REPEATS = 2


def _render(bpy, scene, samples: int) -> np.ndarray:
    scene.cycles.samples = samples
    path = os.path.join(tempfile.mkdtemp(prefix="chebdiff-noise-"), "frame.exr")
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True, scene=scene.name)
    image = bpy.data.images.load(path)
    pixels = np.array(image.pixels[:], dtype=np.float64).reshape(image.size[1], image.size[0], 4)[..., :3]
    bpy.data.images.remove(image)
    os.remove(path)
    return pixels


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--blend", default=str(ROOT / "demo.blend"))
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--reference-samples", type=int, default=512)
    parser.add_argument("--timing-samples", type=int, default=32, help="samples of the renders timed")
    parser.add_argument("--repeats", type=int, default=3, help="renders per setting, one seed each")
    parser.add_argument("--width", type=int, default=160)
    parser.add_argument("--height", type=int, default=120)
    parser.add_argument("--frame", type=int, default=16)
    parser.add_argument("--view", default="demo", choices=sorted(VIEWS))
    parser.add_argument("--path", default="svm", choices=("svm", "osl"))
    args = parser.parse_args(argv)

    bpy, make_demo_blend, pkg, scene = open_demo(args.blend, args.frame, args.width, args.height)
    sync_scene = make_demo_blend.submodule(pkg, "chebdiff_addon.shading.material_sync").sync_scene
    set_view(make_demo_blend, scene.camera, args.view)
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.cycles.shading_system = args.path == "osl"
    skin = bpy.data.materials[make_demo_blend.SKIN]

    def setting(mode: str) -> None:
        skin.chebdiff.light_sampling = mode
        sync_scene(scene)

    setting("ALL")
    reference = _render(bpy, scene, args.reference_samples)
    rmse = {}
    for mode in ("ALL", "SAMPLED"):
        setting(mode)
        errors = []
        for seed in range(1, args.repeats + 1):
            scene.cycles.seed = seed
            errors.append(float(np.mean((_render(bpy, scene, args.samples) - reference) ** 2)))
        rmse[mode] = float(np.sqrt(np.mean(errors)))
    costs, rounds = render_costs(bpy, scene, {mode: lambda mode=mode: setting(mode) for mode in rmse},
                                 args.timing_samples, TIMING_REPEATS)
    time_ratio = median_ratio(rounds, "SAMPLED", "ALL")
    # RMSE falls as 1/√time, so rmse·√time compares the two at equal time.
    ratio = rmse["SAMPLED"] / rmse["ALL"] * np.sqrt(time_ratio)
    print(f"light_sampling_noise: view={args.view} path={args.path} every-light {costs['ALL'].per_sample:.4f} s CPU "
          f"per sample rmse={rmse['ALL']:.5f}; sampled {costs['SAMPLED'].per_sample:.4f} s rmse={rmse['SAMPLED']:.5f} "
          f"({args.samples} spp each, {args.repeats} seeds); time per sample sampled/every={time_ratio:.3f}; "
          f"noise ratio sampled/every at equal time={ratio:.3f} ({args.width}x{args.height}, reference "
          f"{args.reference_samples} spp, Blender {bpy.app.version_string})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
