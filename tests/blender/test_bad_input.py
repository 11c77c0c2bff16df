"""Bad input in Blender: refused up front with one line naming the value or file, nothing changed.

Every case of the issue's Blender side, in real bpy: the batch command (in process, and two cases in a
subprocess), the operators (Bake, Fit Tables to Scene, Import Height Field, Load Tables), a scan file's own
units and the Override Units toggle, missing table images (a Cycles render: black, not magenta), a rename
during a threaded bake, and more lights than one group evaluates. A refusal must leave the previous tables
(image pixels and properties, the record), the material's node tree and every setting but ``last_error``
exactly as they were.
"""
from __future__ import annotations

import hashlib
import importlib
import json
import math
import re
import threading
import time

import numpy as np
import pytest
from test_bake_operator import FIELD_PX, MAX_L, RESOLUTION, _pixels, _plane
from test_batch import run_batch
from test_panels import _draw, _texts

#: A refusal comes before any work: far below the 14–55 s the bakes of such input took.
REFUSAL_SECONDS = 5.0


def _pc(ext, name):
    """A module of the extension's own copy of precompute."""
    return importlib.import_module(f"{ext.__name__}.precompute.{name}")


# --------------------------------------------------------------------------- snapshots

def _settings(material) -> dict:
    """Every setting of ``material.chebdiff`` but ``last_error`` (which says why a refusal happened)."""
    s = material.chebdiff
    values = {}
    for prop in s.bl_rna.properties:
        if prop.identifier in ("rna_type", "last_error"):
            continue
        value = getattr(s, prop.identifier)
        values[prop.identifier] = tuple(value) if prop.type == 'FLOAT' and prop.is_array else value
    return values


def _images(bpy) -> dict:
    """Every table image: its size, a hash of its pixels and its custom properties."""
    return {image.name: (tuple(image.size), hashlib.sha256(_pixels(image).tobytes()).hexdigest(),
                         {key: image[key] for key in image.keys()})
            for image in bpy.data.images if image.name.startswith("chebdiff.")}


def _tree(material):
    tree = material.node_tree
    nodes = sorted((n.name, n.bl_idname, n.node_tree.name if n.bl_idname == "ShaderNodeGroup" else "")
                   for n in tree.nodes)
    links = sorted((link.from_node.name, link.from_socket.identifier, link.to_node.name, link.to_socket.identifier)
                   for link in tree.links)
    group = tree.nodes.get("chebdiff Diffraction")
    return nodes, links, group.node_tree.get("chebdiff_group") if group is not None else None


def _state(bpy, material) -> dict:
    return {"images": _images(bpy), "record": material.get("chebdiff_tables"), "tree": _tree(material),
            "settings": _settings(material), "groups": sorted(g.name for g in bpy.data.node_groups)}


def _files(folder) -> dict:
    return {path: (path.stat().st_mtime_ns, path.read_bytes()) for path in sorted(folder.rglob("*")) if path.is_file()}


# --------------------------------------------------------------------------- inputs

def write_gsf(path, heights_m: np.ndarray, pixel_m: float, z_units: str = "m"):
    """A Gwyddion Simple Field: text header, NUL padding to a multiple of 4, little-endian float32 rows."""
    ny, nx = heights_m.shape
    header = (f"Gwyddion Simple Field 1.0\nXRes = {nx}\nYRes = {ny}\nXReal = {nx * pixel_m!r}\n"
              f"YReal = {ny * pixel_m!r}\nXYUnits = m\nZUnits = {z_units}\n").encode()
    header += b"\0" * (4 - len(header) % 4)
    path.write_bytes(header + np.ascontiguousarray(heights_m, dtype="<f4").tobytes())
    return path


