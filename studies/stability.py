"""Numerical stability study: stiff and degenerate fields, extreme geometry and spectra, storage, bad files.

Each ``*_cases`` function measures one group and returns :class:`Case` records: the
expectation in words, what was measured in words, and the measured numbers. Nothing
here judges a case: ``tests/test_stability.py`` asserts every expectation on the numbers
against facts that do not come from this code (docs/MODEL.md's oracles, Method BR, the
grating equation, float16's range), and ``studies/full_report.py`` shows the cases as
the report's stability section (:func:`report_lines`, :func:`write_csv`).

Groups: stiff height fields (Method M's node growth and its error bound, Method B's
cancellation and divergence), extreme geometry, laser lines, degenerate fields (a
mirror, a spike, 16², non-square, a 4096² field's memory), storage precision, bad files.
This study runs subprocesses and writes files, so it is not part of the extension.
Phases are ``4π Δh / λmin`` in radians, lengths in µm, errors relative to the peak Y.
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import tempfile
import textwrap
import warnings
from dataclasses import dataclass, field as dc_field
from pathlib import Path

import numpy as np

from precompute.chebyshev import ConvergenceWarning, bake_chebyshev, reachable_w_range
from precompute.error_metrics import texel_centre_reference_xyz
from precompute.errorbound import estimate_error_by_L
from precompute.heightfield import HeightField, HeightFieldError
from precompute.procedural import finger_nanostructure, random_field, sinusoidal_grating
from precompute.readers import load_heightfield
from precompute.reference import reference_xyz, spectrum_sq
from precompute.spectra import WAVELENGTH_MIN_NM, spectral_weights
from precompute.storage import apply_plan, plan_storage
from precompute.tablefile import ATTRIBUTE, FORMAT_VERSION, TableFileError, channel_name, load_tables, save_tables
from precompute.tables import Tables
from precompute.taylor import bake_taylor
from precompute.texgrid import TexelGrid

LAMBDA_MIN_UM = WAVELENGTH_MIN_NM / 1e3
STIFF_PHASES = (1.0, 3.0, 10.0, 30.0, 100.0)
LASER_LINES_NM = (532.0, 380.0, 780.0)
ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Case:
    """One measured case: ``expected`` and ``measured`` in words, ``numbers`` what was measured."""

    group: str
    name: str
    expected: str
    measured: str
    numbers: dict = dc_field(default_factory=dict)


def write_laser_csv(path: Path, nm: float) -> Path:
    """An illuminant CSV holding one line at ``nm`` nanometres."""
    path.write_text(f"wavelength_nm,value\n{nm:g},1\n")
    return path


def _max_error_at_texels(tables, L: int, reference: np.ndarray, w_values) -> float:
    """max over texel centres and ``w_values`` of |series − BR| in Y (absolute, RU without the factor)."""
    return max(float(np.abs(tables.texel_centre_series(L, w)[..., 1] - reference[k][..., 1]).max())
               for k, w in enumerate(w_values))


# --------------------------------------------------------------------------
# Stiff height fields
# --------------------------------------------------------------------------

def stiff_field(phase_rad: float, size: int = 48, seed: int = 0) -> HeightField:
    """A random field scaled so that its largest phase 4π Δh / λmin is ``phase_rad``."""
    base = random_field(size, 0.1, 0.4, 1.0, seed=seed)
    dh = phase_rad * LAMBDA_MIN_UM / (4.0 * math.pi)
    return HeightField(base.heights_um / base.height_range_um * dh, 0.1, f"stiff random field, phase {phase_rad:g} rad")


def stiff_cases(phases=STIFF_PHASES, size: int = 48, half_count: int = 10, max_L: int = 8,
                tol: float = 1e-6, taylor_L: int = 25) -> list[Case]:
    """Method M's nodes, sample error and L-table bound, and Method B's error and flags, against the phase.

    Errors are max |Y − BR| over the texel centres at w = −2, −1.3, −0.6, relative to the peak sample.
    """
    cases = []
    grid = TexelGrid(half_count)
    w_check = (-2.0, -1.3, -0.6)
    weights = spectral_weights("E")
    for phase in phases:
        f = stiff_field(phase, size)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            tm = bake_chebyshev(f, max_L, grid, "E", tol=tol)
        warned = any(issubclass(c.category, ConvergenceWarning) for c in caught)
        meta = tm.meta
        ref = texel_centre_reference_xyz(f, grid, w_check, weights)
        peak = max(meta["peak_Y"], 1e-300)
        m_err = _max_error_at_texels(tm, max_L, ref, w_check) / peak
        bound = estimate_error_by_L(tm)[-1]
        cases.append(Case(
            "stiff", f"Method M, phase {phase:g} rad",
            "node count grows with the phase; sample error ≤ tol or a ConvergenceWarning; the L-table bound "
            "is at least the error measured against BR, and says which phases L tables cannot serve",
            f"{meta['node_count']} nodes (attempts {[a[0] for a in meta['node_attempts']]}), sample error "
            f"{meta['sample_error']:.1e}{' (ConvergenceWarning)' if warned else ''}; L={max_L} bound {bound:.1e}, "
            f"measured {m_err:.1e}",
            dict(phase=phase, node_count=meta["node_count"], attempts=[a[0] for a in meta["node_attempts"]],
                 sample_error=meta["sample_error"], tol=tol, warned=warned, bound=bound, measured=m_err)))
        tb = bake_taylor(f, taylor_L, grid, "E")
        d64 = float(tb.meta["digits_lost"])
        plan = plan_storage(tb, "float")
        b_err = _max_error_at_texels(tb, taylor_L, ref, w_check) / peak
        cases.append(Case(
            "stiff", f"Method B L={taylor_L}, phase {phase:g} rad",
            "cancellation measured (taylor.digits_lost in float64, plan_storage's float32 digits); B is accurate "
            "or refused by plan_storage, never silently wrong",
            f"digits lost float64 {d64:.1f}, float32 evaluation {plan.digits_lost_float32:.1f}; error vs BR at texels "
            f"{b_err:.1e}; storage plan: {'ok' if plan.ok else 'refused: ' + (plan.reason or '')[:90]}",
            dict(phase=phase, digits_lost64=d64, digits_lost32=plan.digits_lost_float32, error=b_err,
                 plan_ok=plan.ok)))
    return cases


# --------------------------------------------------------------------------
# Extreme geometry
# --------------------------------------------------------------------------

def extreme_direction_pairs() -> tuple[np.ndarray, np.ndarray]:
    """Grazing, exactly horizontal, below the horizon, opposite, |u| → 2 and non-unit directions."""
    eps = [0.0, 1e-12, 1e-6, 1e-4, 1e-2]
    dirs = [np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0]), np.array([0.6, 0.0, -0.8]),
            np.array([0.0, 1.0, 0.0]), np.array([-1.0, 0.0, 0.0])]
    for e in eps:
        dirs += [np.array([math.sqrt(1 - e * e), 0.0, e]), np.array([0.0, -math.sqrt(1 - e * e), e]),
                 np.array([math.sqrt(0.5 * (1 - e * e)), math.sqrt(0.5 * (1 - e * e)), e])]
    dirs += [np.array([1.3, 0.0, 0.2]), np.array([0.0, 1.5, 0.05]), np.array([0.0, 0.0, 0.0])]  # non-unit
    d = np.array(dirs)
    wi = np.repeat(d, len(d), axis=0)
    wv = np.tile(d, (len(d), 1))
    rng = np.random.default_rng(3)
    z = 10.0 ** rng.uniform(-14, -1, 400) * rng.choice([-1, 1], 400)
    phi = rng.uniform(0, 2 * math.pi, 400)
    r = np.sqrt(np.clip(1 - z * z, 0, None))
    g = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)
    return np.concatenate([wi, g, g[::-1]]), np.concatenate([wv, g[::-1], -g * [1, 1, -1]])


def geometry_cases(size: int = 32, half_count: int = 8) -> list[Case]:
    """BR, Method M (paper, reachable, scene domains) and Method B on :func:`extreme_direction_pairs`.

    Evaluated with NumPy raising on every floating-point error; numbers: non-finite count,
    minimum, and the largest value where n·ωi ≤ 0 or n·ωv ≤ 0.
    """
    f = finger_nanostructure(size, 0.1, ridge_spacing_um=0.8, height_um=0.3)
    grid = TexelGrid(half_count)
    wi, wv = extreme_direction_pairs()
    below = (wi[:, 2] <= 0) | (wv[:, 2] <= 0)
    rng = np.random.default_rng(1)
    scene_range = reachable_w_range(grid) * rng.uniform(0.3, 1.0, (grid.size, grid.size, 1))
    scene_range[..., 1] = scene_range[..., 0] * rng.uniform(0.0, 0.5, (grid.size, grid.size))
    tables = {
        "M paper": bake_chebyshev(f, 4, grid, domain="paper"),
        "M reachable": bake_chebyshev(f, 4, grid, domain="reachable"),
        "M scene": bake_chebyshev(f, 4, grid, domain="scene", w_range=scene_range),
        "B L=9": bake_taylor(f, 9, grid),
    }
    evaluators = {"BR": lambda: reference_xyz(f.heights_um, f.pixel_size_um, wi, wv, spectral_weights("E"))}
    for name, t in tables.items():
        evaluators[name] = lambda t=t: t.evaluate(wi, wv)
    cases = []
    for name, evaluate in evaluators.items():
        with np.errstate(all="raise"):
            try:
                xyz, fp_error = evaluate(), None
            except FloatingPointError as exc:  # a division by zero or overflow inside counts too
                xyz, fp_error = np.full((len(wi), 3), np.nan), str(exc)
        numbers = dict(pairs=len(wi), fp_error=fp_error, nonfinite=int(np.count_nonzero(~np.isfinite(xyz))),
                       min=float(np.nanmin(xyz)) if np.isfinite(xyz).any() else float("nan"),
                       max_below_horizon=float(np.nanmax(np.abs(xyz[below]))) if below.any() else 0.0)
        cases.append(Case("geometry", name, "finite, ≥ 0 for every pair; exactly 0 below the horizon",
                          f"{len(wi)} pairs (grazing to 1e-14, z = 0, below, opposite, |u| → 2, non-unit): "
                          f"{numbers['nonfinite']} non-finite values, minimum {numbers['min']:.3g}, largest below "
                          f"the horizon {numbers['max_below_horizon']:.3g}"
                          + (f"; floating-point error: {fp_error}" if fp_error else ""), numbers))
    edge = tables["M paper"].series(np.array([2.0, 2.5, -7.0]), np.array([0.0, 0.0, 9.0]),
                                    np.array([-1.0, -1.0, -1.0]))
    difference = float(np.abs(edge[0] - edge[1]).max())
    cases.append(Case("geometry", "lookups beyond |u| = 2", "clamp to the edge texel",
                      f"|series(u = 2.5) − series(u = 2)| = {difference:.1e}; "
                      f"{int(np.count_nonzero(~np.isfinite(edge)))} non-finite values at u = 2, 2.5, (−7, 9)",
                      dict(edge_difference=difference, nonfinite=int(np.count_nonzero(~np.isfinite(edge))))))
    return cases


# --------------------------------------------------------------------------
# Laser lines
# --------------------------------------------------------------------------

def order_peak_u(field, wavelength_um: float, order: int, period_um: float, illuminant: str, axis: int = 0) -> float:
    """BR's peak position near the grating order ``order`` at normal incidence (parabolic refinement)."""
    weights = spectral_weights(illuminant)
    centre = -order * wavelength_um / period_um
    width = wavelength_um / (2 * math.pi * min(field.size_um) / 4.0)
    q = centre + np.linspace(-1.5 * width, 1.5 * width, 121)
    w = -(1.0 + np.sqrt(np.clip(1.0 - q * q, 0, None)))
    zeros = np.zeros_like(q)
    u, v = (q, zeros) if axis == 0 else (zeros, q)
    y = spectrum_sq(field.heights_um, field.pixel_size_um, u, v, w, weights.wavelengths_um) @ weights.weights[:, 1]
    k = int(np.clip(np.argmax(y), 1, len(q) - 2))
    a, b, c = np.log(np.maximum(y[k - 1 : k + 2], 1e-300))
    step = q[1] - q[0]
    denom = a - 2 * b + c
    return float(q[k] + (0.5 * step * (a - c) / denom if denom != 0 else 0.0))


