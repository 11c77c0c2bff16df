"""GLSL runtime cost: full-screen 1024×1024 evaluation of shaders/chebdiff_functions.glsl.

    .venv/bin/python benchmarks/glsl_speed.py [--frames 5] [--size 1024] [--half-count 250]
                                              [--no-errors] [--sunbeam PATH]

Renders one full-screen triangle into an RGBA32F target on a standalone OpenGL context
(moderngl, EGL; Mesa llvmpipe on the project's machines, so the times are CPU software
rendering, not a GPU), every pixel one (ωi, ωv) pair: light at θi = 30°, views over
θv ≤ 80° (every pixel lit, no early exit). Times are the median of ``--frames`` frames
after one warm-up, each bracketed by ``ctx.finish()`` (glFinish).

Tables: Method M (L = 1…4 from one bake) and Method B (L = 3, 25, 67), baked on a small
procedural finger field (64² pixels, 0.1 µm, 0.3 µm high) at the paper's texel grid
(N = 250, 501² texels) unless ``--half-count`` says otherwise: the table *contents* do
not change the cost, only their count and size. Texture memory is given two ways: the
tables' own count (``Tables.nbytes``: RGB float32, + the domain image) and what this
shader uploads (one RGBA32F texture array, the 4th channel carrying the per-table scale,
+ one layer for a per-texel domain).

The equal-error comparison ("M at L = 2 vs B at the L where B reaches M's L = 2
error") uses errors computed here with the evaluator on the Sunbeam sample
(``../shared/data/xenopeltis_unicolor_100.png``, pixel 0.1 µm, height 0.44 µm, read in
place, never copied): the w-only error of the normal-incidence slice (the table series
at texel centres against Method BR at the same snapped (u, v), p95 of |ΔXYZ| over the
reference's 99.5th-percentile Y, :func:`precompute.error_metrics.table_error_split`) on a
coarser grid (N = 100) for speed; that error does not depend on the grid much.

:func:`glsl_frame_cost` is the report's shader cost in these units (``studies/full_report.py``
passes it to ``analysis.report.run_measurements``).
"""
from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.glsl_runner import GlslEvaluator, create_context  # noqa: E402

SUNBEAM = ROOT.parent / "shared" / "data" / "xenopeltis_unicolor_100.png"
M_LS = (1, 2, 3, 4)
B_LS = (3, 25, 67)


_CONTEXT = None


def context():
    """The process's one standalone OpenGL context (created on first use; raises without EGL)."""
    global _CONTEXT
    if _CONTEXT is None:
        _CONTEXT = create_context()
    return _CONTEXT


def frame_directions(width: int, height: int, theta_i_deg: float = 30.0, theta_v_max_deg: float = 80.0):
    """(ωi, ωv) images (H, W, 3): fixed light, views on a concentric map of θv ≤ max."""
    x = (np.arange(width) + 0.5) / width * 2 - 1
    y = (np.arange(height) + 0.5) / height * 2 - 1
    x, y = np.meshgrid(x, y)
    r = np.hypot(x, y) / math.sqrt(2.0)
    theta = np.radians(theta_v_max_deg) * r
    phi = np.arctan2(y, x)
    wv = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)
    ti = math.radians(theta_i_deg)
    wi = np.broadcast_to(np.array([math.sin(ti), 0.0, math.cos(ti)]), wv.shape)
    return wi.astype(np.float32), wv.astype(np.float32)


def time_frames(evaluator, frames: int = 5, stats: dict | None = None) -> float:
    """Median seconds per frame (after one warm-up), glFinish around each (``stats``
    receives the minimum too: on a shared machine it is the less disturbed figure)."""
    ctx = evaluator.ctx
    evaluator.draw()
    ctx.finish()
    times = []
    for _ in range(max(1, frames)):
        ctx.finish()
        start = time.perf_counter()
        evaluator.draw()
        ctx.finish()
        times.append(time.perf_counter() - start)
    if stats is not None:
        stats["min"] = min(times)
        stats["median"] = statistics.median(times)
    return statistics.median(times)


def frame_time_s(tables, L: int, width: int = 1024, height: int = 1024, frames: int = 5,
                 hardware_filter: bool = False, stats: dict | None = None) -> float:
    """Median GLSL seconds per width×height frame for L of these tables."""
    ev = GlslEvaluator(context(), tables, hardware_filter=hardware_filter)
    try:
        wi, wv = frame_directions(width, height)
        ev.set_inputs(wi, wv)
        ev.set_params(L)
        seconds = time_frames(ev, frames, stats)
        out_check = ev.read()
        if not np.isfinite(out_check).all():
            raise RuntimeError("non-finite pixels in the benchmark frame")
        return seconds
    finally:
        ev.release()


