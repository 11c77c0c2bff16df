"""Error against run time and memory: Method M and Method B measured against Method BR (issue 5).

``python -m precompute report HEIGHTFIELD --pixel-size-um DX --out DIR`` (or
``python -m precompute.report …``) bakes Method M once (L = 1…max_L from one bake)
and Method B for L = 3, 5, … until it converges (or ``--taylor-max-L``), and
measures for every L:

- bake time, table memory at float32 and float16 (:meth:`Tables.nbytes`), and the
  shader's cost: the GLSL path per 1024² frame when ``benchmarks/glsl_speed.py``
  and an EGL context work, otherwise the NumPy evaluator's time per million
  lookups (the column ``shader_cost_kind`` says which);
- the error against BR on the normal-incidence slice and on random (ωi, ωv)
  pairs (:mod:`errors`): mean / p95 / max of |ΔXYZ| relative to the reference's
  99.5th-percentile Y, and CIEDE2000 of the displayed slice at ``--gain``;
- the split of that error into the w-approximation (texel centres) and the
  (u, v) interpolation (the rest), the latter also against texel resolution.

It writes ``metrics.csv`` (every number), PNG plots, the slice images and
``report.md``. :func:`estimate_error_by_L` and :func:`auto_L` are the cheap,
table-only error estimate the add-on uses to pick L.
"""
from __future__ import annotations

import argparse
import csv
import importlib
import json
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import errors
from .geometry import normal_incidence_view_grid, shading_factor
from .texgrid import TexelGrid

DEFAULT_INTERP_RESOLUTIONS = (251, 501, 1001)
DEFAULT_CONVERGE_TOL = 1e-3
FIGURE_M_L = (1, 2, 3, 4)
FIGURE_B_L = (3, 25, 67)
EVAL_TIMING_PAIRS = 1 << 16
TIMING_REPEATS = 3


# --------------------------------------------------------------------------
# The estimator the add-on uses
# --------------------------------------------------------------------------

def estimate_error_by_L(tables) -> list[float]:
    """Bound on the w-approximation error of L tables, L = 1…count, relative to the peak Y.

    Method M: ``meta['truncation_error_by_L'][L−1] + meta['sample_error']``. With
    |T_m(x)| ≤ 1 on the whole interval, Σ_{m≥L} |c_m| bounds |f − Σ_{m<L} c_m T_m|
    at every w, and the bake's sample error bounds what the converged series misses;
    the maximum over texels divided by the peak sample makes it a max-norm bound at
    texel centres, independent of how the tables are later looked up. Chebyshev
    coefficients of these smooth functions fall geometrically, so the bound is
    within a small factor of the true error (tests check both sides against BR).

    Method B (and tables without that metadata): the tail of the stored terms,
    Σ_{p≥L}^{count−1} |coefficient_p| (|w/2|^p ≤ 1), over the peak. It only sees the
    terms it has, so it is an estimate, not a bound; and Method B's truncated
    sets differ from sets baked at that L (the cross terms of high order).
    """
    meta = tables.meta or {}
    trunc = meta.get("truncation_error_by_L")
    if tables.method == "chebyshev" and trunc:
        sample = float(meta.get("sample_error", 0.0))
        out = [float(t) + sample for t in trunc[: tables.count]]
        return out + [sample] * (tables.count - len(out))
    coeffs = np.abs(tables.coefficients()[..., 1])  # (L, G, G)
    suffix = np.cumsum(coeffs[::-1], axis=0)[::-1]
    peak = meta.get("peak_Y")
    if not peak:
        peak = float(np.abs(tables.coefficients()[0, ..., 1]).max()) if tables.method == "taylor" else 1.0
    peak = max(float(peak), 1e-300)
    return [float(suffix[L].max()) / peak if L < len(suffix) else 0.0 for L in range(1, tables.count + 1)]


def auto_L(tables, tolerance: float) -> int:
    """Smallest L whose :func:`estimate_error_by_L` is within ``tolerance`` (relative to the peak).

    Method B sets hold only odd L, so for Method B the answer is rounded up to odd.
    If no L of the set meets the tolerance, warns and returns the largest L.
    """
    estimates = estimate_error_by_L(tables)
    for L, err in enumerate(estimates, start=1):
        if err <= tolerance:
            if tables.method == "taylor" and L % 2 == 0:
                L = min(L + 1, tables.count)
            return L
    warnings.warn(
        f"no L ≤ {tables.count} meets the tolerance {tolerance:.1e} (best estimate {estimates[-1]:.2e}); "
        f"using L = {tables.count}", UserWarning, stacklevel=2)
    return tables.count


