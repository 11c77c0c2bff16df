"""precompute.validation: every rule, its message, and the file errors that share its class."""
from __future__ import annotations

import math
import os
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from precompute import outputs, validation as v
from precompute.table_schema import check_table_description
from precompute.validation import InputError

NAN, INF = float("nan"), float("inf")


def refused(function, *args, match: str, **kwargs) -> str:
    """The one-line message ``function`` refuses with; it must contain ``match`` (a plain substring)."""
    with pytest.raises(InputError) as info:
        function(*args, **kwargs)
    message = str(info.value)
    assert match in message and "\n" not in message, message
    return message


@pytest.fixture
def memory_24_gib(monkeypatch):
    monkeypatch.setattr(v, "available_memory_bytes", lambda: 24 * 2**30)


# --------------------------------------------------------------------------- settings

@pytest.mark.parametrize("bad, fragment", [
    (0, "0 µm: a pixel size must be a positive, finite length"), (-1, "-1 µm: a pixel size must be a positive"),
    (NAN, "nan µm"), (INF, "inf µm"), (1e-300, "1e-300 µm: a pixel size must lie within 0.0001–100 µm"),
    (1e300, "1e+300 µm: a pixel size must lie within"), ("abc", "'abc': not a number"), (True, "not a number"),
])
def test_pixel_size(bad, fragment):
    message = refused(v.check_pixel_size_um, bad, "--pixel-size-um", match=fragment)
    assert message.startswith("--pixel-size-um ")
    if isinstance(bad, (int, float)) and not isinstance(bad, bool):
        assert "a nanostructure pixel is 0.005–1 µm" in message


def test_pixel_size_limits_pass():
    assert v.check_pixel_size_um(1e-4) == 1e-4 and v.check_pixel_size_um(100) == 100.0
    assert v.check_pixel_size_um("0.1") == 0.1


def test_height_and_height_range():
    assert v.check_height_um(None) is None and v.check_height_um(0) == 0.0 and v.check_height_um(0.44) == 0.44
    refused(v.check_height_um, -1, "--height-um", match="--height-um -1 µm: must be a finite height ≥ 0")
    refused(v.check_height_um, NAN, match="height nan µm: must be a finite height")
    message = refused(v.check_height_um, INF, "Height", match="Height inf µm: at most 1000 µm can be computed")
    assert "inf rad at 380 nm" in message
    message = refused(v.check_height_range_um, 3e299, match="height range 3e+299 µm: at most 1000 µm")
    assert "would reach 9.9e+300 rad" in message and "nm entered as µm?" in message
    assert v.check_height_range_um(1000) == 1000.0


def test_field_size():
    assert v.check_field_size_px(64) == 64 and v.check_field_size_px(64.0) == 64 and v.check_field_size_px(4096)
    for bad in (15, 4097, 100000, -1):
        refused(v.check_field_size_px, bad, "--field-size", match=f"--field-size {bad} px: the built-in field's side "
                                                                   f"must be 16–4096 px")
    refused(v.check_field_size_px, 16.5, match="16.5: not a whole number")


def test_sigma_s():
    assert v.check_sigma_s_um(None) is None and v.check_sigma_s_um(1.5) == 1.5
    for bad in (0, -1, NAN, INF):
        refused(v.check_sigma_s_um, bad, "--sigma-s-um", match="the coherence length must be a positive, finite")
    refused(v.check_sigma_s_um, 0.05, pixel_size_um=0.1, match="σs 0.05 µm: the coherence length must be at least "
                                                                "one pixel (0.1 µm)")
    refused(v.check_sigma_s_um, 13.0, pixel_size_um=0.1, patch_size_um=(6.4, 3.2),
            match="must be at most twice the patch (6.4 µm)")
    assert v.check_sigma_s_um(6.4, pixel_size_um=0.1, patch_size_um=(6.4, 3.2)) == 6.4


def test_f0_gain_tolerance():
    for bad in (0, -0.1, 1.5, NAN):
        refused(v.check_f0, bad, "--f0", match="the reflectance at normal incidence must lie in [1e-06, 1]")
    assert v.check_f0(0.04) == 0.04 and v.check_f0(1) == 1.0
    for bad in (0, -1, NAN, INF):
        refused(v.check_gain, bad, "--gain", match=f"--gain {bad:g}: the display gain must be a positive, finite")
    assert v.check_gain(4000) == 4000.0
    for bad in (0, 2, NAN):
        refused(v.check_tolerance, bad, match="an error tolerance relative to the peak must lie in (0, 1]")
    assert v.check_tolerance(0.01) == 0.01