def spectra_cases(tmpdir: Path, lines_nm=LASER_LINES_NM) -> list[Case]:
    """Single laser lines: wavelengths used, grating order positions, a mirror's Y, the bake's nodes."""
    cases = []
    periods = 8
    grating = sinusoidal_grating(256, 0.05, periods=periods, amplitude_um=0.05)
    d = grating.size_um[0] / periods
    mirror = HeightField(np.full((64, 64), 0.3), 0.5, "constant")
    for nm in lines_nm:
        csv_path = write_laser_csv(Path(tmpdir) / f"laser_{nm:g}.csv", nm)
        weights = spectral_weights(str(csv_path))
        used_nm = [float(x) * 1e3 for x in weights.wavelengths_um]
        lam = weights.wavelengths_um[0]
        peaks = {n: order_peak_u(grating, lam, n, d, str(csv_path)) for n in (1, 2, 3) if n * lam / d < 0.95}
        y_mirror = float(reference_xyz(mirror.heights_um, mirror.pixel_size_um, np.array([0, 0, 1.0]),
                                       np.array([0, 0, 1.0]), weights)[1])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            t = bake_chebyshev(grating, 2, TexelGrid(6), str(csv_path))
        warned = any(issubclass(c.category, ConvergenceWarning) for c in caught)
        cases.append(Case(
            "spectra", f"laser line {nm:g} nm",
            "one wavelength, the line's own (BR and the bake); orders at u = −nλ/d; a mirror gives Y = 1; "
            "Method M converges with a few nodes",
            f"{len(used_nm)} wavelength(s) used ({', '.join(f'{x:g}' for x in used_nm)} nm); orders n={list(peaks)} "
            f"at {', '.join(f'{p:.4f}' for p in peaks.values())} (d = {d:g} µm); mirror Y = {y_mirror:.6f}; "
            f"bake: {t.meta['wavelengths_used']} wavelength(s), {t.meta['node_count']} nodes"
            f"{', ConvergenceWarning' if warned else ''}",
            dict(nm=nm, used_nm=used_nm, period_um=d, peaks=peaks, y_mirror=y_mirror,
                 bake_wavelengths=t.meta["wavelengths_used"], node_count=t.meta["node_count"], warned=warned,
                 nonfinite=int(np.count_nonzero(~np.isfinite(t.images))))))
    return cases


