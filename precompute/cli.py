"""Command line: ``python -m precompute bake|eval|slice|info …``.

Every command checks all of its inputs with :mod:`.validation` before any work
starts. Every failure prints one line ``error: <value or file>: <problem>`` on
stderr and exits with 2 (Ctrl-C: 130, SIGTERM: 143, SIGHUP: 129); nothing is
written then, since outputs are written under a unique temporary name beside them
and only replace their path when complete (:mod:`.outputs`).
``--quiet`` (no progress bar or summary) goes before or after the subcommand.
The error report and the paper's figures are ``python -m analysis report|figures``,
which reuse this module's checks and error handling (:func:`run`).
"""
from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
import warnings

import numpy as np

from .chebyshev import DEFAULT_MAX_L, DEFAULT_TOL, DOMAINS, bake_chebyshev, coefficient_decay, node_count
from .coherence import band_halfwidth_bins, coherence_model
from .geometry import DEFAULT_F0, UNITS
from .heightfield import HeightField, HeightFieldWarning
from .outputs import Terminated, replacing
from .procedural import BUILTIN_FIELDS, BUILTIN_PREFIX
from .readers import load_named_heightfield
from .reference import REFERENCE_WINDOW_TOL, reference_xyz
from .slices import PAPER_SLICE_GAIN_RU
from .spectra import SpectralWeights, spectral_weights
from .tablefile import load_tables, save_tables
from .taylor import DEFAULT_L as TAYLOR_DEFAULT_L, bake_taylor
from .texgrid import TexelGrid
from .validation import (
    InputError,
    bake_memory_bytes,
    check_directions,
    check_f0,
    check_gain,
    check_height_um,
    check_illuminant,
    check_L,
    check_max_L,
    check_memory,
    check_output_path,
    check_pixel_size_um,
    check_resolution,
    check_sigma_s_um,
    check_slice_size,
    check_tiles,
    reference_bytes_per_pair,
    slice_bytes_per_pixel,
)


class ProgressBar:
    """A one-line text progress bar on stderr (nothing when quiet)."""

    def __init__(self, label: str, quiet: bool, width: int = 30):
        self.label, self.quiet, self.width = label, quiet, width
        self.start = time.perf_counter()
        self.shown = -1.0
        # A terminal gets a live bar; a log gets a line every 10 %.
        self.step = 0.0 if sys.stderr.isatty() else 0.1

    def __call__(self, fraction: float, message: str = "") -> None:
        if self.quiet or (fraction < 1.0 and fraction - self.shown < self.step):
            return
        self.shown = fraction
        filled = int(round(fraction * self.width))
        elapsed = time.perf_counter() - self.start
        bar = "#" * filled + "." * (self.width - filled)
        prefix = "" if self.step else "\r"  # a live bar redraws its line
        sys.stderr.write(f"{prefix}{self.label} [{bar}] {fraction * 100:5.1f}% {elapsed:6.1f}s {message[:40]:<40}")
        if fraction >= 1.0 or self.step:
            sys.stderr.write("\n")
        sys.stderr.flush()


