#!/usr/bin/env python3
"""The floor of the skin's render cost: its texture reads and shadow rays alone, per render sample.

    .venv/bin/python benchmarks/render_cost_floor.py [--paths svm,osl] [--orders 2,4] [--samples 32]
        [--repeats 3] [--width 160 --height 120]

In the close-up of ``render_cost.py`` (the skin filling the frame) with the key light alone, the
diffraction group reads at each shading point, for a light of visible size and the world:

- the light's sample: L table texels (bilinear) at its half-vector and the BRDF density's texel
  for the MIS weight, at directions that vary smoothly over the frame;
- the BRDF's draw: the row, column and density texels that draw it and L table texels at the
  drawn direction, a direction that is random from pixel to pixel;

2L + 4 reads, and two shadow rays (the light sample's and the draw's). The floor material adds to
the Principled base an emission of only those reads (at coordinates that are smooth and random in
the same proportion) and rays, summed, with no other arithmetic: no exact node term can cost less.
One line per case, with the same timing as ``render_cost.py``:

    render_cost_floor: view=close-up lights=1 path=<svm|osl> L=<L> reads=<2L+4> rays=2 ratio=<floor/base>
        skin_ratio=<the skin's own, at its L>
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import render_cost  # noqa: E402

#: Scale of the smooth coordinates: about 1.5 table widths over the close-up's frame.
SMOOTH_SCALE = 3.0


def floor_surface(builder, base_shader, table_images, sampling_images, order: int):
    """The base plus an emission of 2·order + 4 texture reads and two shadow rays (see the module docstring)."""
    b = builder
    geometry = b.node("ShaderNodeNewGeometry")
    position, normal = geometry.outputs["Position"], geometry.outputs["Normal"]
    smooth = b.vmath("FRACTION", b.vmath("SCALE", position, scale=SMOOTH_SCALE))
    random = b.node("ShaderNodeTexWhiteNoise", [(0, position)], noise_dimensions="3D").outputs["Color"]
    reads = ([(image, smooth, "Linear") for image in table_images[:order]] + [(sampling_images[2], smooth, "Closest")]
             + [(image, random, "Closest") for image in sampling_images]
             + [(image, random, "Linear") for image in table_images[:order]])
    total = None
    for k, (image, coordinate, interpolation) in enumerate(reads):
        shifted = b.vmath("ADD", coordinate, (0.01 * k, 0.02 * k, 0.0))  # no two reads at one texel
        value = b.node("ShaderNodeTexImage", [(0, shifted)], image=image, interpolation=interpolation,
                       extension="EXTEND").outputs["Color"]
        total = value if total is None else b.vmath("ADD", total, value)
    origin = b.vmath("MULTIPLY_ADD", normal, (1e-4, 1e-4, 1e-4), position)
    direction = b.vmath("NORMALIZE", b.vmath("ADD", normal, b.vmath("SUBTRACT", random, (0.5, 0.5, 0.5))))
    for _ in range(2):
        ray = b.node("ShaderNodeRaycast", [("Position", origin), ("Direction", direction), ("Length", 1e4)])
        total = b.vmath("SCALE", total, scale=b.math("SUBTRACT", 1.0, ray.outputs["Is Hit"]))
    emission = b.node("ShaderNodeEmission", [("Color", total), ("Strength", 0.01)])
    return b.node("ShaderNodeAddShader", [(0, base_shader), (1, emission.outputs[0])]).outputs[0], len(reads)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--blend", default=str(render_cost.ROOT / "demo.blend"))
    parser.add_argument("--paths", default="svm,osl")
    parser.add_argument("--orders", default="2,4", help="comma-separated L of the floor (the paper's 2–4)")
    parser.add_argument("--samples", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--width", type=int, default=160)
    parser.add_argument("--height", type=int, default=120)
    parser.add_argument("--frame", type=int, default=16)
    args = parser.parse_args(argv)

    bpy, make_demo_blend, pkg, scene = render_cost.open_demo(args.blend, args.frame, args.width, args.height)
    nodes = make_demo_blend.submodule(pkg, "chebdiff_addon.shading.nodes")
    owned = make_demo_blend.submodule(pkg, "chebdiff_addon.contract").OWNED_NODES
    sync_scene = make_demo_blend.submodule(pkg, "chebdiff_addon.shading.material_sync").sync_scene
    render_cost.set_view(make_demo_blend, scene.camera, "close-up")
    lights = render_cost.set_light_count(bpy, scene, 1)
    skin = bpy.data.materials[make_demo_blend.SKIN]
    skin.chebdiff.light_sampling = "ALL"
    tree = skin.node_tree
    prefix = f"chebdiff.{skin.name}."
    table_images = sorted((i for i in bpy.data.images if i.name.startswith(prefix + "T")), key=lambda i: i.name)
    sampling_images = [bpy.data.images[prefix + kind] for kind in ("rows", "columns", "pdf")]
    orders = [int(x) for x in args.orders.split(",")]
    if max(orders) > len(table_images):
        parser.error(f"--orders {args.orders}: {args.blend} holds {len(table_images)} tables")
    builder = nodes.Builder(tree, y0=-2000.0)
    floors = {order: floor_surface(builder, tree.nodes[owned["base"]].outputs[0], table_images, sampling_images, order)
              for order in orders}
    output = tree.nodes[owned["output"]].inputs["Surface"]

    def connect(socket):
        return lambda: tree.links.new(socket, output)

    for path in args.paths.split(","):
        scene.cycles.shading_system = path == "osl"
        sync_scene(scene)
        settings = {"base": connect(tree.nodes[owned["base"]].outputs[0]),
                    "skin": connect(tree.nodes[owned["add"]].outputs[0])}
        settings.update({f"floor L={order}": connect(socket) for order, (socket, _) in floors.items()})
        _, rounds = render_cost.render_costs(bpy, scene, settings, args.samples, args.repeats)
        skin_ratio = render_cost.median_ratio(rounds, "skin", "base")
        for order, (_, reads) in floors.items():
            ratio = render_cost.median_ratio(rounds, f"floor L={order}", "base")
            print(f"render_cost_floor: view=close-up lights={lights} path={path} L={order} reads={reads} rays=2 "
                  f"ratio={ratio:.2f} skin_ratio={skin_ratio:.2f} (the skin at L = {skin.chebdiff.L}; "
                  f"{args.width}x{args.height}, 1 and {args.samples} samples, median of {args.repeats}, "
                  f"Blender {bpy.app.version_string})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
