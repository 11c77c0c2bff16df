"""The full error report: ``python -m analysis report`` with GLSL frame times and the stability cases.

    .venv/bin/python studies/full_report.py ../shared/data/xenopeltis_unicolor_100.png \
        --pixel-size-um 0.1 --height-um 0.44 --out docs/report_sunbeam

Takes the options of ``python -m analysis report`` and adds ``--no-glsl`` and
``--no-stability``. The shader-cost column is the GLSL seconds per 1024² frame of
``benchmarks/glsl_speed.py`` when a standalone OpenGL context opens (``--no-glsl`` or no
EGL: the NumPy evaluator's seconds per 10⁶ lookups, as the command line measures); the
stability section and ``stability.csv`` come from ``studies/stability.py``. Exits with 2
and a message on bad input, writing nothing.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from analysis import report, report_page  # noqa: E402
from analysis.cli import add_report_arguments  # noqa: E402
from precompute.heightfield import HeightFieldError  # noqa: E402
from precompute.spectra import SpectrumError  # noqa: E402


def shader_cost(use_glsl: bool, seed: int, log) -> report.ShaderCost:
    """GLSL frame times when a context opens, else the NumPy evaluator's timing."""
    if use_glsl:
        from benchmarks import glsl_speed

        try:
            glsl_speed.context()
            return glsl_speed.glsl_frame_cost
        except Exception as exc:  # no EGL or no OpenGL 3.3 here: say so and time the evaluator
            log(f"no OpenGL context ({type(exc).__name__}: {exc}); timing the NumPy evaluator instead")
    return report.evaluator_cost(seed)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_report_arguments(parser)
    parser.add_argument("--no-glsl", dest="glsl", action="store_false", help="time the NumPy evaluator")
    parser.add_argument("--no-stability", dest="stability", action="store_false", help="skip the stability cases")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    args = parser.parse_args(argv)

    def log(message: str) -> None:
        if not args.quiet:
            print(message, file=sys.stderr, flush=True)

    try:
        result = report.run_measurements(args, shader_cost=shader_cost(args.glsl, args.seed + 1, log), log=log)
    except (HeightFieldError, SpectrumError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sections = ()
    if args.stability:
        from studies import stability

        cases = stability.run_all()
        sections = (stability.report_lines(cases),)
    path = report_page.write_outputs(result, args, log=log, sections=sections)
    if args.stability:
        stability.write_csv(cases, path.parent / "stability.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())