def load_field(args) -> HeightField:
    """The height field named on the command line (a file or ``builtin:NAME``); warnings go to stderr."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", HeightFieldWarning)
        field = load_named_heightfield(args.heightfield, pixel_size_um=args.pixel_size_um, height_um=args.height_um)
    for warning in caught:
        print(f"warning: {warning.message}", file=sys.stderr)
    return field


def tiles_argument(text: str) -> int | str:
    """``--tiles``: 'auto' or a count ≥ 1."""
    try:
        return check_tiles(text, "--tiles")
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def _add_field_arguments(parser, required: bool = True) -> None:
    parser.add_argument("heightfield", nargs=None if required else "?",
                        help="height-field file (png, tif, exr, npy, gwy, gsf, txt) or "
                        + BUILTIN_PREFIX + "|".join(BUILTIN_FIELDS))
    parser.add_argument("--pixel-size-um", type=float, help="pixel size in µm (files with units carry it)")
    parser.add_argument("--height-um", type=float,
                        help="height range in µm (needed for integer images; a built-in field's height scale)")
    parser.add_argument("--illuminant", default="E", help="E, D65, A or a CSV of 'nm, value' (default E)")
    parser.add_argument("--sigma-s-um", type=float, help="coherence length σs in µm (default min(Lx, Ly)/4)")
    parser.add_argument("--tiles", type=tiles_argument, default="auto",
                        help="coherence cells: 'auto' (tiles of ≈ 4σs when the field spans at least two per "
                        "axis), 1 (one window over the field) or N (N tiles along the shorter axis, σs a quarter "
                        "of a tile unless given); default auto")


def _add_source_arguments(parser) -> None:
    """A height field for Method BR, or --tables to go through a table file instead."""
    _add_field_arguments(parser, required=False)
    parser.add_argument("--tables", help="use this table file instead of Method BR")
    parser.add_argument("-L", type=int, help="tables to use (default all)")
    parser.add_argument("--f0", type=float, default=DEFAULT_F0, help=f"Fresnel F0 (default {DEFAULT_F0:g})")


def _inputs(args) -> list[str]:
    """Every file the command reads (an output must not be one of them)."""
    names = ("heightfield", "illuminant", "tables", "directions")
    return [value for value in (getattr(args, name, None) for name in names) if value]


def _check_field_settings(args) -> None:
    """The height-field options' rules (normalised in place), before any file is read."""
    if args.pixel_size_um is not None:
        args.pixel_size_um = check_pixel_size_um(args.pixel_size_um, "--pixel-size-um")
    args.height_um = check_height_um(args.height_um, "--height-um")
    args.illuminant = check_illuminant(args.illuminant, "--illuminant")
    if getattr(args, "sigma_s_um", None) is not None:
        args.sigma_s_um = check_sigma_s_um(args.sigma_s_um, "--sigma-s-um")


def checked_field(args) -> tuple[HeightField, SpectralWeights]:
    """The height field and the illuminant's weights, every setting checked against them."""
    _check_field_settings(args)
    field = load_field(args)
    sigma_s_um, tiles = getattr(args, "sigma_s_um", None), getattr(args, "tiles", "auto")
    if sigma_s_um is not None:
        check_sigma_s_um(sigma_s_um, "--sigma-s-um", field.pixel_size_um, field.size_um)
    try:
        coherence_model(field.heights_um.shape, field.pixel_size_um, sigma_s_um, tiles)
    except ValueError as exc:
        raise InputError(f"--tiles {tiles}: {exc}") from exc
    return field, spectral_weights(args.illuminant)


def band_bins(field: HeightField, args) -> int:
    """DFT bins per axis that Method BR's coherence window reads (its memory per pair and wavelength)."""
    sigma, tiling = coherence_model(field.heights_um.shape, field.pixel_size_um, getattr(args, "sigma_s_um", None),
                                    getattr(args, "tiles", "auto"))
    return max(min(n, int(2 * band_halfwidth_bins(sigma, n * field.pixel_size_um, REFERENCE_WINDOW_TOL)) + 1)
               for n in tiling.size_px)


def _check_source(args) -> None:
    """eval and slice read a height field (Method BR) or a table file, and -L only applies to tables."""
    if bool(args.tables) == bool(args.heightfield):
        raise InputError(f"{args.command} needs a HEIGHTFIELD (Method BR) or --tables T.exr, one of them")
    if args.L is not None and not args.tables:
        raise InputError(f"-L {args.L}: selects tables, and Method BR (a HEIGHTFIELD) uses none; drop -L or pass "
                         f"--tables")