# --------------------------------------------------------------------------
# Degenerate fields
# --------------------------------------------------------------------------

def degenerate_cases(tmpdir: Path) -> list[Case]:
    """A constant field, a single-pixel spike, a 16² field and a non-square crossed grating."""
    cases = []
    weights = spectral_weights("E")
    n = np.array([0.0, 0.0, 1.0])
    # Constant field: a mirror.
    mirror = HeightField(np.full((64, 64), 0.7), 0.5, "constant 0.7 µm")
    theta_deg = [0.0, 5.0, 10.0, 30.0, 60.0]
    theta = np.radians(theta_deg)
    wv = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1)
    y = reference_xyz(mirror.heights_um, mirror.pixel_size_um, n, wv, weights)[:, 1]
    tm = bake_chebyshev(mirror, 3, TexelGrid(20))
    tb = bake_taylor(mirror, 3, TexelGrid(20))
    ym = tm.evaluate(np.tile(n, (5, 1)), wv)[:, 1]
    yb = tb.evaluate(np.tile(n, (5, 1)), wv)[:, 1]
    cases.append(Case("degenerate", "constant field (mirror)", "Y = 1 at the specular peak, nothing elsewhere",
                      f"BR Y at θv = {', '.join(f'{t:g}' for t in theta_deg)}°: {', '.join(f'{v:.2g}' for v in y)}; "
                      f"M {ym[0]:.6f}, B {yb[0]:.6f} at the peak, M ≤ {ym[2:].max():.1e} from 10°",
                      dict(theta_deg=theta_deg, br_y=[float(v) for v in y], m_y=[float(v) for v in ym],
                           b_y=[float(v) for v in yb])))
    # Single-pixel spike.
    h = np.zeros((64, 64))
    h[20, 30] = 0.2
    spike = HeightField(h, 0.1, "single-pixel spike")
    grid = TexelGrid(10)
    tm = bake_chebyshev(spike, 6, grid)
    ws = (-2.0, -1.0)
    ref = texel_centre_reference_xyz(spike, grid, ws, weights)
    err = max(float(np.abs(tm.texel_centre_series(6, w) - ref[k]).max()) for k, w in enumerate(ws))
    y0 = float(ref[0][grid.half_count, grid.half_count, 1])
    cases.append(Case("degenerate", "single-pixel spike", "finite; specular ≈ 1 minus the spike's share; M = BR",
                      f"specular Y {y0:.6f}; max |M − BR| at texels {err:.1e}",
                      dict(specular_y=y0, error=err, reference_min=float(ref.min()),
                           nonfinite=int(np.count_nonzero(~np.isfinite(tm.images))), pixels=h.size)))
    # 16 × 16.
    tiny = sinusoidal_grating(16, 0.1, periods=2, amplitude_um=0.1)
    tm = bake_chebyshev(tiny, 8, TexelGrid(8))
    tb = bake_taylor(tiny, 25, TexelGrid(8))
    ref = texel_centre_reference_xyz(tiny, TexelGrid(8), (-1.5,), weights)[0]
    em = float(np.abs(tm.texel_centre_series(8, -1.5) - ref).max())
    eb = float(np.abs(tb.texel_centre_series(25, -1.5) - ref).max())
    cases.append(Case("degenerate", "16 × 16 field", "bakes; M (L=8) and B (L=25) match BR at texel centres",
                      f"max |M − BR| {em:.1e}, |B − BR| {eb:.1e} (Y = 1 at the peak)",
                      dict(error_m=em, error_b=eb,
                           nonfinite=int(np.count_nonzero(~np.isfinite(tm.images)))
                           + int(np.count_nonzero(~np.isfinite(tb.images))))))
    # Non-square 48 × 32 with gratings along x and y: orders at −λ/dx and −λ/dy.
    lam_um = 0.53
    laser = write_laser_csv(Path(tmpdir) / "laser_530.csv", lam_um * 1e3)
    ny, nx, dx = 32, 48, 0.25
    x = (np.arange(nx) - nx / 2) * dx
    yy = (np.arange(ny) - ny / 2) * dx
    px, py = nx * dx / 4, ny * dx / 4  # 3 µm and 2 µm, four periods each
    hh = 0.04 * np.sin(2 * np.pi * x / px)[None, :] + 0.04 * np.sin(2 * np.pi * yy / py)[:, None]
    rect = HeightField(hh, dx, "48 × 32 crossed grating")
    ux = order_peak_u(rect, lam_um, 1, px, str(laser), axis=0)
    vy = order_peak_u(rect, lam_um, 1, py, str(laser), axis=1)
    cases.append(Case("degenerate", "non-square 48 × 32",
                      f"first orders at u = −λ/dx and v = −λ/dy (λ = {lam_um * 1e3:g} nm, dx = {px:g}, dy = {py:g} µm)",
                      f"u peak {ux:.4f}, v peak {vy:.4f}",
                      dict(wavelength_um=lam_um, period_x_um=px, period_y_um=py, u=ux, v=vy)))
    return cases


