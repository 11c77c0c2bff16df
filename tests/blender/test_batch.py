"""The headless batch command, end to end in fresh Python processes running bpy.

Each subprocess installs the extension zip into its own throw-away Blender user folder
and calls ``bl_ext.user_default.chebdiff.chebdiff_addon.bake.batch.main(argv)`` (what
``blender -b FILE -c chebdiff ...`` calls through ``bpy.utils.register_cli_command``;
bpy-as-a-module cannot take ``-c`` itself).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

SCRIPT = r"""
import importlib, json, sys
import bpy
result = bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default", enable_on_install=True)
assert result == {"FINISHED"}, result
batch = importlib.import_module("bl_ext.user_default.chebdiff.chebdiff_addon.bake.batch")
code = batch.main(json.loads(sys.argv[2]))
sys.stdout.flush()
sys.stderr.flush()
if bpy.app.version < (5, 0, 0):  # bpy-module 4.2 segfaults at exit after add-ons with callbacks
    import os
    os._exit(code)
sys.exit(code)
"""


def run_batch(zip_path, tmp_path, argv):
    user = tmp_path / f"user-{len(list(tmp_path.glob('user-*')))}"
    user.mkdir()
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(user))
    return subprocess.run([sys.executable, "-c", SCRIPT, str(zip_path), json.dumps(argv)],
                          capture_output=True, text=True, env=env, timeout=300)


@pytest.fixture
def scene_file(empty_scene, bpy_module, tmp_path):
    bpy = bpy_module
    bpy.ops.mesh.primitive_plane_add()
    plane = bpy.context.active_object
    plane.name = "Plane"
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    mesh = plane.data
    bpy.data.objects.remove(plane)
    bpy.data.meshes.remove(mesh)
    return path


SMALL = ["--builtin", "--field-size", "64", "--resolution", "51", "--max-L", "2", "-L", "2"]


def test_batch_bake_and_save(extension_zip, scene_file, tmp_path, bpy_module, empty_scene):
    bpy = bpy_module
    result = run_batch(extension_zip, tmp_path, ["bake", "--blend", str(scene_file), "--object", "Plane", *SMALL,
                                                 "--save"])
    assert result.returncode == 0, result.stdout + result.stderr
    assert "chebdiff:" in result.stdout and "%" in result.stdout  # progress lines
    assert f"saved {scene_file}" in result.stdout
    bpy.ops.wm.open_mainfile(filepath=str(scene_file))
    plane = bpy.data.objects["Plane"]
    material = plane.active_material
    assert material is not None and material.name == "Diffraction Skin"
    record = json.loads(material["chebdiff_tables"])
    assert record["L"] == 2 and record["grid_size"] == 51
    bake_settings = empty_scene.chebdiff_addon.bake.bake_settings
    bake_worker = empty_scene.chebdiff_addon.bake.bake_worker
    settings = bake_settings.settings_from_material(material)
    reference = bake_worker.compute_tables(settings, bake_settings.load_field(settings)[0])
    for m in range(2):
        image = bpy.data.images[f"chebdiff.Diffraction Skin.T{m:02d}"]
        assert image.packed_file is not None and not image.use_half_precision
        flat = np.empty(51 * 51 * 4, dtype=np.float32)
        image.pixels.foreach_get(flat)
        np.testing.assert_array_equal(flat.reshape(51, 51, 4)[..., :3], reference.images[m])


def test_batch_failures(extension_zip, scene_file, tmp_path):
    result = run_batch(extension_zip, tmp_path, ["bake", "--blend", str(scene_file), "--object", "Nope", *SMALL])
    assert result.returncode == 2
    assert "--object 'Nope': no such object" in result.stderr and "Plane" in result.stderr

    bad = tmp_path / "broken.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    result = run_batch(extension_zip, tmp_path, ["bake", "--blend", str(scene_file), "--object", "Plane",
                                                 "--heightfield", str(bad), "--resolution", "51", "--max-L", "2"])
    assert result.returncode == 2
    assert "broken.png" in result.stderr

    result = run_batch(extension_zip, tmp_path, ["bake", "--blend", str(scene_file), "--object", "Plane",
                                                 "--resolution", "50"])
    assert result.returncode == 2 and "--resolution 50: must be odd" in result.stderr

    result = run_batch(extension_zip, tmp_path, ["bake", "--object"])
    assert result.returncode == 2 and "--object" in result.stderr


def test_batch_help(extension_zip, tmp_path):
    result = run_batch(extension_zip, tmp_path, ["bake", "--help"])
    assert result.returncode == 0, result.stderr
    for option in ("--object", "--material", "--heightfield", "--pixel-size-um", "--height-um", "-L", "--max-L",
                   "--resolution", "--method", "--tiles", "--save"):
        assert option in result.stdout, option
    result = run_batch(extension_zip, tmp_path, ["--help"])
    assert result.returncode == 0 and "bake" in result.stdout


def test_batch_main_in_process(empty_scene, bpy_module, capsys):
    """main() returns codes (never exits) when called inside a running Blender."""
    batch = empty_scene.chebdiff_addon.bake.batch
    assert batch.main(["bake", "--object", "Missing"]) == 2
    assert "--object 'Missing': no such object" in capsys.readouterr().err
    assert batch.main([]) == 2
    assert batch.blend_from_command_line(["blender", "-b", "x.blend", "-c", "chebdiff"]) is None  # bpy module


# --------------------------------------------------------------------------- data the call must not lose

def _plane_wearing(bpy, material_name: str | None):
    bpy.ops.mesh.primitive_plane_add()
    plane = bpy.context.active_object
    plane.name = "Plane"
    if material_name:
        plane.data.materials.append(bpy.data.materials.new(material_name))
    return plane


def _materials(bpy) -> dict:
    return {m.name: (m.library is not None, m.get("chebdiff_tables")) for m in bpy.data.materials}


def _refused(batch, capsys, argv, fragment) -> str:
    code = batch.main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("chebdiff: error: "), err
    assert fragment in lines[0], lines[0]
    return lines[0]


def test_an_unknown_material_is_refused_unless_asked_for(empty_scene, bpy_module, capsys):
    """A typo in --material used to create a material and put it in the object's slot, exit 0."""
    bpy = bpy_module
    plane = _plane_wearing(bpy, "PlaneMat")
    batch = empty_scene.chebdiff_addon.bake.batch
    before = _materials(bpy)
    line = _refused(batch, capsys, ["bake", "--object", "Plane", "--material", "PlaneMatt", *SMALL],
                    "--material 'PlaneMatt': no such material")
    assert "PlaneMat" in line and "pass --new-material to create it" in line
    assert _materials(bpy) == before and plane.active_material.name == "PlaneMat"
    assert batch.main(["bake", "--object", "Plane", "--material", "PlaneMatt", "--new-material", *SMALL]) == 0
    assert plane.active_material.name == "PlaneMatt" and "PlaneMat" in bpy.data.materials
    assert json.loads(bpy.data.materials["PlaneMatt"]["chebdiff_tables"])["grid_size"] == 51