def glsl_frame_cost(tables, L: int) -> tuple[float, str]:
    """A shader cost for ``analysis.report.run_measurements``: GLSL seconds per 1024² frame."""
    return frame_time_s(tables, L, width=1024, height=1024), "glsl_s_per_1024sq_frame"


def texture_bytes(tables, L: int) -> tuple[int, int]:
    """(Tables.nbytes at float32 for L tables, bytes this shader uploads for L tables)."""
    texels = tables.grid.size ** 2
    domain = 1 if (tables.method == "chebyshev" and tables.w_range is not None) else 0
    return tables.nbytes(4, L), (L + domain) * texels * 4 * 4


def bake_speed_tables(half_count: int, cache: Path | None = None, taylor_ls=B_LS):
    """The timed tables (M up to L = 4, B for each of ``taylor_ls``); ``cache`` (a pickle
    file) keeps them between runs, baking only what it lacks."""
    import pickle

    from precompute.chebyshev import bake_chebyshev
    from precompute.procedural import finger_nanostructure
    from precompute.taylor import bake_taylor
    from precompute.texgrid import TexelGrid

    m, b = None, {}
    if cache is not None and cache.is_file():
        with open(cache, "rb") as fh:
            m, b = pickle.load(fh)
        if m.grid.half_count != half_count:
            m, b = None, {}
    field = finger_nanostructure(64, 0.1, 1.2, 0.3, seed=1)
    grid = TexelGrid(half_count)
    missing = [L for L in taylor_ls if L not in b]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if m is None:
            m = bake_chebyshev(field, max_L=max(M_LS), grid=grid)
        for L in missing:
            b[L] = bake_taylor(field, L=L, grid=grid)
    if cache is not None and (missing or not cache.is_file()):
        with open(cache, "wb") as fh:
            pickle.dump((m, b), fh)
    return m, b


# --------------------------------------------------------------------------- errors

def sunbeam_errors(path: Path, half_count: int = 100, slice_size: int = 96, taylor_ls=None, log=print) -> dict:
    """w-only slice error p95 (relative to the reference's p99.5 Y) of M L = 1…4 and B L."""
    from precompute import error_metrics
    from precompute.chebyshev import bake_chebyshev
    from precompute.geometry import normal_incidence_view_grid
    from precompute.readers import load_heightfield
    from precompute.reference import reference_xyz
    from precompute.spectra import spectral_weights
    from precompute.taylor import bake_taylor
    from precompute.texgrid import TexelGrid

    field = load_heightfield(path, pixel_size_um=0.1, height_um=0.44)
    grid = TexelGrid(half_count)
    weights = spectral_weights("E")
    wi, wv, inside = normal_incidence_view_grid(slice_size)
    wi, wv = wi[inside], wv[inside]
    t0 = time.perf_counter()
    ref = reference_xyz(field.heights_um, field.pixel_size_um, wi, wv, weights)
    snapped = error_metrics.snapped_reference_xyz(field.heights_um, field.pixel_size_um, wi, wv, grid, weights)
    scale = error_metrics.reference_scale(ref)
    log(f"  Sunbeam reference (Method BR) on {len(wi)} slice directions: {time.perf_counter() - t0:.1f} s")
    result = {"M": {}, "B": {}, "half_count": half_count, "slice_size": slice_size}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = bake_chebyshev(field, max_L=max(M_LS), grid=grid)
        for L in M_LS:
            split = error_metrics.table_error_split(m, L, wi, wv, ref, snapped, scale)
            result["M"][L] = float(np.percentile(split["w"], 95))
        for L in (taylor_ls or list(range(3, 68, 2))):
            b = bake_taylor(field, L=L, grid=grid)
            split = error_metrics.table_error_split(b, L, wi, wv, ref, snapped, scale)
            result["B"][L] = float(np.percentile(split["w"], 95))
            result.setdefault("digits_lost", {})[L] = float(b.meta.get("digits_lost", float("nan")))
    return result


def equal_error_L(b_errors: dict, target: float):
    for L in sorted(b_errors):
        if b_errors[L] <= target:
            return L
    return None


# --------------------------------------------------------------------------- main