LARGE_FIELD_SCRIPT = textwrap.dedent("""
    import json, resource, sys, time, warnings
    import numpy as np
    sys.path.insert(0, {root!r})
    from precompute.procedural import sinusoidal_grating
    from precompute.chebyshev import bake_chebyshev
    from precompute.texgrid import TexelGrid
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    field = sinusoidal_grating({size}, 0.05, periods={size} // 32, amplitude_um=0.05)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tables = bake_chebyshev(field, 2, TexelGrid(2), {illuminant!r})
    # VmHWM belongs to this process's own address space; ru_maxrss on Linux can carry the
    # parent's peak across fork + exec, so it is only the fall-back.
    try:
        hwm = [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:")][0]
    except (OSError, IndexError, ValueError):
        hwm = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps(dict(seconds=time.perf_counter() - t0, rss_kib=hwm,
                          rss_before_kib=before, nodes=tables.meta["node_count"],
                          finite=bool(np.isfinite(tables.images).all()))))
""")


def large_field_case(size: int = 4096, tmpdir: Path | None = None) -> list[Case]:
    """A size² field baked at a 5² grid for one wavelength in a subprocess: its peak RSS (VmHWM)."""
    tmp = Path(tempfile.mkdtemp() if tmpdir is None else tmpdir)
    laser = write_laser_csv(tmp / "laser_530.csv", 530.0)
    script = LARGE_FIELD_SCRIPT.format(root=str(ROOT), size=size, illuminant=str(laser))
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    name = f"{size} × {size} field, 5² grid, one wavelength"
    expected = "the engine streams κ stacks under its memory budget: peak RSS < 1.5 GB"
    if proc.returncode != 0:
        return [Case("degenerate", name, expected, f"subprocess failed: {proc.stderr[-300:]}",
                     dict(returncode=proc.returncode))]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    rss = out["rss_kib"] * 1024.0
    return [Case("degenerate", name, expected,
                 f"peak RSS {rss / 1e9:.2f} GB ({out['nodes']} nodes, {out['seconds']:.1f} s; the field itself is "
                 f"{size * size * 8 / 1e9:.2f} GB in float64)",
                 dict(returncode=0, rss_bytes=rss, seconds=out["seconds"], finite=out["finite"]))]