# --------------------------------------------------------------------------
# Measurement
# --------------------------------------------------------------------------

def random_pairs(count: int, seed: int = 0, max_theta_deg: float = 80.0):
    """``count`` (ωi, ωv) pairs, each direction uniform in solid angle over θ ≤ ``max_theta_deg``."""
    rng = np.random.default_rng(seed)
    cos_min = math.cos(math.radians(max_theta_deg))

    def draw():
        z = rng.uniform(cos_min, 1.0, count)
        phi = rng.uniform(0.0, 2.0 * math.pi, count)
        r = np.sqrt(1.0 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)

    return draw(), draw()


def shader_cost(tables, L: int, wi: np.ndarray, wv: np.ndarray) -> tuple[float, str]:
    """GLSL seconds per 1024² frame if available, else NumPy evaluator seconds per 10⁶ lookups."""
    try:
        module = importlib.import_module("benchmarks.glsl_speed")
        for name in ("frame_time_s", "time_frame", "frame_seconds"):
            fn = getattr(module, name, None)
            if fn is not None:
                return float(fn(tables, L, width=1024, height=1024)), "glsl_s_per_1024sq_frame"
    except Exception:  # no module, no EGL context, no GPU: fall back to the evaluator
        pass
    n = min(len(wi), EVAL_TIMING_PAIRS)
    tables.evaluate(wi[:256], wv[:256], L)  # warm-up
    best = math.inf
    for _ in range(TIMING_REPEATS):  # the least disturbed of a few runs
        start = time.perf_counter()
        tables.evaluate(wi[:n], wv[:n], L)
        best = min(best, time.perf_counter() - start)
    return best * 1e6 / n, "numpy_evaluator_s_per_1e6_lookups"


@dataclass
class Setup:
    field: object
    weights: object
    gain: float
    slice_wi: np.ndarray
    slice_wv: np.ndarray
    inside: np.ndarray
    pairs_wi: np.ndarray
    pairs_wv: np.ndarray
    ref_slice: np.ndarray
    ref_pairs: np.ndarray
    scale_slice: float
    scale_pairs: float
    timing_wi: np.ndarray
    timing_wv: np.ndarray


def exposure_gain(setup: Setup) -> float:
    """The gain that shows the reference slice's 99.5th-percentile Y at display white (Y = 1)."""
    return 1.0 / setup.scale_slice


class SnappedReferences:
    """BR at the texel-snapped (u, v) of each resolution, computed once and shared by all L."""

    def __init__(self, setup: Setup):
        self.setup = setup
        self.cache = {}

    def get(self, grid: TexelGrid):
        key = (grid.half_count, grid.exponent, grid.extent)
        if key not in self.cache:
            s = self.setup
            f = s.field
            self.cache[key] = (
                errors.snapped_reference_xyz(f.heights_um, f.pixel_size_um, s.slice_wi, s.slice_wv, grid, s.weights),
                errors.snapped_reference_xyz(f.heights_um, f.pixel_size_um, s.pairs_wi, s.pairs_wv, grid, s.weights),
            )
        return self.cache[key]


