"""`python -m precompute` (and `python -m analysis` for report and figures) end to end, in subprocesses, as a
user runs it."""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]


#: The subcommands of ``python -m analysis``; every other one is ``python -m precompute``'s.
ANALYSIS_COMMANDS = ("report", "figures")


def run(*args, check=True):
    package = "analysis" if args and str(args[0]) in ANALYSIS_COMMANDS else "precompute"
    proc = subprocess.run([sys.executable, "-m", package, *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


def random_directions(n, seed=0):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(2 * n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 2] = np.abs(d[:, 2])
    return np.concatenate([d[:n], d[n:]], axis=1)


@pytest.fixture(scope="module")
def field_npy(tmp_path_factory):
    from precompute.procedural import finger_nanostructure

    path = tmp_path_factory.mktemp("cli") / "finger.npy"
    np.save(path, finger_nanostructure(64, 0.1, ridge_spacing_um=1.2, height_um=0.3, seed=5).heights_um)
    return path


def test_bake_info_eval_slice(tmp_path, field_npy):
    tables = tmp_path / "t.exr"
    out = run("bake", field_npy, "--pixel-size-um", 0.1, "--max-L", 4, "--resolution", 61, "--out", tables)
    assert "L = 4" in out.stdout and tables.is_file()
    info = run("info", tables).stdout
    assert "chebyshev, L = 4" in info and "61 × 61" in info and "MiB float16" in info

    directions = tmp_path / "d.npy"
    np.save(directions, random_directions(200))
    ref_out, tab_out = tmp_path / "ref.npy", tmp_path / "tab.npy"
    run("eval", field_npy, "--pixel-size-um", 0.1, "--directions", directions, "--out", ref_out)
    run("eval", "--tables", tables, "-L", 4, "--directions", directions, "--out", tab_out)
    ref, tab = np.load(ref_out), np.load(tab_out)
    assert ref.shape == tab.shape == (200, 3) and np.isfinite(ref).all() and (tab >= 0).all()
    # Coarse 61² tables: agreement to a few percent of the brightest value.
    assert np.abs(ref - tab).mean() < 0.02 * ref[:, 1].max()

    png = tmp_path / "s.png"
    run("slice", "--tables", tables, "--gain", 1000, "--size", 64, "--out", png)
    image = np.asarray(Image.open(png))
    assert image.shape == (64, 64, 3) and image.max() > 0 and image[0, 0].sum() == 0


def test_bake_and_eval_with_tiles(tmp_path, field_npy):
    tables = tmp_path / "t.exr"
    run("--quiet", "bake", field_npy, "--pixel-size-um", 0.1, "--tiles", 2, "--max-L", 4, "--resolution", 41,
        "--out", tables)
    info = run("info", tables).stdout
    assert "tiles         4 (2 × 2) of 45 × 45 px (4.5 × 4.5 µm)" in info and "sigma_s_um    1.125" in info
    directions = tmp_path / "d.npy"
    np.save(directions, random_directions(100, seed=1))
    ref_out, tab_out = tmp_path / "ref.npy", tmp_path / "tab.npy"
    run("eval", field_npy, "--pixel-size-um", 0.1, "--tiles", 2, "--directions", directions, "--out", ref_out)
    run("eval", "--tables", tables, "--directions", directions, "--out", tab_out)
    ref, tab = np.load(ref_out), np.load(tab_out)
    assert np.abs(ref - tab).mean() < 0.02 * ref[:, 1].max()


def test_taylor_bake_and_builtin_field(tmp_path):
    tables = tmp_path / "b.exr"
    run("--quiet", "bake", "builtin:grating", "--method", "taylor", "-L", 5, "--resolution", 31, "--out", tables)
    assert "taylor, L = 5" in run("info", tables).stdout


@pytest.mark.parametrize("where", ["before", "after"])
def test_quiet_before_or_after_the_subcommand(tmp_path, field_npy, where):
    """``--quiet`` is accepted on either side of the subcommand and silences the bar and the summary."""
    tables = tmp_path / "q.exr"
    bake = ["bake", field_npy, "--pixel-size-um", 0.1, "--max-L", 1, "--resolution", 11, "--out", tables]
    proc = run(*(["--quiet", *bake] if where == "before" else [*bake, "--quiet"]))
    assert tables.is_file() and proc.stdout == "" and "bake chebyshev" not in proc.stderr
    loud = run(*bake)
    assert "wrote" in loud.stdout and "bake chebyshev" in loud.stderr


def test_builtin_fields_are_the_catalogue(tmp_path):
    """``builtin:finger`` is the add-on's built-in field (precompute.procedural.builtin_field)."""
    from precompute.procedural import builtin_field
    from precompute.tablefile import load_tables

    tables = tmp_path / "f.exr"
    run("bake", "builtin:finger", "--max-L", 1, "--resolution", 11, "--out", tables, "--quiet")
    assert load_tables(tables).meta["heightfield_source"] == builtin_field("finger").source


@pytest.mark.parametrize(
    "args, message",
    [
        (["bake", "missing.png", "--pixel-size-um", "0.1", "--height-um", "0.3"], "missing.png"),
        (["bake", "builtin:nothing"], "unknown built-in field"),
        (["bake", "FIELD", "--pixel-size-um", "-1"], "pixel size"),
        (["bake", "FIELD", "--pixel-size-um", "0.1", "--resolution", "100"], "odd"),
        (["bake", "FIELD", "--pixel-size-um", "0.1", "--illuminant", "nope.csv"], "nope.csv"),
        (["bake", "FIELD", "--pixel-size-um", "0.1", "--method", "taylor", "-L", "4"], "odd"),
        (["bake", "FIELD", "--pixel-size-um", "0.1", "--tiles", "0"], "--tiles"),
        (["bake", "FIELD", "--pixel-size-um", "0.1", "--tiles", "9"], "too small"),
    ],
)
def test_bake_errors_write_nothing(tmp_path, field_npy, args, message):
    out = tmp_path / "never.exr"
    args = [str(field_npy) if a == "FIELD" else a for a in args]
    proc = run(*args, "--out", out, check=False)
    assert proc.returncode == 2 and message in proc.stderr and "error:" in proc.stderr
    assert not out.exists() and not list(tmp_path.iterdir())


def test_eval_refuses_bad_directions(tmp_path, field_npy):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((5, 4)))
    proc = run("eval", field_npy, "--pixel-size-um", 0.1, "--directions", bad, "--out", tmp_path / "o.npy", check=False)
    assert proc.returncode == 2 and "shape (P, 6)" in proc.stderr and not (tmp_path / "o.npy").exists()
    nan = tmp_path / "nan.npy"
    np.save(nan, np.full((2, 6), np.nan))
    proc = run("eval", field_npy, "--pixel-size-um", 0.1, "--directions", nan, "--out", tmp_path / "o.npy", check=False)
    assert proc.returncode == 2 and "NaN" in proc.stderr


def test_info_on_a_non_table_file(tmp_path):
    junk = tmp_path / "junk.exr"
    junk.write_bytes(b"\x76\x2f\x31\x01garbage")
    proc = run("info", junk, check=False)
    assert proc.returncode == 2 and "junk.exr" in proc.stderr



# --------------------------------------------------------------------------- bad input: refused up front

def snapshot(*folders: Path) -> dict:
    """Every file under ``folders``: its modification time and content hash."""
    return {path: (path.stat().st_mtime_ns, hashlib.sha256(path.read_bytes()).hexdigest())
            for folder in folders for path in sorted(folder.rglob("*")) if path.is_file()}


def assert_refused(proc, *fragments: str) -> str:
    """Exit 2, no traceback, and stderr's one ``error:`` line (besides warnings) holds every fragment."""
    lines = [line for line in proc.stderr.splitlines() if line and not line.startswith("warning:")]
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert all(fragment in lines[0] for fragment in fragments), (fragments, lines[0])
    return lines[0]


def _rewrite_header(src: Path, dst: Path, text: str) -> None:
    import OpenEXR

    exr = OpenEXR.File(str(src), separate_channels=True)
    header = {**exr.header(), "chebdiff": text}
    OpenEXR.File(header, {name: ch.pixels for name, ch in exr.channels().items()}).write(str(dst))


def _rewrite_description(src: Path, dst: Path, change) -> None:
    import OpenEXR

    exr = OpenEXR.File(str(src), separate_channels=True)
    header = dict(exr.header())
    description = json.loads(header["chebdiff"])
    change(description)
    header["chebdiff"] = json.dumps(description)
    OpenEXR.File(header, {name: ch.pixels for name, ch in exr.channels().items()}).write(str(dst))


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, field_npy):
    """Inputs of every kind, good and bad, in one folder that no refused command may touch."""
    import OpenEXR

    folder = tmp_path_factory.mktemp("inputs")
    heights = np.load(field_npy)
    np.save(folder / "field.npy", heights)
    np.save(folder / "huge.npy", heights * 1e300)
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Y": heights.astype(np.float32)}).write(str(folder / "field.exr"))
    Image.fromarray((heights / heights.max() * 255).astype(np.uint8)).save(folder / "field.png")
    directions = random_directions(20)
    np.save(folder / "d.npy", directions)
    np.save(folder / "complex.npy", directions.astype(np.complex128) * (1 + 1e-3j))
    np.save(folder / "strings.npy", directions.astype(str))
    (folder / "overflow.csv").write_text("nm, power\n400, 1e308\n700, 1e308\n")
    run("bake", folder / "field.npy", "--pixel-size-um", 0.1, "--max-L", 3, "--resolution", 11, "--quiet",
        "--out", folder / "t3.exr")
    tampered = {"extent0": lambda d: d.update(grid_extent=0), "extentnan": lambda d: d.update(grid_extent=float("nan")),
                "exponent0": lambda d: d.update(grid_exponent=0), "L1e9": lambda d: d.update(L=1e9),
                "truncation": lambda d: d["meta"].update(truncation_error_by_L=0.5)}
    tampered.update({
        "tiles": lambda d: d["meta"].update(tiles={"mode": "ensemble", "count": 4}),
        "scale1e38": lambda d: d.update(scales=[1e38] * 3),
        "short_errors": lambda d: d["meta"].update(truncation_error_by_L=[0.1]),
        "taylor_even": lambda d: d.update(method="taylor", L=2, scales=d["scales"][:2])})
    for name, change in tampered.items():
        _rewrite_description(folder / "t3.exr", folder / f"{name}.exr", change)
    _rewrite_header(folder / "t3.exr", folder / "deep.exr", '{"format_version": 1, "meta": ' + "[" * 100000
                    + "]" * 100000 + "}")
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {"A": np.ones_like(heights, np.float32)}).write(
        str(folder / "alpha.exr"))
    for name in ("t3.exr", "field.exr"):
        data = (folder / name).read_bytes()
        (folder / f"cut_{name}").write_bytes(data[: int(len(data) * 0.9)])
    np.save(folder / "pedestal.npy", heights + 1e300)
    ihdr = (40000).to_bytes(4, "big") * 2 + bytes([16, 0, 0, 0, 0])
    (folder / "huge.png").write_bytes(b"\x89PNG\r\n\x1a\n" + len(ihdr).to_bytes(4, "big") + b"IHDR" + ihdr
                                      + b"\0" * 4 + b"junk")
    return folder


