#!/usr/bin/env python3
"""What "Fit Tables to Scene" buys on the committed demo: tables, memory and bake time
of scene-fitted tables against the paper's full domain at equal error.

    .venv/bin/python benchmarks/scene_fit_gain.py [--blend demo.blend] [--full-resolution 251]
        [--sizes 101,151,201,251] [--max-L 8] [--max-frames 24] [--max-vertices 2000]
        [--eval-pairs 1500] [--field-size 0] [--json out.json]

Blender 5.0 only (Blender 4.2 cannot read the demo's file format). The demo's
"Snake" scene is analysed by the add-on (``chebdiff_addon.bake.scene_analysis``: its
animated camera and the material's circling point light over frames 1…48, at most
``--max-vertices`` vertices of the snake); the fit uses those direction pairs, and
the error is measured with Method BR at *other* direction pairs of the same scene
(the frames half-way between the analysed ones, ``--eval-pairs`` of them), so the fit
is not judged only at its own samples. ``analysis.scene_gain.measure_scene_gain``
does the bakes: the full paper domain at ``--full-resolution`` sets the target error
(the smallest L within 10 % of its best), then scene-fitted grids (exponents 5 and 2)
and full-domain grids of every size in ``--sizes``; the cheapest of each kind that
meets the target is reported (with the add-on's w margin, ``FIT_W_MARGIN``; the texel
dilation is measure_scene_gain's, 1); then the add-on's own fit (``scene_analysis.fit_domain``:
texel dilation ``fit_dilate(size)``) at each size. Error: p95 of |ΔXYZ| relative to the p99.5 Y of BR.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _mib(n: float) -> str:
    return f"{n / 2**20:.2f} MiB"


def _row(name, c):
    if c is None:
        return f"| {name} | – | – | – | – | – | – |"
    return (f"| {name} | {c.resolution}² (E = {c.extent:.2f}, p = {c.exponent:g}) | {c.L} | {_mib(c.bytes_float32)} | "
            f"{c.bake_s:.1f} | {c.err_p95 * 100:.2f} % | {c.mean_w_width:.2f} |")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--blend", default=str(ROOT / "demo.blend"))
    parser.add_argument("--scene", default="Snake")
    parser.add_argument("--full-resolution", type=int, default=251)
    parser.add_argument("--sizes", default="101,151,201,251")
    parser.add_argument("--max-L", type=int, default=8)
    parser.add_argument("--max-frames", type=int, default=24)
    parser.add_argument("--max-vertices", type=int, default=2000)
    parser.add_argument("--eval-pairs", type=int, default=1500)
    parser.add_argument("--field-size", type=int, default=0, help="built-in field size (0: the material's)")
    parser.add_argument("--addon-dilate", default="",
                        help="also bake the add-on's own fit (scene_analysis.fit_domain) with these texel dilations, "
                             "e.g. 2,4 (default: fit_dilate(size), the add-on's choice)")
    parser.add_argument("--json", default="")
    args = parser.parse_args(argv)

    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="chebdiff-bench-"))
    sys.path[:0] = [str(ROOT), str(ROOT / "scripts")]  # analysis/ and the demo scene builder
    import bpy

    if bpy.app.version < (5, 0, 0):
        print("scene_fit_gain: demo.blend needs Blender 5.0 (4.2 cannot read its file format)", file=sys.stderr)
        return 2
    import make_demo_blend

    pkg = make_demo_blend.load_package()
    sub = lambda name: make_demo_blend.submodule(pkg, name)  # noqa: E731
    from analysis import scene_gain

    analysis, bake_settings = sub("chebdiff_addon.bake.scene_analysis"), sub("chebdiff_addon.bake.bake_settings")
    scene_domain = sub("precompute.scene_domain")
    bpy.ops.wm.open_mainfile(filepath=str(Path(args.blend).resolve()))
    scene = bpy.data.scenes[args.scene]
    if bpy.context.window is not None:
        bpy.context.window.scene = scene
    material = bpy.data.materials[make_demo_blend.SKIN]
    if args.field_size:
        material.chebdiff.builtin_size_px = args.field_size

    t0 = time.perf_counter()
    samples = analysis.analyse_scene(scene, material, max_frames=args.max_frames, max_vertices=args.max_vertices)
    analyse_s = time.perf_counter() - t0
    step = samples.frame_step
    between = [f + step // 2 for f in samples.frames_analysed if f + step // 2 <= scene.frame_end] if step > 1 \
        else samples.frames_analysed
    evaluation = analysis.analyse_scene(scene, material, max_vertices=args.max_vertices, frames=between)
    lit = evaluation.lit
    ewi, ewv = evaluation.wi[lit], evaluation.wv[lit]
    pick = np.random.default_rng(0).choice(len(ewi), size=min(args.eval_pairs, len(ewi)), replace=False)
    u, v, w = samples.uvw()
    print(f"scene_fit_gain: {args.scene}: frames {samples.frames_analysed[0]}…{samples.frames_analysed[-1]} "
          f"(step {step}), camera {samples.cameras}, lights {samples.lights}, objects {samples.objects}, "
          f"{samples.corners_per_frame} vertices/frame → {samples.count} lit pairs in {analyse_s:.1f} s; "
          f"max |u|,|v| = {max(np.abs(u).max(), np.abs(v).max()):.3f}, w ∈ [{w.min():.3f}, {w.max():.3f}]; "
          f"error at {len(pick)} pairs of frames {between[0]}…{between[-1]}", flush=True)

    field, _ = bake_settings.load_field(bake_settings.settings_from_material(material))
    sizes = tuple(int(x) for x in args.sizes.split(","))
    gain = scene_gain.measure_scene_gain(field, samples.wi[samples.lit], samples.wv[samples.lit],
                                           full_resolution=args.full_resolution, sizes=sizes, max_L=args.max_L,
                                           eval_wi=ewi[pick], eval_wv=ewv[pick], w_margin=analysis.FIT_W_MARGIN,
                                           log=lambda m: print(f"  {m}", flush=True))
    addon_best = None
    errors_module, reference = sub("precompute.error_metrics"), sub("precompute.reference")
    spectra = sub("precompute.spectra")
    ref = reference.reference_xyz(field.heights_um, field.pixel_size_um, ewi[pick], ewv[pick],
                                  spectra.spectral_weights("E"))
    scale = errors_module.reference_scale(ref)
    for size in sizes:
        dilations = [int(x) for x in args.addon_dilate.split(",")] if args.addon_dilate else [analysis.fit_dilate(size)]
        for dilate in dilations:
            fit = analysis.fit_domain(samples, size, exponent=2.0, dilate=dilate)
            t1 = time.perf_counter()
            tables = fit.domain.bake(field, args.max_L)
            bake_s = time.perf_counter() - t1
            cover = scene_domain.coverage(fit.domain, *scene_domain.scene_uvw(ewi[pick], ewv[pick]))
            errs = [float(np.percentile(errors_module.relative_error(tables.evaluate(ewi[pick], ewv[pick], L), ref,
                                                                      scale), 95)) for L in range(1, args.max_L + 1)]
            print(f"  add-on fit {size}², dilate {dilate}: bake {bake_s:.1f} s, w intervals hold {cover:.1%}, "
                  f"p95 by L " + ", ".join(f"{e:.1e}" for e in errs), flush=True)
            for L, e in enumerate(errs, 1):
                if e <= gain.target_p95:
                    c = scene_gain.Config("scene", size, fit.domain.extent, L, tables.nbytes(4, L), bake_s, e,
                                            e, e, fit.domain.mean_w_width, 2.0)
                    if addon_best is None or c.bytes_float32 < addon_best[0].bytes_float32:
                        addon_best = (c, dilate)
                    break
    print(f"\nfield {field.heights_um.shape[1]}×{field.heights_um.shape[0]} px, target p95 error "
          f"{gain.target_p95 * 100:.2f} % (paper domain, {gain.baseline.resolution}², L = {gain.baseline.L}); "
          f"scene grid's w intervals hold {gain.coverage:.1%} of the error's pairs\n")
    print("| tables | grid | L | memory f32 | bake (s) | error p95 | mean w width |")
    print("|---|---|---|---|---|---|---|")
    print(_row("paper domain, baseline", gain.baseline))
    print(_row("paper domain, cheapest at the target", gain.best_full))
    print(_row("scene-fitted, cheapest at the target", gain.best_scene))
    if addon_best is not None:
        print(_row(f"add-on fit (dilate {addon_best[1]}), cheapest at the target", addon_best[0]))
        base = gain.best_full or gain.baseline
        print(f"\nadd-on fit vs cheapest paper domain: {addon_best[0].bytes_float32 / base.bytes_float32:.1%} of the "
              f"memory, L {base.L} → {addon_best[0].L}")
    results = {"pairs_fit": samples.count, "pairs_error": int(len(pick)), "analysis_s": analyse_s,
               "target_p95": gain.target_p95, "coverage": gain.coverage}
    for key in ("baseline", "best_full", "best_scene"):
        c = getattr(gain, key)
        results[key] = None if c is None else {k: getattr(c, k) for k in (
            "kind", "resolution", "extent", "exponent", "L", "bytes_float32", "bake_s", "err_p95", "mean_w_width")}
    for against in ("baseline", "best_full"):
        s = gain.savings(against)
        if s:
            print(f"\nscene-fitted vs {against.replace('_', ' ')}: {s['memory_ratio']:.1%} of the memory, "
                  f"{s['bake_time_ratio']:.1%} of the bake time, L {s['tables'][0]} → {s['tables'][1]}")
            results[f"savings_vs_{against}"] = s
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