def measure_tables(setup: Setup, snapped: SnappedReferences, tables, L: int, extra: dict) -> tuple[dict, np.ndarray]:
    """One row of metrics for L tables; returns (row, slice XYZ)."""
    s = setup
    snap_slice, snap_pairs = snapped.get(tables.grid)
    sl = errors.table_error_split(tables, L, s.slice_wi, s.slice_wv, s.ref_slice, snap_slice, s.scale_slice)
    pr = errors.table_error_split(tables, L, s.pairs_wi, s.pairs_wv, s.ref_pairs, snap_pairs, s.scale_pairs)
    cost, kind = shader_cost(tables, L, s.timing_wi, s.timing_wv)
    row = dict(extra)
    row.update(method=tables.method, L=L, resolution=tables.grid.size, domain=tables.domain,
               bytes_float32=tables.nbytes(4, L), bytes_float16=tables.nbytes(2, L),
               shader_cost=cost, shader_cost_kind=kind)
    for name, split, scale in (("slice", sl, s.scale_slice), ("pairs", pr, s.scale_pairs)):
        total = errors.Summary.of(split["total"])
        w_only = errors.Summary.of(split["w"])
        row.update(total.as_dict(f"{name}_err"))
        row.update(w_only.as_dict(f"{name}_werr"))
        row.update({f"{name}_interp_{k}": getattr(total, k) - getattr(w_only, k) for k in ("mean", "p95", "max")})
    de = errors.ciede2000(sl["test"], s.ref_slice, s.gain)
    row.update(errors.Summary.of(de).as_dict("slice_de2000"))
    de = errors.ciede2000(sl["test"], s.ref_slice, exposure_gain(s))
    row.update(errors.Summary.of(de).as_dict("slice_de2000_exposed"))
    # The estimator's check: Y at texel centres without the factor, relative to the peak sample.
    factor = shading_factor(s.slice_wi, s.slice_wv)
    lit = factor > 0
    test_y = errors.snapped_table_xyz(tables, s.slice_wi[lit], s.slice_wv[lit], L)[:, 1] / factor[lit]
    ref_y = snap_slice[lit, 1] / factor[lit]
    peak = float((tables.meta or {}).get("peak_Y", 1.0) or 1.0)
    row["texel_Y_err_max_rel_peak"] = float(np.abs(test_y - ref_y).max() / peak) if lit.any() else 0.0
    estimates = estimate_error_by_L(tables)
    row["estimated_err"] = estimates[L - 1] if tables.method == "chebyshev" else float("nan")
    return row, sl["test"]


def taylor_L_candidates(max_L: int) -> list[int]:
    cands = list(range(3, min(25, max_L) + 1, 2)) + list(range(29, max_L + 1, 4))
    if max_L % 2 == 1 and max_L not in cands:
        cands.append(max_L)
    return sorted(set(cands))


def _bake_taylor(field, L, grid, illuminant):
    from .taylor import bake_taylor

    return bake_taylor(field, L, grid, illuminant)


def _slice_image(setup: Setup, xyz_inside: np.ndarray) -> np.ndarray:
    full = np.zeros(setup.inside.shape + (3,))
    full[setup.inside] = xyz_inside
    return full


def _to_srgb(xyz_image: np.ndarray, gain: float) -> np.ndarray:
    try:
        from .slices import srgb_image

        return np.asarray(srgb_image(xyz_image, gain))
    except Exception:
        return errors.xyz_to_srgb_uint8(xyz_image, gain)


def _save_png(image: np.ndarray, path: Path) -> None:
    try:
        from .slices import save_png

        save_png(image, path)
        return
    except Exception:
        pass
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image

    matplotlib.image.imsave(str(path), image)


