"""Command line: ``python -m analysis report|figures …``.

The error report (:mod:`.report`, :mod:`.report_page`) and the paper's figures
(:mod:`.figures`, :mod:`.figures_page`), with the checks, the one-line ``error:``
refusals and the exit codes of ``python -m precompute`` (:func:`precompute.cli.run`).
Every option is checked before any work starts.
"""
from __future__ import annotations

import argparse
import sys

from precompute.chebyshev import DEFAULT_MAX_L, DOMAINS
from precompute.cli import band_bins, checked_field, command_parser, run
from precompute.procedural import BUILTIN_FIELDS, BUILTIN_PREFIX
from precompute.slices import PAPER_SLICE_GAIN_RU
from precompute.taylor import DEFAULT_L as TAYLOR_DEFAULT_L
from precompute.validation import (
    InputError,
    check_gain,
    check_incidence_deg,
    check_max_L,
    check_memory,
    check_output_folder,
    check_resolution,
    check_slice_size,
    check_tolerance,
    reference_bytes_per_pair,
    slice_bytes_per_pixel,
)

from . import figures, figures_page, report, report_page


def _check_report(args) -> None:
    """Every option of ``report`` against the rules, the field and this machine's memory."""
    check_output_folder(args.out, "--out")
    max_L = check_max_L(args.max_L, "chebyshev", "--max-L")
    taylor_L = check_max_L(args.taylor_max_L, "taylor", "--taylor-max-L")
    check_resolution(args.resolution, "taylor", taylor_L, name="--resolution")
    for resolution in args.interp_resolutions:
        check_resolution(resolution, "chebyshev", max_L, name="--interp-resolutions")
    check_gain(args.gain, "--gain")
    check_tolerance(args.converge_tol, "--converge-tol")
    for angle in args.albedo_angles:
        check_incidence_deg(angle, "--albedo-angles")
    if args.pairs < 1:
        raise InputError(f"--pairs {args.pairs}: at least one direction pair is needed")
    field, weights = checked_field(args)
    bins = band_bins(field, args)
    check_slice_size(args.slice_size, slice_bytes_per_pixel(None, weights.count, bins), "--slice-size")
    check_memory(args.pairs * reference_bytes_per_pair(weights.count, bins),
                 f"--pairs {args.pairs}: Method BR for {args.pairs} pairs")


def cmd_report(args) -> int:
    _check_report(args)
    log = (lambda message: None) if args.quiet else (lambda message: print(message, file=sys.stderr, flush=True))
    result = report.run_measurements(args, shader_cost=report.evaluator_cost(args.seed + 1), log=log)
    report_page.write_outputs(result, args, log=log)
    return 0


def _int_list(text: str) -> list[int]:
    return [int(t) for t in text.split(",") if t.strip()]


def _float_list(text: str) -> list[float]:
    return [float(t) for t in text.split(",") if t.strip()]


def add_report_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``report`` (what :func:`.report.run_measurements` reads)."""
    parser.add_argument("heightfield", help="height-field file or " + BUILTIN_PREFIX + "|".join(BUILTIN_FIELDS))
    parser.add_argument("--pixel-size-um", type=float, default=None, help="pixel size in µm")
    parser.add_argument("--height-um", type=float, default=None, help="height of full scale (integer images) in µm")
    parser.add_argument("--illuminant", default="E", help="E, D65, A or a 'nm, value' CSV file")
    parser.add_argument("--resolution", type=int, default=501, help="table resolution 2N+1 (default 501)")
    parser.add_argument("--gain", type=float, default=PAPER_SLICE_GAIN_RU,
                        help="display gain in RU for images and ΔE00")
    parser.add_argument("--max-L", type=int, default=DEFAULT_MAX_L, help="Method M: L = 1…max-L from one bake")
    parser.add_argument("--taylor-max-L", type=int, default=TAYLOR_DEFAULT_L, help="Method B: largest L")
    parser.add_argument("--pairs", type=int, default=3000, help="random (ωi, ωv) pairs")
    parser.add_argument("--slice-size", type=int, default=256, help="slice image size in pixels")
    parser.add_argument("--interp-resolutions", type=_int_list, default=list(report.DEFAULT_INTERP_RESOLUTIONS),
                        help="resolutions for the interpolation study, comma separated")
    parser.add_argument("--converge-tol", type=float, default=report.DEFAULT_CONVERGE_TOL,
                        help="Method B counts as converged when its w-only slice error p95 is below this")
    parser.add_argument("--domain", default="paper", choices=DOMAINS[:2], help="Method M domain")
    parser.add_argument("--albedo-angles", type=_float_list, default=list(report.DEFAULT_ALBEDO_ANGLES_DEG),
                        help="incidence angles (degrees, comma separated) of the directional albedo in physical "
                             "units; empty for none")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-scene", dest="scene", action="store_false", help="skip the scene-domain study")
    parser.add_argument("--out", required=True, help="output folder")


def build_parser() -> argparse.ArgumentParser:
    parser, quiet = command_parser("python -m analysis", __doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)

    rep = commands.add_parser("report", parents=[quiet], help="error against run time and memory, against Method BR")
    add_report_arguments(rep)
    rep.set_defaults(run=cmd_report)

    fig = commands.add_parser("figures", parents=[quiet], help="the paper's Figures 3–5 for its five test fields")
    figures.add_arguments(fig)
    fig.set_defaults(run=figures_page.run_command)
    return parser


def main(argv: list[str] | None = None) -> int:
    return run(build_parser(), argv)