def _bake_count(args) -> int:
    """The number of tables the bake computes (Chebyshev: max(--max-L, -L); Taylor: -L, default 67)."""
    if args.method == "taylor":
        if args.domain != "paper":
            raise InputError(f"--domain {args.domain}: Method B (taylor) tables use the paper's w; --domain applies "
                             f"to chebyshev only")
        return check_max_L(TAYLOR_DEFAULT_L if args.L is None else args.L, "taylor", "-L")
    count = check_max_L(args.max_L, "chebyshev", "--max-L")
    return count if args.L is None else max(count, check_max_L(args.L, "chebyshev", "-L"))


def cmd_bake(args) -> int:
    out = check_output_path(args.out, _inputs(args), ".exr", "--out")
    count = _bake_count(args)
    check_resolution(args.resolution, args.method, count, name="--resolution")
    field, weights = checked_field(args)
    if args.method == "chebyshev":
        nodes = node_count(coefficient_decay(field.centred(), weights), count, DEFAULT_TOL)
        check_memory(bake_memory_bytes(args.resolution, "chebyshev", count, nodes),
                     f"--resolution {args.resolution}: a bake of {args.resolution}² texels at {nodes} Chebyshev "
                     f"nodes (this field's {field.height_range_um:.3g} µm range)")
    grid = TexelGrid.from_size(args.resolution)
    progress = ProgressBar(f"bake {args.method}", args.quiet)
    start = time.perf_counter()
    if args.method == "chebyshev":
        tables = bake_chebyshev(field, max_L=count, grid=grid, illuminant=args.illuminant, domain=args.domain,
                                sigma_s_um=args.sigma_s_um, progress=progress, units=args.units, tiles=args.tiles)
        if args.L is not None:
            tables = tables.truncated(args.L)
    else:
        tables = bake_taylor(field, L=count, grid=grid, illuminant=args.illuminant, sigma_s_um=args.sigma_s_um,
                             progress=progress, units=args.units, tiles=args.tiles)
    seconds = time.perf_counter() - start
    tables.meta["bake_seconds"] = seconds
    save_tables(tables, out)
    if not args.quiet:
        _summary(f"wrote {out}: {tables.method}, {tables.units} units, L = {tables.count}, {grid.size}² texels, "
                 f"{tables.nbytes() / 2**20:.1f} MiB float32, baked in {seconds:.1f} s")
    return 0


def _read_directions(path: str) -> tuple[np.ndarray, np.ndarray]:
    if not os.path.isfile(path):  # a FIFO or a device would block or never end
        raise InputError(f"--directions {path}: " + ("no such file" if not os.path.exists(path) else
                                                     "not a regular file (a folder, a pipe or a device)"))
    try:
        directions = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read directions as .npy ({exc})") from exc
    return check_directions(directions, path)


def _checked_tables(args):
    """The table file and the -L to use of it (None: all)."""
    tables = load_tables(args.tables)
    L = None if args.L is None else check_L(args.L, tables.method, tables.count, "-L")
    return tables, L


def cmd_eval(args) -> int:
    out = check_output_path(args.out, _inputs(args), ".npy", "--out")
    _check_source(args)
    f0 = check_f0(args.f0, "--f0")
    wi, wv = _read_directions(args.directions)
    if args.tables:
        tables, L = _checked_tables(args)
        xyz, units = tables.evaluate(wi, wv, L=L, f0=f0), tables.units
    else:
        field, weights = checked_field(args)
        check_memory(len(wi) * reference_bytes_per_pair(weights.count, band_bins(field, args)),
                     f"--directions {args.directions}: Method BR for {len(wi)} pairs")
        xyz = reference_xyz(field.heights_um, field.pixel_size_um, wi, wv, weights, f0, args.sigma_s_um,
                            units=args.units, tiles=args.tiles)
        units = args.units
    with replacing(out) as partial, open(partial, "wb") as handle:
        np.save(handle, xyz)
    if not args.quiet:
        _summary(f"wrote {out}: {len(xyz)} XYZ values ({units} units)")
    return 0


