#!/usr/bin/env python3
"""Render cost of Diffraction Skin: CPU time per render sample with the skin vs the Principled base alone.

    .venv/bin/python benchmarks/render_cost.py [--blend demo.blend] [--samples 128] [--eevee-samples 16]
        [--repeats 3] [--width 160 --height 120] [--frame 16] [--lights 1,8,32]
        [--paths svm,svm-sampled,osl,osl-sampled,eevee] [--views demo,close-up] [--json out.json]

The demo's snake scene (eight lights of every kind, the HDRI-like world) is rendered for each
Cycles shading path — SVM nodes and OSL, each with every light at every sample and with *Sampled*
light sampling (``-sampled``) — and for EEVEE (``eevee``: on Blender 5.3+ the group's light-loop
output, which the material's EEVEE output renders), once with the full skin (Principled base + the
diffraction group) and once with the material's outputs relinked to the Principled base alone
(same scene, lights, samples and shading path; shadows wherever the path casts them). ``--lights``
sets the scene's light count: the key light alone, the demo's eight, or the eight and copies of
its glints around the snake.

``svm-floor`` and ``osl-floor`` measure the smallest term the add-on builds: the group built for the
first of the render's lights alone (the key light with ``--lights 1``) at its centre, one table
evaluation and its shadow ray per shading point, no shape and no world, in the same scene against
the same base.

A render's time is a fixed part (scene sync, BVH, image loading, shader compilation, OSL's JIT: seconds
at these sizes) plus its samples' shading, which is what a production render of many pixels and
samples pays. Each configuration is therefore rendered at one sample and at ``--samples``,
skin and base in turn, ``--repeats`` times after a warm-up, and the cost of a sample is the
difference of the times over ``--samples`` − 1; ``ratio`` is the median of the repeats' ratios, each
from renders that ran close together. One line per case:

    render_cost: view=<demo|close-up> lights=<N> path=<svm|svm-sampled|osl|osl-sampled|eevee|svm-floor|osl-floor>
        ratio=<skin/base> spread=<the lowest>-<the highest repeat's ratio>
        total_ratio=<skin/base of one whole render at --samples> ...

``ratio`` is of the CPU time of the render threads per sample, which other jobs on a shared machine
disturb far less than the wall clock; ``spread`` shows how far the repeats disagree (other jobs
and the fixed part's own variation, about 0.2 s between renders here, fall on each difference);
``total_ratio`` includes the fixed part, as a short preview render pays it. EEVEE here runs on the
software OpenGL (llvmpipe), about 1.6 s of CPU per sample at 160×120, so it renders
``--eevee-samples``; EEVEE keeps a compiled material between renders, so after each change of
setting a render of one sample compiles it before the timed ones.
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VIEWS = {"demo": None, "close-up": ((-1.2, 0.12, 0.5), (-1.2, 0.3, 0.1))}


def open_demo(blend: str, frame: int, width: int, height: int):
    """(bpy, make_demo_blend, the add-on package, the "Snake" scene) of ``blend`` opened at ``frame``,
    ``width`` × ``height``, on the CPU, every sample rendered and none denoised (the samples' cost alone),
    in a throw-away Blender user folder."""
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
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.use_denoising = False
    return bpy, make_demo_blend, pkg, scene


def set_view(make_demo_blend, camera, view: str) -> None:
    """Pose ``camera`` for one of :data:`VIEWS`; "demo" keeps the demo's own animated camera."""
    pose = VIEWS[view]
    if pose is not None:  # the body filling most of the frame: the skin's worst case
        camera.animation_data_clear()
        camera.location = pose[0]
        make_demo_blend.look_at(camera, pose[1])


def timed_render(bpy, scene) -> float:
    """CPU seconds of every thread of this process in one render: on a machine shared with other jobs
    the CPU time still measures the render's own work."""
    cpu = time.process_time()
    bpy.ops.render.render(write_still=False, scene=scene.name)
    return time.process_time() - cpu


@dataclass
class RenderCost:
    """CPU seconds of one render sample and of one whole render at ``samples`` (the best of the repeats)."""

    per_sample: float
    total: float


def set_samples(scene, count: int) -> None:
    """The render's samples, in Cycles and in EEVEE."""
    scene.cycles.samples = count
    scene.eevee.taa_render_samples = count


def render_costs(bpy, scene, settings: dict, samples: int, repeats: int) -> tuple[dict, list]:
    """({name: :class:`RenderCost`}, [per repeat: {name: CPU s per sample}]) of the scene under each of
    ``settings`` ({name: a function that applies it}). Each repeat renders every setting at one sample
    and at ``samples``, after a warm-up render of each, so that a slow spell of a shared machine falls
    on all of them; in EEVEE, which compiles a changed material at its next render and keeps it, the
    warm-up follows each change."""
    if samples < 2:
        raise ValueError(f"--samples {samples}: at least 2, so that a sample's cost can be told from the render's")
    scene.render.filepath = os.path.join(tempfile.gettempdir(), "chebdiff_bench.png")
    set_samples(scene, 1)
    for apply in settings.values():
        apply()
        bpy.ops.render.render(write_still=False, scene=scene.name)  # warm-up
    eevee = scene.render.engine != "CYCLES"
    rounds, totals = [], []
    for _ in range(repeats):
        times = {}
        for name, apply in settings.items():
            apply()
            if eevee:
                set_samples(scene, 1)
                bpy.ops.render.render(write_still=False, scene=scene.name)
            for count in (1, samples):
                set_samples(scene, count)
                times[name, count] = timed_render(bpy, scene)
        rounds.append({name: max(times[name, samples] - times[name, 1], 1e-9) / (samples - 1) for name in settings})
        totals.append({name: times[name, samples] for name in settings})
    costs = {name: RenderCost(min(r[name] for r in rounds), min(t[name] for t in totals)) for name in settings}
    return costs, rounds


def repeat_ratios(rounds: list, name: str, against: str) -> list[float]:
    """Per :func:`render_costs`' repeat, setting ``name``'s time per sample over ``against``'s: each
    repeat's renders ran close together."""
    return [r[name] / r[against] for r in rounds]


def median_ratio(rounds: list, name: str, against: str) -> float:
    """The median of :func:`repeat_ratios`."""
    return statistics.median(repeat_ratios(rounds, name, against))


def floor_group(bpy, pkg, make_demo_blend, material, scene):
    """A group built for ``material``'s tables and the first of the render's lights at its centre
    alone, without the world: one table evaluation and its shadow ray per shading point."""
    skin_material = make_demo_blend.submodule(pkg, "chebdiff_addon.shading.skin_material")
    diffraction_group = make_demo_blend.submodule(pkg, "chebdiff_addon.shading.diffraction_group")
    record, tables, layouts, _ = skin_material.desired_record(material, scene)
    group = bpy.data.node_groups.new("chebdiff render-cost floor", "ShaderNodeTree")
    diffraction_group.build(group, dict(tables, world=None), [(layouts[0][0], "POINT")], record["path"],
                            record["mode"], record["soft_samples"])
    return group


def _set_output(material, owned: dict, base_only: bool, group=None) -> None:
    """The skin, or its Principled base alone, in the output for every engine and in the owned EEVEE
    output where there is one; ``group``: the diffraction group the skin uses."""
    tree = material.node_tree
    if group is not None:
        tree.nodes[owned["group"]].node_tree = group
    for output, skin in (("output", "add"), ("eevee_output", "eevee_add")):
        if owned[output] in tree.nodes:
            source = tree.nodes[owned["base"] if base_only else owned[skin]]
            tree.links.new(source.outputs[0], tree.nodes[owned[output]].inputs["Surface"])


def eevee_engine(bpy) -> str:
    """EEVEE's engine name: ``BLENDER_EEVEE_NEXT`` in 4.2, ``BLENDER_EEVEE`` from 4.3 on."""
    items = bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items.keys()
    return "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in items else "BLENDER_EEVEE"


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
    parser.add_argument("--samples", type=int, default=128,
                        help="the render's samples (the other has one): enough that the fixed part's variation "
                             "stays a few per cent of the samples' time")
    parser.add_argument("--eevee-samples", type=int, default=16, help="the EEVEE render's samples (the other has one)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--width", type=int, default=160)
    parser.add_argument("--height", type=int, default=120)
    parser.add_argument("--frame", type=int, default=16)
    parser.add_argument("--lights", default="8", help="comma-separated light counts (1, 8, or more)")
    parser.add_argument("--paths", default="svm,svm-sampled,osl,osl-sampled",
                        help="comma-separated: svm, svm-sampled, osl, osl-sampled, eevee, svm-floor, osl-floor")
    parser.add_argument("--views", default="demo,close-up")
    parser.add_argument("--json", default="")
    args = parser.parse_args(argv)

    bpy, make_demo_blend, pkg, scene = open_demo(args.blend, args.frame, args.width, args.height)
    sync_scene = make_demo_blend.submodule(pkg, "chebdiff_addon.shading.material_sync").sync_scene
    owned = make_demo_blend.submodule(pkg, "chebdiff_addon.contract").OWNED_NODES
    skin = bpy.data.materials[make_demo_blend.SKIN]
    results = {"blender": bpy.app.version_string, "samples": args.samples, "eevee_samples": args.eevee_samples,
               "resolution": [args.width, args.height], "frame": args.frame, "threads": os.cpu_count(), "cases": []}
    for view in args.views.split(","):
        set_view(make_demo_blend, scene.camera, view)
        for count in (int(c) for c in args.lights.split(",")):
            used = set_light_count(bpy, scene, count)
            for path in args.paths.split(","):
                floor, eevee = path.endswith("-floor"), path == "eevee"
                scene.render.engine = eevee_engine(bpy) if eevee else "CYCLES"
                scene.cycles.shading_system = path.startswith("osl")
                skin.chebdiff.light_sampling = "SAMPLED" if path.endswith("-sampled") else "ALL"
                sync_scene(scene)
                group_node = skin.node_tree.nodes[owned["group"]]
                group = group_node.node_tree
                measured = floor_group(bpy, pkg, make_demo_blend, skin, scene) if floor else group
                samples = args.eevee_samples if eevee else args.samples
                costs, rounds = render_costs(bpy, scene, {
                    "base": functools.partial(_set_output, skin, owned, base_only=True, group=measured),
                    "skin": functools.partial(_set_output, skin, owned, base_only=False, group=measured)},
                    samples, args.repeats)
                group_node.node_tree = group
                if floor:
                    bpy.data.node_groups.remove(measured)
                base, full = costs["base"], costs["skin"]
                ratios = repeat_ratios(rounds, "skin", "base")
                ratio = statistics.median(ratios)
                total_ratio = full.total / base.total
                results["cases"].append({"view": view, "lights": used, "path": path,
                                         "base_cpu_s_per_sample": base.per_sample,
                                         "skin_cpu_s_per_sample": full.per_sample, "ratio": ratio,
                                         "ratios": ratios,
                                         "base_cpu_s": base.total, "skin_cpu_s": full.total,
                                         "total_ratio": total_ratio})
                print(f"render_cost: view={view} lights={used} path={path} ratio={ratio:.2f} "
                      f"spread={min(ratios):.2f}-{max(ratios):.2f} total_ratio={total_ratio:.2f} (CPU s per sample: "
                      f"Principled only {base.per_sample:.3f}, Diffraction Skin {full.per_sample:.3f}; whole render at "
                      f"{samples} samples {base.total:.2f} and {full.total:.2f} s; L = {skin.chebdiff.L}, "
                      f"{args.width}x{args.height}, Blender {bpy.app.version_string})", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
