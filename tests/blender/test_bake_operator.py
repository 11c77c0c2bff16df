"""The bake through the real operators and the worker, with small fields (64², 51², max_L 2)."""
from __future__ import annotations

import json
import threading

import numpy as np
import pytest

FIELD_PX = 64
RESOLUTION = 51
MAX_L = 2


def _plane(bpy, material_name="Skin", **settings):
    bpy.ops.mesh.primitive_plane_add()
    obj = bpy.context.active_object
    material = bpy.data.materials.new(material_name)
    obj.data.materials.append(material)
    s = material.chebdiff
    s.builtin_size_px = FIELD_PX
    s.resolution = RESOLUTION
    s.max_L = MAX_L
    for key, value in settings.items():
        setattr(s, key, value)
    return obj, material


def _pixels(image) -> np.ndarray:
    width, height = image.size
    flat = np.empty(width * height * 4, dtype=np.float32)
    image.pixels.foreach_get(flat)
    return flat.reshape(height, width, 4)


def _chebdiff_images(bpy, material_name="Skin"):
    return sorted(i.name for i in bpy.data.images if i.name.startswith(f"chebdiff.{material_name}."))


def _names(material_name: str, L: int, domain: bool = False) -> list[str]:
    """The image names of L tables, the sampling images and the domain image."""
    names = [f"chebdiff.{material_name}.T{m:02d}" for m in range(L)]
    names += [f"chebdiff.{material_name}.{kind}" for kind in ("rows", "columns", "pdf")]
    return sorted(names + ([f"chebdiff.{material_name}.domain"] if domain else []))


def _tree_snapshot(material):
    if material.node_tree is None:
        return None
    tree = material.node_tree
    return (sorted((n.name, n.bl_idname) for n in tree.nodes),
            sorted((link.from_node.name, link.from_socket.identifier, link.to_node.name, link.to_socket.identifier)
                   for link in tree.links),
            dict(tree.items()) if hasattr(tree, "items") else None)


def _reference_tables(ext, material):
    """The same bake computed directly with the precompute code (deterministic)."""
    bake_settings = ext.chebdiff_addon.bake.bake_settings
    bake_worker = ext.chebdiff_addon.bake.bake_worker
    settings = bake_settings.settings_from_material(material)
    field, _ = bake_settings.load_field(settings)
    return bake_worker.compute_tables(settings, field)


@pytest.fixture
def baked(empty_scene, bpy_module):
    bpy = bpy_module
    obj, material = _plane(bpy)
    assert bpy.ops.chebdiff.bake(material=material.name) == {'FINISHED'}
    return obj, material


def test_bake_writes_float_packed_images(empty_scene, bpy_module, baked, tmp_path):
    bpy = bpy_module
    ext = empty_scene
    obj, material = baked
    assert _chebdiff_images(bpy) == _names("Skin", 2)
    reference = _reference_tables(ext, material)
    record = json.loads(material["chebdiff_tables"])
    assert record["method"] == "chebyshev" and record["L"] == MAX_L and record["grid_size"] == RESOLUTION
    assert record["images"] == ["chebdiff.Skin.T00", "chebdiff.Skin.T01"] and record["domain_image"] is None
    np.testing.assert_array_equal(record["scales"], reference.scales)
    assert bpy.data.images["chebdiff.Skin.T00"]["chebdiff_tables"] == material["chebdiff_tables"]
    sampling = ext.precompute.importance.build(reference)
    pdf = _pixels(bpy.data.images["chebdiff.Skin.pdf"])[..., 0]
    np.testing.assert_allclose(pdf, sampling.pdf.astype(np.float32), rtol=1e-6)
    np.testing.assert_array_equal(_pixels(bpy.data.images["chebdiff.Skin.rows"])[0, :, 0], sampling.row_slots)
    for m in range(MAX_L):
        image = bpy.data.images[f"chebdiff.Skin.T{m:02d}"]
        assert image.is_float and not image.use_half_precision
        assert image.packed_file is not None
        assert image.colorspace_settings.name == "Non-Color"
        assert image.alpha_mode == 'CHANNEL_PACKED'
        assert tuple(image.size) == (RESOLUTION, RESOLUTION)
        assert image["chebdiff_index"] == m and image["chebdiff_scale"] == reference.scales[m]
        pixels = _pixels(image)
        np.testing.assert_array_equal(pixels[..., :3], reference.images[m])  # row 0 = v = -2 = bottom
        np.testing.assert_array_equal(pixels[..., 3], 1.0)
    s = material.chebdiff
    assert s.status == 'DONE' and s.last_error == ""
    # The bake's threads add their wavelength batches in the order they finish (float32 partial sums).
    assert s.error_by_L() == pytest.approx(reference.meta["truncation_error_by_L"], rel=1e-5)
    # read_tables reconstructs exactly what was baked
    tables = ext.chebdiff_addon.shading.table_images.read_tables(material)
    np.testing.assert_array_equal(tables.images, reference.images)
    assert tables.grid == reference.grid and tables.method == "chebyshev"
    # the packed float32 data survive a save and a reload
    path = tmp_path / "baked.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    for m in range(MAX_L):
        image = bpy.data.images[f"chebdiff.Skin.T{m:02d}"]
        assert not image.use_half_precision
        np.testing.assert_array_equal(_pixels(image)[..., :3], reference.images[m])


