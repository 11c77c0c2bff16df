#!/usr/bin/env python3
"""The demo's snake three ways, under the demo's lights: Diffraction Skin as created, a Principled
BSDF of the same pigment, and a thin-film Principled.

    .venv/bin/python scripts/compare_materials.py [--out docs/images] [--frame 16] [--samples 16]

The skin is the material ``scripts/make_demo_blend.py`` bakes, with no edits. The Principled BSDF
has the skin's Base Color and Blender's own defaults otherwise (specular level 0.5, roughness 0.5):
what the snake looks like without diffraction. The thin-film Principled is the closest a
Principled BSDF comes to an iridescent skin by hand: the same pigment, roughness 0.25 and a
keratin film (IOR 1.55) 380 nm thick (Blender 4.2 and newer). Writes ``demo_snake.png`` (the
skin, as ``make demo`` renders that frame), ``demo_principled.png`` and ``demo_thin_film.png`` and
prints each render's time.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

#: Thickness (nm) and IOR of the thin-film Principled's film: keratin, a first-order blue-green.
FILM_NM, FILM_IOR = 380.0, 1.55
FILM_ROUGHNESS = 0.25


def principled(name: str, base_color, thin_film: bool):
    import bpy

    material = bpy.data.materials.new(name)
    if material.node_tree is None:
        material.use_nodes = True
    bsdf = next(n for n in material.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    bsdf.inputs["Base Color"].default_value = (*base_color, 1.0)
    if thin_film:
        bsdf.inputs["Roughness"].default_value = FILM_ROUGHNESS
        bsdf.inputs["Thin Film Thickness"].default_value = FILM_NM
        bsdf.inputs["Thin Film IOR"].default_value = FILM_IOR
    return material


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=str(ROOT / "docs" / "images"))
    parser.add_argument("--frame", type=int, default=16)
    parser.add_argument("--samples", type=int, default=16)
    args = parser.parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    import make_demo_blend
    from demo import render

    make_demo_blend.build_demo(out=Path(tempfile.mkdtemp(prefix="chebdiff-compare-")) / "demo.blend")
    import bpy

    scene = bpy.data.scenes["Snake"]
    snake = bpy.data.objects["Snake"]
    skin = snake.data.materials[0]
    pigment = tuple(skin.chebdiff.base_color)
    variants = [("snake", skin), ("principled", principled("Principled", pigment, thin_film=False)),
                ("thin_film", principled("Thin Film", pigment, thin_film=True))]
    for name, material in variants:
        snake.data.materials[0] = material
        path = out / f"demo_{name}.png"
        seconds = render(scene, args.frame, path, args.samples)
        print(f"compare_materials: {path} ({seconds:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