# --------------------------------------------------------------------------- tables

def test_max_L():
    assert v.check_max_L(8, "chebyshev") == 8 and v.check_max_L(67, "taylor") == 67
    for bad in (0, -1, 9):
        refused(v.check_max_L, bad, "chebyshev", "-L", match=f"-L {bad}: a chebyshev bake keeps 1–8 tables")
    refused(v.check_max_L, 4, "taylor", match="max-L 4: Taylor (Method B) tables come as 2N+1, an odd count")
    refused(v.check_max_L, 0, "taylor", match="a taylor bake keeps 1–199 tables")
    refused(v.check_max_L, 201, "taylor", match="a taylor bake keeps 1–199 tables (the paper's worst case needs 67)")
    refused(v.check_max_L, 3, "fourier", match="method 'fourier': choose chebyshev or taylor")
    assert set(v.MAX_TABLES) == set(__import__("precompute.tables", fromlist=["METHODS"]).METHODS)


def test_L_against_the_tables():
    assert v.check_L(3, "chebyshev", 3) == 3
    for bad in (0, -1, 5):
        refused(v.check_L, bad, "chebyshev", 3, "-L", match=f"-L {bad}: the tables hold 3, so L must be 1–3")
    refused(v.check_L, 2, "taylor", 5, match="L 2: Taylor (Method B) tables are used as 2N+1, an odd count")


def test_resolution(memory_24_gib):
    assert v.check_resolution(501) == 501
    for bad in (100, 1, 0, -3):
        refused(v.check_resolution, bad, name="--resolution", match=f"--resolution {bad}: must be odd and at least 3")
    start = time.perf_counter()
    message = refused(v.check_resolution, 1000001, name="--resolution",
                      match="--resolution 1000001: a chebyshev bake of 1000001² texels and 8 tables needs about")
    assert "TiB, more than the 24 GiB of memory available on this machine" in message
    refused(v.check_resolution, 20001, "taylor", 67, match="a taylor bake of 20001² texels and 67 tables needs about")
    assert time.perf_counter() - start < 0.1  # arithmetic, nothing allocated


def test_no_memory_refusal_where_the_system_does_not_say(monkeypatch):
    monkeypatch.setattr(v, "available_memory_bytes", lambda: None)
    assert v.check_resolution(1000001) == 1000001


def test_available_memory_is_what_can_be_allocated_now():
    """MemAvailable (free memory and reclaimable caches), not MemTotal, which other programs share."""
    with open("/proc/meminfo") as handle:
        fields = {line.split(":")[0]: int(line.split()[1]) * 1024 for line in handle}
    available = v.available_memory_bytes()
    assert available <= fields["MemTotal"]
    assert available == pytest.approx(min(fields["MemAvailable"], v._cgroup_headroom() or math.inf), rel=0.05)


def test_bake_memory_estimate_matches_a_bake():
    """The estimate is within a factor 2 of what a small bake allocates (NumPy reports to tracemalloc)."""
    from precompute.chebyshev import bake_chebyshev
    from precompute.procedural import finger_nanostructure
    from precompute.spectra import spectral_weights
    from precompute.taylor import bake_taylor
    from precompute.texgrid import TexelGrid

    field = finger_nanostructure(16, 0.05, height_um=0.3)
    grid = TexelGrid.from_size(101)
    spectral_weights("E")  # colour-science's tables load once, outside the measurement
    for method, bake in (("chebyshev", lambda: bake_chebyshev(field, max_L=4, grid=grid)),
                         ("taylor", lambda: bake_taylor(field, L=9, grid=grid))):
        tracemalloc.start()
        tables = bake()
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        nodes = tables.meta.get("node_count")
        estimate = v.bake_memory_bytes(101, method, tables.count, nodes)
        assert 0.5 < estimate / peak < 2.0, (method, estimate, peak)