def run_in(workdir: Path, inputs: Path, *args):
    """``run`` with {name} placeholders: files of ``inputs``, and OUT: ``workdir``/out."""
    def expand(arg):
        arg = str(arg)
        if arg.startswith("OUT"):
            return str(workdir / ("out" + arg[3:]))
        if arg.startswith("{") and arg.endswith("}"):
            return str(inputs / arg[1:-1])
        return arg
    return run(*map(expand, args), check=False)


FIELD = ["{field.npy}", "--pixel-size-um", "0.1"]
TINY = ["--resolution", "11", "--max-L", "2"]


@pytest.mark.parametrize("args, fragments", [
    # data lost: an output that is an input, or of another kind
    (["bake", "{field.exr}", "--pixel-size-um", "0.1", *TINY, "--out", "{field.exr}"],
     ["--out ", "field.exr: is also an input of this command"]),
    (["bake", "{field.png}", "--pixel-size-um", "0.1", "--height-um", "0.3", *TINY, "--out", "{field.png}"],
     ["field.png: this writes OpenEXR tables; its name must end in .exr"]),
    (["eval", "--tables", "{t3.exr}", "--directions", "{d.npy}", "--out", "{t3.exr}"],
     ["t3.exr: this writes a NumPy array; its name must end in .npy"]),
    (["eval", "--tables", "{t3.exr}", "--directions", "{d.npy}", "--out", "{d.npy}"],
     ["d.npy: is also an input of this command"]),
    (["slice", "{field.png}", "--pixel-size-um", "0.1", "--height-um", "0.3", "--size", "8", "--out", "{field.png}"],
     ["field.png: is also an input of this command"]),
    # silent wrong results
    (["bake", *FIELD, *TINY, "-L", "0", "--out", "OUT.exr"], ["-L 0: a chebyshev bake keeps 1–8 tables"]),
    (["bake", *FIELD, "--method", "taylor", "-L", "0", "--resolution", "11", "--out", "OUT.exr"],
     ["-L 0: a taylor bake keeps 1–199 tables"]),
    (["eval", "--tables", "{t3.exr}", "-L", "0", "--directions", "{d.npy}", "--out", "OUT.npy"],
     ["-L 0: the tables hold 3, so L must be 1–3"]),
    (["eval", "--tables", "{t3.exr}", "-L", "-1", "--directions", "{d.npy}", "--out", "OUT.npy"], ["-L -1"]),
    (["slice", "--tables", "{t3.exr}", "-L", "0", "--size", "8", "--out", "OUT.png"], ["-L 0: the tables hold 3"]),
    (["slice", "--tables", "{t3.exr}", "-L", "-1", "--size", "8", "--out", "OUT.png"], ["-L -1"]),
    (["bake", *FIELD, *TINY, "--sigma-s-um", "-1", "--out", "OUT.exr"],
     ["--sigma-s-um -1 µm: the coherence length must be a positive, finite length"]),
    (["eval", "--tables", "{t3.exr}", "--directions", "{complex.npy}", "--out", "OUT.npy"],
     ["complex.npy: dtype complex128 is not real numbers"]),
    (["eval", "--tables", "{extent0.exr}", "--directions", "{d.npy}", "--out", "OUT.npy"],
     ["extent0.exr: grid_extent 0: must lie in (0, 2]"]),
    (["eval", "--tables", "{extentnan.exr}", "--directions", "{d.npy}", "--out", "OUT.npy"],
     ["extentnan.exr: grid_extent nan"]),
    (["slice", "--tables", "{t3.exr}", "--gain", "nan", "--size", "8", "--out", "OUT.png"],
     ["--gain nan: the display gain must be a positive, finite number"]),
    (["eval", *FIELD, "-L", "2", "--directions", "{d.npy}", "--out", "OUT.npy"], ["-L 2: selects tables"]),
    (["eval", *FIELD, "--tables", "{t3.exr}", "--directions", "{d.npy}", "--out", "OUT.npy"], ["one of them"]),
    (["eval", "--tables", "{t3.exr}", "--f0", "0", "--directions", "{d.npy}", "--out", "OUT.npy"],
     ["--f0 0: the reflectance at normal incidence must lie in [1e-06, 1]"]),
    # tracebacks before
    (["bake", "{field.npy}", "--pixel-size-um", "1e-300", *TINY, "--out", "OUT.exr"],
     ["--pixel-size-um 1e-300 µm: a pixel size must lie within 0.0001–100 µm"]),
    (["bake", *FIELD, *TINY, "--sigma-s-um", "0", "--out", "OUT.exr"], ["--sigma-s-um 0 µm"]),
    (["bake", *FIELD, *TINY, "--sigma-s-um", "nan", "--out", "OUT.exr"], ["--sigma-s-um nan µm"]),
    (["bake", *FIELD, "--max-L", "2", "--resolution", "1000001", "--out", "OUT.exr"],
     ["--resolution 1000001: a chebyshev bake of 1000001² texels and 2 tables needs about",
      "of memory available on this machine"]),
    (["slice", "--tables", "{t3.exr}", "--size", "100000", "--out", "OUT.png"],
     ["--size 100000: a 100000² slice needs about", "of memory available on this machine"]),
    (["slice", *FIELD, "--size", "100000", "--out", "OUT.png"],
     ["--size 100000", "of memory available on this machine"]),
    (["eval", "--tables", "{t3.exr}", "-L", "5", "--directions", "{d.npy}", "--out", "OUT.npy"],
     ["-L 5: the tables hold 3, so L must be 1–3"]),
    (["slice", "--tables", "{t3.exr}", "-L", "5", "--size", "8", "--out", "OUT.png"], ["-L 5: the tables hold 3"]),
    (["eval", "--tables", "{exponent0.exr}", "--directions", "{d.npy}", "--out", "OUT.npy"],
     ["exponent0.exr: grid_exponent 0: must lie within 1–8"]),
    (["info", "{L1e9.exr}"], ["L1e9.exr: L 1000000000: a chebyshev table file holds 1–8 tables"]),
    (["info", "{truncation.exr}"], ["truncation.exr: meta truncation_error_by_L must be a list of numbers, got 0.5"]),
    (["bake", *FIELD, *TINY, "--out", "OUT_missing/t.exr"], ["out_missing does not exist"]),
    (["bake", *FIELD, *TINY, "--out", ""], ["--out path is empty: give a file name"]),
    (["eval", "--tables", "{t3.exr}", "--directions", "{strings.npy}", "--out", "OUT.npy"],
     ["strings.npy: dtype <U32 is not real numbers"]),
    (["bake", "{huge.npy}", "--pixel-size-um", "0.1", *TINY, "--out", "OUT.exr"],
     ["huge.npy: height range", "µm: at most 1000 µm can be computed"]),
    (["bake", "{field.npy}", "--pixel-size-um", "1e300", *TINY, "--out", "OUT.exr"], ["--pixel-size-um 1e+300 µm"]),
    (["bake", *FIELD, *TINY, "--illuminant", "{overflow.csv}", "--out", "OUT.exr"],
     ["overflow.csv: spectral power up to 1e+308 overflows the spectral integrals"]),
    (["bake", *FIELD, *TINY, "--illuminant", "D50", "--out", "OUT.exr"],
     ["--illuminant 'D50': neither a known illuminant (E, D65, A) nor an existing"]),
    (["bake", "builtin:finger", "--height-um", "inf", *TINY, "--out", "OUT.exr"], ["--height-um inf µm"]),
    (["bake", "builtin:finger", "--height-um", "-1", *TINY, "--out", "OUT.exr"], ["--height-um -1 µm"]),
    (["report", *FIELD, "--taylor-max-L", "4", "--out", "OUT_report"], ["--taylor-max-L 4: Taylor (Method B)"]),
    # a physical lower bound on F0: no NaN written
    (["eval", "--tables", "{t3.exr}", "--f0", "1e-300", "--directions", "{d.npy}", "--out", "OUT.npy"],
     ["--f0 1e-300: the reflectance at normal incidence must lie in [1e-06, 1]"]),
    (["slice", "--tables", "{t3.exr}", "--f0", "1e-300", "--size", "8", "--out", "OUT.png"], ["--f0 1e-300"]),
    (["eval", *FIELD, "--f0", "1e-300", "--directions", "{d.npy}", "--out", "OUT.npy"], ["--f0 1e-300"]),
    # table metadata: one schema, no traceback, tampered values refused
    (["info", "{tiles.exr}"], ["tiles.exr: meta tiles per_axis must be a list of numbers, got None"]),
    (["info", "{deep.exr}"], ["deep.exr: the 'chebdiff' metadata is damaged"]),
    (["info", "{scale1e38.exr}"], ["scale1e38.exr: scale 1e+38: a table's scale is its peak |coefficient|"]),
    (["info", "{short_errors.exr}"], ["short_errors.exr: meta truncation_error_by_L holds 1 errors for L = 3"]),
    (["info", "{taylor_even.exr}"], ["taylor_even.exr: L 2: Taylor (Method B) tables come as 2N+1"]),
    # late refusals moved up front
    (["bake", "{pedestal.npy}", "--pixel-size-um", "0.1", *TINY, "--out", "OUT.exr"],
     ["pedestal.npy: heights reach 1e+300 µm from zero"]),
    (["bake", *FIELD, *TINY, "--out", "OUT" + "x" * 250 + ".exr"], ["cannot create a file there (File name too long)"]),
    (["bake", *FIELD, *TINY, "--out", "/proc/self/t.exr"], ["--out /proc/self/t.exr: "]),
    (["bake", "{alpha.exr}", "--pixel-size-um", "0.1", *TINY, "--out", "OUT.exr"],
     ["alpha.exr: EXR file has no Y or R channel, only alpha (A)"]),
    (["bake", "{huge.png}", "--pixel-size-um", "0.1", "--height-um", "0.3", *TINY, "--out", "OUT.exr"],
     ["huge.png: a field of 1,600,000,000 samples needs about 149 GiB, more than the"]),
    # one error line, whatever argparse says
    (["bake", *FIELD, "--resolution", "abc", "--out", "OUT.exr"], ["error: bake: argument --resolution: invalid int"]),
    (["bake", *FIELD], ["error: bake: the following arguments are required: --out"]),
    # figures: every flag and the output before its run
    (["figures", "--max-L", "1", "--out", "OUT_fig"], ["--max-L 1: the figures show Method M with L = 1–4"]),
    (["figures", "--image-size", "0", "--out", "OUT_fig"], ["--image-size 0: a slice image needs at least 1 pixel"]),
    (["figures", "--pairs", "0", "--out", "OUT_fig"], ["--pairs 0: at least one direction pair is needed"]),
    (["figures", "--out", "{d.npy}"], ["d.npy: is a file, not a folder"]),
    (["figures", "--taylor-max-L", "1", "--out", "OUT_fig"], ["--taylor-max-L 1: the figures show Method B with 3"]),
    (["figures", "--fields", "python", "--out", "OUT_fig"], ["--fields: unknown field(s) python"]),
])
def test_bad_input_is_refused_up_front(tmp_path, inputs, args, fragments):
    """Each case of the issue: exit 2, one line naming the value or file, nothing written or changed, quickly."""
    before = snapshot(inputs, tmp_path)
    start = time.perf_counter()
    proc = run_in(tmp_path, inputs, *args)
    seconds = time.perf_counter() - start
    assert_refused(proc, *fragments)
    assert snapshot(inputs, tmp_path) == before and not list(tmp_path.iterdir())
    assert seconds < 20, f"refused only after {seconds:.0f} s"