# --------------------------------------------------------------------------
# Storage precision
# --------------------------------------------------------------------------

def storage_cases() -> list[Case]:
    """float16 plans: Method M's round trip, values beyond float16's range, Method B on stiff fields."""
    cases = []
    f = finger_nanostructure(48, 0.1, ridge_spacing_um=0.8, height_um=0.3)
    tm = bake_chebyshev(f, 6, TexelGrid(25))
    plan = plan_storage(tm, "half")
    stored = apply_plan(tm, plan)
    rng = np.random.default_rng(0)
    z = rng.uniform(0.2, 1.0, (2000, 2))
    phi = rng.uniform(0, 2 * np.pi, (2000, 2))
    r = np.sqrt(1 - z**2)
    wi = np.stack([r[:, 0] * np.cos(phi[:, 0]), r[:, 0] * np.sin(phi[:, 0]), z[:, 0]], -1)
    wv = np.stack([r[:, 1] * np.cos(phi[:, 1]), r[:, 1] * np.sin(phi[:, 1]), z[:, 1]], -1)
    a, b = tm.evaluate(wi, wv), stored.evaluate(wi, wv)
    scale = max(float(np.percentile(a[:, 1], 99.5)), 1e-300)
    err = float((np.linalg.norm(a - b, axis=-1) / np.maximum(np.linalg.norm(a, axis=-1), scale)).max())
    sub_unit = max(t.nonzero_fraction_subnormal_at_unit for t in plan.tables)
    sub_plan = max(t.nonzero_fraction_subnormal for t in plan.tables)
    cases.append(Case("storage", "Method M float16 round trip",
                      "plan keeps float16 with per-table scales; evaluated error small",
                      f"plan {plan.precision}, round-trip error {plan.error_half:.1e} (texels), {err:.1e} on 2000 "
                      f"pairs (of max(|XYZ|, p99.5 Y)); subnormal share of non-zero values {sub_unit:.0%} at [−1, 1] "
                      f"storage, {sub_plan:.1e} with the planned scales",
                      dict(plan_ok=plan.ok, precision=plan.precision, error_half=plan.error_half, error_pairs=err,
                           subnormal_at_unit=sub_unit, subnormal_planned=sub_plan)))
    big = Tables(tm.method, tm.images * 1e6, tm.scales / 1e6, tm.grid, tm.domain, tm.w_range, tm.meta)
    plan = plan_storage(big, "half")
    stored_max = float(np.abs(apply_plan(big, plan).images).max()) if plan.ok else float("nan")
    cases.append(Case("storage", "values beyond float16's range", "detected and re-scaled per table",
                      f"stored max {float(np.abs(big.images).max()):.2g}; plan {plan.precision} with multipliers "
                      f"{plan.multipliers.min():.2g}…{plan.multipliers.max():.2g}, stored max after {stored_max:.3g}",
                      dict(plan_ok=plan.ok, precision=plan.precision, max_before=float(np.abs(big.images).max()),
                           max_after=stored_max)))
    for phase in (30.0, 100.0):
        tb = bake_taylor(stiff_field(phase), 25 if phase < 50 else 67, TexelGrid(8))
        plan = plan_storage(tb, "half")
        cases.append(Case("storage", f"Method B, stiff field ({phase:g} rad)", "refused: cannot be stored usefully",
                          f"max scale {tb.scales.max():.2g}; plan ok={plan.ok}: {plan.reason}",
                          dict(phase=phase, plan_ok=plan.ok, max_scale=float(tb.scales.max()))))
    return cases