def test_linked_and_packed_library_data_are_refused_before_the_bake(empty_scene, bpy_module, capsys, tmp_path):
    """Linked material, linked object, packed library: exit 0 and "saved" before, with no bake in the file."""
    bpy = bpy_module
    library = tmp_path / "library.blend"
    bpy.ops.mesh.primitive_plane_add()
    shared = bpy.context.active_object
    shared.name = "LibPlane"
    shared.data.materials.append(bpy.data.materials.new("LibMat"))
    bpy.data.libraries.write(str(library), {shared, bpy.data.materials["LibMat"]})
    bpy.data.objects.remove(shared)
    bpy.data.materials.remove(bpy.data.materials["LibMat"])
    with bpy.data.libraries.load(str(library), link=True) as (source, linked):
        linked.objects = ["LibPlane"]
    bpy.context.scene.collection.objects.link(linked.objects[0])
    plane = _plane_wearing(bpy, None)
    plane.data.materials.append(bpy.data.materials["LibMat"])
    batch = empty_scene.chebdiff_addon.bake.batch
    before = _materials(bpy)
    _refused(batch, capsys, ["bake", "--object", "Plane", *SMALL], f"--material 'LibMat' is linked from the library "
                                                                   f"{library}")
    _refused(batch, capsys, ["bake", "--object", "LibPlane", *SMALL], "--object 'LibPlane' is linked from the library")
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    bpy.ops.file.pack_libraries()
    assert bpy.data.libraries[0].packed_file is not None
    line = _refused(batch, capsys, ["bake", "--object", "Plane", *SMALL, "--save"], "--material 'LibMat' is linked")
    assert "(packed into this file)" in line and "make it local first" in line
    assert _materials(bpy) == before and not any(i.name.startswith("chebdiff.") for i in bpy.data.images)