def cmd_slice(args) -> int:
    from .slices import reference_slice_xyz, save_png, srgb_image, tables_slice_xyz

    out = check_output_path(args.out, _inputs(args), ".png", "--out")
    _check_source(args)
    f0 = check_f0(args.f0, "--f0")
    gain = check_gain(args.gain, "--gain")
    if args.tables:
        tables, L = _checked_tables(args)
        size = check_slice_size(args.size, slice_bytes_per_pixel(L or tables.count), "--size")
        xyz = tables_slice_xyz(tables, size, L=L, f0=f0)
    else:
        field, weights = checked_field(args)
        size = check_slice_size(args.size, slice_bytes_per_pixel(None, weights.count,
                                                                 band_bins(field, args)), "--size")
        xyz = reference_slice_xyz(field, size, args.illuminant, f0, args.sigma_s_um, args.tiles)
    with replacing(out) as partial:
        save_png(srgb_image(xyz, gain), partial)
    if not args.quiet:
        _summary(f"wrote {out}: {size}² slice at {gain:g} RU")
    return 0


def describe_tables(tables, path: str = "") -> str:
    """What ``info`` prints: method, grid, memory, provenance and the error bound per L."""
    meta = tables.meta
    lines = [
        f"{path}: chebdiff tables",
        f"  method        {tables.method}, L = {tables.count}, domain {tables.domain}, {tables.units} units",
        f"  grid          {tables.grid.size} × {tables.grid.size} texels, "
        f"u = {tables.grid.extent:g}·(i/N)^{tables.grid.exponent:g}",
        f"  memory        {tables.nbytes(4) / 2**20:.2f} MiB float32, {tables.nbytes(2) / 2**20:.2f} MiB float16",
    ]
    keys = ("heightfield_source", "heightfield_shape", "pixel_size_um", "height_range_um", "sigma_s_um",
            "illuminant", "wavelengths_used", "node_count", "sample_error", "taylor_order", "digits_lost",
            "bake_seconds")
    lines += [f"  {k:<13} {meta[k]}" for k in keys if k in meta]
    if meta.get("tiles", {}).get("mode") == "ensemble":
        t = meta["tiles"]
        lines.append(f"  tiles         {t['count']} ({t['per_axis'][0]} × {t['per_axis'][1]}) of {t['size_px'][0]} × "
                     f"{t['size_px'][1]} px ({t['size_um'][0]:g} × {t['size_um'][1]:g} µm), |S|² averaged")
    if "truncation_error_by_L" in meta:
        bound = ", ".join(f"L={L}: {e:.1e}" for L, e in enumerate(meta["truncation_error_by_L"], 1))
        lines.append(f"  error bound   {bound} (of peak Y)")
    return "\n".join(lines)


def cmd_info(args) -> int:
    print(describe_tables(load_tables(args.tables), args.tables))
    return 0


class CommandParser(argparse.ArgumentParser):
    """argparse whose refusal is the one ``error:`` line of every other refusal (no usage lines before it)."""

    def error(self, message):
        self.exit(2, f"error: {self.prog.split()[-1]}: {message}; see {self.prog} --help\n")


def command_parser(prog: str, description: str) -> tuple[CommandParser, argparse.ArgumentParser]:
    """(a parser taking ``--quiet`` before the subcommand, the parent that takes it after one)."""
    parser = CommandParser(prog=prog, description=description)
    parser.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    # After the subcommand too; SUPPRESS leaves a --quiet given before it in place.
    quiet = argparse.ArgumentParser(add_help=False)
    quiet.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS, help="no progress bar or summary")
    return parser, quiet


