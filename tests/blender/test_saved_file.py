"""A saved .blend renders the same on a Blender that has no chebdiff installed.

The scene of ``test_material_render`` is built with the installed extension, rendered,
saved; then a fresh Python process (``bpy`` with an empty ``BLENDER_USER_RESOURCES``:
no extension, no add-on, auto-run of scripts off) opens the file and renders it again.
The pixels must be identical: packed float images, the internal OSL text (with its
compiled bytecode in the node) and non-scripted drivers carry everything. The child
also moves the sun and checks that the drivers follow (they run without Python).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_material_render import bake_tables, build_scene, eevee_engine, read_exr, render_pixels  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.every_version]

CHILD = r"""
import json, sys
import bpy
path, out = sys.argv[1], sys.argv[2]
bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
import addon_utils
enabled = [m for m in bpy.context.preferences.addons.keys() if "chebdiff" in m]
scene = bpy.context.scene
scene.render.filepath = out
bpy.ops.render.render(write_still=True)
material = bpy.data.materials["Skin"]
sun = bpy.data.objects["Sun"]
sun.rotation_euler = (0.25, 0.5, 0.75)
sun.data.energy = 2.5
bpy.context.view_layer.update()
nodes = material.node_tree.nodes["chebdiff Diffraction"].node_tree.nodes
rotation = [nodes["Light 0 Rotation"].inputs[i].default_value for i in range(3)]
energy = nodes["Light 0 Energy"].outputs[0].default_value
print("CHILD_RESULT " + json.dumps({"enabled": enabled, "has_chebdiff_rna": hasattr(material, "chebdiff"),
                                     "rotation": rotation, "energy": energy,
                                     "autoexec": bpy.context.preferences.filepaths.use_scripts_auto_execute}))
"""


@pytest.fixture(scope="module")
def tables(extension):
    return bake_tables(extension)


@pytest.mark.parametrize("case", ["cycles_osl", "cycles_nodes", "eevee"])
def test_saved_file_renders_without_the_extension(case, empty_scene, bpy_module, tables, tmp_path):
    bpy = bpy_module
    engine = eevee_engine(bpy) if case == "eevee" else "CYCLES"
    size = 16 if case == "eevee" else 32
    build_scene(bpy, empty_scene, tables, engine, osl=(case == "cycles_osl"), size=size)
    here = render_pixels(bpy, tmp_path / "here.exr")
    blend = tmp_path / f"{case}.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    assert all(image.packed_file is not None for image in bpy.data.images if image.name.startswith("chebdiff."))

    user = tempfile.mkdtemp(prefix="chebdiff-no-extension-")
    env = dict(os.environ, BLENDER_USER_RESOURCES=user)
    env.pop("PYTHONPATH", None)
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    there_path = tmp_path / "there.exr"
    proc = subprocess.run([sys.executable, str(script), str(blend), str(there_path)], env=env, cwd=str(tmp_path),
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    line = next(text for text in proc.stdout.splitlines() if text.startswith("CHILD_RESULT "))
    child = json.loads(line[len("CHILD_RESULT "):])
    assert child["enabled"] == [] and not child["has_chebdiff_rna"], child
    assert not child["autoexec"], child
    assert np.allclose(child["rotation"], [0.25, 0.5, 0.75], atol=1e-5), child
    assert abs(child["energy"] - 2.5) < 1e-6, child
    there = read_exr(there_path)
    print(f"{case}: peak {np.abs(here).max():.4f}, max |here − there| {np.abs(here - there).max():.3g}")
    assert np.abs(here).max() > 0.05
    assert np.array_equal(here, there), float(np.abs(here - there).max())


DEMO_CHILD = r"""
import json, sys
import bpy
import numpy as np
path, out = sys.argv[1], sys.argv[2]
bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)
result = {"enabled": [m for m in bpy.context.preferences.addons.keys() if "chebdiff" in m]}
for name in ("Snake", "Lab"):
    scene = bpy.data.scenes[name]
    scene.render.resolution_x, scene.render.resolution_y = 80, 60
    scene.cycles.samples = 4
    scene.frame_set(30 if name == "Snake" else 1)
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.filepath = out + name + ".exr"
    bpy.ops.render.render(write_still=True, scene=name)
    image = bpy.data.images.load(scene.render.filepath)
    pixels = np.array(image.pixels[:]).reshape(-1, 4)[:, :3]
    chroma = pixels.max(axis=1) - pixels.min(axis=1)
    result[name] = {"max": float(pixels.max()), "chroma_p99": float(np.quantile(chroma, 0.99)),
                    "negative": int((pixels < 0).sum())}