def test_slice_size(memory_24_gib):
    assert v.check_slice_size(256, v.slice_bytes_per_pixel(4)) == 256
    for bad in (0, -5):
        refused(v.check_slice_size, bad, 100.0, "--size", match=f"--size {bad}: a slice image needs at least 1 pixel")
    message = refused(v.check_slice_size, 100000, v.slice_bytes_per_pixel(8), "--size",
                      match="--size 100000: a 100000² slice needs about")
    assert "more than the 24 GiB of memory available" in message
    assert v.slice_bytes_per_pixel(None, 81, 10) > 50 * v.slice_bytes_per_pixel(8)  # Method BR's window weights
    assert v.reference_bytes_per_pair(81, 10) == 8 * 81 * 64


def good_description(**changes) -> dict:
    description = {"format_version": 1, "method": "chebyshev", "L": 2, "grid_half_count": 5, "grid_exponent": 5.0,
                   "grid_extent": 2.0, "domain": "paper", "units": "relative", "scales": [1.0, 0.5],
                   "meta": {"truncation_error_by_L": [0.1, 0.01], "sample_error": 1e-7, "peak_Y": 1.0}}
    description.update(changes)
    return description


def test_table_description():
    layout = check_table_description(good_description())
    assert (layout.count, layout.half_count, layout.exponent, layout.extent) == (2, 5, 5.0, 2.0)
    assert layout.scales == (1.0, 0.5) and layout.meta["peak_Y"] == 1.0
    assert check_table_description(good_description(L=2.0, grid_extent=0.5)).extent == 0.5
    description = good_description()
    del description["grid_extent"]
    assert check_table_description(description).extent == 2.0


@pytest.mark.parametrize("changes, fragment", [
    ({"grid_extent": 0}, "grid_extent 0: must lie in (0, 2]"), ({"grid_extent": NAN}, "grid_extent nan"),
    ({"grid_extent": 3}, "grid_extent 3"), ({"grid_exponent": 0}, "grid_exponent 0: must lie within 1–8"),
    ({"grid_exponent": NAN}, "grid_exponent nan"), ({"grid_exponent": None}, "grid_exponent None: not a number"),
    ({"L": 0}, "L 0: a chebyshev table file holds 1–8 tables"),
    ({"L": 1e9}, "L 1000000000: a chebyshev table file holds 1–8"),
    ({"L": 2.5}, "L 2.5: not a whole number"), ({"L": "2"}, "L '2': not a whole number"),
    ({"grid_half_count": 0}, "grid_half_count 0: must be at least 1"),
    ({"scales": [1.0]}, "1 scales for L = 2 tables"), ({"scales": [1.0, NAN]}, "scales holds NaN or Inf"),
    ({"scales": "1, 2"}, "scales must be a list of numbers"),
    ({"meta": []}, "meta is list, not a JSON object"),
    ({"meta": {"truncation_error_by_L": 0.1}}, "meta truncation_error_by_L must be a list of numbers, got 0.1"),
    ({"meta": {"truncation_error_by_L": [INF]}}, "meta truncation_error_by_L holds NaN or Inf"),
    ({"meta": {"truncation_error_by_L": [-1]}}, "holds negative errors"),
    ({"meta": {"sample_error": "small"}}, "meta sample_error 'small': must be a finite number ≥ 0"),
    ({"meta": {"peak_Y": NAN}}, "meta peak_Y nan"),
    # tampered but finite: refused by the schema, never shown or rendered
    ({"scales": [1.0, -0.5]}, "scale -0.5: a table's scale is its peak |coefficient|, positive and at most 1e+12"),
    ({"scales": [1e38, 1.0]}, "scale 1e+38"), ({"scales": [0, 1.0]}, "scale 0:"),
    ({"method": "fourier"}, "method 'fourier': must be one of chebyshev, taylor"),
    ({"domain": "inverted"}, "domain 'inverted': must be one of paper, reachable, scene"),
    ({"units": "furlongs"}, "units 'furlongs': must be one of relative, physical"),
    ({"method": "taylor", "L": 2}, "L 2: Taylor (Method B) tables come as 2N+1, an odd count"),
    ({"method": "taylor", "L": 3, "scales": [1.0] * 3, "domain": "scene"}, "Taylor (Method B) tables use the paper's"),
    ({"meta": {"truncation_error_by_L": [0.1]}}, "truncation_error_by_L holds 1 errors for L = 2 tables"),
    ({"meta": {"tiles": "many"}}, "meta tiles 'many': not a JSON object"),
    ({"meta": {"tiles": {"mode": "ensemble"}}}, "meta tiles count None: not a whole number"),
    ({"meta": {"tiles": {"mode": "x", "count": 1}}}, "meta tiles mode 'x'"),
    ({"meta": {"tiles": {"mode": "ensemble", "count": 4, "per_axis": [2], "size_px": [8, 8], "size_um": [1, 1]}}},
     "meta tiles per_axis [2.0]: must be two positive numbers"),
    ({"meta": {"tiles": {"mode": "ensemble", "count": 5, "per_axis": [2, 2], "size_px": [8, 8], "size_um": [1, 1]}}},
     "meta tiles count 5: must be per_axis 2 × 2"),
])
def test_table_description_refusals(changes, fragment):
    refused(check_table_description, good_description(**changes), match=fragment)