def build_parser() -> argparse.ArgumentParser:
    parser, quiet = command_parser("python -m precompute", __doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)

    bake = commands.add_parser("bake", parents=[quiet], help="bake lookup tables into one EXR file")
    _add_field_arguments(bake)
    bake.add_argument("--method", choices=("chebyshev", "taylor"), default="chebyshev")
    bake.add_argument("-L", type=int, help="tables to keep (chebyshev) or L = 2N+1 (taylor, default 67)")
    bake.add_argument("--max-L", type=int, default=DEFAULT_MAX_L, help="Chebyshev tables baked (default 8)")
    bake.add_argument("--resolution", type=int, default=501, help="texels per axis, 2N+1 (default 501)")
    bake.add_argument("--domain", choices=DOMAINS[:2], default="paper", help="Chebyshev w-domain")
    bake.add_argument("--units", choices=UNITS, default="relative",
                      help="relative (the paper's RU, for slices and comparisons) or physical (the energy-conserving "
                           "BRDF the Blender material renders); default relative")
    bake.add_argument("--out", required=True, help="output .exr")
    bake.set_defaults(run=cmd_bake)

    ev = commands.add_parser("eval", parents=[quiet], help="XYZ for direction pairs by Method BR or through tables")
    _add_source_arguments(ev)
    ev.add_argument("--directions", required=True, help=".npy of shape (P, 6): ωi then ωv, local frame")
    ev.add_argument("--out", required=True, help="output .npy of shape (P, 3), XYZ")
    ev.add_argument("--units", choices=UNITS, default="relative", help="Method BR's units (default relative)")
    ev.set_defaults(run=cmd_eval)

    sl = commands.add_parser("slice", parents=[quiet], help="normal-incidence BRDF slice as a PNG (paper Figs. 3–4)")
    _add_source_arguments(sl)
    sl.add_argument("--gain", type=float, default=PAPER_SLICE_GAIN_RU,
                    help=f"gain in RU (default {PAPER_SLICE_GAIN_RU:g})")
    sl.add_argument("--size", type=int, default=256)
    sl.add_argument("--out", required=True, help="output .png")
    sl.set_defaults(run=cmd_slice)

    info = commands.add_parser("info", parents=[quiet], help="what a table file holds and its memory")
    info.add_argument("tables")
    info.set_defaults(run=cmd_info)

    return parser


def _fail(message: str, code: int = 2) -> int:
    """Print one ``error:`` line (after a live progress bar's line) and return the exit code."""
    with contextlib.suppress(OSError, ValueError):  # a stderr that cannot be written: the exit status says it
        newline = "\n" if sys.stderr.isatty() else ""
        print(f"{newline}error: {' '.join(message.split())}", file=sys.stderr, flush=True)
    return code


def _open_standard_streams() -> None:
    """A closed stdout or stderr (``>&-``) reads as the null device: the run and its exit status stand."""
    for name in ("stdout", "stderr"):
        if getattr(sys, name) is None:
            setattr(sys, name, open(os.devnull, "w", encoding="utf-8"))


def _summary(text: str) -> None:
    """Print a command's summary and flush it now, not at exit (where a closed pipe or a full disk would make
    Python exit 120 after the output was written); raises InputError saying so."""
    try:
        print(text, flush=True)
    except OSError as exc:
        sys.stdout = open(os.devnull, "w", encoding="utf-8")  # nothing more to flush at exit
        raise InputError(f"stdout: cannot print the summary ({exc.strerror or exc}); the output itself was "
                         f"written") from None


def main(argv: list[str] | None = None) -> int:
    return run(build_parser(), argv)


def run(parser: argparse.ArgumentParser, argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run its subcommand; every failure becomes one ``error:`` line and an exit code."""
    _open_standard_streams()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except (InputError, ValueError, OSError) as exc:  # InputError: HeightFieldError, SpectrumError, TableFileError
        return _fail(str(exc))
    except MemoryError as exc:
        return _fail(f"out of memory: {exc}")
    except Terminated as exc:
        return _fail(f"ended by {exc}; no output was written", 128 + exc.signum)
    except KeyboardInterrupt:
        return _fail("interrupted; no output was written", 130)