def test_rebake_updates_images_in_place(empty_scene, bpy_module, baked):
    bpy = bpy_module
    obj, material = baked
    pointers = {name: bpy.data.images[name].as_pointer() for name in _chebdiff_images(bpy)}
    material.chebdiff.resolution = 31
    # INVOKE (what a UI button does) runs synchronously in background mode
    assert bpy.ops.chebdiff.bake('INVOKE_DEFAULT', material="Skin") == {'FINISHED'}
    assert _chebdiff_images(bpy) == sorted(pointers)
    reference = _reference_tables(empty_scene, material)
    for name, pointer in pointers.items():
        image = bpy.data.images[name]
        assert image.as_pointer() == pointer  # the same datablock, rewritten
        assert image.is_float and not image.use_half_precision and image.packed_file is not None
        kind = name.rsplit(".", 1)[1]
        if kind in ("rows", "columns", "pdf"):  # the sampling images: sized by the cells, 30 rows
            assert image.size[1] == (1 if kind == "rows" else 30)
            continue
        assert tuple(image.size) == (31, 31)
        np.testing.assert_array_equal(_pixels(image)[..., :3], reference.images[image["chebdiff_index"]])
    # fewer tables: the surplus image goes, nothing is left behind
    material.chebdiff.max_L = 1
    material.chebdiff.L = 1
    assert bpy.ops.chebdiff.bake(material="Skin") == {'FINISHED'}
    assert _chebdiff_images(bpy) == _names("Skin", 1)
    assert len(bpy.data.images) == 4 + sum(1 for i in bpy.data.images if not i.name.startswith("chebdiff.Skin."))
    orphans = [i.name for i in bpy.data.images if i.users == 0]
    assert orphans == []


def _cancel_after_first_progress(job):
    seen = []

    def progress(fraction, message):
        seen.append(fraction)
        job.cancel()

    job.on_progress = progress
    return seen


def test_cancelled_bake_keeps_previous_tables(empty_scene, bpy_module, baked):
    bpy = bpy_module
    bake_worker = empty_scene.chebdiff_addon.bake.bake_worker
    bake_results = empty_scene.chebdiff_addon.bake.bake_results
    obj, material = baked
    before = {name: _pixels(bpy.data.images[name]).copy() for name in _chebdiff_images(bpy)}
    tree_before = _tree_snapshot(material)
    record_before = material["chebdiff_tables"]
    material.chebdiff.resolution = 31  # what the cancelled bake would have written
    # the real worker function, run here, cancelled after its first progress callback
    job = bake_worker.new_job(material)
    seen = _cancel_after_first_progress(job)
    job.run()
    assert job.state == 'CANCELLED' and len(seen) == 1 and job.tables is None
    level, message = bake_results.finish_job(material, job)
    assert level == 'WARNING' and "cancelled" in message
    # and the same on a worker thread, as the modal operator runs it
    job = bake_worker.new_job(material)
    seen = _cancel_after_first_progress(job)
    job.start()
    assert isinstance(job._thread, threading.Thread)
    job.join(60)
    assert job.finished and job.state == 'CANCELLED'
    bake_results.finish_job(material, job)
    assert _chebdiff_images(bpy) == sorted(before)
    for name, pixels in before.items():
        np.testing.assert_array_equal(_pixels(bpy.data.images[name]), pixels)
    assert _tree_snapshot(material) == tree_before
    assert material["chebdiff_tables"] == record_before
    assert material.chebdiff.status == 'DONE' and "cancelled" in material.chebdiff.last_error
    assert bake_worker.ACTIVE_JOBS == {}


