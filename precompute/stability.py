"""Numerical stability cases (issue 5): each states its expected behaviour and checks it.

Every case function returns a list of :class:`Case` (group, name, expected,
measured, passed, numbers); :func:`run_all` runs them all, :func:`report_lines`
renders a Markdown section and :func:`write_csv` a CSV. ``tests/test_stability.py``
asserts on the same functions, so the report and the tests cannot disagree.

Groups: stiff height fields (Method M's node growth and convergence flag, Method
B's cancellation), extreme geometry, extreme spectra, degenerate fields, storage
precision, bad files.
"""
from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import textwrap
import warnings
from dataclasses import dataclass, field as dc_field
from pathlib import Path

import numpy as np

from .texgrid import TexelGrid

LAMBDA_MIN_UM = 0.38
STIFF_PHASES = (1.0, 3.0, 10.0, 30.0, 100.0)
#: Tolerance on a grating order's position in u (a 2 % of the peak width; 530 vs 532 nm moves order 2 by 3e-3).
ORDER_TOL_U = 1.5e-3
ROOT = Path(__file__).resolve().parents[1]


@dataclass
class Case:
    group: str
    name: str
    expected: str
    measured: str
    passed: bool
    numbers: dict = dc_field(default_factory=dict)


def _field(heights, dx, source):
    from .heightfield import HeightField

    return HeightField(np.asarray(heights, dtype=np.float64), dx, source)


def _write_laser(path: Path, nm: float) -> Path:
    path.write_text(f"wavelength_nm,value\n{nm:g},1\n")
    return path


def texel_centre_reference(field, grid: TexelGrid, w_values, illuminant="E") -> np.ndarray:
    """BR's spectrally integrated XYZ (no factor) at every texel centre and each w: (W, G, G, 3)."""
    from .reference import spectrum_sq
    from .spectra import spectral_weights

    weights = spectral_weights(illuminant)
    g = grid.samples()
    u, v = np.meshgrid(g, g)  # rows along v
    out = []
    for w in w_values:
        s2 = spectrum_sq(field.heights_um, field.pixel_size_um, u.ravel(), v.ravel(), np.full(u.size, float(w)),
                         weights.wavelengths_um)
        out.append((s2 @ weights.weights).reshape(grid.size, grid.size, 3))
    return np.stack(out)


# --------------------------------------------------------------------------
# Stiff height fields
# --------------------------------------------------------------------------

def stiff_field(phase_rad: float, size: int = 48, seed: int = 0):
    """A random field scaled so that its maximum phase 4π Δh / λmin is ``phase_rad``."""
    from .heightfield import random_field

    base = random_field(size, 0.1, 0.4, 1.0, seed=seed)
    dh = phase_rad * LAMBDA_MIN_UM / (4.0 * math.pi)
    return _field(base.heights_um / base.height_range_um * dh, 0.1, f"stiff random field, phase {phase_rad:g} rad")