def run_measurements(args, log=print) -> dict:
    """Everything the report shows, as plain data (rows for metrics.csv and extras)."""
    from .chebyshev import bake_chebyshev
    from .heightfield import load_heightfield
    from .reference import reference_xyz
    from .spectra import spectral_weights

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:  # the CLI's loader also knows builtin:NAME fields
            from .cli import load_field

            field = load_field(args)
        except ImportError:
            field = load_heightfield(args.heightfield, args.pixel_size_um, args.height_um)
    weights = spectral_weights(args.illuminant)
    wi, wv, inside = normal_incidence_view_grid(args.slice_size)
    pwi, pwv = random_pairs(args.pairs, args.seed)
    twi, twv = random_pairs(EVAL_TIMING_PAIRS, args.seed + 1)
    t0 = time.perf_counter()
    ref_slice = reference_xyz(field.heights_um, field.pixel_size_um, wi[inside], wv[inside], weights)
    ref_pairs = reference_xyz(field.heights_um, field.pixel_size_um, pwi, pwv, weights)
    br_time = time.perf_counter() - t0
    setup = Setup(field, weights, args.gain, wi[inside], wv[inside], inside, pwi, pwv, ref_slice, ref_pairs,
                  errors.reference_scale(ref_slice), errors.reference_scale(ref_pairs), twi, twv)
    log(f"BR: {len(ref_slice) + len(ref_pairs)} pairs in {br_time:.1f} s")
    snapped = SnappedReferences(setup)
    rows, images = [], {"reference": ref_slice}
    main_grid = TexelGrid.from_size(args.resolution)
    resolutions = sorted(set(args.interp_resolutions) | {args.resolution})
    cheb_main = None
    for res in resolutions:
        grid = TexelGrid.from_size(res)
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            tables = bake_chebyshev(field, args.max_L, grid, args.illuminant, domain=args.domain)
        bake_s = time.perf_counter() - t0
        log(f"M bake at {res}²: {bake_s:.1f} s, {tables.meta['node_count']} nodes")
        for L in range(1, args.max_L + 1):
            row, test = measure_tables(setup, snapped, tables, L, {
                "bake_s": bake_s, "bake_note": f"one bake serves L=1..{args.max_L}",
                "node_count": tables.meta["node_count"], "convergence_warning": bool(caught)})
            rows.append(row)
            if res == args.resolution and L in FIGURE_M_L:
                images[f"M_L{L}"] = test
        if res == args.resolution:
            cheb_main = tables
    # Method B at the main resolution until it converges (w-error p95 on the slice).
    converged_at = None
    must = {L for L in FIGURE_B_L if L <= args.taylor_max_L} | {args.taylor_max_L if args.taylor_max_L % 2 else args.taylor_max_L - 1}
    for L in taylor_L_candidates(args.taylor_max_L):
        if converged_at is not None and L not in must:
            continue
        t0 = time.perf_counter()
        tables = _bake_taylor(field, L, main_grid, args.illuminant)
        bake_s = time.perf_counter() - t0
        row, test = measure_tables(setup, snapped, tables, L, {
            "bake_s": bake_s, "bake_note": f"bake_taylor(L={L})", "digits_lost": tables.meta.get("digits_lost")})
        rows.append(row)
        log(f"B L={L}: bake {bake_s:.1f} s, slice p95 {row['slice_err_p95']:.2e}, w p95 {row['slice_werr_p95']:.2e}")
        if L in FIGURE_B_L:
            images[f"B_L{L}"] = test
        if converged_at is None and row["slice_werr_p95"] <= args.converge_tol:
            converged_at = L
    result = {"rows": rows, "images": images, "setup": setup, "br_time_s": br_time, "cheb_main": cheb_main,
              "taylor_converged_at": converged_at, "field": field}
    if args.stability:
        from . import stability

        t0 = time.perf_counter()
        result["stability"] = stability.run_all(quick=False)
        log(f"stability cases: {time.perf_counter() - t0:.1f} s")
    if args.scene:
        from . import scene_domain

        t0 = time.perf_counter()
        sizes = tuple(sorted({s for s in scene_domain.DEFAULT_SIZES if s < args.resolution} | {args.resolution}))
        result["scene"] = scene_domain.synthetic_scene_report(field, args.illuminant, full_resolution=args.resolution,
                                                              sizes=sizes, max_L=args.max_L, log=log)
        log(f"scene domain study: {time.perf_counter() - t0:.1f} s")
    return result


# --------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------

def write_csv(rows: list[dict], path: Path) -> None:
    keys = []
    for row in rows:
        keys += [k for k in row if k not in keys]
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})


def pareto_front(cost: np.ndarray, err: np.ndarray) -> np.ndarray:
    """Indices of the points no other point beats in both cost and error, by ascending cost."""
    order = np.lexsort((err, cost))
    front, best = [], math.inf
    for i in order:
        if err[i] < best:
            front.append(i)
            best = err[i]
    return np.array(front, dtype=int)