def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=5)
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--half-count", type=int, default=250, help="texel grid N of the timed tables (2N+1 texels)")
    parser.add_argument("--error-half-count", type=int, default=100)
    parser.add_argument("--sunbeam", type=Path, default=SUNBEAM)
    parser.add_argument("--no-errors", action="store_true", help="skip the Sunbeam error figures")
    parser.add_argument("--taylor-L", type=lambda t: [int(x) for x in t.split(",")], default=list(B_LS),
                        help="Method B table counts to time (default 3,25,67)")
    parser.add_argument("--hardware-filter", action="store_true", help="also time CHEBDIFF_HARDWARE_FILTER")
    parser.add_argument("--cache", type=Path, default=None,
                        help="pickle file for the timed tables (reused when present; e.g. /tmp/glsl_speed_tables.pkl)")
    args = parser.parse_args(argv)

    try:
        ctx = context()
    except Exception as exc:
        print(f"no OpenGL context through EGL: {exc}")
        return 1
    load = ""
    if hasattr(os, "getloadavg"):
        load = f"; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    print(f"OpenGL: {ctx.info['GL_RENDERER']} ({ctx.info['GL_VERSION']}); frame {args.size}×{args.size}, "
          f"median of {args.frames} frames{load}")
    t0 = time.perf_counter()
    m, b = bake_speed_tables(args.half_count, args.cache, args.taylor_L)
    print(f"bakes for timing (finger field 64², grid {m.grid.size}²): {time.perf_counter() - t0:.1f} s")
    rows = []
    for method, L, tables in [("M", L, m) for L in M_LS] + [("B", L, b[L]) for L in args.taylor_L]:
        stats = {}
        seconds = frame_time_s(tables, L, args.size, args.size, args.frames, stats=stats)
        hw = frame_time_s(tables, L, args.size, args.size, args.frames, True) if args.hardware_filter else None
        spec_bytes, gpu_bytes = texture_bytes(tables, L)
        rows.append((method, L, seconds, hw, spec_bytes, gpu_bytes, stats["min"]))
    print()
    head = (f"{'method':>6} {'L':>3} {'ms/frame':>10} {'min ms':>8} {'Mpix/s':>8} {'tables MiB (RGB f32)':>21} "
            f"{'uploaded MiB (RGBA32F)':>23}")
    if args.hardware_filter:
        head += f" {'ms/frame hw filter':>19}"
    print(head)
    for method, L, seconds, hw, spec_bytes, gpu_bytes, fastest in rows:
        mpix = args.size ** 2 / seconds / 1e6
        line = (f"{method:>6} {L:>3} {seconds * 1e3:>10.1f} {fastest * 1e3:>8.1f} {mpix:>8.2f} "
                f"{spec_bytes / 2**20:>21.2f} {gpu_bytes / 2**20:>23.2f}")
        if hw is not None:
            line += f" {hw * 1e3:>19.1f}"
        print(line)
    times = {(r[0], r[1]): r[2] for r in rows}
    mems = {(r[0], r[1]): r[5] for r in rows}

    if args.no_errors or not args.sunbeam.is_file():
        if not args.no_errors:
            print(f"\n(no Sunbeam sample at {args.sunbeam}: equal-error ratio skipped)")
        return 0
    print(f"\nErrors on the Sunbeam sample (w-only slice error p95, grid {2 * args.error_half_count + 1}²):")
    err = sunbeam_errors(args.sunbeam, args.error_half_count)
    for L, e in err["M"].items():
        print(f"  M L={L:>2}: {e:.3e}")
    for L, e in err["B"].items():
        print(f"  B L={L:>2}: {e:.3e}   (digits lost {err['digits_lost'][L]:.1f})")
    target = err["M"][2]
    L_b = equal_error_L(err["B"], target)
    if L_b is None:
        print(f"\nMethod B does not reach M L=2's error {target:.3e} up to L = {max(err['B'])}.")
        return 0
    b_tables = b[L_b] if L_b in b else bake_speed_tables(args.half_count, args.cache, [L_b])[1][L_b]
    t_b = times.get(("B", L_b)) or frame_time_s(b_tables, L_b, args.size, args.size, args.frames)
    mem_b = mems.get(("B", L_b)) or texture_bytes(b_tables, L_b)[1]
    t_m = times[("M", 2)]
    print(f"\nM at L=2 vs B at L={L_b} (where B first reaches M L=2's error {target:.3e}): "
          f"time ratio B/M = {t_b / t_m:.2f} ({t_b * 1e3:.1f} ms vs {t_m * 1e3:.1f} ms per frame), "
          f"memory ratio B/M = {mem_b / mems[('M', 2)]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
