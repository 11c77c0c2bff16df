"""Error against run time and memory: Method M and Method B measured against Method BR.

:func:`run_measurements` bakes Method M once (L = 1…max_L from one bake, at every
resolution of the interpolation study) and Method B for L = 3, 5, … until it converges
(or ``taylor_max_L``), and measures for every L:

- bake time, table memory at float32 and float16 (:meth:`Tables.nbytes`), and the
  shader's cost from the ``shader_cost`` callable its caller passes: the command line
  passes :func:`evaluator_cost` (the NumPy evaluator's seconds per 10⁶ lookups),
  ``studies/full_report.py`` the GLSL seconds per 1024² frame of
  ``benchmarks/glsl_speed.py``; the column ``shader_cost_kind`` says which;
- the error against BR on the normal-incidence slice and on random (ωi, ωv) pairs
  (:mod:`.errors`): mean / p95 / max of |ΔXYZ| relative to the reference's
  99.5th-percentile Y, and CIEDE2000 of the displayed slice at ``gain``;
- the split of that error into the w-approximation (texel centres) and the (u, v)
  interpolation (the rest), the latter also against texel resolution;
- the estimate of :mod:`.errorbound` against the error measured at texel centres;
- the directional albedo in physical units at a few incidence angles (:mod:`.albedo`), and the
  fraction of it in the diffraction lobes.

:mod:`.report_page` turns the result into ``metrics.csv``, plots and ``report.md``.
"""
from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from precompute import error_metrics
from precompute.errorbound import estimate_error_by_L
from precompute.geometry import normal_incidence_view_grid, shading_factor
from precompute.readers import load_named_heightfield
from precompute.texgrid import TexelGrid

DEFAULT_INTERP_RESOLUTIONS = (251, 501, 1001)
DEFAULT_ALBEDO_ANGLES_DEG = (0.0, 30.0, 60.0)
DEFAULT_CONVERGE_TOL = 1e-3
FIGURE_M_L = (1, 2, 3, 4)
FIGURE_B_L = (3, 25, 67)
EVAL_TIMING_PAIRS = 1 << 16
TIMING_REPEATS = 3

#: ``shader_cost(tables, L) -> (cost, kind)``: the run time of L tables in the caller's units, named by ``kind``.
ShaderCost = Callable[[object, int], tuple[float, str]]


def random_pairs(count: int, seed: int = 0, max_theta_deg: float = 80.0) -> tuple[np.ndarray, np.ndarray]:
    """``count`` (ωi, ωv) pairs, each direction uniform in solid angle over θ ≤ ``max_theta_deg``."""
    rng = np.random.default_rng(seed)
    cos_min = math.cos(math.radians(max_theta_deg))

    def draw():
        z = rng.uniform(cos_min, 1.0, count)
        phi = rng.uniform(0.0, 2.0 * math.pi, count)
        r = np.sqrt(1.0 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)

    return draw(), draw()


def evaluator_cost(seed: int, pairs: int = EVAL_TIMING_PAIRS, repeats: int = TIMING_REPEATS) -> ShaderCost:
    """A :data:`ShaderCost`: seconds per 10⁶ lookups of ``Tables.evaluate`` on ``pairs`` random pairs.

    The least disturbed (fastest) of ``repeats`` runs after a warm-up, on this CPU.
    """
    wi, wv = random_pairs(pairs, seed)

    def cost(tables, L: int) -> tuple[float, str]:
        tables.evaluate(wi[:256], wv[:256], L)  # warm-up
        best = math.inf
        for _ in range(repeats):
            start = time.perf_counter()
            tables.evaluate(wi, wv, L)
            best = min(best, time.perf_counter() - start)
        return best * 1e6 / pairs, "numpy_evaluator_s_per_1e6_lookups"

    return cost


@dataclass
class Setup:
    """The field, the reference (Method BR) at the slice and pair directions, and their error scales (RU)."""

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


def exposure_gain(setup: Setup) -> float:
    """The gain (RU) that shows the reference slice's 99.5th-percentile Y at display white (Y = 1)."""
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
            snapped = error_metrics.snapped_reference_xyz
            self.cache[key] = (
                snapped(f.heights_um, f.pixel_size_um, s.slice_wi, s.slice_wv, grid, s.weights),
                snapped(f.heights_um, f.pixel_size_um, s.pairs_wi, s.pairs_wv, grid, s.weights),
            )
        return self.cache[key]