# --------------------------------------------------------------------------
# Bad files
# --------------------------------------------------------------------------

def _bad_heightfield_files(tmp: Path) -> dict[str, Path]:
    """NaN, Inf, 3-D, 8 × 8, truncated and mislabelled height-field files."""
    from PIL import Image

    good = np.random.default_rng(0).uniform(0, 0.2, (32, 32))
    bad = {}
    for name, file, values in (("NaN height", "nan.npy", (3, 4, np.nan)), ("Inf height", "inf.npy", (5, 5, np.inf))):
        a = good.copy()
        a[values[0], values[1]] = values[2]
        np.save(tmp / file, a)
        bad[name] = tmp / file
    np.save(tmp / "cube.npy", np.zeros((4, 32, 32)))
    bad["3-D array"] = tmp / "cube.npy"
    np.save(tmp / "small.npy", np.zeros((8, 8)))
    bad["8 × 8 array"] = tmp / "small.npy"
    np.save(tmp / "good.npy", good)
    raw = (tmp / "good.npy").read_bytes()
    (tmp / "truncated.npy").write_bytes(raw[: len(raw) // 3])
    bad["truncated .npy"] = tmp / "truncated.npy"
    Image.fromarray(np.round(good / 0.2 * 255).astype(np.uint8)).save(tmp / "good.png")
    raw = (tmp / "good.png").read_bytes()
    (tmp / "truncated.png").write_bytes(raw[: len(raw) // 2])
    bad["truncated .png"] = tmp / "truncated.png"
    (tmp / "text.png").write_text("not a png")
    bad["text named .png"] = tmp / "text.png"
    return bad


def bad_file_cases(tmpdir: Path) -> list[Case]:
    """Bad height-field and table files through the library and ``python -m precompute bake``."""
    tmp = Path(tmpdir)
    cases = []
    for name, path in _bad_heightfield_files(tmp).items():
        try:
            load_heightfield(path, pixel_size_um=0.1, height_um=0.3 if path.suffix == ".png" else None)
            message = None
        except HeightFieldError as exc:
            message = str(exc)
        cases.append(Case("bad files", f"height field: {name}", "HeightFieldError naming the file",
                          "accepted" if message is None else message[:110], dict(path=str(path), error=message)))
        out = tmp / f"out_{path.stem}.exr"
        proc = subprocess.run([sys.executable, "-m", "precompute", "--quiet", "bake", str(path), "--pixel-size-um",
                               "0.1", "--height-um", "0.3", "--resolution", "5", "--max-L", "1", "--out", str(out)],
                              capture_output=True, text=True, cwd=str(ROOT), timeout=120)
        written = sorted(p.name for p in tmp.glob(f"out_{path.stem}*"))
        last = proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else ""
        cases.append(Case("bad files", f"`python -m precompute bake` on {name}",
                          "exit code ≠ 0, a message on stderr naming the file, no output file",
                          f"exit {proc.returncode}, stderr: {last[:90] or '(none)'}; "
                          f"files written: {written or 'none'}",
                          dict(path=str(path), returncode=proc.returncode, stderr=proc.stderr, written=written)))
    cases += _bad_table_cases(tmp)
    return cases


def _bad_table_cases(tmp: Path) -> list[Case]:
    field = sinusoidal_grating(32, 0.1, periods=4, amplitude_um=0.05)
    tables = bake_chebyshev(field, 2, TexelGrid(4))
    raw = save_tables(tables, tmp / "good.exr").read_bytes()
    (tmp / "truncated.exr").write_bytes(raw[: len(raw) // 2])
    _write_mismatched_exr(tables, tmp / "shape.exr")
    cases = []
    for name, p in (("truncated .exr", tmp / "truncated.exr"), ("channels of the wrong shape", tmp / "shape.exr")):
        try:
            load_tables(p)
            message = None
        except TableFileError as exc:
            message = str(exc)
        cases.append(Case("bad files", f"tables: {name}", "TableFileError naming the file",
                          "accepted" if message is None else message[:110], dict(path=str(p), error=message)))
    nan_images = tables.images.copy()
    nan_images.flat[7] = np.nan
    nan_tables = Tables(tables.method, nan_images, tables.scales, tables.grid, tables.domain, None, tables.meta)
    try:
        save_tables(nan_tables, tmp / "nan.exr")
        error = None
    except (TableFileError, ValueError) as exc:
        error = f"{type(exc).__name__}: {exc}"
    written = sorted(p.name for p in tmp.glob("nan*.exr*"))
    cases.append(Case("bad files", "save_tables with NaN", "refuses to write NaN tables (nothing written)",
                      f"{'refused: ' + error[:90] if error else 'written'}; files: {written or 'none'}",
                      dict(error=error, written=written)))
    try:
        save_tables(tables, tmp / "no_such_dir" / "x.exr")
        error = None
    except (OSError, RuntimeError, TableFileError, ValueError) as exc:  # OpenEXR raises RuntimeError
        error = f"{type(exc).__name__}: {exc}"
    left = (tmp / "no_such_dir").exists()
    cases.append(Case("bad files", "save into a missing folder", "an error, no partial file",
                      f"{'error: ' + error[:90] if error else 'no error'}; folder created: {left}",
                      dict(error=error, folder_created=left)))
    return cases


def _write_mismatched_exr(tables, path: Path) -> None:
    """A table file whose metadata claims a larger grid than its channels hold."""
    import OpenEXR

    channels = {channel_name(m, c): np.ascontiguousarray(tables.images[m, :, :, k], np.float32)
                for m in range(tables.count) for k, c in enumerate("XYZ")}
    description = {"format_version": FORMAT_VERSION, "method": tables.method, "L": tables.count,
                   "grid_half_count": tables.grid.half_count + 3, "grid_exponent": tables.grid.exponent,
                   "grid_extent": 2.0, "domain": "paper", "scales": [float(s) for s in tables.scales], "meta": {}}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              ATTRIBUTE: json.dumps(description)}
    OpenEXR.File(header, channels).write(str(path))


# --------------------------------------------------------------------------
# All cases, as a report section
# --------------------------------------------------------------------------

def run_all(large_field_size: int | None = 4096) -> list[Case]:
    """Every case; ``large_field_size`` None skips the memory case of a large field."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cases = stiff_cases()
            cases += geometry_cases()
            cases += spectra_cases(tmp)
            cases += degenerate_cases(tmp)
            if large_field_size:
                cases += large_field_case(large_field_size, tmpdir=tmp)
            cases += storage_cases()
            cases += bad_file_cases(tmp)
    return cases


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def report_lines(cases: list[Case]) -> list[str]:
    """The report's "Stability" section: one table row per case."""
    out = ["## Stability", "",
           "Each case states what must happen and what was measured (`studies/stability.py`); "
           "`tests/test_stability.py` asserts every expectation on the measured numbers.", "",
           "| group | case | expected | measured |", "|---|---|---|---|"]
    out += [f"| {c.group} | {_cell(c.name)} | {_cell(c.expected)} | {_cell(c.measured)} |" for c in cases]
    out.append("")
    return out


def write_csv(cases: list[Case], path: Path) -> None:
    """``stability.csv``: group, case, expected, measured and the numbers as JSON."""
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["group", "case", "expected", "measured", "numbers"])
        for c in cases:
            writer.writerow([c.group, c.name, c.expected, c.measured, json.dumps(c.numbers, default=float)])