def test_output_onto_a_folder_leaves_no_partial(tmp_path, inputs):
    (tmp_path / "isdir.exr").mkdir()
    proc = run_in(tmp_path, inputs, "bake", *FIELD, *TINY, "--out", tmp_path / "isdir.exr")
    assert_refused(proc, "isdir.exr: is a folder; give a file name")
    assert [p.name for p in tmp_path.iterdir()] == ["isdir.exr"] and not list((tmp_path / "isdir.exr").iterdir())


def test_output_into_a_read_only_folder_is_refused_before_the_bake(read_only_folder, inputs):
    proc = run_in(read_only_folder, inputs, "bake", *FIELD, *TINY, "--out", read_only_folder / "t.exr")
    assert_refused(proc, f"the folder {read_only_folder} is not writable")
    assert not list(read_only_folder.iterdir()) and "bake chebyshev" not in proc.stderr  # no bake started


@pytest.mark.parametrize("signum, code, said", [
    (signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "ended by SIGTERM"),
    (signal.SIGHUP, 129, "ended by SIGHUP")])
def test_a_signal_during_the_write_leaves_the_previous_file_and_no_partial(tmp_path, inputs, signum, code, said):
    """Ctrl-C, or what timeout, systemd and SLURM send, while the table file is being written: the old file
    and the user's own t.exr.partial intact, no temporary file left."""
    out, own = tmp_path / "t.exr", tmp_path / "t.exr.partial"
    out.write_bytes(b"previous tables")
    own.write_bytes(b"the user's own file")
    stall = ("import os, signal, sys, time, OpenEXR\n"
             "signal.signal(signal.SIGINT, signal.default_int_handler)  # a background job inherits it ignored\n"
             "report = os.fdopen(os.dup(1), 'w')  # OpenEXR's own stdout is captured during the write\n"
             "class Stalling(OpenEXR.File):\n"
             "    def write(self, path):\n"
             "        super().write(path)\n"
             "        print('partial written', file=report, flush=True)\n"
             "        time.sleep(60)\n"
             "OpenEXR.File = Stalling\n"
             "from precompute.cli import main\n"
             "sys.exit(main(sys.argv[1:]))\n")
    args = ["bake", str(inputs / "field.npy"), "--pixel-size-um", "0.1", *TINY, "--quiet", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-c", stall, *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    for _ in range(100):
        if proc.stdout.readline().strip() == "partial written":
            break
    assert len(list(tmp_path.glob(".t.exr.*.partial"))) == 1  # interrupted in the middle of the write
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == code and "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == f"error: {said}; no output was written"
    assert out.read_bytes() == b"previous tables" and own.read_bytes() == b"the user's own file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.exr", "t.exr.partial"]