def test_a_failed_fit_to_scene_leaves_nothing_assigned(empty_scene, bpy_module, capsys):
    """No camera to fit to: the bake fails, and the new material it had put on the plane is gone again."""
    bpy = bpy_module
    plane = _plane_wearing(bpy, None)
    batch = empty_scene.chebdiff_addon.bake.batch
    code = batch.main(["bake", "--object", "Plane", "--fit-scene", *SMALL])
    err = capsys.readouterr().err
    assert code == 1 and "chebdiff: error: " in err, err
    assert len(plane.data.materials) == 0 and "Diffraction Skin" not in bpy.data.materials


def test_a_read_only_blend_is_refused_before_the_bake_with_save(empty_scene, bpy_module, capsys, tmp_path):
    bpy = bpy_module
    _plane_wearing(bpy, "PlaneMat")
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    path.chmod(0o444)
    immutable = os.geteuid() == 0  # root ignores modes
    if immutable and subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode != 0:
        pytest.skip("root cannot make a file read-only here (no chattr +i)")
    content = path.read_bytes()
    try:
        _refused(empty_scene.chebdiff_addon.bake.batch, capsys, ["bake", "--object", "Plane", *SMALL, "--save"],
                 f"--save {path}: the file is read-only")
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(path)], check=True)
    assert path.read_bytes() == content and bpy.data.materials["PlaneMat"].get("chebdiff_tables") is None


def test_a_damaged_blend_is_refused_with_exit_2(extension_zip, scene_file, tmp_path):
    damaged = tmp_path / "damaged.blend"
    damaged.write_bytes(scene_file.read_bytes()[:200])
    result = run_batch(extension_zip, tmp_path, ["bake", "--blend", str(damaged), "--object", "Plane", *SMALL])
    lines = [line for line in result.stderr.splitlines() if line.startswith("chebdiff: error: ")]
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    assert len(lines) == 1 and f"--blend {damaged}: Blender cannot open it" in lines[0], result.stderr


def test_an_object_without_material_gets_a_new_one_not_another_objects(empty_scene, bpy_module, capsys):
    bpy = bpy_module
    batch = empty_scene.chebdiff_addon.bake.batch
    dressed = _plane_wearing(bpy, None)
    assert batch.main(["bake", "--object", "Plane", *SMALL]) == 0, capsys.readouterr().err
    skin = dressed.active_material
    record = skin["chebdiff_tables"]
    bare = _plane_wearing(bpy, None)
    assert bare.name == "Plane.001"
    assert batch.main(["bake", "--object", "Plane.001", *SMALL, "--resolution", "31"]) == 0, capsys.readouterr().err
    assert bare.active_material != skin and bare.active_material.name.startswith("Diffraction Skin.")
    assert skin["chebdiff_tables"] == record and dressed.active_material == skin
