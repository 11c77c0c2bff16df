"""Tables shared between materials and objects: nothing of one changes when another is baked or loaded.

A duplicate (``material.copy()``, Blender's Duplicate) starts with its original's table images; a rebake of
either must leave the other's images, record and renders as they were. Load Tables onto an object without
a material makes a new material, never takes another object's, and is refused while a bake of the
material runs (the bake would replace what it loaded when it finishes).
"""
from __future__ import annotations

import hashlib
import json

import pytest
import test_bad_input
from test_bad_input import _assert_unchanged, _state
from test_bake_operator import _pixels, _plane

table_files = test_bad_input.table_files  # the good and broken table files, a fixture


def _bad_input_pc(ext):
    """precompute's modules in the extension's own copy, by name."""
    return lambda name: test_bad_input._pc(ext, name)


def _texture_images(tree, seen=None) -> set:
    """Every image an image-texture node inside ``tree`` (and its groups, recursively) samples."""
    seen = set() if seen is None else seen
    found = set()
    for node in tree.nodes:
        if node.bl_idname == "ShaderNodeTexImage" and node.image is not None:
            found.add(node.image)
        elif node.bl_idname == "ShaderNodeGroup" and node.node_tree is not None and node.node_tree not in seen:
            seen.add(node.node_tree)
            found |= _texture_images(node.node_tree, seen)
    return found


def _contents(images) -> dict:
    return {image.name: (tuple(image.size), hashlib.sha256(_pixels(image).tobytes()).hexdigest()) for image in images}


def _baked_plane(bpy, name):
    """A plane wearing ``name``, baked, lit by a point light (so its group samples the tables)."""
    bpy.ops.object.light_add(type='POINT', location=(0.0, 0.0, 3.0))
    obj, material = _plane(bpy, name)
    assert bpy.ops.chebdiff.apply_skin(material=name) == {'FINISHED'}
    assert material.chebdiff.status == 'DONE'
    return obj, material


@pytest.mark.parametrize("change", [{"resolution": 31}, {"height_um": 0.6}], ids=["resolution", "height"])
def test_rebaking_the_original_leaves_its_duplicate_alone(change, empty_scene, bpy_module):
    """The copy's render peak went 0.77 → 2.94 when its original was rebaked, its record still saying 51²."""
    bpy = bpy_module
    _, original = _baked_plane(bpy, "Skin")
    bpy.ops.mesh.primitive_plane_add(location=(3, 0, 0))
    other = bpy.context.active_object
    copy = original.copy()
    other.data.materials.append(copy)
    record, rendered = copy["chebdiff_tables"], _texture_images(copy.node_tree)
    before = _contents(rendered)
    assert {image.name for image in rendered} & set(json.loads(record)["images"])  # the copy samples the tables
    for key, value in change.items():
        setattr(original.chebdiff, key, value)
    assert bpy.ops.chebdiff.bake(material="Skin") == {'FINISHED'}
    assert copy["chebdiff_tables"] == record and _contents(_texture_images(copy.node_tree)) == before
    assert _texture_images(copy.node_tree) == rendered  # the same images, untouched
    ours = json.loads(original["chebdiff_tables"])
    assert not set(ours["images"]) & set(json.loads(record)["images"])
    assert _texture_images(original.node_tree).isdisjoint(rendered)
    size = change.get("resolution", 51)
    assert all(tuple(bpy.data.images[n].size) == (size, size) for n in ours["images"])
    # the duplicate's own bake then gives it images of its own, and nothing is left that no record names
    assert bpy.ops.chebdiff.bake(material=copy.name) == {'FINISHED'}
    named = set()
    for material in (original, copy):
        r = json.loads(material["chebdiff_tables"])
        named |= set(r["images"]) | set(r["sampling_images"].values()) | ({r["domain_image"]} - {None})
    assert {i.name for i in bpy.data.images if i.name.startswith("chebdiff.")} == named
    assert json.loads(original["chebdiff_tables"]) == ours


def test_load_tables_on_an_object_without_material_takes_no_other_material(empty_scene, bpy_module, table_files):
    """It used to take the other object's 'Diffraction Skin' and replace its tables (51² → 21²)."""
    bpy = bpy_module
    _, material = _baked_plane(bpy, "Diffraction Skin")
    before = _state(bpy, material)
    bpy.ops.mesh.primitive_plane_add(location=(3, 0, 0))
    bare = bpy.context.active_object
    assert bpy.ops.chebdiff.load_tables(filepath=str(table_files / "good.exr")) == {'FINISHED'}
    after = _state(bpy, material)
    for key in ("record", "tree", "settings"):
        assert after[key] == before[key], key
    assert {name: after["images"].get(name) for name in before["images"]} == before["images"]
    loaded = bare.active_material
    assert loaded is not None and loaded != material and loaded.name.startswith("Diffraction Skin.")
    assert json.loads(loaded["chebdiff_tables"])["grid_size"] == 21


def test_load_tables_during_a_running_bake_is_refused(empty_scene, bpy_module, table_files):
    """Accepted before, and silently overwritten when the bake finished."""
    bpy = bpy_module
    ext = empty_scene
    bake_worker = ext.chebdiff_addon.bake.bake_worker
    _, material = _baked_plane(bpy, "Skin")
    before = _state(bpy, material)
    job = bake_worker.new_job(material)
    bake_worker.ACTIVE_JOBS[job.material_name] = job
    material.name = "Skin renamed"  # the job is found by the material, not by its name
    try:
        with pytest.raises(RuntimeError, match="a bake of 'Skin renamed' is running and would replace these tables"):
            bpy.ops.chebdiff.load_tables(filepath=str(table_files / "good.exr"), material=material.name)
    finally:
        bake_worker.ACTIVE_JOBS.pop(job.material_name, None)
    material.name = "Skin"
    _assert_unchanged(bpy, material, before)


def test_a_material_samples_its_tables_and_three_other_images(empty_scene, bpy_module):
    """The Taylor limit's arithmetic: EEVEE counted 40 samplers for 35 tables with a sun of visible size and a
    lit world (37 with a point light), two of them its own; the material's tree holds the rest."""
    import math

    from test_material_render import build_scene

    bpy = bpy_module
    pc = _bad_input_pc(empty_scene)
    table_images = empty_scene.chebdiff_addon.shading.table_images
    L = table_images.GPU_SAMPLERS - table_images.OTHER_SAMPLERS
    tables = pc("taylor").bake_taylor(pc("procedural").finger_nanostructure(16, 0.05), L=L,
                                      grid=pc("texgrid").TexelGrid(5), units="physical")
    material, _, sun = build_scene(bpy, empty_scene, tables, "CYCLES", size=8)
    material.chebdiff.L = L
    sun.data.angle = math.radians(10.0)  # a light of visible size: the BRDF's sampling images
    bpy.context.scene.world.node_tree.nodes["Background"].inputs[0].default_value = (0.2, 0.3, 0.5, 1.0)
    empty_scene.chebdiff_addon.shading.skin_material.refresh(material, force=True, capture_world=True)
    sampled = _texture_images(material.node_tree)
    tables_sampled = {image for image in sampled if image.name.startswith("chebdiff.Skin.T")}
    assert len(tables_sampled) == L
    others = sorted(image.name for image in sampled - tables_sampled)
    assert others == ["chebdiff.Skin.columns", "chebdiff.Skin.pdf", "chebdiff.Skin.rows"]  # + EEVEE's own two
    with pytest.raises(ValueError, match=f"L {L + 2}: a material samples each table as an image"):
        table_images.check_renderable("taylor", L + 2, False, "L")