def make_plots(rows: list[dict], resolution: int, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    main = [r for r in rows if r["resolution"] == resolution]
    made = []
    series = [("chebyshev", "Method M", "o", "C0"), ("taylor", "Method B", "s", "C3")]

    def scatter(ax, xkey, ykey):
        for method, label, marker, colour in series:
            sel = [r for r in main if r["method"] == method]
            x = [r[xkey] for r in sel]
            y = [max(r[ykey], 1e-9) for r in sel]
            ax.plot(x, y, marker=marker, color=colour, label=label, linestyle="-", markersize=4)
            for r, xi, yi in zip(sel, x, y):
                ax.annotate(str(r["L"]), (xi, yi), textcoords="offset points", xytext=(3, 3), fontsize=6)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        made.append(name)

    fig, ax = plt.subplots(figsize=(5.5, 4))
    scatter(ax, "bytes_float32", "slice_err_p95")
    ax.set_xlabel("table memory, float32 (bytes)")
    ax.set_ylabel("slice error p95 (|ΔXYZ| / p99.5 Y)")
    ax.set_title("Error vs memory (labels: L)")
    ax.legend()
    save(fig, "error_vs_memory.png")

    fig, ax = plt.subplots(figsize=(5.5, 4))
    scatter(ax, "shader_cost", "slice_err_p95")
    cost = np.array([r["shader_cost"] for r in main])
    err = np.array([max(r["slice_err_p95"], 1e-9) for r in main])
    front = pareto_front(cost, err)
    ax.step(cost[front], err[front], where="post", color="k", linewidth=0.8, alpha=0.6, label="Pareto front")
    kind = main[0]["shader_cost_kind"] if main else ""
    ax.set_xlabel("shader cost: " + kind.replace("_", " "))
    ax.set_ylabel("slice error p95 (|ΔXYZ| / p99.5 Y)")
    ax.set_title("Error vs run time")
    ax.legend()
    save(fig, "error_vs_runtime.png")

    fig, ax = plt.subplots(figsize=(5.5, 4))
    for method, label, marker, colour in series:
        sel = [r for r in main if r["method"] == method]
        ax.plot([r["L"] for r in sel], [max(r["slice_err_p95"], 1e-9) for r in sel], marker=marker, color=colour,
                label=f"{label}: total")
        ax.plot([r["L"] for r in sel], [max(r["slice_werr_p95"], 1e-9) for r in sel], marker=marker, color=colour,
                linestyle="--", markerfacecolor="none", label=f"{label}: w only")
    sel = [r for r in main if r["method"] == "chebyshev"]
    ax.plot([r["L"] for r in sel], [max(r["estimated_err"], 1e-9) for r in sel], color="C2", linestyle=":",
            label="M: estimate (bound, rel. peak)")
    ax.plot([r["L"] for r in sel], [max(r["texel_Y_err_max_rel_peak"], 1e-9) for r in sel], color="C2",
            marker="x", linestyle="none", label="M: measured max at texels (rel. peak)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("L (tables)")
    ax.set_ylabel("error")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Error split: w-approximation and (u, v) interpolation")
    save(fig, "error_split.png")
    return made


def _pct(x: float) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    x *= 100.0
    if x == 0:
        return "0 %"
    if x >= 10:
        return f"{x:.0f} %"
    if x >= 1:
        return f"{x:.1f} %"
    return f"{x:.2g} %"


def _mb(b: float) -> str:
    return f"{b / 2**20:.1f}"


def _md_table(header: list[str], lines: list[list]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in line) + " |" for line in lines]
    return out


def write_report(result: dict, args, out: Path, plots: list[str]) -> Path:
    rows = result["rows"]
    setup = result["setup"]
    field = result["field"]
    res = args.resolution
    main = [r for r in rows if r["resolution"] == res]
    M = {r["L"]: r for r in main if r["method"] == "chebyshev"}
    B = {r["L"]: r for r in main if r["method"] == "taylor"}
    lines = [f"# Error report: {Path(args.heightfield).name}", ""]
    lines += [
        f"Height field `{Path(args.heightfield).name}`: {field.nx} × {field.ny} px, pixel {field.pixel_size_um:g} µm, "
        f"height range {field.height_range_um:.3f} µm (full scale {args.height_um} µm). Illuminant {args.illuminant}, "
        f"tables {res} × {res} (paper grid, u = 2 (i/N)^5), Method M domain `{args.domain}`, gain {args.gain:g} RU. "
        f"Errors against Method BR: the normal-incidence slice ({args.slice_size}² image, "
        f"{len(setup.ref_slice)} view directions inside the disc) and {len(setup.ref_pairs)} random (ωi, ωv) pairs "
        f"(each uniform in solid angle, θ ≤ 80°). |ΔXYZ| is relative to the reference's 99.5th-percentile Y over "
        f"the same set (slice: {setup.scale_slice:.3g} RU, pairs: {setup.scale_pairs:.3g} RU). ΔE00 is CIEDE2000 of the "
        f"displayed slice (XYZ × gain → sRGB, clipped). BR took {result['br_time_s']:.0f} s for all of them.",
        "",
        "## BRDF slices (normal incidence, like the paper's Figures 3–4)",
        "",
    ]
    panels = [("reference", "Reference (BR)")] + [(f"M_L{L}", f"M, L = {L}") for L in FIGURE_M_L if L <= args.max_L]
    panels += [(f"B_L{L}", f"B, L = {L}") for L in FIGURE_B_L if f"B_L{L}" in result["images"]]
    lines += ["| " + " | ".join(t for _, t in panels) + " |", "|" + "|".join("---" for _ in panels) + "|",
              "| " + " | ".join(f"![{t}](slice_{k}.png)" for k, t in panels) + " |",
              "| " + " | ".join(f"![{t}, exposed](slice_{k}_exposed.png)" for k, t in panels) + " |", "",
              f"Top row: gain {args.gain:g} RU. Bottom row: gain {exposure_gain(setup):.3g} RU, which maps the reference's "
              f"99.5th-percentile Y to display white (in this project's units, MODEL.md §3, a gain of {args.gain:g} RU "
              f"clips most of the slice to white).", ""]
    lines += ["## Error against L", ""]
    header = ["method", "L", "memory f32 / f16 (MiB)", "bake (s)", "shader cost", "slice mean", "slice p95",
              "slice max", "ΔE00 mean / p95", "ΔE00 p95 exposed", "pairs mean", "pairs p95", "pairs max", "w-only slice p95",
              "w-only pairs p95", "interp. slice p95 (total − w)"]
    table = []
    for r in [M[L] for L in sorted(M)] + [B[L] for L in sorted(B)]:
        table.append([
            "M" if r["method"] == "chebyshev" else "B", r["L"],
            f"{_mb(r['bytes_float32'])} / {_mb(r['bytes_float16'])}", f"{r['bake_s']:.1f}",
            f"{r['shader_cost']:.3g}", _pct(r["slice_err_mean"]), _pct(r["slice_err_p95"]), _pct(r["slice_err_max"]),
            f"{r['slice_de2000_mean']:.2f} / {r['slice_de2000_p95']:.2f}", f"{r['slice_de2000_exposed_p95']:.2f}",
            _pct(r["pairs_err_mean"]),
            _pct(r["pairs_err_p95"]), _pct(r["pairs_err_max"]), _pct(r["slice_werr_p95"]),
            _pct(r["pairs_werr_p95"]), _pct(r["slice_interp_p95"])])
    lines += _md_table(header, table)
    kind = main[0]["shader_cost_kind"] if main else ""
    lines += ["", f"Shader cost: `{kind}`" + (
        " — the NumPy evaluator (`Tables.evaluate`, the shaders' specification) on this CPU; the GLSL timing "
        "(`benchmarks/glsl_speed.py`) was not available here, so these are CPU numbers and only their ratios "
        "between L carry over to a GPU." if kind.startswith("numpy") else
        " — `benchmarks/glsl_speed.frame_time_s`: seconds per 1024² frame of the GLSL shader (median of 5 frames). "
        "Where the OpenGL context is Mesa llvmpipe (the project's machines) that is CPU software rendering, so "
        "only the ratios between L carry over to a GPU."),
        "Method M's bake time is one bake that serves every L ≤ max L; Method B's is one `bake_taylor(L)` per row.",
        ""]
    lines += [f"![error vs memory]({plots[0]}) ![error vs run time]({plots[1]})", "", f"![error split]({plots[2]})", ""]
    # Interpolation against resolution.
    lines += ["## The two error sources against texel resolution (Method M)", "",
              "w-only: the series at the texel nearest each direction against BR at that texel's (u, v) and the true w "
              "(no interpolation). Interpolation: total − w-only. With the converged tables (largest L) the total "
              "error is the interpolation error alone.", ""]
    header = ["resolution", "L", "total slice p95", "w-only slice p95", "interp. slice p95", "total pairs p95",
              "w-only pairs p95", "ΔE00 p95", "ΔE00 p95 exposed"]
    table = []
    for r in sorted((r for r in rows if r["method"] == "chebyshev"), key=lambda r: (r["L"], r["resolution"])):
        if r["L"] in (1, 2, 3, args.max_L):
            table.append([r["resolution"], r["L"], _pct(r["slice_err_p95"]), _pct(r["slice_werr_p95"]),
                          _pct(r["slice_interp_p95"]), _pct(r["pairs_err_p95"]), _pct(r["pairs_werr_p95"]),
                          f"{r['slice_de2000_p95']:.2f}", f"{r['slice_de2000_exposed_p95']:.2f}"])
    lines += _md_table(header, table) + [""]
    # The estimator.
    cheb = result["cheb_main"]
    lines += ["## Choosing L from the tables alone (`estimate_error_by_L`, `auto_L`)", "",
              "The estimate is the Chebyshev tail bound Σ_{m≥L} |c_m| (max over texels, Y) plus the bake's sample error, "
              "relative to the peak sample (`meta['truncation_error_by_L']`, `meta['sample_error']`, "
              f"`meta['peak_Y']` = {cheb.meta['peak_Y']:.3g}). It bounds the w-approximation at every texel centre "
              "and every w; it says nothing about the (u, v) interpolation, which depends on the resolution. "
              "Measured: max over the slice's texel centres of |ΔY| (without the factor C·n·ωi) relative to the same "
              "peak.", ""]
    header = ["L", "estimate (bound)", "measured max at texels", "ratio"]
    table = []
    for L in sorted(M):
        e, m = M[L]["estimated_err"], M[L]["texel_Y_err_max_rel_peak"]
        table.append([L, f"{e:.2e}", f"{m:.2e}", f"{e / m:.1f}" if m > 0 else "–"])
    lines += _md_table(header, table)
    lines += ["", "auto_L: " + ", ".join(f"tolerance {t:g} → L = {auto_L_quiet(cheb, t)}" for t in (1e-1, 1e-2, 1e-3, 1e-4)), ""]
    lines += summary_lines(result, args)
    if "stability" in result:
        from . import stability

        lines += stability.report_lines(result["stability"])
    if "scene" in result:
        from . import scene_domain

        lines += scene_domain.report_lines(result["scene"])
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def auto_L_quiet(tables, tolerance: float) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return auto_L(tables, tolerance)


#: Errors within this fraction count as equal (converged tables share the interpolation floor).
EQUAL_ERROR_SLACK = 0.01


def equal_error_L(B: dict, target: float, key: str) -> int | None:
    """Smallest B L whose ``key`` error is at most ``target`` (within 1 %; None if none)."""
    for L in sorted(B):
        if B[L][key] <= target * (1.0 + EQUAL_ERROR_SLACK):
            return L
    return None


def summary_lines(result: dict, args) -> list[str]:
    rows = [r for r in result["rows"] if r["resolution"] == args.resolution]
    M = {r["L"]: r for r in rows if r["method"] == "chebyshev"}
    B = {r["L"]: r for r in rows if r["method"] == "taylor"}
    out = ["## Summary in numbers", ""]
    if 2 in M:
        m2 = M[2]
        out.append(f"- Method M with L = 2: slice error p95 {_pct(m2['slice_err_p95'])} (w-only {_pct(m2['slice_werr_p95'])}), "
                   f"ΔE00 p95 {m2['slice_de2000_p95']:.2f} (exposed: {m2['slice_de2000_exposed_p95']:.2f}), pairs p95 {_pct(m2['pairs_err_p95'])}; "
                   f"{_mb(m2['bytes_float32'])} MiB in float32.")
        for key, what in (("slice_werr_p95", "w-only slice error"), ("slice_err_p95", "total slice error")):
            L_b = equal_error_L(B, m2[key], key)
            out.append(f"- Method B needs L = {L_b if L_b else '> ' + str(max(B) if B else 0)} to match M L = 2's {what} "
                       f"({_pct(m2[key])}).")
    if M and B:
        out += ["", "Equal error: for each Method M L, the smallest Method B L whose total slice error p95 is no larger "
                "(within 1 %, at the same texel grid), and what it costs.", ""]
        header = ["M L", "M slice p95", "B L", "B slice p95", "memory B / M", "shader cost B / M", "bake B / M"]
        table = []
        for L in sorted(M):
            m = M[L]
            L_b = equal_error_L(B, m["slice_err_p95"], "slice_err_p95")
            if L_b is None:
                table.append([L, _pct(m["slice_err_p95"]), f"> {max(B)}", "–", "–", "–", "–"])
                continue
            b = B[L_b]
            table.append([L, _pct(m["slice_err_p95"]), L_b, _pct(b["slice_err_p95"]),
                          f"{b['bytes_float32'] / m['bytes_float32']:.1f}×", f"{b['shader_cost'] / m['shader_cost']:.1f}×",
                          f"{b['bake_s'] / m['bake_s']:.1f}×"])
        out += _md_table(header, table) + [""]
    if B:
        conv = result["taylor_converged_at"]
        out.append(f"- Method B reaches a w-only slice error p95 ≤ {args.converge_tol:g} at L = {conv}." if conv else
                   f"- Method B did not reach a w-only slice error p95 ≤ {args.converge_tol:g} up to L = {max(B)}.")
    out.append("")
    return out


def write_outputs(result: dict, args, log=print) -> Path:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(result["rows"], out / "metrics.csv")
    for key, xyz in result["images"].items():
        image = _slice_image(result["setup"], xyz)
        _save_png(_to_srgb(image, args.gain), out / f"slice_{key}.png")
        _save_png(_to_srgb(image, exposure_gain(result["setup"])), out / f"slice_{key}_exposed.png")
    plots = make_plots(result["rows"], args.resolution, out)
    extra = {"taylor_converged_at": result["taylor_converged_at"], "br_time_s": result["br_time_s"],
             "scale_slice": result["setup"].scale_slice, "scale_pairs": result["setup"].scale_pairs}
    if "stability" in result:
        from . import stability

        stability.write_csv(result["stability"], out / "stability.csv")
    if "scene" in result:
        from . import scene_domain

        scene_domain.write_csv(result["scene"], out / "scene.csv")
    (out / "summary.json").write_text(json.dumps(extra, indent=1))
    path = write_report(result, args, out, plots)
    log(f"wrote {path}")
    return path


def _int_list(text: str) -> list[int]:
    return [int(t) for t in text.split(",") if t.strip()]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``python -m precompute report``."""
    parser.add_argument("heightfield", help="height field file")
    parser.add_argument("--pixel-size-um", type=float, default=None, help="pixel size in µm")
    parser.add_argument("--height-um", type=float, default=None, help="height of full scale (integer images) in µm")
    parser.add_argument("--illuminant", default="E", help="E, D65, A or a 'nm, value' CSV file")
    parser.add_argument("--resolution", type=int, default=501, help="table resolution 2N+1 (default 501)")
    parser.add_argument("--gain", type=float, default=4000.0, help="display gain in RU for images and ΔE00")
    parser.add_argument("--max-L", type=int, default=8, help="Method M: L = 1…max-L from one bake")
    parser.add_argument("--taylor-max-L", type=int, default=67, help="Method B: largest L")
    parser.add_argument("--pairs", type=int, default=3000, help="random (ωi, ωv) pairs")
    parser.add_argument("--slice-size", type=int, default=256, help="slice image size in pixels")
    parser.add_argument("--interp-resolutions", type=_int_list, default=list(DEFAULT_INTERP_RESOLUTIONS),
                        help="resolutions for the interpolation study, comma separated")
    parser.add_argument("--converge-tol", type=float, default=DEFAULT_CONVERGE_TOL,
                        help="Method B counts as converged when its w-only slice error p95 is below this")
    parser.add_argument("--domain", default="paper", choices=("paper", "reachable"), help="Method M domain")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-stability", dest="stability", action="store_false", help="skip the stability cases")
    parser.add_argument("--no-scene", dest="scene", action="store_false", help="skip the scene-domain study")
    parser.add_argument("--out", required=True, help="output folder")


def run(args) -> int:
    """Run the report; 0 on success, 2 on bad input (message on stderr, nothing written)."""
    from .heightfield import HeightFieldError
    from .spectra import SpectrumError

    try:
        result = run_measurements(args, log=lambda m: print(m, file=sys.stderr, flush=True))
    except (HeightFieldError, SpectrumError, ValueError) as exc:
        print(f"report: {exc}", file=sys.stderr)
        return 2
    write_outputs(result, args, log=lambda m: print(m, file=sys.stderr))
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m precompute.report", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
