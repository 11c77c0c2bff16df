#!/usr/bin/env python3
"""The main demo: build and install the extension, bake, render the snake and the lab.

    .venv/bin/python scripts/demo.py --out out [--frames 1,16,32,48] [--samples 8]

1. builds the extension zip (``scripts/build_extension.py``: ``build_extension(dir,
   wheels=False)``; this venv has scipy, colour-science and OpenEXR);
2. installs and enables it in a throw-away ``BLENDER_USER_RESOURCES`` (never the
   user's own Blender configuration);
3. creates the demo scene (``scripts/make_demo_blend.py``: a snake wearing Diffraction
   Skin with a moving light and camera, and the paper's Figure 1 lab in scene "Lab"),
   bakes the built-in finger field with the add-on's bake (251² tables), saves it as
   ``out/demo_scene.blend``;
4. renders frames of the snake and one of the lab with Cycles (320×240, few samples)
   to ``out/`` and prints the paths.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ADDON_MODULE = "bl_ext.user_default.chebdiff"


def _load(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def install_extension(work: Path):
    """Build the zip and install it into the (temporary) user resources; returns the package."""
    build = _load(ROOT / "scripts" / "build_extension.py", "chebdiff_build_extension")
    zips = build.build_extension(work / "dist", wheels=False)
    import bpy

    result = bpy.ops.extensions.package_install_files(filepath=str(zips[0]), repo="user_default",
                                                       enable_on_install=True)
    if result != {"FINISHED"} or ADDON_MODULE not in sys.modules:
        raise RuntimeError(f"installing {zips[0]} failed: {result}")
    return sys.modules[ADDON_MODULE], zips[0]


def render(scene, frame: int, path: Path, samples: int) -> float:
    import bpy

    window = bpy.context.window
    if window is not None:
        window.scene = scene
    scene.frame_set(frame)
    scene.cycles.samples = samples
    scene.render.filepath = str(path)
    scene.render.image_settings.file_format = "PNG"
    start = time.perf_counter()
    bpy.ops.render.render(write_still=True, scene=scene.name)
    return time.perf_counter() - start


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out", help="output folder (default: out)")
    parser.add_argument("--frames", default="1,16,32,48", help="snake frames to render")
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--resolution", type=int, default=251, help="table resolution (odd)")
    args = parser.parse_args(argv)
    out = Path(args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()

    work = Path(tempfile.mkdtemp(prefix="chebdiff-demo-"))
    user = work / "blender_user"
    user.mkdir()
    if "bpy" in sys.modules:
        raise RuntimeError("bpy was imported before BLENDER_USER_RESOURCES could be set")
    os.environ["BLENDER_USER_RESOURCES"] = str(user)
    try:
        pkg, zip_path = install_extension(work)
        print(f"demo: installed {zip_path.name} into a temporary Blender user folder", flush=True)
        sys.path.insert(0, str(ROOT / "scripts"))
        import make_demo_blend

        blend = make_demo_blend.build_demo(pkg, out=out / "demo_scene.blend", resolution=args.resolution)
        import bpy

        written = []
        snake = bpy.data.scenes["Snake"]
        for frame in [int(f) for f in args.frames.split(",") if f.strip()]:
            path = out / f"snake_{frame:04d}.png"
            seconds = render(snake, frame, path, args.samples)
            written.append(path)
            print(f"demo: rendered {path} ({seconds:.1f} s)", flush=True)
        if "Lab" in bpy.data.scenes and bpy.data.scenes["Lab"].camera is not None:
            path = out / "lab_0001.png"
            seconds = render(bpy.data.scenes["Lab"], 1, path, args.samples)
            written.append(path)
            print(f"demo: rendered {path} ({seconds:.1f} s)", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"demo: done in {time.perf_counter() - started:.0f} s", flush=True)
    print(f"demo: scene {blend}")
    for path in written:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
