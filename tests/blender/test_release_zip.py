"""The released zip on the Blender this suite runs: installed from a Python that has only bpy.

``make test`` runs this file on every tested Blender (5.3 in ``.venv``, 5.2 and 4.2 LTS in their
own environments). The zip is built as ``make extension`` builds it (the linux-x64 platform only,
to keep the download small), with the wheels of every Python a supported Blender runs. A fresh
process then sees nothing of this virtual environment but bpy and the packages bpy itself
requires (linked into a folder of their own; ``python -S`` keeps site-packages off ``sys.path``):
SciPy, colour-science and OpenEXR can only come from the zip's wheels. In that process the zip is
installed and enabled with ``bpy.ops.extensions.package_install_files``, a material is baked with
the batch command and rendered with Cycles.
"""
from __future__ import annotations

import importlib.metadata
import importlib.util
import json
import os
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RUNTIME_IMPORTS = ("scipy", "colour", "OpenEXR", "tifffile", "gwyfile")

SCRIPT = r"""
import importlib, importlib.util, json, math, sys
for name in ("scipy", "colour", "OpenEXR"):
    assert importlib.util.find_spec(name) is None, f"{name} is visible before the install"
import bpy
zip_path, out = sys.argv[1], sys.argv[2]
result = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
assert result == {"FINISHED"}, result
assert "bl_ext.user_default.chebdiff" in bpy.context.preferences.addons
batch = importlib.import_module("bl_ext.user_default.chebdiff.chebdiff_addon.bake.batch")
bpy.ops.mesh.primitive_plane_add()
bpy.context.active_object.name = "Plane"
code = batch.main(["bake", "--object", "Plane", "--builtin", "--field-size", "64", "--resolution", "51",
                   "--max-L", "2", "-L", "2"])
assert code == 0, code
modules = {}
for name in %(imports)r:
    module = importlib.import_module(name)
    modules[name] = module.__file__
scene = bpy.context.scene
bpy.ops.object.camera_add(location=(0, 0, 3))
scene.camera = bpy.context.active_object
bpy.ops.object.light_add(type="SUN", location=(0, 0, 3))
scene.render.engine = "CYCLES"
scene.cycles.samples = 4
scene.render.resolution_x = scene.render.resolution_y = 32
scene.render.filepath = out
scene.render.image_settings.file_format = "OPEN_EXR"
bpy.ops.render.render(write_still=True)
image = bpy.data.images.load(out)
pixels = list(image.pixels)
print("RESULT " + json.dumps({"modules": modules, "version": list(bpy.app.version),
                              "finite": all(math.isfinite(p) for p in pixels), "peak": max(pixels)}), flush=True)
sys.stdout.flush()
if bpy.app.version < (5, 0, 0):  # bpy-module 4.2 segfaults at exit after add-ons with callbacks
    import os
    os._exit(0)
"""


def _build_script():
    spec = importlib.util.spec_from_file_location("chebdiff_build_extension", ROOT / "scripts" / "build_extension.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _requirement_names(dist: importlib.metadata.Distribution) -> list[str]:
    names = []
    for requirement in dist.requires or ():
        if "extra ==" in requirement:
            continue
        names.append(re.split(r"[\s;<>=!~\[(]", requirement, maxsplit=1)[0])
    return names


def only_bpy_path(folder: Path) -> Path:
    """A folder that links bpy and the distributions it requires (recursively), nothing else."""
    folder.mkdir()
    todo, seen = ["bpy"], set()
    while todo:
        name = todo.pop()
        key = re.sub(r"[-_.]+", "-", name).lower()
        if key in seen:
            continue
        seen.add(key)
        try:
            dist = importlib.metadata.distribution(name)
        except importlib.metadata.PackageNotFoundError:  # required only under another marker (Python version)
            continue
        site = Path(dist.locate_file(""))
        tops = {Path(str(f)).parts[0] for f in dist.files or () if not str(f).startswith("..")}
        for top in tops:
            if not (folder / top).exists() and (site / top).exists():
                (folder / top).symlink_to(site / top)
        todo.extend(_requirement_names(dist))
    return folder


@pytest.fixture(scope="module")
def release_zip(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("release")
    zips = _build_script().build_extension(out, wheels=True, platforms=["linux-x64"])
    assert len(zips) == 1, zips
    return zips[0]


def test_zip_carries_a_wheel_set_for_each_python(release_zip):
    build = _build_script()
    with zipfile.ZipFile(release_zip) as z:
        manifest = tomllib.loads(z.read("blender_manifest.toml").decode())
        names = z.namelist()
    wheels = [Path(w).name for w in manifest["wheels"]]
    assert all(f"wheels/{w}" in names for w in wheels)
    assert manifest["platforms"] == ["linux-x64"]
    for python in build.PYTHON_VERSIONS:
        tag = "cp" + python.replace(".", "")
        for dist in ("scipy", "openexr", "pillow"):
            assert [w for w in wheels if w.lower().startswith(dist + "-") and f"-{tag}-" in w], (dist, tag, wheels)
    pure = [w.split("-")[0] for w in wheels if w.endswith("-none-any.whl")]
    assert len(pure) == len(set(pure)), wheels


def test_installs_bakes_and_renders_from_a_python_with_only_bpy(release_zip, tmp_path):
    site = only_bpy_path(tmp_path / "only-bpy")
    assert not {p.name for p in site.iterdir()} & {"scipy", "colour", "OpenEXR"}
    user = tmp_path / "user"
    user.mkdir()
    bootstrap = f"import sys; sys.path.insert(0, {str(site)!r}); sys.argv[1:1] = []\n"
    result = subprocess.run(
        [sys.executable, "-S", "-c", bootstrap + SCRIPT % {"imports": RUNTIME_IMPORTS}, str(release_zip),
         str(tmp_path / "render.exr")],
        capture_output=True, text=True, timeout=600,
        env=dict(os.environ, BLENDER_USER_RESOURCES=str(user), PYTHONNOUSERSITE="1"))
    lines = [line for line in result.stdout.splitlines() if line.startswith("RESULT ")]
    assert result.returncode == 0 and lines, result.stdout[-3000:] + result.stderr[-3000:]
    report = json.loads(lines[0].removeprefix("RESULT "))
    import bpy

    assert tuple(report["version"]) == tuple(bpy.app.version)
    for name, path in report["modules"].items():
        assert path.startswith(str(user)), (name, path)  # from the zip's wheels, in the throw-away user folder
    assert report["finite"] and report["peak"] > 0
    assert "DeprecationWarning" not in result.stderr, result.stderr[-3000:]