def measure_tables(setup: Setup, snapped: SnappedReferences, tables, L: int, extra: dict,
                   shader_cost: ShaderCost) -> tuple[dict, np.ndarray]:
    """One row of metrics for L tables; returns (row, slice XYZ)."""
    s = setup
    snap_slice, snap_pairs = snapped.get(tables.grid)
    sl = error_metrics.table_error_split(tables, L, s.slice_wi, s.slice_wv, s.ref_slice, snap_slice, s.scale_slice)
    pr = error_metrics.table_error_split(tables, L, s.pairs_wi, s.pairs_wv, s.ref_pairs, snap_pairs, s.scale_pairs)
    cost, kind = shader_cost(tables, L)
    row = dict(extra)
    row.update(method=tables.method, L=L, resolution=tables.grid.size, domain=tables.domain,
               bytes_float32=tables.nbytes(4, L), bytes_float16=tables.nbytes(2, L),
               shader_cost=cost, shader_cost_kind=kind)
    for name, split in (("slice", sl), ("pairs", pr)):
        total = error_metrics.Summary.of(split["total"])
        w_only = error_metrics.Summary.of(split["w"])
        row.update(total.as_dict(f"{name}_err"))
        row.update(w_only.as_dict(f"{name}_werr"))
        row.update({f"{name}_interp_{k}": getattr(total, k) - getattr(w_only, k) for k in ("mean", "p95", "max")})
    de = error_metrics.ciede2000(sl["test"], s.ref_slice, s.gain)
    row.update(error_metrics.Summary.of(de).as_dict("slice_de2000"))
    de = error_metrics.ciede2000(sl["test"], s.ref_slice, exposure_gain(s))
    row.update(error_metrics.Summary.of(de).as_dict("slice_de2000_exposed"))
    # The estimator's check: Y at texel centres without the factor, relative to the peak sample.
    factor = shading_factor(s.slice_wi, s.slice_wv)
    lit = factor > 0
    test_y = error_metrics.snapped_table_xyz(tables, s.slice_wi[lit], s.slice_wv[lit], L)[:, 1] / factor[lit]
    ref_y = snap_slice[lit, 1] / factor[lit]
    peak = float((tables.meta or {}).get("peak_Y", 1.0) or 1.0)
    row["texel_Y_err_max_rel_peak"] = float(np.abs(test_y - ref_y).max() / peak) if lit.any() else 0.0
    estimates = estimate_error_by_L(tables)
    row["estimated_err"] = estimates[L - 1] if tables.method == "chebyshev" else float("nan")
    return row, sl["test"]


def taylor_L_candidates(max_L: int) -> list[int]:
    """Method B's L to bake: every odd L up to 25, then every fourth, and ``max_L`` if odd."""
    cands = list(range(3, min(25, max_L) + 1, 2)) + list(range(29, max_L + 1, 4))
    if max_L % 2 == 1 and max_L not in cands:
        cands.append(max_L)
    return sorted(set(cands))


def run_measurements(args, shader_cost: ShaderCost, log=print) -> dict:
    """Everything the report shows, as plain data (rows for metrics.csv and extras).

    ``args`` holds the options of ``python -m analysis report`` (``analysis.cli``);
    ``shader_cost`` measures the run time of each table set (:data:`ShaderCost`).
    """
    from precompute.chebyshev import bake_chebyshev
    from precompute.reference import reference_xyz
    from precompute.spectra import spectral_weights
    from precompute.taylor import bake_taylor

    from .albedo import directional_albedo

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        field = load_named_heightfield(args.heightfield, args.pixel_size_um, args.height_um)
    weights = spectral_weights(args.illuminant)
    wi, wv, inside = normal_incidence_view_grid(args.slice_size)
    pwi, pwv = random_pairs(args.pairs, args.seed)
    t0 = time.perf_counter()
    ref_slice = reference_xyz(field.heights_um, field.pixel_size_um, wi[inside], wv[inside], weights)
    ref_pairs = reference_xyz(field.heights_um, field.pixel_size_um, pwi, pwv, weights)
    br_time = time.perf_counter() - t0
    setup = Setup(field, weights, args.gain, wi[inside], wv[inside], inside, pwi, pwv, ref_slice, ref_pairs,
                  error_metrics.reference_scale(ref_slice), error_metrics.reference_scale(ref_pairs))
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
                "node_count": tables.meta["node_count"], "convergence_warning": bool(caught)}, shader_cost)
            rows.append(row)
            if res == args.resolution and L in FIGURE_M_L:
                images[f"M_L{L}"] = test
        if res == args.resolution:
            cheb_main = tables
    # Method B at the main resolution until it converges (w-error p95 on the slice).
    converged_at = None
    largest_odd = args.taylor_max_L if args.taylor_max_L % 2 else args.taylor_max_L - 1
    must = {L for L in FIGURE_B_L if L <= args.taylor_max_L} | {largest_odd}
    for L in taylor_L_candidates(args.taylor_max_L):
        if converged_at is not None and L not in must:
            continue
        t0 = time.perf_counter()
        tables = bake_taylor(field, L, main_grid, args.illuminant)
        bake_s = time.perf_counter() - t0
        row, test = measure_tables(setup, snapped, tables, L, {
            "bake_s": bake_s, "bake_note": f"bake_taylor(L={L})", "digits_lost": tables.meta.get("digits_lost")},
            shader_cost)
        rows.append(row)
        log(f"B L={L}: bake {bake_s:.1f} s, slice p95 {row['slice_err_p95']:.2e}, w p95 {row['slice_werr_p95']:.2e}")
        if L in FIGURE_B_L:
            images[f"B_L{L}"] = test
        if converged_at is None and row["slice_werr_p95"] <= args.converge_tol:
            converged_at = L
    t0 = time.perf_counter()
    albedos = [directional_albedo(field.heights_um, field.pixel_size_um, angle, weights)
               for angle in args.albedo_angles]
    if albedos:
        log(f"directional albedo at {len(albedos)} incidence angles: {time.perf_counter() - t0:.1f} s")
    result = {"rows": rows, "images": images, "setup": setup, "br_time_s": br_time, "cheb_main": cheb_main,
              "taylor_converged_at": converged_at, "field": field, "albedo": albedos}
    if args.scene:
        from . import scene_gain

        t0 = time.perf_counter()
        sizes = tuple(sorted({s for s in scene_gain.DEFAULT_SIZES if s < args.resolution} | {args.resolution}))
        result["scene"] = scene_gain.synthetic_scene_report(field, args.illuminant, full_resolution=args.resolution,
                                                              sizes=sizes, max_L=args.max_L, log=log)
        log(f"scene domain study: {time.perf_counter() - t0:.1f} s")
    return result