def test_table_description_must_be_an_object_with_its_keys():
    refused(check_table_description, [1, 2], match="the metadata is list, not a JSON object")
    description = good_description()
    del description["scales"]
    refused(check_table_description, description, match="the metadata lacks 'scales'")


# --------------------------------------------------------------------------- data

def unit_pairs(n: int = 4) -> np.ndarray:
    return np.tile([0.0, 0.0, 1.0, 0.6, 0.0, 0.8], (n, 1))


def test_directions():
    wi, wv = v.check_directions(unit_pairs())
    assert wi.shape == wv.shape == (4, 3) and wi.dtype == np.float64
    assert v.check_directions(np.tile([0, 0, 1, 0, 0, 1], (2, 1)))[1].dtype == np.float64  # integers are real
    refused(v.check_directions, unit_pairs().astype(complex), "d.npy", match="d.npy: dtype complex128 is not real")
    refused(v.check_directions, unit_pairs().astype(str), match="dtype <U32 is not real numbers")
    refused(v.check_directions, unit_pairs() > 0, match="dtype bool is not real numbers")
    refused(v.check_directions, unit_pairs().tolist(), match="not a single array")
    refused(v.check_directions, np.zeros((5, 4)), match="must have shape (P, 6) (ωi then ωv), P ≥ 1, got (5, 4)")
    refused(v.check_directions, np.zeros((0, 6)), match="got (0, 6)")
    bad = unit_pairs()
    bad[1, 2] = NAN
    refused(v.check_directions, bad, match="directions hold NaN or Inf")
    refused(v.check_directions, 2 * unit_pairs(), match="directions must be unit vectors")


def write_csv(path: Path, rows: str) -> Path:
    path.write_text(rows)
    return path


def test_illuminant_names(tmp_path):
    assert v.check_illuminant("d65") == "D65" and v.check_illuminant("E") == "E" and v.check_illuminant("a") == "A"
    for bad in ("D50", "nope.csv"):
        refused(v.check_illuminant, bad, "--illuminant",
                match=f"--illuminant '{bad}': neither a known illuminant (E, D65, A) nor an existing 'nm, value' CSV")
    refused(v.check_illuminant, "", match="give E, D65, A or a 'nm, value' CSV file")
    refused(v.check_illuminant, None, match="illuminant None")
    refused(v.check_illuminant, str(tmp_path), match="is a folder, not an illuminant file")
    good = write_csv(tmp_path / "good.csv", "nm, power\n400, 1\n700, 2\n")
    assert v.check_illuminant(str(good)) == str(good)


@pytest.mark.parametrize("rows, fragment", [
    ("400, 1e308\n700, 1e308\n", "spectral power up to 1e+308 overflows the spectral integrals (at most 1e+30)"),
    ("400, -1\n700, 1\n", "spectral power must be non-negative"),
    ("400, nan\n700, 1\n", "the spectrum holds NaN or Inf values"),
    ("400, 1, 2\n", "expected two columns"),
    ("0, 1\n700, 1\n", "wavelengths must be positive"),
    ("200, 1\n300, 1\n", "the spectrum has no power over 380–780 nm"),
    ("400, 1\n500, 2, 3\n", "cannot read the spectrum as 'nm, value' CSV"),
])
def test_illuminant_files(tmp_path, rows, fragment):
    path = write_csv(tmp_path / "spd.csv", rows)
    message = refused(v.check_illuminant, str(path), match=fragment)
    assert message.startswith(str(path))


def test_illuminant_lines_between_grid_samples_pass(tmp_path):
    laser = write_csv(tmp_path / "laser.csv", "532.1, 1\n")
    assert v.read_spectrum_csv(laser)[0].tolist() == [532.1]