def test_two_bakes_to_one_output_at_once_leave_one_whole_table_file(tmp_path, inputs):
    """Illuminants E and D65 into the same --out at the same time: both exit 0 and the file is one of them."""
    out = tmp_path / "t.exr"
    procs = [subprocess.Popen([sys.executable, "-m", "precompute", "bake", str(inputs / "field.npy"),
                               "--pixel-size-um", "0.1", "--resolution", "101", "--max-L", "2", "--illuminant",
                               illuminant, "--quiet", "--out", str(out)], cwd=ROOT, stderr=subprocess.PIPE, text=True)
             for illuminant in ("E", "D65")]
    errors = [proc.communicate(timeout=300)[1] for proc in procs]
    assert [proc.returncode for proc in procs] == [0, 0], errors
    from precompute.tablefile import load_tables

    assert load_tables(out).meta["illuminant"] in ("E", "D65") and [p.name for p in tmp_path.iterdir()] == ["t.exr"]


@pytest.mark.parametrize("args, fragment", [
    (["info", "{cut_t3.exr}"], "cut_t3.exr: not a readable OpenEXR file"),
    (["bake", "{cut_field.exr}", "--pixel-size-um", "0.1", *TINY, "--out", "OUT.exr"], "cut_field.exr: cannot read"),
])
def test_openexr_own_lines_do_not_surround_the_error(tmp_path, inputs, args, fragment):
    """OpenEXR's C++ core prints its complaints on stdout and stderr; they become the one error line's."""
    proc = run_in(tmp_path, inputs, *args)
    line = assert_refused(proc, fragment, "EXR_ERR_")
    assert proc.stdout == "" and "Warning" not in line, proc.stdout
    assert not list(tmp_path.iterdir())