def test_threaded_bake_completes(empty_scene, bpy_module):
    bpy = bpy_module
    bake_worker = empty_scene.chebdiff_addon.bake.bake_worker
    bake_results = empty_scene.chebdiff_addon.bake.bake_results
    obj, material = _plane(bpy)
    job = bake_worker.new_job(material)
    fractions = []
    job.on_progress = lambda f, m: fractions.append(f)
    job.start()
    job.join(120)
    assert job.state == 'DONE' and fractions and fractions[-1] == 1.0
    level, message = bake_results.finish_job(material, job)
    assert level in ('INFO', 'WARNING'), message
    assert _chebdiff_images(bpy) == _names("Skin", 2)


def _truncated_png(path):
    from PIL import Image

    heights = (np.random.default_rng(0).random((64, 64)) * 255).astype(np.uint8)
    Image.fromarray(heights).save(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path


def test_corrupt_heightfield_is_reported(empty_scene, bpy_module, baked, tmp_path):
    bpy = bpy_module
    obj, material = baked
    before = _pixels(bpy.data.images["chebdiff.Skin.T00"]).copy()
    bad = _truncated_png(tmp_path / "truncated.png")
    with pytest.raises(RuntimeError, match="truncated.png"):
        bpy.ops.chebdiff.import_heightfield(filepath=str(bad), material="Skin")
    assert material.chebdiff.source == 'BUILTIN'  # not taken
    material.chebdiff.source = 'FILE'
    material.chebdiff.filepath = str(bad)
    with pytest.raises(RuntimeError, match="truncated.png"):
        bpy.ops.chebdiff.bake(material="Skin")
    assert "truncated.png" in material.chebdiff.last_error
    np.testing.assert_array_equal(_pixels(bpy.data.images["chebdiff.Skin.T00"]), before)
    # Blender carries on: a good field bakes afterwards
    material.chebdiff.source = 'BUILTIN'
    assert bpy.ops.chebdiff.bake(material="Skin") == {'FINISHED'}
    assert material.chebdiff.last_error == ""


def test_import_heightfield_sets_file(empty_scene, bpy_module, tmp_path):
    bpy = bpy_module
    obj, material = _plane(bpy)
    heights = np.random.default_rng(1).random((64, 64)) * 0.2
    path = tmp_path / "field.npy"
    np.save(path, heights)
    assert bpy.ops.chebdiff.import_heightfield(filepath=str(path), material="Skin") == {'FINISHED'}
    assert material.chebdiff.source == 'FILE' and material.chebdiff.filepath == str(path)
    assert bpy.ops.chebdiff.bake(material="Skin") == {'FINISHED'}
    record = json.loads(material["chebdiff_tables"])
    assert record["meta"]["heightfield_source"] == str(path)


def test_load_tables_and_errors(empty_scene, bpy_module, tmp_path):
    bpy = bpy_module
    ext = empty_scene
    obj, material = _plane(bpy)
    reference = _reference_tables(ext, material)
    from importlib import import_module

    tablefile = import_module(ext.__name__ + ".precompute.tablefile")
    path = tablefile.save_tables(reference, tmp_path / "tables.exr")
    assert bpy.ops.chebdiff.load_tables(filepath=str(path), material="Skin") == {'FINISHED'}
    for m in range(MAX_L):
        np.testing.assert_array_equal(_pixels(bpy.data.images[f"chebdiff.Skin.T{m:02d}"])[..., :3], reference.images[m])
    bogus = tmp_path / "bogus.exr"
    bogus.write_bytes(b"not an exr at all")
    with pytest.raises(RuntimeError, match="bogus.exr"):
        bpy.ops.chebdiff.load_tables(filepath=str(bogus), material="Skin")
    missing = tmp_path / "missing.exr"
    with pytest.raises(RuntimeError, match="missing.exr"):
        bpy.ops.chebdiff.load_tables(filepath=str(missing), material="Skin")
    np.testing.assert_array_equal(_pixels(bpy.data.images["chebdiff.Skin.T00"])[..., :3], reference.images[0])


def test_reachable_domain_writes_domain_image(empty_scene, bpy_module):
    bpy = bpy_module
    obj, material = _plane(bpy, domain='REACHABLE')
    assert bpy.ops.chebdiff.bake(material="Skin") == {'FINISHED'}
    assert _chebdiff_images(bpy) == _names("Skin", 2, domain=True)
    tables = empty_scene.chebdiff_addon.shading.table_images.read_tables(material)
    reference = _reference_tables(empty_scene, material)
    np.testing.assert_array_equal(tables.w_range, reference.w_range)
    material.chebdiff.domain = 'PAPER'
    assert bpy.ops.chebdiff.bake(material="Skin") == {'FINISHED'}
    assert _chebdiff_images(bpy) == _names("Skin", 2)


def test_taylor_bake(empty_scene, bpy_module):
    bpy = bpy_module
    obj, material = _plane(bpy, method='TAYLOR')
    material.chebdiff.max_L = 2
    with pytest.raises(RuntimeError, match="odd"):
        bpy.ops.chebdiff.bake(material="Skin")
    material.chebdiff.max_L = 3
    material.chebdiff.L = 3
    assert bpy.ops.chebdiff.bake(material="Skin") == {'FINISHED'}
    assert json.loads(material["chebdiff_tables"])["method"] == "taylor"
    assert _chebdiff_images(bpy) == _names("Skin", 3)
    material.chebdiff.L = 2  # Method B sums an odd number of powers
    assert material.chebdiff.L == 3


def test_apply_and_remove_skin(empty_scene, bpy_module):
    bpy = bpy_module
    bpy.ops.mesh.primitive_plane_add()
    plane = bpy.context.active_object
    bpy.ops.mesh.primitive_cube_add(location=(3, 0, 0))
    cube = bpy.context.active_object
    plane.select_set(True)
    material = bpy.data.materials.new("Diffraction Skin")  # small settings instead of the defaults
    material.chebdiff.builtin_size_px = FIELD_PX
    material.chebdiff.resolution = RESOLUTION
    material.chebdiff.max_L = MAX_L
    assert bpy.ops.chebdiff.apply_skin() == {'FINISHED'}
    assert plane.active_material == material and cube.active_material == material
    assert _chebdiff_images(bpy, "Diffraction Skin") == _names("Diffraction Skin", 2)
    assert material.chebdiff.status == 'DONE'
    # applying again reuses the baked tables (no second bake)
    seconds = material.chebdiff.bake_seconds
    assert bpy.ops.chebdiff.apply_skin() == {'FINISHED'}
    assert material.chebdiff.bake_seconds == seconds
    assert bpy.ops.chebdiff.remove_skin() == {'FINISHED'}
    assert plane.active_material is None and cube.active_material is None
    assert "Diffraction Skin" not in bpy.data.materials
    assert _chebdiff_images(bpy, "Diffraction Skin") == []


def test_duplicated_renamed_and_long_named_materials(empty_scene, bpy_module, baked):
    bpy = bpy_module
    obj, material = baked
    duplicate = material.copy()  # "Skin.001", still naming Skin's images in its record
    assert duplicate.name == "Skin.001"
    assert bpy.ops.chebdiff.bake(material="Skin.001") == {'FINISHED'}
    assert _chebdiff_images(bpy) == sorted(_names("Skin.001", 2) + _names("Skin", 2))
    assert bpy.ops.chebdiff.bake(material="Skin") == {'FINISHED'}  # must not touch Skin.001's images
    assert len(_chebdiff_images(bpy)) == 10
    material.name = "Renamed"
    assert bpy.ops.chebdiff.bake(material="Renamed") == {'FINISHED'}
    names = sorted(i.name for i in bpy.data.images if i.name.startswith("chebdiff."))
    assert names == sorted(_names("Renamed", 2) + _names("Skin.001", 2))
    long_name = "A rather long material name for a diffraction skin, sixty"
    material.name = long_name
    for _ in range(2):
        assert bpy.ops.chebdiff.bake(material=long_name) == {'FINISHED'}
    record = json.loads(material["chebdiff_tables"])
    assert all(bpy.data.images.get(name) is not None for name in record["images"])
    assert len([i for i in bpy.data.images if i.name.startswith("chebdiff.")]) == 10
    assert empty_scene.chebdiff_addon.shading.table_images.read_tables(material) is not None
