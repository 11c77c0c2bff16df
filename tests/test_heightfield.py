"""precompute.heightfield (the type and its checks), .readers (files) and .procedural (generators, catalogue)."""
from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from precompute.heightfield import NYQUIST_LAMBDA_MIN_UM, HeightField, HeightFieldError, HeightFieldWarning
from precompute.procedural import (
    BUILTIN_FIELDS,
    blazed_grating,
    builtin_field,
    finger_nanostructure,
    quasirandom_field,
    random_field,
    sinusoidal_grating,
)
from precompute.readers import SUPPORTED_EXTENSIONS, FileUnits, file_units, load_heightfield, load_named_heightfield

# Fine pixels and small heights: no plausibility warning is expected.
DX = 0.05


def ramp_image(ny: int = 20, nx: int = 24) -> np.ndarray:
    """Integer-valued test pattern: value grows down the rows (top row dark)
    and along the columns, with the TOP displayed row (row 0 in the file) set
    bright so that orientation is visible."""
    rows = np.arange(ny)[:, None]
    cols = np.arange(nx)[None, :]
    img = (rows * 3 + cols) % 200
    img[0, :] = 250  # top row as displayed: bright
    return img


@pytest.fixture(autouse=True)
def warnings_are_errors():
    """Any unexpected warning fails the test; tests that expect one use pytest.warns."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", HeightFieldWarning)
        yield


# ----------------------------------------------------------------- writers

def write_png(path: Path, array: np.ndarray) -> Path:
    from PIL import Image

    Image.fromarray(array).save(path)
    return path


def write_tiff(path: Path, array: np.ndarray) -> Path:
    import tifffile

    tifffile.imwrite(path, array)
    return path


def write_exr(path: Path, channels: dict) -> Path:
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {k: v.astype(np.float32) for k, v in channels.items()}).write(str(path))
    return path


def write_gsf(path: Path, data: np.ndarray, header: dict) -> Path:
    """Minimal Gwyddion Simple Field writer (header, NUL padding to 4, float32 LE)."""
    ny, nx = data.shape
    text = "Gwyddion Simple Field 1.0\n" + f"XRes = {nx}\nYRes = {ny}\n"
    text += "".join(f"{k} = {v}\n" for k, v in header.items())
    raw = text.encode("utf-8")
    raw += b"\0" * (4 - len(raw) % 4)
    path.write_bytes(raw + data.astype("<f4").tobytes())
    return path


def write_gwy(path: Path, data_m: np.ndarray, xreal_m: float, yreal_m: float,
              z_unit: str = "m") -> Path:
    from gwyfile.objects import GwyContainer, GwyDataField, GwySIUnit

    field = GwyDataField(np.asarray(data_m, dtype=np.float64), xreal=xreal_m, yreal=yreal_m,
                         si_unit_xy=GwySIUnit(unitstr="m"), si_unit_z=GwySIUnit(unitstr=z_unit))
    container = GwyContainer()
    container["/0/data"] = field
    container["/0/data/title"] = "Height"
    container.tofile(str(path))
    return path


# ----------------------------------------------------------------- images

def test_png_8bit_scaling_and_orientation(tmp_path):
    img = ramp_image().astype(np.uint8)
    hf = load_heightfield(write_png(tmp_path / "a.png", img), pixel_size_um=DX, height_um=0.5)
    assert hf.shape == (20, 24) and (hf.nx, hf.ny) == (24, 20)
    assert hf.pixel_size_um == DX
    np.testing.assert_allclose(hf.heights_um, np.flipud(img) / 255.0 * 0.5, rtol=0, atol=1e-12)
    assert hf.heights_um[-1, 0] == pytest.approx(250 / 255 * 0.5)   # top displayed row is h[-1]
    assert hf.heights_um[0, 5] == pytest.approx(((19 * 3 + 5) % 200) / 255 * 0.5)
    assert hf.size_um == pytest.approx((24 * DX, 20 * DX))


def test_png_16bit_full_scale(tmp_path):
    img = (ramp_image().astype(np.uint16) * 262)  # up to 65500
    img[3, 4] = 65535
    hf = load_heightfield(write_png(tmp_path / "b.png", img), pixel_size_um=DX, height_um=0.4)
    np.testing.assert_allclose(hf.heights_um, np.flipud(img) / 65535.0 * 0.4, atol=1e-12)
    assert hf.heights_um[-4, 4] == pytest.approx(0.4)


def test_png_rgb_uses_rec709_luminance(tmp_path):
    grey = ramp_image().astype(np.uint8)
    rgb = np.stack([grey, grey, grey], axis=-1)
    rgb[5, 6] = (255, 0, 0)
    rgba = np.concatenate([rgb, np.full(grey.shape + (1,), 7, np.uint8)], axis=-1)
    for name, arr in (("rgb.png", rgb), ("rgba.png", rgba)):
        hf = load_heightfield(write_png(tmp_path / name, arr), pixel_size_um=DX, height_um=1.0)
        assert hf.heights_um[-1, 3] == pytest.approx(250 / 255)          # grey reads back
        assert hf.heights_um[20 - 1 - 5, 6] == pytest.approx(0.2126)   # pure red


@pytest.mark.parametrize("dtype,full", [(np.uint8, 255), (np.uint16, 65535)])
def test_tiff_integer(tmp_path, dtype, full):
    img = ramp_image().astype(dtype)
    hf = load_heightfield(write_tiff(tmp_path / "c.TIF", img), pixel_size_um=DX, height_um=0.3)
    np.testing.assert_allclose(hf.heights_um, np.flipud(img) / full * 0.3, atol=1e-12)


def test_tiff_float_as_um_and_rescaled(tmp_path):
    img = (ramp_image() * 0.001 - 0.05).astype(np.float32)
    path = write_tiff(tmp_path / "d.tiff", img)
    hf = load_heightfield(path, pixel_size_um=DX)
    np.testing.assert_allclose(hf.heights_um, np.flipud(img).astype(np.float64), atol=0)
    scaled = load_heightfield(path, pixel_size_um=DX, height_um=0.2)
    assert scaled.heights_um.min() == pytest.approx(0.0)
    assert scaled.heights_um.max() == pytest.approx(0.2)
    assert scaled.heights_um[-1, 0] == pytest.approx(0.2)  # 0.2 µm top row = bright = max


def test_exr_single_channel_and_rgb(tmp_path):
    img = (ramp_image() * 0.002).astype(np.float32)
    hf = load_heightfield(write_exr(tmp_path / "e.exr", {"Y": img}), pixel_size_um=DX)
    np.testing.assert_allclose(hf.heights_um, np.flipud(img).astype(np.float64))
    assert hf.heights_um[-1, 0] == pytest.approx(0.5)
    # Without Y the R channel is used.
    hf2 = load_heightfield(write_exr(tmp_path / "f.EXR", {"R": img, "G": 0 * img, "B": 0 * img}),
                           pixel_size_um=DX, height_um=1.0)
    assert hf2.heights_um.max() == pytest.approx(1.0)
    assert hf2.heights_um[-1, 0] == pytest.approx(1.0)


def test_npy_not_flipped(tmp_path):
    arr = ramp_image() * 0.001
    np.save(tmp_path / "g.npy", arr)
    hf = load_heightfield(tmp_path / "g.npy", pixel_size_um=DX)
    np.testing.assert_array_equal(hf.heights_um, arr)   # h[j, i] as stored
    assert hf.heights_um[0, 0] == pytest.approx(0.25)


# ----------------------------------------------------------------- AFM formats

def test_gsf_units_to_um(tmp_path):
    data_m = (ramp_image() * 1e-9).astype(np.float32)        # nm steps, in metres
    path = write_gsf(tmp_path / "h.gsf", data_m,
                     {"XReal": 24 * 50e-9, "YReal": 20 * 50e-9, "XYUnits": "m", "ZUnits": "m"})
    hf = load_heightfield(path)
    assert hf.pixel_size_um == pytest.approx(0.05)
    np.testing.assert_allclose(hf.heights_um, np.flipud(data_m).astype(np.float64) * 1e6,
                               rtol=1e-12)
    assert hf.heights_um[-1, 0] == pytest.approx(0.25, rel=1e-6)     # 250 nm
    over = load_heightfield(path, pixel_size_um=0.02, height_um=0.1)
    assert over.pixel_size_um == 0.02
    assert over.height_range_um == pytest.approx(0.1)


def test_gsf_truncated_and_unitless(tmp_path):
    data = ramp_image().astype(np.float32) * 0.001
    path = write_gsf(tmp_path / "t.gsf", data, {"XReal": 1.2, "YReal": 1.0, "XYUnits": "um"})
    hf = load_heightfield(path)                                # z unitless: µm as-is
    assert hf.pixel_size_um == pytest.approx(0.05)
    assert hf.heights_um[-1, 0] == pytest.approx(0.25, rel=1e-6)
    path.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(HeightFieldError, match="t.gsf.*truncated"):
        load_heightfield(path)


def test_gwy_units_to_um(tmp_path):
    data_m = ramp_image() * 2e-9
    path = write_gwy(tmp_path / "i.gwy", data_m, xreal_m=24 * 40e-9, yreal_m=20 * 40e-9)
    hf = load_heightfield(path)
    assert hf.pixel_size_um == pytest.approx(0.04)
    np.testing.assert_allclose(hf.heights_um, np.flipud(data_m) * 1e6, rtol=1e-12)
    assert hf.heights_um[-1, 0] == pytest.approx(0.5)


def test_gwy_non_length_z_unit_needs_height(tmp_path):
    path = write_gwy(tmp_path / "v.gwy", ramp_image() * 1.0, 24e-6 * DX, 20e-6 * DX, z_unit="V")
    with pytest.raises(HeightFieldError, match="v.gwy.*'V'"):
        load_heightfield(path)
    assert load_heightfield(path, height_um=0.3).height_range_um == pytest.approx(0.3)


def test_text_gwyddion_header(tmp_path):
    data_m = ramp_image() * 1e-9
    lines = ["# Channel: Height", "# Width: 1.200 µm", "# Height: 1.000 µm",
             "# Value units: m"]
    lines += ["\t".join(f"{v:.6e}" for v in row) for row in data_m]
    path = tmp_path / "j.txt"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    hf = load_heightfield(path)
    assert hf.pixel_size_um == pytest.approx(0.05)
    np.testing.assert_allclose(hf.heights_um, np.flipud(data_m) * 1e6, rtol=1e-6)
    assert hf.heights_um[-1, 0] == pytest.approx(0.25)


def test_text_separators_and_nm_width(tmp_path):
    data = ramp_image() * 0.001
    csv = tmp_path / "k.csv"
    csv.write_text("# exported\n" + "\n".join(",".join(f"{v:g}" for v in r) for r in data))
    hf = load_heightfield(csv, pixel_size_um=DX)                    # unitless: µm as-is
    np.testing.assert_allclose(hf.heights_um, np.flipud(data))
    semi = tmp_path / "l.dat"
    semi.write_text("# Width: 1200 nm\n"
                    + "\n".join(";".join(f"{v:g}".replace(".", ",") for v in r) for r in data))
    hf2 = load_heightfield(semi)
    assert hf2.pixel_size_um == pytest.approx(0.05)
    np.testing.assert_allclose(hf2.heights_um, np.flipud(data))


# ----------------------------------------------------------------- errors

def error_message(path, **kwargs) -> str:
    with pytest.raises(HeightFieldError) as info:
        load_heightfield(path, **kwargs)
    message = str(info.value)
    assert Path(path).name in message
    return message


def test_error_missing_and_unsupported(tmp_path):
    assert "not found" in error_message(tmp_path / "nope.png", pixel_size_um=DX, height_um=1)
    (tmp_path / "x.bmp").write_bytes(b"BM")
    msg = error_message(tmp_path / "x.bmp", pixel_size_um=DX)
    assert ".bmp" in msg and all(ext in msg for ext in SUPPORTED_EXTENSIONS)


def test_error_not_2d_too_small_nan(tmp_path):
    np.save(tmp_path / "cube.npy", np.zeros((20, 20, 3)))
    assert "2-D" in error_message(tmp_path / "cube.npy", pixel_size_um=DX)
    np.save(tmp_path / "small.npy", np.zeros((15, 40)))
    assert "40 × 15" in error_message(tmp_path / "small.npy", pixel_size_um=DX)
    arr = np.zeros((20, 20))
    arr[1, 2] = np.nan
    arr[3, 4] = np.inf
    arr[5, 6] = -np.inf
    np.save(tmp_path / "nan.npy", arr)
    assert "3 of 400" in error_message(tmp_path / "nan.npy", pixel_size_um=DX)
    import tifffile

    tif = tmp_path / "stack.tif"
    tifffile.imwrite(tif, np.zeros((3, 20, 20), np.float32), photometric="minisblack")
    assert "pages" in error_message(tif, pixel_size_um=DX)


def test_error_bad_parameters(tmp_path):
    np.save(tmp_path / "ok.npy", np.zeros((20, 20)))
    for bad in (0.0, -0.1, float("nan"), float("inf")):
        assert "pixel size" in error_message(tmp_path / "ok.npy", pixel_size_um=bad)
    assert "height_um" in error_message(tmp_path / "ok.npy", pixel_size_um=DX, height_um=-1.0)
    assert "pixel_size_um" in error_message(tmp_path / "ok.npy")       # no pixel size at all
    png = write_png(tmp_path / "int.png", ramp_image().astype(np.uint8))
    assert "height_um" in error_message(png, pixel_size_um=DX)        # integer needs height


def test_error_corrupt_and_truncated(tmp_path):
    rng = np.random.default_rng(0)
    png = write_png(tmp_path / "trunc.png", rng.integers(0, 255, (64, 64), dtype=np.uint8))
    png.write_bytes(png.read_bytes()[: png.stat().st_size // 2])
    error_message(png, pixel_size_um=DX, height_um=1.0)
    exr = write_exr(tmp_path / "trunc.exr", {"Y": rng.random((64, 64))})
    exr.write_bytes(exr.read_bytes()[: exr.stat().st_size // 2])
    error_message(exr, pixel_size_um=DX)
    for name in ("junk.tif", "junk.exr", "junk.gwy", "junk.npy", "junk.gsf"):
        (tmp_path / name).write_bytes(b"\x00garbage" * 10)
        error_message(tmp_path / name, pixel_size_um=DX, height_um=1.0)
    ragged = tmp_path / "ragged.txt"
    ragged.write_text("\n".join(" ".join(["1"] * (20 if j != 7 else 19)) for j in range(20)))
    assert "line 8" in error_message(ragged, pixel_size_um=DX)
    words = tmp_path / "words.asc"
    words.write_text("\n".join(" ".join(["1"] * 20) for _ in range(19)) + "\nfoo bar\n")
    assert "line 20" in error_message(words, pixel_size_um=DX)


def test_error_non_square_pixels(tmp_path):
    path = write_gsf(tmp_path / "rect.gsf", np.zeros((20, 24)),
                     {"XReal": 2.4, "YReal": 4.0, "XYUnits": "um"})
    assert "square" in error_message(path)
    assert load_heightfield(path, pixel_size_um=0.05).pixel_size_um == 0.05


def test_error_heights_whose_phases_cannot_be_computed(tmp_path):
    """Magnitudes that would give NaN or meaningless phases are refused when the file is read."""
    np.save(tmp_path / "huge.npy", ramp_image() * 1e300)
    assert "at most 1000 µm can be computed" in error_message(tmp_path / "huge.npy", pixel_size_um=DX)
    span = np.zeros((20, 20))
    span[0, 0], span[1, 1] = -1e308, 1e308
    np.save(tmp_path / "span.npy", span)
    assert "beyond float64's" in error_message(tmp_path / "span.npy", pixel_size_um=DX, height_um=0.3)
    spike = np.full((20, 20), 0.1, np.float32)
    spike[3, 3] = np.finfo(np.float32).max
    tif = write_tiff(tmp_path / "spike.tif", spike)
    assert "height range 3.40282e+38 µm" in error_message(tif, pixel_size_um=DX)
    assert np.isfinite(load_heightfield(tif, pixel_size_um=DX, height_um=0.3).heights_um).all()
    assert "pixel size" in error_message(tmp_path / "span.npy", pixel_size_um=1e300)


# ----------------------------------------------------------------- a file's own units

def test_file_units_of_files_with_units(tmp_path):
    data_m = (ramp_image() * 1e-9).astype(np.float32)
    gsf = write_gsf(tmp_path / "h.gsf", data_m, {"XReal": 24 * 0.5e-6, "YReal": 20 * 0.5e-6, "XYUnits": "m",
                                                  "ZUnits": "m"})
    units = file_units(gsf)
    assert units == FileUnits(pytest.approx(0.5), "absolute", "m", (20, 24), pytest.approx(0.247, rel=1e-6))
    with pytest.warns(HeightFieldWarning, match="too coarse"):
        loaded = load_heightfield(gsf)  # what a bake uses unless the user overrides the units
    assert loaded.pixel_size_um == pytest.approx(units.pixel_size_um)
    assert loaded.height_range_um == pytest.approx(units.height_range_um, rel=1e-6)
    volts = write_gwy(tmp_path / "v.gwy", ramp_image() * 1.0, 24e-6 * DX, 20e-6 * DX, z_unit="V")
    assert file_units(volts) == FileUnits(pytest.approx(DX), "needs_scale", "V", (20, 24), None)


def test_file_units_of_files_without_units(tmp_path):
    png = write_png(tmp_path / "i.png", ramp_image().astype(np.uint8))
    assert file_units(png) == FileUnits(None, "needs_scale", "", (20, 24), None)
    np.save(tmp_path / "f.npy", ramp_image() * 0.001)
    assert file_units(tmp_path / "f.npy") == FileUnits(None, "absolute", "", (20, 24), pytest.approx(0.247))
    with pytest.raises(HeightFieldError, match="missing.gsf: file not found"):
        file_units(tmp_path / "missing.gsf")


def test_a_pngs_units_come_from_its_chunks_without_decoding_a_pixel(tmp_path, monkeypatch):
    """A 140 KB PNG of 12000² pixels took a panel 4.5 s and 1.8 GB; its chunks say all a panel shows."""
    import time
    import tracemalloc

    from PIL import Image

    from precompute import validation

    monkeypatch.setattr(validation, "available_memory_bytes", lambda: 2**40)  # the memory rule passes it
    png = tmp_path / "huge.png"
    Image.new("1", (12000, 12000)).save(png)
    tracemalloc.start()
    start = time.perf_counter()
    units = file_units(png)
    seconds, peak = time.perf_counter() - start, tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert units == FileUnits(None, "needs_scale", "", (12000, 12000), None)
    assert seconds < 0.5 and peak < 2**20, (seconds, peak)
    data = png.read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(HeightFieldError, match="cut.png: cannot read .png file"):
        file_units(tmp_path / "cut.png")
    monkeypatch.setattr(validation, "available_memory_bytes", lambda: 2**30)
    with pytest.raises(HeightFieldError, match="huge.png: a field of 144,000,000 samples needs about"):
        file_units(png)


def test_an_exr_without_y_or_r_says_which_channel_it_reads(tmp_path):
    import OpenEXR

    heights = ramp_image().astype(np.float32) * 0.01
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {"G": heights, "A": np.ones_like(heights)}).write(
        str(tmp_path / "g.exr"))
    with pytest.warns(HeightFieldWarning, match="g.exr: EXR file has no Y or R channel; heights read from channel G"):
        field = load_heightfield(tmp_path / "g.exr", pixel_size_um=0.05)
    assert field.height_range_um == pytest.approx(float(np.ptp(heights)), rel=1e-6)
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {"A": heights}).write(str(tmp_path / "a.exr"))
    with pytest.raises(HeightFieldError, match="a.exr: EXR file has no Y or R channel, only alpha"):
        load_heightfield(tmp_path / "a.exr", pixel_size_um=0.05)


# ----------------------------------------------------------------- warnings

def test_warning_large_range(tmp_path):
    np.save(tmp_path / "nm.npy", ramp_image() * 1.0)                   # 3…250 "µm"
    with pytest.warns(HeightFieldWarning, match="nm entered as µm"):
        hf = load_heightfield(tmp_path / "nm.npy", pixel_size_um=DX)
    assert hf.height_range_um == pytest.approx(247.0)   # 250 − 3


def test_warning_coarse_pixels(tmp_path):
    np.save(tmp_path / "coarse.npy", np.zeros((20, 20)))
    with pytest.warns(HeightFieldWarning) as record:
        load_heightfield(tmp_path / "coarse.npy", pixel_size_um=0.15)
    message = str(record[0].message)
    assert "coarse.npy" in message and "|u| > λ/(2·dx)" in message
    assert "λ ≥ 600 nm" in message                                     # 4·dx = 0.6 µm
    # Threshold: warn exactly when 1/(2 dx) < 2/λmin, i.e. dx > λmin/4 = 0.095 µm.
    limit = NYQUIST_LAMBDA_MIN_UM / 4
    HeightField(np.zeros((16, 16)), limit * 0.999).validated()           # no warning
    with pytest.warns(HeightFieldWarning, match="no visible"):
        HeightField(np.zeros((16, 16)), 0.3).validated()


# ----------------------------------------------------------------- container

def test_heightfield_container():
    arr = np.arange(16 * 20, dtype=np.float64).reshape(20, 16) * 1e-3
    hf = HeightField(arr, 0.05, "unit test")
    assert hf.height_range_um == pytest.approx(0.319)
    assert hf.centred().mean() == pytest.approx(0.0, abs=1e-15)
    assert not hf.heights_um.flags.writeable
    arr[0, 0] = 99.0                                                    # a copy was taken
    assert hf.heights_um[0, 0] == 0.0
    x, y = hf.coordinates_um()
    assert x[0] == pytest.approx(-8 * 0.05) and y[10] == 0.0
    same = HeightField(hf.heights_um.copy(), 0.05, "other source")
    assert hf.sha256() == same.sha256() and len(hf.sha256()) == 64
    assert hf.sha256() != HeightField(hf.heights_um, 0.051).sha256()
    assert hf.sha256() != HeightField(hf.heights_um.reshape(16, 20), 0.05).sha256()
    for bad in (np.zeros((16, 16, 2)), np.zeros((15, 16)), np.full((16, 16), np.nan)):
        with pytest.raises(HeightFieldError, match="my source"):
            HeightField(bad, 0.05, "my source")
    with pytest.raises(HeightFieldError, match="my source"):
        HeightField(np.zeros((16, 16)), 0.0, "my source")


# ----------------------------------------------------------------- procedural

def test_sinusoidal_grating_values():
    hf = sinusoidal_grating((64, 32), 0.05, period_um=0.8, amplitude_um=0.1)
    assert hf.shape == (32, 64)
    for i in (0, 5, 32, 40, 63):
        expected = 0.1 * np.sin(2 * np.pi * (i - 32) * 0.05 / 0.8)
        assert hf.heights_um[7, i] == pytest.approx(expected, abs=1e-15)
    assert hf.heights_um[3, 32] == 0.0                       # x = 0 at the patch centre
    assert hf.heights_um[0, 36] == pytest.approx(0.1)        # x = d/4
    assert np.ptp(hf.heights_um, axis=0).max() == 0.0         # constant along y
    by_count = sinusoidal_grating((64, 32), 0.05, periods=4, amplitude_um=0.1)
    np.testing.assert_allclose(by_count.heights_um, hf.heights_um, atol=1e-15)
    rotated = sinusoidal_grating(32, 0.05, period_um=0.8, amplitude_um=0.1, angle_deg=90)
    assert np.ptp(rotated.heights_um, axis=1).max() < 1e-15   # now constant along x
    assert rotated.heights_um[20, 0] == pytest.approx(0.1)    # y = 4·dx = d/4


def test_blazed_grating_rises_along_x():
    hf = blazed_grating((64, 16), 0.05, period_um=0.8, depth_um=0.2)
    row = hf.heights_um[5]
    assert row[32] == 0.0 and row[48] == 0.0                  # facets start at x = 0, d
    np.testing.assert_allclose(row[32:48], 0.2 * np.arange(16) / 16, atol=1e-12)
    steps = np.diff(row)
    assert np.all((steps > 0) | (steps < -0.15))              # rise, then drop by depth
    assert row.min() == 0.0 and row.max() < 0.2


def test_random_field_rms_and_correlation():
    ell = 0.5
    hf = random_field(256, 0.05, correlation_length_um=ell, rms_height_um=0.05, seed=3)
    h = hf.heights_um
    assert np.sqrt(np.mean(h ** 2)) == pytest.approx(0.05, rel=0.1)
    assert abs(h.mean()) < 1e-12
    spectrum = np.abs(np.fft.fft2(h)) ** 2
    acf = np.fft.ifft2(spectrum).real / h.size / np.mean(h ** 2)
    profile = 0.5 * (acf[0, :40] + acf[:40, 0])
    lag = np.argmax(profile < np.exp(-1))                     # first lag below 1/e
    r = (lag - 1 + (profile[lag - 1] - np.exp(-1)) / (profile[lag - 1] - profile[lag])) * 0.05
    assert r == pytest.approx(ell, rel=0.2)
    again = random_field(256, 0.05, ell, 0.05, seed=3)
    assert again.sha256() == hf.sha256()
    assert random_field(256, 0.05, ell, 0.05, seed=4).sha256() != hf.sha256()
    assert random_field((32, 48), 0.05, 0.2, 0.01).shape == (48, 32)


def test_finger_nanostructure():
    hf = finger_nanostructure(256, 0.1, ridge_spacing_um=1.2, height_um=0.3, seed=7)
    assert hf.shape == (256, 256)
    assert hf.heights_um.min() == pytest.approx(0.0, abs=1e-15)
    assert hf.heights_um.max() == pytest.approx(0.3)
    assert finger_nanostructure(256, 0.1, 1.2, 0.3, seed=7).sha256() == hf.sha256()
    assert finger_nanostructure(256, 0.1, 1.2, 0.3, seed=8).sha256() != hf.sha256()
    # Ridges along y: profiles along y vary much less than profiles along x,
    # and the dominant x frequency is near 1/spacing.
    grad_x = np.abs(np.diff(hf.heights_um, axis=1)).mean()
    grad_y = np.abs(np.diff(hf.heights_um, axis=0)).mean()
    assert grad_x > 2 * grad_y
    power = (np.abs(np.fft.rfft(hf.heights_um - hf.heights_um.mean(), axis=1)) ** 2).mean(axis=0)
    freq = np.fft.rfftfreq(256, d=0.1)
    assert 1 / freq[np.argmax(power[1:]) + 1] == pytest.approx(1.2, rel=0.15)
    along_x = finger_nanostructure((64, 32), 0.1, 1.0, 0.2, seed=1, ridge_axis="x")
    assert along_x.shape == (32, 64) and along_x.height_range_um == pytest.approx(0.2)



def _first_shell(hf, spacing_um):
    """(radial frequency of the strongest ring beyond 0.5/spacing, share of the first hexagonal shell's power
    within ±10° of the lattice's six directions) of a quasi-random field's power spectrum."""
    n = hf.nx
    power = np.abs(np.fft.fftshift(np.fft.fft2(hf.centred()))) ** 2
    f = (np.arange(n) - n // 2) / (n * hf.pixel_size_um)
    fx, fy = np.meshgrid(f, f)
    radius = np.hypot(fx, fy)
    step = 1.0 / (n * hf.pixel_size_um)
    bins = np.rint(radius / step).astype(int)
    profile = np.bincount(bins.ravel(), power.ravel()) / np.bincount(bins.ravel())
    lowest = int(np.ceil(0.5 / spacing_um / step))
    peak = (lowest + np.argmax(profile[lowest:n // 2])) * step
    shell = np.abs(radius - 2 / (np.sqrt(3) * spacing_um)) < 0.15 / spacing_um
    angle = np.degrees(np.arctan2(fy, fx)) % 60.0          # reciprocal vectors at 30° + k·60°
    near = np.minimum(np.abs(angle - 30.0), 60.0 - np.abs(angle - 30.0)) < 10.0
    return peak, power[shell & near].sum() / power[shell].sum()


def test_quasirandom_field():
    """Bumps on a hexagonal lattice: µm units, [0, h], seeded; its spectrum peaks on the lattice's first shell
    (|f| = 2/(√3 a)) and the six peaks spread into a ring as the correlation length falls."""
    hf = quasirandom_field(256, 0.1, spacing_um=1.0, correlation_length_um=2.0, disorder=0.3, height_um=0.3, seed=5)
    assert hf.shape == (256, 256) and hf.pixel_size_um == 0.1
    assert hf.heights_um.min() == pytest.approx(0.0, abs=1e-15) and hf.heights_um.max() == pytest.approx(0.3)
    assert quasirandom_field(256, 0.1, 1.0, 2.0, 0.3, 0.3, seed=5).sha256() == hf.sha256()
    assert quasirandom_field(256, 0.1, 1.0, 2.0, 0.3, 0.3, seed=6).sha256() != hf.sha256()
    assert quasirandom_field((64, 40), 0.1).shape == (40, 64)
    shell = 2 / np.sqrt(3)
    peak, _ = _first_shell(hf, 1.0)
    assert peak == pytest.approx(shell, rel=0.15)
    concentration = []
    for xi in (100.0, 2.0, 0.4):                             # ordered → short-range order → liquid-like
        peak, share = _first_shell(quasirandom_field(256, 0.1, 1.0, xi, 0.3, 0.3, seed=5), 1.0)
        concentration.append(share)
        if xi > 1:
            assert peak == pytest.approx(shell, rel=0.15), xi
    assert concentration[0] > 0.95                           # a translated perfect lattice: six sharp peaks
    assert concentration[0] > concentration[1] > concentration[2]
    assert concentration[2] < 0.45                           # ±10° of six directions: 1/3 for an isotropic ring
    spacing = quasirandom_field(256, 0.1, spacing_um=1.6, correlation_length_um=100.0, disorder=0.3, seed=5)
    assert _first_shell(spacing, 1.6)[0] == pytest.approx(shell / 1.6, rel=0.1)
    with pytest.raises(ValueError, match="spacing_um"):
        quasirandom_field(64, 0.1, spacing_um=0.0)
    with pytest.raises(ValueError, match="disorder"):
        quasirandom_field(64, 0.1, disorder=-1.0)


def test_builtin_catalogue():
    """One catalogue: every entry makes a valid field at its size and pixel size, scaled by its height."""
    assert set(BUILTIN_FIELDS) >= {"finger", "grating", "blazed", "random", "quasirandom"}
    for name, entry in BUILTIN_FIELDS.items():
        field = builtin_field(name, pixel_size_um=0.05, size_px=(48, 32))
        assert field.shape == (32, 48) and field.pixel_size_um == 0.05, name
        doubled = builtin_field(name, pixel_size_um=0.05, size_px=(48, 32), height_um=2 * entry.default_height_um)
        np.testing.assert_allclose(doubled.centred(), 2 * field.centred(), atol=1e-12, err_msg=name)
    # the add-on's built-in source: ridges along y, 1.2 µm apart, spanning [0, height]
    finger = builtin_field("finger", pixel_size_um=0.1, size_px=64, height_um=0.08)
    assert finger.sha256() == finger_nanostructure(64, 0.1, ridge_spacing_um=1.2, height_um=0.08, seed=0).sha256()
    assert finger.height_range_um == pytest.approx(0.08)
    assert builtin_field("grating").height_range_um == pytest.approx(0.2, rel=1e-3)  # peak to valley
    with pytest.raises(HeightFieldError, match="builtin:nothing: unknown built-in field"):
        builtin_field("nothing")


def test_load_named_heightfield(tmp_path):
    """A command line's field: ``builtin:NAME`` (pixel 0.1 µm unless given) or a file."""
    assert load_named_heightfield("builtin:random").sha256() == builtin_field("random").sha256()
    assert load_named_heightfield("builtin:blazed", pixel_size_um=0.05).pixel_size_um == 0.05
    path = tmp_path / "h.npy"
    np.save(path, np.linspace(0.0, 0.1, 20 * 24).reshape(20, 24))
    assert load_named_heightfield(str(path), pixel_size_um=DX).sha256() == load_heightfield(path, DX).sha256()
    with pytest.raises(HeightFieldError, match="unknown built-in field"):
        load_named_heightfield("builtin:nothing")


# ----------------------------------------------------------------- real data

def test_real_xenopeltis_sample(sunbeam_path):
    path = sunbeam_path
    # dx = 0.1 µm is slightly coarser than λmin/4 = 0.095 µm: the Nyquist warning fires.
    with pytest.warns(HeightFieldWarning, match="Nyquist"):
        hf = load_heightfield(path, pixel_size_um=0.1, height_um=0.44)
    assert hf.shape == (100, 100)
    assert hf.size_um == pytest.approx((10.0, 10.0))
    assert 0.2 < hf.height_range_um <= 0.44
    assert hf.heights_um.max() <= 0.44 + 1e-12 and hf.heights_um.min() >= 0.0


def test_builtin_field_refuses_what_validation_refuses():
    for kwargs, fragment in ((dict(height_um=float("inf")), "builtin:finger: height inf µm"),
                             (dict(size_px=100000), "builtin:finger: field size 100000 px"),
                             (dict(size_px=(64, 8)), "field size 8 px"),
                             (dict(pixel_size_um=0.0), "builtin:finger: pixel size 0 µm")):
        with pytest.raises(HeightFieldError, match=fragment):
            builtin_field("finger", **kwargs)