#: The .gsf of the issue: 0.5 µm pixels and a 0.245 µm range (Blender used to bake 0.1 µm and 0.30 µm).
GSF_PIXEL_UM, GSF_RANGE_UM = 0.5, 0.245


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Bad (and a few good) input files, in a folder no refused call may change."""
    import tifffile
    from PIL import Image

    folder = tmp_path_factory.mktemp("bad_inputs")
    x = np.arange(FIELD_PX)
    grating = 0.5 * (1.0 + np.sin(2.0 * np.pi * (x[None, :] + 0.5 * x[:, None]) / 8.0))
    write_gsf(folder / "scan.gsf", grating * GSF_RANGE_UM * 1e-6, GSF_PIXEL_UM * 1e-6)
    spike = np.zeros((FIELD_PX, FIELD_PX), np.float32)
    spike[10, 20] = np.finfo(np.float32).max
    tifffile.imwrite(folder / "float_max.tif", spike)
    (folder / "overflow.csv").write_text("nm, power\n400, 1e308\n700, 1e308\n")
    Image.fromarray((grating * 255).astype(np.uint8)).save(folder / "field.png")
    np.save(folder / "field.npy", grating * 0.2)
    (folder / "notablend.png").write_bytes((folder / "field.png").read_bytes())
    data = (folder / "field.png").read_bytes()
    (folder / "broken.png").write_bytes(data[: len(data) // 2])
    (folder / "folder.blend").mkdir()
    return folder


@pytest.fixture
def baked(empty_scene, bpy_module):
    """A plane wearing 'Skin' with baked tables (2 tables, 51²), and its state."""
    bpy = bpy_module
    obj, material = _plane(bpy)
    obj.name = "Plane"
    assert bpy.ops.chebdiff.apply_skin(material="Skin") == {'FINISHED'}
    assert material.chebdiff.status == 'DONE'
    return material, _state(bpy, material)


def _assert_unchanged(bpy, material, before):
    after = _state(bpy, material)
    for key in before:
        assert after[key] == before[key], key


# --------------------------------------------------------------------------- batch command

BATCH_CASES = [
    # silent wrong results before: Blender's property limits clamped these and the bake ran with exit 0
    (["--pixel-size-um", "0"], ["--pixel-size-um 0 µm: a pixel size must be a positive, finite length"]),
    (["--pixel-size-um", "-1"], ["--pixel-size-um -1 µm: a pixel size must be a positive, finite length"]),
    (["--pixel-size-um", "nan"], ["--pixel-size-um nan µm"]),
    (["--height-um", "-1"], ["--height-um -1 µm: must be a finite height ≥ 0"]),
    (["--builtin", "--height-um", "inf"], ["--height-um inf µm: at most 1000 µm can be computed"]),
    (["--field-size", "100000"], ["--field-size 100000 px: the built-in field's side must be 16–4096 px"]),
    (["--resolution", "1"], ["--resolution 1: must be odd and at least 3"]),
    (["--resolution", "50"], ["--resolution 50: must be odd"]),
    (["--resolution", "100001"], ["--resolution 100001: a chebyshev bake of 100001² texels", "of memory available"]),
    (["--resolution", "2003"], ["--resolution 2003: the add-on's Table Resolution takes 3–2001"]),
    (["-L", "0"], ["-L 0: a chebyshev bake keeps 1–8 tables"]),
    (["--max-L", "2", "-L", "3"], ["-L 3: the tables hold 2, so L must be 1–2"]),
    (["--max-L", "9"], ["--max-L 9: a chebyshev bake keeps 1–8 tables"]),
    (["--method", "taylor", "--max-L", "4"], ["--max-L 4: Taylor (Method B) tables come as 2N+1"]),
    # rendered black: more table images than a GPU shader samples (EEVEE: "too many samplers")
    (["--method", "taylor", "--max-L", "29"], ["--max-L 29: a material samples each table as an image",
                                               "at most 32 fit a GPU shader", "keep at most 27 taylor tables"]),
    (["--method", "taylor", "-L", "67"], ["--max-L 67: a material samples each table", "at most 27 taylor"]),
    (["--tolerance", "0"], ["--tolerance 0: an error tolerance relative to the peak must lie in (0, 1]"]),
    (["--tolerance", "1e-7"], ["--tolerance 1e-07: the add-on's Error Tolerance takes 1e-06–1"]),
    # NaN tables before
    (["--illuminant", "{overflow.csv}"], ["overflow.csv: spectral power up to 1e+308 overflows"]),
    (["--heightfield", "{float_max.tif}"], ["float_max.tif: height range 3.40282e+38 µm: at most 1000 µm"]),
    # tracebacks before
    (["--illuminant", "D50"], ["--illuminant 'D50': neither a known illuminant (E, D65, A)"]),
    (["--blend", "{notablend.png}"], ["--blend ", "notablend.png: not a .blend file"]),
    (["--blend", "{missing.blend}"], ["--blend ", "missing.blend", "no such file"]),
    (["--heightfield", "{broken.png}"], ["broken.png: cannot read .png file"]),
    (["--heightfield", "{missing.png}"], ["missing.png: file not found"]),
    # data lost: an output that is an input, of another kind, or a folder
    (["--save-as", "{out.png}"], ["--save-as ", "out.png: this writes a Blender file; its name must end in .blend"]),
    (["--save-as", "{folder.blend}"], ["--save-as ", "folder.blend: is a folder"]),
    (["--save-as", "{nowhere/out.blend}"], ["--save-as ", "does not exist"]),
    (["--save"], ["--save: this file has never been saved"]),
    (["--object", "Nope"], ["--object 'Nope': no such object", "Plane"]),
    # data lost: a typo in --material made a new material and put it in the object's slot
    (["--material", "Skinn"], ["--material 'Skinn': no such material", "Skin", "pass --new-material to create it"]),
    (["--new-material"], ["--new-material: name the material to create with --material NAME"]),
    # flags ignored or contradicting each other
    (["--heightfield", ""], ["--heightfield is empty: give a height-field file, or --builtin"]),
    (["--builtin", "--heightfield", "{field.png}"], ["--builtin and --heightfield: the bake uses one field"]),
    # argparse's own refusals: one line, no usage lines
    (["--resolution", "abc"], ["argument --resolution: invalid int value: 'abc'", "--help"]),
]


def _expand(args, folder):
    return [str(folder / a[1:-1]) if a.startswith("{") else a for a in args]


def _one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("chebdiff: error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("args, fragments", BATCH_CASES, ids=[" ".join(args) for args, _ in BATCH_CASES])
def test_batch_refuses_bad_flags_and_changes_nothing(args, fragments, baked, empty_scene, bpy_module, inputs, capsys):
    bpy = bpy_module
    material, before = baked
    files = _files(inputs)
    argv = ["bake", *_expand(args, inputs)] + ([] if "--object" in args else ["--object", "Plane"])
    started = time.perf_counter()
    code = empty_scene.chebdiff_addon.bake.batch.main(argv)
    seconds = time.perf_counter() - started
    line = _one_error_line(capsys.readouterr().err)
    assert code == 2 and all(f in line for f in fragments), (code, line)
    assert seconds < REFUSAL_SECONDS
    _assert_unchanged(bpy, material, before)
    assert _files(inputs) == files
    assert sorted(m.name for m in bpy.data.materials) == ["Skin"]  # no material created either


def test_batch_failed_call_leaves_no_values_behind(baked, empty_scene, bpy_module, capsys):
    """After a refused --pixel-size-um nan the next call runs: nothing of the refused call stayed."""
    bpy = bpy_module
    material, before = baked
    batch = empty_scene.chebdiff_addon.bake.batch
    assert batch.main(["bake", "--object", "Plane", "--pixel-size-um", "nan", "--resolution", "31"]) == 2
    _assert_unchanged(bpy, material, before)
    capsys.readouterr()
    assert batch.main(["bake", "--object", "Plane", "--resolution", "31"]) == 0, capsys.readouterr().err
    assert json.loads(material["chebdiff_tables"])["grid_size"] == 31
    assert material.chebdiff.pixel_size_um == pytest.approx(0.1)


def test_batch_help_documents_the_exit_codes(empty_scene, capsys):
    batch = empty_scene.chebdiff_addon.bake.batch
    assert batch.main(["bake", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "2 bad input, refused before anything changed" in text and "1 the bake or the save failed" in text


@pytest.mark.parametrize("args, fragment", [
    (["--blend", "{notablend.png}", "--object", "Plane"], "notablend.png: not a .blend file"),
    (["--illuminant", "D50", "--object", "Plane"], "--illuminant 'D50': neither a known illuminant (E, D65, A)"),
])
def test_batch_refusals_in_a_fresh_process(args, fragment, extension_zip, inputs, tmp_path):
    files = _files(inputs)
    result = run_batch(extension_zip, tmp_path, ["bake", *_expand(args, inputs)])
    assert result.returncode == 2, result.stdout + result.stderr
    line = _one_error_line(result.stderr)
    assert fragment in line, line
    assert _files(inputs) == files


# --------------------------------------------------------------------------- operators

def _bake_refused(bpy, material, fragments):
    started = time.perf_counter()
    with pytest.raises(RuntimeError) as info:
        bpy.ops.chebdiff.bake(material=material.name)
    assert time.perf_counter() - started < REFUSAL_SECONDS
    message = str(info.value)
    assert all(f in message for f in fragments), message
    assert all(f in material.chebdiff.last_error for f in fragments)


@pytest.mark.parametrize("settings, fragments", [
    # a float TIFF holding one float32-max pixel, Height 0: used to bake NaN tables with status DONE
    ({"source": 'FILE', "filepath": "{float_max.tif}", "height_um": 0.0},
     ["float_max.tif: height range 3.40282e+38 µm: at most 1000 µm can be computed"]),
    # an illuminant of 1e308 values: NaN tables before
    ({"illuminant": 'FILE', "illuminant_path": "{overflow.csv}"}, ["overflow.csv: spectral power up to 1e+308"]),
    ({"illuminant": 'FILE', "illuminant_path": ""}, ["Light Spectrum '': give E, D65, A or a 'nm, value' CSV"]),
    ({"source": 'FILE', "filepath": "{missing.png}"}, ["missing.png: file not found"]),
    ({"source": 'FILE', "filepath": ""}, ["Scan File: no height-field file chosen"]),
    ({"method": 'TAYLOR', "max_L": 2}, ["Highest Quality 2: Taylor (Method B) tables come as 2N+1"]),
    ({"method": 'TAYLOR', "max_L": 67}, ["Highest Quality 67: a material samples each table as an image"]),
    ({"max_L": 9}, ["Highest Quality 9: a chebyshev bake keeps 1–8 tables"]),
])
def test_bake_refuses_bad_settings_up_front(settings, fragments, baked, bpy_module, inputs):
    bpy = bpy_module
    material, _ = baked
    s = material.chebdiff
    for key, value in settings.items():
        setattr(s, key, str(inputs / value[1:-1]) if isinstance(value, str) and value.startswith("{") else value)
    before = _state(bpy, material)
    _bake_refused(bpy, material, fragments)
    _assert_unchanged(bpy, material, before)
    assert s.status == 'DONE'


def test_fit_to_scene_refuses_before_the_analysis_and_restores_its_settings(baked, bpy_module, inputs):
    bpy = bpy_module
    material, _ = baked
    s = material.chebdiff
    s.method, s.max_L, s.L = 'TAYLOR', 9, 3
    s.illuminant, s.illuminant_path = 'FILE', str(inputs / "overflow.csv")
    before = _state(bpy, material)
    with pytest.raises(RuntimeError, match="overflow.csv: spectral power"):
        bpy.ops.chebdiff.fit_to_scene(material=material.name)
    _assert_unchanged(bpy, material, before)  # method, Highest Quality and Angle Range as they were


def test_import_heightfield_refuses_a_bad_file(baked, bpy_module, inputs):
    bpy = bpy_module
    material, before = baked
    for name, fragment in (("float_max.tif", "height range 3.40282e+38 µm"), ("broken.png", "cannot read .png")):
        with pytest.raises(RuntimeError, match=re.escape(fragment)):
            bpy.ops.chebdiff.import_heightfield(filepath=str(inputs / name), material=material.name)
        assert material.chebdiff.source == 'BUILTIN' and material.chebdiff.filepath == ""
        _assert_unchanged(bpy, material, before)


def _rewrite(src, dst, change=None, truncate_metadata=False):
    import OpenEXR

    exr = OpenEXR.File(str(src), separate_channels=True)
    header = dict(exr.header())
    description = json.loads(header["chebdiff"])
    if change is not None:
        change(description)
    text = json.dumps(description)
    header["chebdiff"] = text[: len(text) // 2] if truncate_metadata else text
    channels = {name: ch.pixels for name, ch in exr.channels().items()}
    OpenEXR.File(header, channels).write(str(dst))
    return dst


@pytest.fixture(scope="module")
def table_files(extension, tmp_path_factory):
    """A good three-table file (21², other than the material's two 51² tables) and broken copies of it."""
    folder = tmp_path_factory.mktemp("table_files")
    field = _pc(extension, "procedural").finger_nanostructure(FIELD_PX, 0.1)
    tables = _pc(extension, "chebyshev").bake_chebyshev(field, max_L=3, grid=_pc(extension, "texgrid").TexelGrid(10),
                                                        units="physical")
    good = _pc(extension, "tablefile").save_tables(tables, folder / "good.exr")
    _rewrite(good, folder / "bad_scale.exr", lambda d: d.update(scales=[1.0, 1.0, 1e300]))
    _rewrite(good, folder / "inf_scale.exr", lambda d: d.update(scales=[1.0, 1.0, float("inf")]))
    _rewrite(good, folder / "scene_without_domain.exr", lambda d: d.update(domain="scene"))
    _rewrite(good, folder / "truncated_record.exr", truncate_metadata=True)
    many = _pc(extension, "taylor").bake_taylor(field, L=29, grid=_pc(extension, "texgrid").TexelGrid(10),
                                                units="physical")
    _pc(extension, "tablefile").save_tables(many, folder / "taylor29.exr")
    relative = _pc(extension, "chebyshev").bake_chebyshev(field, max_L=3, grid=_pc(extension, "texgrid").TexelGrid(10))
    _pc(extension, "tablefile").save_tables(relative, folder / "relative.exr")
    return folder


@pytest.mark.parametrize("name, fragment", [
    ("bad_scale.exr", "scale 1e+300: a table's scale is its peak |coefficient|"),
    ("inf_scale.exr", "scales holds NaN or Inf"),
    ("scene_without_domain.exr", "domain 'scene' needs the channels domain.lo and domain.hi"),
    ("truncated_record.exr", "metadata is damaged"),
    ("relative.exr", "these tables are in relative units"),
    ("taylor29.exr", "L 29: a material samples each table as an image"),
    ("missing.exr", "no such table file"),
])
def test_load_tables_is_all_or_nothing(name, fragment, baked, bpy_module, table_files):
    """A file refused part-way used to resize the images, add a T02 and replace the record (status DONE)."""
    bpy = bpy_module
    material, before = baked
    path = table_files / name
    with pytest.raises(RuntimeError) as info:
        bpy.ops.chebdiff.load_tables(filepath=str(path), material=material.name)
    assert str(path) in str(info.value) and fragment in str(info.value), str(info.value)
    assert fragment in material.chebdiff.last_error
    _assert_unchanged(bpy, material, before)
    assert "chebdiff.Skin.T02" not in bpy.data.images and material.chebdiff.status == 'DONE'
    # and the good file loads afterwards
    assert bpy.ops.chebdiff.load_tables(filepath=str(table_files / "good.exr"), material=material.name) == {'FINISHED'}
    assert json.loads(material["chebdiff_tables"])["L"] == 3 and tuple(bpy.data.images["chebdiff.Skin.T02"].size) \
        == (21, 21)


def test_load_tables_onto_selected_objects_creates_nothing_on_failure(empty_scene, bpy_module, table_files):
    bpy = bpy_module
    bpy.ops.mesh.primitive_plane_add()
    obj = bpy.context.active_object
    materials = set(bpy.data.materials.keys())
    with pytest.raises(RuntimeError, match="truncated_record.exr"):
        bpy.ops.chebdiff.load_tables(filepath=str(table_files / "truncated_record.exr"))
    assert set(bpy.data.materials.keys()) == materials and obj.active_material is None


# --------------------------------------------------------------------------- a file's own units

def test_gsf_units_are_the_files_unless_overridden(empty_scene, bpy_module, inputs, capfd):
    """A .gsf bakes at its own units, not at the Pixel Size (0.1) and Height Range (0.44) settings, unless
    Override Units is on."""
    bpy = bpy_module
    ext = empty_scene
    bake_text = ext.chebdiff_addon.ui.bake_text
    path = inputs / "scan.gsf"
    with pytest.warns(UserWarning, match="too coarse for visible light"):  # as the bake reports it
        cli_field = _pc(ext, "readers").load_heightfield(path)
    assert cli_field.pixel_size_um == pytest.approx(GSF_PIXEL_UM) and cli_field.height_range_um == pytest.approx(
        GSF_RANGE_UM, rel=1e-5)
    obj, material = _plane(bpy)
    s = material.chebdiff
    assert bpy.ops.chebdiff.import_heightfield(filepath=str(path), material="Skin") == {'FINISHED'}
    assert "From the file: 0.5 µm pixels, 0.245 µm range" in capfd.readouterr().out  # the operator's report
    assert bake_text.file_units_text(s) == "From the file: 0.5 µm pixels, 0.245 µm range"
    assert bake_text.settings_in_use(s) == (False, False)
    text = _texts(_draw(bpy, ext, material))
    assert "From the file: 0.5 µm pixels, 0.245 µm range" in text
    assert bpy.ops.chebdiff.bake(material="Skin") == {'FINISHED'}
    meta = json.loads(material["chebdiff_tables"])["meta"]
    assert meta["pixel_size_um"] == pytest.approx(cli_field.pixel_size_um)
    assert meta["height_range_um"] == pytest.approx(cli_field.height_range_um)
    assert meta["heightfield_sha256"] == cli_field.sha256()  # the very field the command line reads

    s.override_units = True
    assert bake_text.file_units_text(s) == "Settings apply; the file has 0.5 µm pixels, 0.245 µm range"
    assert bake_text.settings_in_use(s) == (True, True)
    assert bpy.ops.chebdiff.bake(material="Skin") == {'FINISHED'}
    meta = json.loads(material["chebdiff_tables"])["meta"]
    assert meta["pixel_size_um"] == pytest.approx(0.1) and meta["height_range_um"] == pytest.approx(0.44)


def test_batch_overrides_only_the_scale_it_is_given(empty_scene, bpy_module, inputs, capsys):
    bpy = bpy_module
    obj, material = _plane(bpy)
    obj.name = "Plane"
    batch = empty_scene.chebdiff_addon.bake.batch
    code = batch.main(["bake", "--object", "Plane", "--heightfield", str(inputs / "scan.gsf"), "--height-um", "0.4"])
    assert code == 0, capsys.readouterr().err
    meta = json.loads(material["chebdiff_tables"])["meta"]
    assert meta["pixel_size_um"] == pytest.approx(GSF_PIXEL_UM) and meta["height_range_um"] == pytest.approx(0.4)
    assert material.chebdiff.override_units


@pytest.mark.parametrize("name, text, in_use", [
    ("field.png", "The file has no units: Pixel Size and Height Range apply", (True, True)),
    ("field.npy", "From the file: 0.2 µm range; Pixel Size applies", (True, False)),
    ("broken.png", "Cannot read the file: cannot read .png file", (True, True)),
    ("missing.png", "Cannot read the file: file not found", (True, True)),
])
def test_panel_says_which_scales_apply(name, text, in_use, empty_scene, bpy_module, inputs):
    bpy = bpy_module
    bake_text = empty_scene.chebdiff_addon.ui.bake_text
    obj, material = _plane(bpy, source='FILE', filepath=str(inputs / name))
    assert bake_text.file_units_text(material.chebdiff).startswith(text)
    assert bake_text.settings_in_use(material.chebdiff) == in_use
    log = _draw(bpy, empty_scene, material)
    assert ("prop", "override_units") in log and ("prop", "pixel_size_um") in log
    assert all(len(entry[1]) <= 70 for entry in log if entry[0] == "label")


def test_file_units_are_read_once_per_file_version(empty_scene, bpy_module, inputs, tmp_path, monkeypatch):
    bake_settings = empty_scene.chebdiff_addon.bake.bake_settings
    path = tmp_path / "scan.gsf"
    path.write_bytes((inputs / "scan.gsf").read_bytes())
    calls = []
    real = bake_settings.file_units
    monkeypatch.setattr(bake_settings, "file_units", lambda p: calls.append(p) or real(p))
    for _ in range(3):
        bake_settings.cached_file_units(str(path))
    assert len(calls) == 1
    write_gsf(path, np.zeros((32, 32)), 0.25e-6)  # another size: a new version even within the clock's tick
    assert bake_settings.cached_file_units(str(path)).pixel_size_um == pytest.approx(0.25) and len(calls) == 2


# --------------------------------------------------------------------------- the material

def test_missing_table_images_render_black_and_say_why(empty_scene, bpy_module, tmp_path, capsys):
    """Deleted table images used to render magenta (mean RGB 601, −215, 274) with no hint."""
    import test_material_render as harness

    bpy = bpy_module
    ext = empty_scene
    tables = _pc(ext, "chebyshev").bake_chebyshev(_pc(ext, "procedural").finger_nanostructure(FIELD_PX, 0.1),
                                                  max_L=2, grid=_pc(ext, "texgrid").TexelGrid.from_size(RESOLUTION),
                                                  units="physical")
    material, _, _ = harness.build_scene(bpy, ext, tables, "CYCLES", osl=False, size=16)
    material.chebdiff.L = 2
    harness.silence_base(material)
    assert harness.render_pixels(bpy, tmp_path / "before.exr").max() > 0.0  # the diffraction is there
    record = json.loads(material["chebdiff_tables"])
    for name in ext.chebdiff_addon.shading.table_images.record_image_names(record):
        bpy.data.images.remove(bpy.data.images[name])
    capsys.readouterr()
    ext.chebdiff_addon.shading.material_sync.sync_scene(bpy.context.scene)  # what the depsgraph handler runs
    assert "Skin: the table images are missing (deleted?): the diffraction renders black" in capsys.readouterr().out
    assert "table images are missing" in material.chebdiff.last_warning
    assert "table images are missing" in _texts(_draw(bpy, ext, material))
    pixels = harness.render_pixels(bpy, tmp_path / "after.exr")
    assert np.isfinite(pixels).all() and np.abs(pixels).max() == 0.0, pixels.reshape(-1, 3).mean(axis=0)


def test_renaming_the_material_during_a_threaded_bake_keeps_the_result(empty_scene, bpy_module):
    bpy = bpy_module
    bake_worker = empty_scene.chebdiff_addon.bake.bake_worker
    bake_results = empty_scene.chebdiff_addon.bake.bake_results
    obj, material = _plane(bpy)
    job = bake_worker.new_job(material)
    renamed = threading.Event()
    job.on_progress = lambda fraction, message: renamed.wait(30)  # the worker waits for the rename
    job.start()
    material.name = "Renamed"
    renamed.set()
    job.join(120)
    assert job.state == 'DONE'
    level, message = bake_results.finish_job(bake_worker.find_material(job), job)
    assert level in ('INFO', 'WARNING') and "Renamed" in message, message
    record = json.loads(material["chebdiff_tables"])
    assert record["images"] == [f"chebdiff.Renamed.T{m:02d}" for m in range(MAX_L)]
    assert empty_scene.chebdiff_addon.shading.table_images.table_images(material) is not None
    assert material.chebdiff.status == 'DONE' and bake_worker.ACTIVE_JOBS == {}


@pytest.mark.parametrize("count", [6, 18])
def test_every_light_up_to_the_limit_then_the_brightest(count, baked, empty_scene, bpy_module):
    """Six lamps used to light with one or four; beyond 16 the brightest at the object are used and counted."""
    bpy = bpy_module
    material, _ = baked
    ext = empty_scene
    skin = ext.chebdiff_addon.shading.skin_material
    scene = bpy.context.scene
    names = []
    for k in range(count):
        light = bpy.data.objects.new(f"Lamp{k:02d}", bpy.data.lights.new(f"Lamp{k:02d}", "POINT"))
        light.data.energy = 100.0
        light.data.shadow_soft_size = 0.0  # points: a quick group to build
        angle = 2.0 * math.pi * k / count
        light.location = (math.cos(angle) * (1.0 + k), math.sin(angle) * (1.0 + k), 2.0)  # farther: dimmer
        scene.collection.objects.link(light)
        names.append(light.name)
    skin.refresh(material, scene)
    group = material.node_tree.nodes["chebdiff Diffraction"].node_tree
    used = [signature[0] for signature in json.loads(group["chebdiff_group"])["lights"]]
    limit = ext.chebdiff_addon.contract.MAX_LIGHTS
    assert used == names[:limit]  # the nearest, i.e. brightest at the plane
    assert skin.left_out_lights(scene, material) == max(0, count - limit)
    text = _texts(_draw(bpy, ext, material))
    assert f"Lit by {min(count, limit)} lights of the scene" in text
    assert ("2 more lights are left out" in text) == (count > limit)
