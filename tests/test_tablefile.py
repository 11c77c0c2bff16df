"""Table files: bit-exact round trips and clear refusals."""
from __future__ import annotations

import json

import numpy as np
import pytest

from precompute.chebyshev import bake_chebyshev
from precompute.procedural import finger_nanostructure
from precompute.tablefile import FORMAT_VERSION, TableFileError, load_tables, save_tables
from precompute.taylor import bake_taylor
from precompute.texgrid import TexelGrid


@pytest.fixture(scope="module")
def field():
    return finger_nanostructure(64, 0.1, ridge_spacing_um=1.2, height_um=0.3, seed=4)


@pytest.mark.parametrize("domain", ["paper", "reachable"])
def test_chebyshev_round_trip_is_bit_exact(tmp_path, field, domain):
    tables = bake_chebyshev(field, max_L=3, grid=TexelGrid(30), domain=domain)
    path = save_tables(tables, tmp_path / "t.exr")
    back = load_tables(path)
    assert back.images.dtype == np.float32 and np.array_equal(back.images, tables.images)
    assert np.array_equal(back.scales, tables.scales)
    assert back.meta == tables.meta and back.method == "chebyshev" and back.domain == domain
    assert (back.w_range is None) == (domain == "paper")
    if back.w_range is not None:
        assert np.array_equal(back.w_range, tables.w_range)
    assert back.meta["heightfield_sha256"] == field.sha256()
    for key in ("sigma_s_um", "patch_size_um", "pixel_size_um", "height_range_um", "illuminant", "wavelength_nm"):
        assert key in back.meta
    save_tables(back, tmp_path / "again.exr")
    assert np.array_equal(load_tables(tmp_path / "again.exr").images, tables.images)


def test_taylor_round_trip(tmp_path, field):
    tables = bake_taylor(field, L=5, grid=TexelGrid(20))
    back = load_tables(save_tables(tables, tmp_path / "b.exr"))
    assert back.method == "taylor" and back.count == 5 and np.array_equal(back.images, tables.images)


def test_file_shows_v_up(tmp_path, field):
    """EXR rows are top-down: the first stored row is v = +2 (table row G−1)."""
    import OpenEXR

    tables = bake_chebyshev(field, max_L=1, grid=TexelGrid(10))
    path = save_tables(tables, tmp_path / "t.exr")
    pixels = OpenEXR.File(str(path), separate_channels=True).channels()["T00.Y"].pixels
    assert np.array_equal(pixels[0], tables.images[0, -1, :, 1])


def _rewrite_description(src, dst, change):
    import OpenEXR

    exr = OpenEXR.File(str(src), separate_channels=True)
    header = dict(exr.header())
    description = json.loads(header["chebdiff"])
    change(description)
    header["chebdiff"] = json.dumps(description)
    channels = {name: ch.pixels for name, ch in exr.channels().items()}
    OpenEXR.File(header, channels).write(str(dst))


def test_newer_format_is_refused(tmp_path, field):
    path = save_tables(bake_chebyshev(field, max_L=1, grid=TexelGrid(10)), tmp_path / "t.exr")
    newer = tmp_path / "newer.exr"
    _rewrite_description(path, newer, lambda d: d.update(format_version=FORMAT_VERSION + 1))
    with pytest.raises(TableFileError, match=r"newer.exr.*version 2 is newer"):
        load_tables(newer)


def test_bad_files_are_refused(tmp_path, field):
    with pytest.raises(TableFileError, match="missing.exr"):
        load_tables(tmp_path / "missing.exr")
    with pytest.raises(TableFileError, match="is a folder, not a table file"):
        load_tables(tmp_path)
    junk = tmp_path / "junk.exr"
    junk.write_bytes(b"not an exr at all")
    with pytest.raises(TableFileError, match="junk.exr"):
        load_tables(junk)
    path = save_tables(bake_chebyshev(field, max_L=2, grid=TexelGrid(10)), tmp_path / "t.exr")
    truncated = tmp_path / "truncated.exr"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(TableFileError, match="truncated.exr"):
        load_tables(truncated)
    fewer = tmp_path / "fewer.exr"
    _rewrite_description(path, fewer, lambda d: d.update(L=3, scales=d["scales"] + [1.0]) or
                         d["meta"]["truncation_error_by_L"].append(0.0))
    with pytest.raises(TableFileError, match="T02.X is missing"):
        load_tables(fewer)