print("CHILD_RESULT " + json.dumps(result))
"""


def committed_demo(bpy) -> Path:
    """The committed demo.blend (skips on a Blender older than the 5.0 that wrote it)."""
    if bpy.app.version < (5, 0, 0):
        pytest.skip("demo.blend is written by Blender 5.0, whose file format Blender 4.2 cannot read "
                    "(on 4.2, regenerate it with scripts/make_demo_blend.py)")
    demo = Path(__file__).resolve().parents[2] / "demo.blend"
    assert demo.is_file(), "run scripts/make_demo_blend.py"
    return demo


def test_committed_demo_blend_renders_without_the_extension(bpy_module, tmp_path):
    """demo.blend (committed, < 5 MB) renders colourful diffraction on a Blender without chebdiff."""
    demo = committed_demo(bpy_module)
    assert demo.stat().st_size < 5e6
    env = dict(os.environ, BLENDER_USER_RESOURCES=tempfile.mkdtemp(prefix="chebdiff-no-extension-"))
    script = tmp_path / "demo_child.py"
    script.write_text(DEMO_CHILD)
    proc = subprocess.run([sys.executable, str(script), str(demo), str(tmp_path / "demo_")], env=env,
                          cwd=str(tmp_path), capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    line = next(text for text in proc.stdout.splitlines() if text.startswith("CHILD_RESULT "))
    result = json.loads(line[len("CHILD_RESULT "):])
    print(f"demo.blend: {result}")
    assert result["enabled"] == []
    for name in ("Snake", "Lab"):
        assert result[name]["max"] > 0.2, result
        assert result[name]["chroma_p99"] > 0.05, result  # saturated colours, not grey or black
        assert result[name]["negative"] == 0, result


def test_the_demo_emits_no_negative_light_in_either_engine(empty_scene, bpy_module, tmp_path):
    """demo.blend with the add-on: Cycles (OSL, as saved) and EEVEE renders have no negative pixel."""
    bpy = bpy_module
    bpy.ops.wm.open_mainfile(filepath=str(committed_demo(bpy)), load_ui=False)
    scene = bpy.data.scenes["Snake"]
    scene.render.resolution_x, scene.render.resolution_y = 96, 72
    scene.cycles.samples = 8
    scene.frame_set(16)
    counts = {}
    items = bpy.types.RenderSettings.bl_rna.properties["engine"].enum_items.keys()
    for engine in ("CYCLES", "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in items else "BLENDER_EEVEE"):
        scene.render.engine = engine
        empty_scene.chebdiff_addon.shading.material_sync.sync_scene(scene)
        scene.render.image_settings.file_format = "OPEN_EXR"
        scene.render.image_settings.color_depth = "32"
        scene.render.filepath = str(tmp_path / f"{engine}.exr")
        bpy.ops.render.render(write_still=True, scene=scene.name)
        image = bpy.data.images.load(scene.render.filepath)
        pixels = np.array(image.pixels[:]).reshape(-1, 4)[:, :3]
        counts[engine] = (int((pixels < 0).sum()), float(pixels.max()))
    print(f"demo negative pixels (count, max): {counts}")
    assert all(count == 0 and peak > 0.05 for count, peak in counts.values()), counts