# --------------------------------------------------------------------------- files

def test_output_path(tmp_path):
    out = tmp_path / "t.exr"
    assert v.check_output_path(out, suffix=".exr") == out
    assert v.check_output_path(tmp_path / "T.EXR", suffix=".exr")
    refused(v.check_output_path, "", match="output path is empty")
    refused(v.check_output_path, None, name="--out", match="--out path is empty")
    refused(v.check_output_path, tmp_path / "t.png", suffix=".exr", name="--out",
            match="t.png: this writes OpenEXR tables; its name must end in .exr")
    (tmp_path / "isdir.exr").mkdir()
    refused(v.check_output_path, tmp_path / "isdir.exr", suffix=".exr", match="isdir.exr: is a folder")
    refused(v.check_output_path, tmp_path / "missing" / "t.exr", match="the folder")
    refused(v.check_output_path, tmp_path / "missing" / "t.exr", match="missing does not exist")


def test_output_path_in_a_read_only_folder(read_only_folder):
    refused(v.check_output_path, read_only_folder / "t.exr", match=f"the folder {read_only_folder} is not writable")
    refused(v.check_output_folder, read_only_folder / "report", match=f"{read_only_folder} is not a writable folder")


def test_output_path_is_not_an_input(tmp_path):
    source = tmp_path / "x.exr"
    source.write_bytes(b"input")
    link = tmp_path / "link.exr"
    link.symlink_to(source)
    hard = tmp_path / "hard.exr"
    os.link(source, hard)
    for out in (source, link, hard, tmp_path / "." / "x.exr"):
        refused(v.check_output_path, out, inputs=[None, "builtin:finger", str(source)], name="--out",
                match="is also an input of this command")
    assert v.check_output_path(tmp_path / "y.exr", inputs=[source]) == tmp_path / "y.exr"