def stiff_cases(phases=STIFF_PHASES, size: int = 48, grid: TexelGrid = TexelGrid(10), max_L: int = 8,
                tol: float = 1e-6, taylor_L: int = 25, L_tolerance: float = 1e-3) -> list[Case]:
    """Method M raises its nodes with the phase and flags what L tables cannot reach; B's cancellation is caught."""
    from .chebyshev import ConvergenceWarning, bake_chebyshev
    from .report import estimate_error_by_L
    from .storage import plan_storage
    from .taylor import bake_taylor

    cases, nodes_seen = [], []
    w_check = (-2.0, -1.3, -0.6)
    for phase in phases:
        f = stiff_field(phase, size)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            tm = bake_chebyshev(f, max_L, grid, "E", tol=tol)
        warned = any(issubclass(c.category, ConvergenceWarning) for c in caught)
        meta = tm.meta
        ref = texel_centre_reference(f, grid, w_check)
        peak = max(meta["peak_Y"], 1e-300)
        m_err = max(float(np.abs(tm.texel_centre_series(max_L, w)[..., 1] - ref[k][..., 1]).max()) / peak
                    for k, w in enumerate(w_check))
        estimate = estimate_error_by_L(tm)[-1]
        reaches = estimate <= L_tolerance
        nodes_seen.append(meta["node_count"])
        monotone = nodes_seen == sorted(nodes_seen)
        converged = meta["sample_error"] <= tol
        ok = monotone and (converged or warned) and (reaches or m_err > L_tolerance * 0.1) and m_err <= estimate * 1.5 + 1e-6
        cases.append(Case(
            "stiff", f"Method M, phase {phase:g} rad",
            "node count grows with the phase; sample error ≤ tol or ConvergenceWarning; the L-table bound says "
            "whether L tables reach the tolerance, and bounds the measured error",
            f"{meta['node_count']} nodes (attempts {[a[0] for a in meta['node_attempts']]}), sample error "
            f"{meta['sample_error']:.1e}{' (ConvergenceWarning)' if warned else ''}; L={max_L} bound {estimate:.1e}, "
            f"measured {m_err:.1e} → {'reaches' if reaches else 'flags: cannot reach'} {L_tolerance:g}",
            bool(ok),
            dict(phase=phase, node_count=meta["node_count"], attempts=len(meta["node_attempts"]),
                 sample_error=meta["sample_error"], warned=warned, bound=estimate, measured=m_err, reaches=reaches)))
        tb = bake_taylor(f, taylor_L, grid, "E")
        d64 = float(tb.meta["digits_lost"])
        plan = plan_storage(tb, "float")
        b_err = max(float(np.abs(tb.texel_centre_series(taylor_L, w)[..., 1] - ref[k][..., 1]).max()) / peak
                    for k, w in enumerate(w_check))
        detected = (not plan.ok) or d64 >= 3.0
        ok = b_err <= 1e-2 or detected  # B is either accurate or the failure is reported
        cases.append(Case(
            "stiff", f"Method B L={taylor_L}, phase {phase:g} rad",
            "cancellation measured (taylor.digits_lost in float64, plan_storage's float32 digits); B is accurate "
            "or flagged, never silently wrong",
            f"digits lost float64 {d64:.1f}, float32 evaluation {plan.digits_lost_float32:.1f}; error vs BR at texels "
            f"{b_err:.1e}; storage plan: {'ok' if plan.ok else 'refused: ' + (plan.reason or '')[:90]}",
            bool(ok), dict(phase=phase, digits_lost64=d64, digits_lost32=plan.digits_lost_float32, error=b_err,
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


def geometry_cases(size: int = 32, grid: TexelGrid = TexelGrid(8)) -> list[Case]:
    """Finite, non-negative output everywhere; zero below the horizon (both methods, all domains)."""
    from .chebyshev import bake_chebyshev, reachable_w_range
    from .heightfield import finger_nanostructure
    from .reference import reference_xyz
    from .spectra import spectral_weights
    from .taylor import bake_taylor

    f = finger_nanostructure(size, 0.1, ridge_spacing_um=0.8, height_um=0.3)
    wi, wv = extreme_direction_pairs()
    below = (wi[:, 2] <= 0) | (wv[:, 2] <= 0)
    rng = np.random.default_rng(1)
    scene_range = reachable_w_range(grid) * rng.uniform(0.3, 1.0, (grid.size, grid.size, 1))
    scene_range[..., 1] = scene_range[..., 0] * rng.uniform(0.0, 0.5, (grid.size, grid.size))
    evaluators = {"BR": lambda: reference_xyz(f.heights_um, f.pixel_size_um, wi, wv, spectral_weights("E"))}
    tables = {
        "M paper": bake_chebyshev(f, 4, grid, domain="paper"),
        "M reachable": bake_chebyshev(f, 4, grid, domain="reachable"),
        "M scene": bake_chebyshev(f, 4, grid, domain="scene", w_range=scene_range),
        "B L=9": bake_taylor(f, 9, grid),
    }
    for name, t in tables.items():
        evaluators[name] = lambda t=t: t.evaluate(wi, wv)
    cases = []
    for name, fn in evaluators.items():
        with np.errstate(all="raise"):
            try:
                xyz = fn()
                error = None
            except FloatingPointError as exc:  # a division by zero or overflow inside is a failure too
                xyz, error = None, str(exc)
        if xyz is None:
            cases.append(Case("geometry", name, "finite, ≥ 0, 0 below the horizon", f"floating-point error: {error}",
                              False))
            continue
        finite = bool(np.isfinite(xyz).all())
        nonneg = bool((xyz >= 0).all())
        dark = bool((xyz[below] == 0).all())
        cases.append(Case("geometry", name, "finite, ≥ 0 for every pair; exactly 0 below the horizon",
                          f"{len(wi)} pairs (grazing to 1e-14, z = 0, below, opposite, |u| → 2, non-unit): finite "
                          f"{finite}, ≥ 0 {nonneg}, 0 below the horizon {dark}", finite and nonneg and dark,
                          dict(pairs=len(wi), max=float(np.nanmax(xyz)))))
    # Lookups beyond |u| = 2 clamp to the edge.
    t = tables["M paper"]
    edge = t.series(np.array([2.0, 2.5, -7.0]), np.array([0.0, 0.0, 9.0]), np.array([-1.0, -1.0, -1.0]))
    ok = np.isfinite(edge).all() and np.allclose(edge[0], edge[1])
    cases.append(Case("geometry", "lookups beyond |u| = 2", "clamp to the edge texel", f"series at u=2 and 2.5 equal: {ok}",
                      bool(ok)))
    return cases


# --------------------------------------------------------------------------
# Extreme spectra
# --------------------------------------------------------------------------

def order_peak_u(field, wavelength_um: float, order: int, period_um: float, illuminant: str, axis: int = 0) -> float:
    """BR's peak position near the grating order ``order`` at normal incidence (parabolic refinement)."""
    from .reference import spectrum_sq
    from .spectra import spectral_weights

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


def spectra_cases(tmpdir: Path) -> list[Case]:
    """A 532 nm laser line uses one wavelength and its orders land at u = −nλ/d; the spectrum's ends work."""
    from .chebyshev import ConvergenceWarning, bake_chebyshev
    from .heightfield import sinusoidal_grating
    from .reference import reference_xyz
    from .spectra import spectral_weights

    cases = []
    grating = sinusoidal_grating(256, 0.05, periods=8, amplitude_um=0.05)
    d = grating.size_um[0] / 8
    mirror = _field(np.full((64, 64), 0.3), 0.5, "constant")
    for nm in (532.0, 380.0, 780.0):
        csv_path = _write_laser(Path(tmpdir) / f"laser_{nm:g}.csv", nm)
        weights = spectral_weights(str(csv_path))
        used = float(weights.wavelengths_um[0]) if weights.count else float("nan")
        peaks = {n: order_peak_u(grating, used, n, d, str(csv_path)) for n in (1, 2, 3) if n * used / d < 0.95}
        dev_used = max(abs(p + n * used / d) for n, p in peaks.items())
        dev_nominal = max(abs(p + n * nm * 1e-3 / d) for n, p in peaks.items())
        y_mirror = float(reference_xyz(mirror.heights_um, mirror.pixel_size_um, np.array([0, 0, 1.0]),
                                       np.array([0, 0, 1.0]), weights)[1])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            t = bake_chebyshev(grating, 2, TexelGrid(6), str(csv_path))
        warned = any(issubclass(c.category, ConvergenceWarning) for c in caught)
        xyz_ok = bool(np.isfinite(t.images).all())
        ok = weights.count == 1 and dev_used < ORDER_TOL_U and abs(y_mirror - 1) < 1e-9 and t.meta["wavelengths_used"] == 1 and xyz_ok
        cases.append(Case(
            "spectra", f"laser line {nm:g} nm",
            "one wavelength used (BR and the bake); orders at u = −nλ/d for the λ used (|Δu| < 1.5e-3); "
            "a mirror gives Y = 1",
            f"{weights.count} wavelength ({used * 1e3:.0f} nm used); orders n={list(peaks)} at "
            f"{', '.join(f'{p:.4f}' for p in peaks.values())} (d = {d:g} µm): |Δu| ≤ {dev_used:.1e} against "
            f"λ = {used * 1e3:.0f} nm, {dev_nominal:.1e} against {nm:g} nm; mirror Y = {y_mirror:.6f}",
            bool(ok), dict(nm=nm, used_nm=used * 1e3, dev_used=dev_used, dev_nominal=dev_nominal, y_mirror=y_mirror)))
        if warned:
            cases.append(Case(
                "spectra", f"laser line {nm:g} nm: Method M convergence check",
                "converges with a few nodes (a 0.05 µm grating: 7–12 nodes at 532 or 780 nm)",
                f"{t.meta['node_count']} nodes and a ConvergenceWarning (sample error {t.meta['sample_error']:.1e} "
                f"of the peak Y): chebyshev.py measures the check error of X, Y, Z against the peak of Y, and at "
                f"{nm:g} nm z̄ is ≫ ȳ, so Z's float32 noise never falls below tol", False,
                dict(informational=True, node_count=t.meta["node_count"])))
        if abs(used * 1e3 - nm) > 0.01:
            cases.append(Case(
                "spectra", f"laser line {nm:g} nm kept at its wavelength",
                f"orders at u = −n·{nm * 1e-3:g}/d (the line's own wavelength)",
                f"spectra.py moves an off-grid line to the nearest 5 nm sample ({used * 1e3:.0f} nm): orders are off "
                f"by {dev_nominal:.1e} in u ({abs(used * 1e3 - nm) / nm:.1%} of λ)", False, dict(informational=True)))
    return cases


# --------------------------------------------------------------------------
# Degenerate fields
# --------------------------------------------------------------------------

def degenerate_cases(tmpdir: Path) -> list[Case]:
    from .chebyshev import bake_chebyshev
    from .heightfield import sinusoidal_grating
    from .reference import reference_xyz
    from .spectra import spectral_weights
    from .taylor import bake_taylor

    cases = []
    weights = spectral_weights("E")
    n = np.array([0.0, 0.0, 1.0])
    # Constant field: a mirror.
    mirror = _field(np.full((64, 64), 0.7), 0.5, "constant 0.7 µm")
    theta = np.radians([0.0, 5.0, 10.0, 30.0, 60.0])
    wv = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1)
    y = reference_xyz(mirror.heights_um, mirror.pixel_size_um, n, wv, weights)[:, 1]
    tm = bake_chebyshev(mirror, 3, TexelGrid(20))
    tb = bake_taylor(mirror, 3, TexelGrid(20))
    ym = tm.evaluate(np.tile(n, (5, 1)), wv)[:, 1]
    yb = tb.evaluate(np.tile(n, (5, 1)), wv)[:, 1]
    ok = abs(y[0] - 1) < 1e-9 and y[2:].max() < 1e-9 and abs(ym[0] - 1) < 1e-5 and abs(yb[0] - 1) < 1e-5 and ym[2:].max() < 1e-6
    cases.append(Case("degenerate", "constant field (mirror)", "Y = 1 at the specular peak, nothing elsewhere",
                      f"BR Y at θv = 0, 5, 10, 30, 60°: {', '.join(f'{v:.2g}' for v in y)}; M {ym[0]:.6f}, B {yb[0]:.6f} "
                      f"at the peak, M ≤ {ym[2:].max():.1e} beyond 10°", bool(ok)))
    # Single-pixel spike.
    h = np.zeros((64, 64))
    h[20, 30] = 0.2
    spike = _field(h, 0.1, "single-pixel spike")
    grid = TexelGrid(10)
    tm = bake_chebyshev(spike, 6, grid)
    ref = texel_centre_reference(spike, grid, (-2.0, -1.0))
    err = max(float(np.abs(tm.texel_centre_series(6, w) - ref[k]).max()) for k, w in enumerate((-2.0, -1.0)))
    y0 = float(ref[0][grid.half_count, grid.half_count, 1])
    ok = np.isfinite(tm.images).all() and (ref >= 0).all() and err < 1e-4 and 0.99 < y0 <= 1.0
    cases.append(Case("degenerate", "single-pixel spike", "finite; specular ≈ 1 minus the spike's share; M = BR",
                      f"specular Y {y0:.6f}; max |M − BR| at texels {err:.1e}", bool(ok)))
    # 16 × 16.
    tiny = sinusoidal_grating(16, 0.1, periods=2, amplitude_um=0.1)
    tm = bake_chebyshev(tiny, 8, TexelGrid(8))
    tb = bake_taylor(tiny, 25, TexelGrid(8))
    ref = texel_centre_reference(tiny, TexelGrid(8), (-1.5,))[0]
    em = float(np.abs(tm.texel_centre_series(8, -1.5) - ref).max())
    eb = float(np.abs(tb.texel_centre_series(25, -1.5) - ref).max())
    ok = em < 1e-4 and eb < 1e-4 and np.isfinite(tm.images).all() and np.isfinite(tb.images).all()
    cases.append(Case("degenerate", "16 × 16 field", "bakes; M (L=8) and B (L=25) match BR at texel centres",
                      f"max |M − BR| {em:.1e}, |B − BR| {eb:.1e} (Y = 1 at the peak)", bool(ok)))
    # Non-square 48 × 32 with gratings along x and y: orders at −nλ/dx and −mλ/dy.
    laser = _write_laser(Path(tmpdir) / "laser_530.csv", 530.0)
    ny, nx, dx = 32, 48, 0.25
    x = (np.arange(nx) - nx / 2) * dx
    yy = (np.arange(ny) - ny / 2) * dx
    px, py = nx * dx / 4, ny * dx / 4  # 3 µm and 2 µm, four periods each
    hh = 0.04 * np.sin(2 * np.pi * x / px)[None, :] + 0.04 * np.sin(2 * np.pi * yy / py)[:, None]
    rect = _field(hh, dx, "48 × 32 crossed grating")
    ux = order_peak_u(rect, 0.53, 1, px, str(laser), axis=0)
    vy = order_peak_u(rect, 0.53, 1, py, str(laser), axis=1)
    ok = abs(ux + 0.53 / px) < 2e-3 and abs(vy + 0.53 / py) < 2e-3
    cases.append(Case("degenerate", "non-square 48 × 32", "first orders at u = −λ/dx and v = −λ/dy (dx = 3, dy = 2 µm)",
                      f"u peak {ux:.4f} (expected {-0.53 / px:.4f}), v peak {vy:.4f} (expected {-0.53 / py:.4f})",
                      bool(ok), dict(u=ux, v=vy)))
    return cases


LARGE_FIELD_SCRIPT = textwrap.dedent("""
    import json, resource, sys, time, warnings
    import numpy as np
    sys.path.insert(0, {root!r})
    from precompute.heightfield import sinusoidal_grating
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


def large_field_case(size: int = 4096, limit_bytes: float = 1.5e9, tmpdir: Path | None = None) -> list[Case]:
    """A size² field baked at a 5² grid in a subprocess: peak RSS (VmHWM) stays under ``limit_bytes``."""
    tmp = Path(tempfile.mkdtemp() if tmpdir is None else tmpdir)
    laser = _write_laser(tmp / "laser_530.csv", 530.0)
    script = LARGE_FIELD_SCRIPT.format(root=str(ROOT), size=size, illuminant=str(laser))
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        return [Case("degenerate", f"{size} × {size} field", f"peak RSS < {limit_bytes / 1e9:g} GB",
                     f"subprocess failed: {proc.stderr[-300:]}", False)]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    rss = out["rss_kib"] * 1024.0
    ok = rss < limit_bytes and out["finite"]
    return [Case("degenerate", f"{size} × {size} field, 5² grid, one wavelength",
                 f"the engine streams κ stacks under its memory budget: peak RSS < {limit_bytes / 1e9:g} GB",
                 f"peak RSS {rss / 1e9:.2f} GB ({out['nodes']} nodes, {out['seconds']:.1f} s; the field itself is "
                 f"{size * size * 8 / 1e9:.2f} GB in float64)", bool(ok), dict(rss_bytes=rss, seconds=out["seconds"]))]


# --------------------------------------------------------------------------
# Storage precision
# --------------------------------------------------------------------------

def storage_cases() -> list[Case]:
    from .chebyshev import bake_chebyshev
    from .heightfield import finger_nanostructure
    from .storage import FLOAT16_MAX, apply_plan, plan_storage
    from .tables import Tables
    from .taylor import bake_taylor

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
    ok = plan.ok and plan.precision == "half" and err < 2e-3
    cases.append(Case("storage", "Method M float16 round trip",
                      "plan keeps float16 with per-table scales; evaluated error small",
                      f"plan {plan.precision}, round-trip error {plan.error_half:.1e} (texels), {err:.1e} on 2000 pairs "
                      f"(of max(|XYZ|, p99.5 Y)); subnormal share of non-zero values {sub_unit:.0%} at [−1, 1] storage, "
                      f"{sub_plan:.1e} with the planned scales", bool(ok)))
    big = Tables(tm.method, tm.images * 1e6, tm.scales / 1e6, tm.grid, tm.domain, tm.w_range, tm.meta)
    plan = plan_storage(big, "half")
    ok = plan.ok and plan.precision == "half" and float(np.abs(big.images).max()) > FLOAT16_MAX
    cases.append(Case("storage", "values beyond float16's range", "detected and re-scaled per table",
                      f"stored max {float(np.abs(big.images).max()):.2g} > {FLOAT16_MAX:g}; plan {plan.precision} with "
                      f"multipliers {plan.multipliers.min():.2g}…{plan.multipliers.max():.2g}", bool(ok)))
    for phase in (30.0, 100.0):
        tb = bake_taylor(stiff_field(phase), 25 if phase < 50 else 67, TexelGrid(8))
        plan = plan_storage(tb, "half")
        ok = not plan.ok
        cases.append(Case("storage", f"Method B, stiff field ({phase:g} rad)", "flagged: cannot be stored usefully",
                          f"max scale {tb.scales.max():.2g}; plan ok={plan.ok}: {plan.reason}", bool(ok)))
    return cases


# --------------------------------------------------------------------------
# Bad files
# --------------------------------------------------------------------------

def _cli_available() -> bool:
    return (ROOT / "precompute" / "cli.py").is_file()


def bad_file_cases(tmpdir: Path) -> list[Case]:
    """NaN/Inf, truncated and wrongly shaped files are refused with a message; nothing is written."""
    from .chebyshev import bake_chebyshev
    from .heightfield import HeightFieldError, load_heightfield, sinusoidal_grating
    from .tablefile import TableFileError, load_tables, save_tables
    from .tables import Tables

    tmp = Path(tmpdir)
    cases = []
    good = np.random.default_rng(0).uniform(0, 0.2, (32, 32))
    bad = {}
    a = good.copy(); a[3, 4] = np.nan; np.save(tmp / "nan.npy", a); bad["NaN height"] = tmp / "nan.npy"
    a = good.copy(); a[5, 5] = np.inf; np.save(tmp / "inf.npy", a); bad["Inf height"] = tmp / "inf.npy"
    np.save(tmp / "cube.npy", np.zeros((4, 32, 32))); bad["3-D array"] = tmp / "cube.npy"
    np.save(tmp / "small.npy", np.zeros((8, 8))); bad["8 × 8 array"] = tmp / "small.npy"
    np.save(tmp / "good.npy", good)
    raw = (tmp / "good.npy").read_bytes()
    (tmp / "truncated.npy").write_bytes(raw[: len(raw) // 3]); bad["truncated .npy"] = tmp / "truncated.npy"
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image

    matplotlib.image.imsave(str(tmp / "good.png"), np.tile(good[..., None] / 0.2, (1, 1, 3)))
    raw = (tmp / "good.png").read_bytes()
    (tmp / "truncated.png").write_bytes(raw[: len(raw) // 2]); bad["truncated .png"] = tmp / "truncated.png"
    (tmp / "text.png").write_text("not a png"); bad["text named .png"] = tmp / "text.png"
    for name, path in bad.items():
        try:
            load_heightfield(path, pixel_size_um=0.1, height_um=0.3 if path.suffix == ".png" else None)
            cases.append(Case("bad files", f"height field: {name}", "HeightFieldError naming the file", "accepted!", False))
        except HeightFieldError as exc:
            message = str(exc)
            cases.append(Case("bad files", f"height field: {name}", "HeightFieldError naming the file",
                              message[:110], str(path) in message))
        out = tmp / f"out_{path.stem}.exr"
        if _cli_available():
            proc = subprocess.run([sys.executable, "-m", "precompute", "--quiet", "bake", str(path), "--pixel-size-um",
                                   "0.1", "--height-um", "0.3", "--resolution", "5", "--max-L", "1", "--out", str(out)],
                                  capture_output=True, text=True, cwd=str(ROOT), timeout=120)
            written = out.exists() or any(tmp.glob(f"out_{path.stem}*"))
            cases.append(Case("bad files", f"`python -m precompute bake` on {name}",
                              "exit code ≠ 0, a message on stderr, no output file",
                              f"exit {proc.returncode}, stderr: {proc.stderr.strip().splitlines()[-1][:90] if proc.stderr.strip() else '(none)'}; "
                              f"file written: {written}", proc.returncode != 0 and not written and bool(proc.stderr.strip())))
    # Table files.
    field = sinusoidal_grating(32, 0.1, periods=4, amplitude_um=0.05)
    tables = bake_chebyshev(field, 2, TexelGrid(4))
    path = save_tables(tables, tmp / "good.exr")
    raw = path.read_bytes()
    (tmp / "truncated.exr").write_bytes(raw[: len(raw) // 2])
    nan_tables = Tables(tables.method, np.where(np.arange(tables.images.size).reshape(tables.images.shape) == 7,
                                                np.nan, tables.images).astype(np.float32),
                        tables.scales, tables.grid, tables.domain, None, tables.meta)
    nan_written = True
    try:
        save_tables(nan_tables, tmp / "nan.exr")
    except Exception:
        nan_written = False
    _write_mismatched_exr(tables, tmp / "shape.exr")
    for name, p in (("truncated .exr", tmp / "truncated.exr"), ("NaN in a table", tmp / "nan.exr"),
                    ("channels of the wrong shape", tmp / "shape.exr")):
        if not p.exists():
            cases.append(Case("bad files", f"tables: {name}", "refused", "save_tables refused to write it", True))
            continue
        try:
            load_tables(p)
            cases.append(Case("bad files", f"tables: {name}", "TableFileError naming the file", "accepted!", False))
        except TableFileError as exc:
            cases.append(Case("bad files", f"tables: {name}", "TableFileError naming the file", str(exc)[:110],
                              str(p) in str(exc)))
    cases.append(Case("bad files", "save_tables with NaN", "refuses to write NaN tables (nothing written)",
                      "writes the file (load_tables refuses it later)" if nan_written else "refused", not nan_written,
                      dict(informational=True)))
    try:
        save_tables(tables, tmp / "no_such_dir" / "x.exr")
        ok = False
    except Exception:
        ok = not (tmp / "no_such_dir").exists()
    cases.append(Case("bad files", "save into a missing folder", "an error, no partial file", f"error raised, nothing left: {ok}", ok))
    return cases


def _write_mismatched_exr(tables, path: Path) -> None:
    """A table file whose metadata claims a larger grid than its channels hold."""
    import OpenEXR

    from .tablefile import ATTRIBUTE, FORMAT_VERSION, channel_name

    channels = {channel_name(m, c): np.ascontiguousarray(tables.images[m, :, :, k], np.float32)
                for m in range(tables.count) for k, c in enumerate("XYZ")}
    description = {"format_version": FORMAT_VERSION, "method": tables.method, "L": tables.count,
                   "grid_half_count": tables.grid.half_count + 3, "grid_exponent": tables.grid.exponent,
                   "grid_extent": 2.0, "domain": "paper", "scales": [float(s) for s in tables.scales], "meta": {}}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, ATTRIBUTE: json.dumps(description)}
    OpenEXR.File(header, channels).write(str(path))


# --------------------------------------------------------------------------
# All cases
# --------------------------------------------------------------------------

def run_all(quick: bool = True, large_field_size: int | None = None) -> list[Case]:
    """Every case; ``quick`` skips the 4096² memory case unless ``large_field_size`` is given."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cases = stiff_cases()
            cases += geometry_cases()
            cases += spectra_cases(tmp)
            cases += degenerate_cases(tmp)
            size = large_field_size if large_field_size else (None if quick else 4096)
            if size:
                cases += large_field_case(size, tmpdir=tmp)
            cases += storage_cases()
            cases += bad_file_cases(tmp)
    return cases


def report_lines(cases: list[Case]) -> list[str]:
    out = ["## Stability", "",
           "Each case states what must happen and what was measured (`precompute/stability.py`; "
           "`tests/test_stability.py` asserts the same). ✔ = as expected, ✘ = not, ⚠ finding = a behaviour of "
           "code outside these modules that does not meet the expectation (reported, not asserted).", "",
           "| group | case | expected | measured | |", "|---|---|---|---|---|"]
    for c in cases:
        cell = lambda s: str(s).replace("|", "\\|").replace("\n", " ")
        mark = "✔" if c.passed else ("⚠ finding" if c.numbers.get("informational") else "✘")
        out.append(f"| {c.group} | {cell(c.name)} | {cell(c.expected)} | {cell(c.measured)} | {mark} |")
    out.append("")
    return out


def write_csv(cases: list[Case], path: Path) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["group", "case", "expected", "measured", "passed", "numbers"])
        for c in cases:
            writer.writerow([c.group, c.name, c.expected, c.measured, c.passed, json.dumps(c.numbers, default=float)])