def test_plain_exr_is_not_tables(tmp_path):
    import OpenEXR

    plain = tmp_path / "plain.exr"
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Y": np.zeros((4, 4), np.float32)}).write(str(plain))
    with pytest.raises(TableFileError, match="not chebdiff tables"):
        load_tables(plain)


def test_tables_with_nan_are_not_written(tmp_path, field):
    tables = bake_chebyshev(field, max_L=1, grid=TexelGrid(10))
    tables.images[0, 3, 4, 1] = np.nan
    with pytest.raises(TableFileError, match="NaN or Inf"):
        save_tables(tables, tmp_path / "nan.exr")
    assert not list(tmp_path.iterdir())


@pytest.fixture(scope="module")
def small_file(field, tmp_path_factory):
    """Two Chebyshev tables of 11² texels in a table file."""
    return save_tables(bake_chebyshev(field, max_L=2, grid=TexelGrid(5)), tmp_path_factory.mktemp("small") / "t.exr")


@pytest.mark.parametrize("change, fragment", [
    (lambda d: d.update(grid_extent=0), "grid_extent 0: must lie in (0, 2]"),
    (lambda d: d.update(grid_extent=float("nan")), "grid_extent nan"),
    (lambda d: d.update(grid_exponent=0), "grid_exponent 0: must lie within 1–8"),
    (lambda d: d.update(L=1e9), "L 1000000000: a chebyshev table file holds 1–8 tables"),
    (lambda d: d.update(L=1, scales=[1.0]), "the file holds 2 tables' channels, but its metadata says L = 1"),
    (lambda d: d.update(grid_half_count=4), "channel T00.X has shape (11, 11), expected (9, 9)"),
    (lambda d: d.update(scales=[1.0, float("inf")]), "scales holds NaN or Inf"),
    (lambda d: d.update(scales=[1.0, 1e300]), "scale 1e+300: a table's scale is its peak |coefficient|"),
    (lambda d: d.update(domain="reachable"), "domain 'reachable' needs the channels domain.lo and domain.hi"),
    (lambda d: d["meta"].update(truncation_error_by_L="small"), "meta truncation_error_by_L must be a list"),
    (lambda d: d.update(meta=[]), "meta is list, not a JSON object"),
])
def test_tampered_metadata_is_refused_whole(tmp_path, small_file, change, fragment):
    """A record that does not add up is refused before anything is built, with one line naming the file."""
    tampered = tmp_path / "tampered.exr"
    _rewrite_description(small_file, tampered, change)
    with pytest.raises(TableFileError) as info:
        load_tables(tampered)
    message = str(info.value)
    assert message.startswith(f"{tampered}: ") and fragment in message and "\n" not in message


class _Interrupted(Exception):
    pass


@pytest.mark.parametrize("interruption", [_Interrupted, KeyboardInterrupt])
def test_an_interrupted_write_leaves_the_previous_file_and_no_partial(tmp_path, field, monkeypatch, interruption):
    """Whatever stops the write after the partial file exists (an error, Ctrl-C), the old file stays, alone."""
    import OpenEXR

    tables = bake_chebyshev(field, max_L=1, grid=TexelGrid(5))
    path = save_tables(tables, tmp_path / "t.exr")
    before = path.read_bytes()

    class Failing(OpenEXR.File):
        def write(self, filename):
            super().write(filename)
            raise interruption()

    monkeypatch.setattr(OpenEXR, "File", Failing)
    with pytest.raises(interruption):
        save_tables(tables.truncated(1), path)
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["t.exr"]


def test_writing_onto_a_folder_or_into_a_missing_one_fails_cleanly(tmp_path, field):
    tables = bake_chebyshev(field, max_L=1, grid=TexelGrid(5))
    (tmp_path / "isdir.exr").mkdir()
    with pytest.raises(OSError):
        save_tables(tables, tmp_path / "isdir.exr")
    with pytest.raises(FileNotFoundError, match="missing"):
        save_tables(tables, tmp_path / "missing" / "t.exr")
    assert [p.name for p in tmp_path.iterdir()] == ["isdir.exr"] and not list((tmp_path / "isdir.exr").iterdir())