def test_output_folder(tmp_path):
    assert v.check_output_folder(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert v.check_output_folder(tmp_path) == tmp_path
    (tmp_path / "f").write_text("x")
    refused(v.check_output_folder, tmp_path / "f", match="f: is a file, not a folder")
    refused(v.check_output_folder, "", match="output folder path is empty")


def test_blend_input(tmp_path):
    refused(v.check_blend_input, tmp_path / "missing.blend", "--blend", match="missing.blend'")
    refused(v.check_blend_input, "", match="no such file")
    png = tmp_path / "notablend.png"
    png.write_bytes(b"\x89PNG\r\n")
    refused(v.check_blend_input, png, "--blend", match="--blend " + str(png) + ": not a .blend file (its name ends in "
                                                         "'.png')")
    fake = tmp_path / "fake.blend"
    fake.write_bytes(b"hello world")
    refused(v.check_blend_input, fake, match="not a Blender file")
    for magic in (b"BLENDER-v402", b"\x28\xb5\x2f\xfd....", b"\x1f\x8b...."):
        fake.write_bytes(magic)
        assert v.check_blend_input(fake) == fake


def test_replacing_writes_only_complete_outputs(tmp_path):
    out = tmp_path / "o.npy"
    out.write_bytes(b"previous")
    (tmp_path / "o.npy.partial").write_bytes(b"the user's own file")
    with outputs.replacing(out) as partial:
        assert partial.parent == tmp_path and partial.name.startswith(".o.npy.") and partial.suffix == ".partial"
        partial.write_bytes(b"new")
    assert out.read_bytes() == b"new" and sorted(p.name for p in tmp_path.iterdir()) == ["o.npy", "o.npy.partial"]
    assert (tmp_path / "o.npy.partial").read_bytes() == b"the user's own file"
    assert out.stat().st_mode & 0o777 == outputs._default_mode()  # as a plain open() would make it, not 0600
    (tmp_path / "o.npy.partial").unlink()
    for interruption in (RuntimeError("disk full"), KeyboardInterrupt(), outputs.Terminated(15)):
        with pytest.raises(type(interruption)), outputs.replacing(out) as partial:
            partial.write_bytes(b"half")
            raise interruption
        assert out.read_bytes() == b"new" and sorted(p.name for p in tmp_path.iterdir()) == ["o.npy"]


def test_two_writers_of_one_output_each_leave_a_complete_file(tmp_path):
    """Interleaved writes to one path: separate temporary files, and the last rename wins whole."""
    out = tmp_path / "t.exr"
    with outputs.replacing(out) as first, outputs.replacing(out) as second:
        assert first != second
        first.write_bytes(b"E" * 1000)
        second.write_bytes(b"D65" * 500)
    assert out.read_bytes() == b"E" * 1000 and [p.name for p in tmp_path.iterdir()] == ["t.exr"]


@pytest.mark.parametrize("name, fragment", [
    ("x" * 250 + ".exr", "cannot create a file there (File name too long)"),
    (b"caf\xe9.exr".decode("utf-8", "surrogateescape"), "caf\\udce9.exr: the name is not valid UTF-8"),
])
def test_output_names_that_cannot_be_written_are_refused_up_front(tmp_path, name, fragment):
    refused(v.check_output_path, tmp_path / name, (), ".exr", "--out", match=fragment)
    assert not list(tmp_path.iterdir())


def test_outputs_under_proc_and_sys_are_refused_up_front():
    for folder in ("/proc/self", "/sys/kernel"):
        if os.path.isdir(folder):
            refused(v.check_output_path, f"{folder}/t.exr", (), ".exr", "--out", match="t.exr: ")


def test_f0_has_a_physical_lower_bound():
    assert v.check_f0(0.04) == 0.04 and v.check_f0(v.MIN_F0) == v.MIN_F0 and v.check_f0(1) == 1.0
    for bad in (1e-300, 1e-7, 0, -0.1, 1.5, NAN):
        refused(v.check_f0, bad, "--f0", match=f"--f0 {bad:g}: the reflectance at normal incidence must lie in [1e-06")


def test_a_pedestal_under_the_relief_counts():
    v.check_height_offset_um(-2.0, 3.0)
    message = refused(v.check_height_offset_um, 1e300, 1e300 + 0.3, match="heights reach 1e+300 µm from zero")
    assert "subtract the pedestal" in message
    refused(v.check_height_offset_um, -1e9, -1e9 + 0.3, match="heights reach 1e+09 µm")


def test_field_memory_from_the_header(tmp_path, memory_24_gib):
    """A PNG header claiming 40000² pixels is refused from its 24 bytes, without decoding (the IDAT is junk)."""
    import struct
    import zlib

    from precompute.field_header import field_pixels

    ihdr = struct.pack(">IIBBBBB", 40000, 40000, 16, 0, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    png = tmp_path / "huge.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk + b"junk")
    assert field_pixels(png) == 40000**2
    npy = tmp_path / "huge.npy"
    with open(npy, "wb") as handle:
        np.lib.format.write_array_header_1_0(handle, {"descr": "<f8", "fortran_order": False, "shape": (30000, 20000)})
    assert field_pixels(npy) == 6e8
    start = time.perf_counter()
    message = refused(v.check_field_memory, field_pixels(png), str(png), match="huge.png: a field of 1,600,000,000")
    assert "more than the 24 GiB of memory available" in message and time.perf_counter() - start < 0.1
    v.check_field_memory(256**2, "small")
    v.check_field_memory(None, "unknown")


# --------------------------------------------------------------------------- the file errors are InputErrors

def test_file_errors_are_input_errors():
    from precompute.heightfield import HeightFieldError
    from precompute.spectra import WAVELENGTH_MIN_NM, SpectrumError
    from precompute.tablefile import TableFileError

    assert all(issubclass(error, InputError) for error in (HeightFieldError, SpectrumError, TableFileError))
    assert issubclass(InputError, ValueError)
    assert math.isclose(v.SHORTEST_WAVELENGTH_UM * 1000, WAVELENGTH_MIN_NM)


def test_validation_needs_no_heavy_library():
    import ast

    tree = ast.parse(Path(v.__file__).read_text(encoding="utf-8"))
    imported = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import)
                for alias in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom) and node.module and not node.level}
    assert not imported & {"scipy", "colour", "OpenEXR", "bpy", "PIL", "tifffile"}


@pytest.mark.parametrize("rows", ["300, 1\n900, 1\n", "379, 1\n385, 0\n", "775, 0\n790, 1\n"])
def test_illuminant_power_from_a_segment_crossing_into_the_visible_range(tmp_path, rows):
    assert len(v.read_spectrum_csv(write_csv(tmp_path / "spd.csv", rows))[0]) == 2