def test_a_missing_tmpdir_still_bakes_and_reads_tables(tmp_path, inputs):
    """The temporary output lies beside the output, and OpenEXR's lines are only held where TMPDIR allows."""
    env = dict(os.environ, TMPDIR=str(tmp_path / "missing"))
    out = tmp_path / "t.exr"
    for args in (["bake", inputs / "field.npy", "--pixel-size-um", 0.1, *TINY, "--quiet", "--out", out],
                 ["info", out]):
        proc = subprocess.run([sys.executable, "-m", "precompute", *map(str, args)], cwd=ROOT, env=env,
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert "chebyshev, L = 2" in proc.stdout and [p.name for p in tmp_path.iterdir()] == ["t.exr"]


def test_a_fifo_as_directions_is_refused_without_blocking(tmp_path, inputs):
    fifo = tmp_path / "directions.npy"
    os.mkfifo(fifo)
    proc = run_in(tmp_path, inputs, "eval", "--tables", "{t3.exr}", "--directions", fifo, "--out", "OUT.npy")
    assert_refused(proc, "directions.npy: not a regular file (a folder, a pipe or a device)")
    assert [p.name for p in tmp_path.iterdir()] == ["directions.npy"]


def test_a_name_that_is_not_utf8_is_refused_before_the_bake(tmp_path, inputs):
    name = os.fsencode(tmp_path) + b"/caf\xe9.exr"
    proc = subprocess.run([sys.executable, "-m", "precompute", "bake", str(inputs / "field.npy"), "--pixel-size-um",
                           "0.1", *TINY, "--out", name], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert_refused(proc, "caf\\udce9.exr: the name is not valid UTF-8")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("redirect", [">&-", ">/dev/full", "2>&-"])
def test_a_closed_or_full_stdout_or_stderr_still_gives_the_file_and_a_clear_status(tmp_path, inputs, redirect):
    out = tmp_path / "x.npy"
    command = (f"{sys.executable} -m precompute eval --tables {inputs / 't3.exr'} --directions {inputs / 'd.npy'} "
               f"--out {out} {redirect}")
    proc = subprocess.run(["sh", "-c", command], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert np.load(out).shape == (20, 3) and "Traceback" not in proc.stderr
    if redirect == ">/dev/full":
        assert_refused(proc, "stdout: cannot print the summary (No space left on device); the output itself was")
    else:
        assert proc.returncode == 0, proc.stderr


def test_good_input_still_runs_with_its_messages(tmp_path, inputs):
    """Known illuminants in any case, -L within the file, a slice through a subset: all exit 0."""
    out = tmp_path / "d65.exr"
    run("bake", inputs / "field.npy", "--pixel-size-um", 0.1, *TINY, "--illuminant", "d65", "--quiet", "--out", out)
    assert "illuminant" in run("info", out).stdout and "D65" in run("info", out).stdout
    run("eval", "--tables", inputs / "t3.exr", "-L", 3, "--directions", inputs / "d.npy", "--out", tmp_path / "x.npy")
    run("slice", "--tables", inputs / "t3.exr", "-L", 1, "--size", 8, "--out", tmp_path / "s.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d65.exr", "s.png", "x.npy"]
    assert os.path.getsize(tmp_path / "s.png") > 0
