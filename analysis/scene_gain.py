"""What scene-fitted tables buy: L, memory and bake time against the full paper domain at equal error.

A scene's fitted domain (``precompute/scene_domain.py``: a cropped grid and per-texel w
intervals) is baked at several grid sizes and exponents; each bake's error is measured
with Method BR at the scene's own sampled directions (or other directions of the same
scene), |ΔXYZ| relative to the reference's p99.5 Y. :func:`measure_scene_gain` finds the
cheapest tables of each kind that meet the full domain's error; :func:`synthetic_scene_report`
runs it for a camera orbit (:func:`orbit_directions`) for the error report.
"""
from __future__ import annotations

import csv
import math
import time
import warnings
from dataclasses import dataclass, field as dc_field
from pathlib import Path

import numpy as np

from precompute.scene_domain import DEFAULT_MARGIN, DEFAULT_W_MARGIN, coverage, fit_scene_domain, scene_uvw
from precompute.texgrid import TexelGrid

DEFAULT_SIZES = (101, 151, 201, 251, 301, 401, 501)
#: Grid exponents tried for scene-fitted grids: the paper's 5 crowds texels at the specular
#: centre, which a scene may never look at; 2 spreads them over the cropped extent.
DEFAULT_EXPONENTS = (5.0, 2.0)


@dataclass
class Config:
    kind: str  # 'full' or 'scene'
    resolution: int
    extent: float
    L: int
    bytes_float32: int
    bake_s: float
    err_p95: float
    err_max: float
    err_mean: float
    mean_w_width: float = 2.0
    exponent: float = 5.0


@dataclass
class SceneGain:
    pairs: int
    target_p95: float
    baseline: Config
    best_full: Config | None
    best_scene: Config | None
    tried: list = dc_field(default_factory=list)
    coverage: float = 1.0
    description: str = ""

    def savings(self, against: str = "baseline") -> dict:
        base = self.baseline if against == "baseline" else self.best_full
        if base is None or self.best_scene is None:
            return {}
        s = self.best_scene
        return {"memory_ratio": s.bytes_float32 / base.bytes_float32, "bake_time_ratio": s.bake_s / base.bake_s,
                "tables": (base.L, s.L)}


def _errors_by_L(tables, wi, wv, ref, scale, max_L):
    from precompute.error_metrics import relative_error

    out = []
    for L in range(1, max_L + 1):
        e = relative_error(tables.evaluate(wi, wv, L), ref, scale)
        out.append((float(np.percentile(e, 95)), float(e.max()), float(e.mean())))
    return out


def measure_scene_gain(field, wi, wv, illuminant: str = "E", full_resolution: int = 501,
                       sizes=DEFAULT_SIZES, max_L: int = 8, target_p95: float | None = None,
                       margin: float = DEFAULT_MARGIN, w_margin: float = DEFAULT_W_MARGIN,
                       eval_wi=None, eval_wv=None, exponents=DEFAULT_EXPONENTS, log=None) -> SceneGain:
    """Memory, tables and bake time of scene-fitted tables against the full domain at equal error.

    Error: |ΔXYZ| relative to the p99.5 Y of Method BR at the scene's own direction
    pairs (``wi``, ``wv``). The target is ``target_p95`` or, by default, the full
    paper-domain tables at ``full_resolution`` with the smallest L whose p95 error
    is within 10 % of their best (L = max_L). For each size in ``sizes`` the
    scene-fitted bake (and a full-domain bake, for the fairest comparison) reports
    the smallest L that meets the target; the cheapest in memory wins.

    The domain is fitted to (``wi``, ``wv``); the error is measured at (``eval_wi``,
    ``eval_wv``) when given (other directions of the same scene, so that the fit is
    not judged only at its own samples), else at the fitting pairs.
    """
    from precompute.chebyshev import bake_chebyshev
    from precompute.error_metrics import reference_scale
    from precompute.reference import reference_xyz
    from precompute.spectra import spectral_weights

    u, v, w = scene_uvw(wi, wv)
    wi = np.asarray(wi if eval_wi is None else eval_wi, dtype=np.float64).reshape(-1, 3)
    wv = np.asarray(wv if eval_wv is None else eval_wv, dtype=np.float64).reshape(-1, 3)
    lit = (wi[:, 2] > 0) & (wv[:, 2] > 0)
    wi, wv = wi[lit], wv[lit]
    ref = reference_xyz(field.heights_um, field.pixel_size_um, wi, wv, spectral_weights(illuminant))
    scale = reference_scale(ref)
    tried = []

    def bake_and_measure(kind, size, exponent=5.0):
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if kind == "full":
                tables = bake_chebyshev(field, max_L, TexelGrid.from_size(size), illuminant)
                dom = None
            else:
                dom = fit_scene_domain(u, v, w, size, margin, w_margin, exponent=exponent)
                tables = dom.bake(field, max_L, illuminant)
        bake_s = time.perf_counter() - t0
        errs = _errors_by_L(tables, wi, wv, ref, scale, max_L)
        configs = [Config(kind, size, tables.grid.extent, L, tables.nbytes(4, L), bake_s, *errs[L - 1],
                          mean_w_width=2.0 if dom is None else dom.mean_w_width, exponent=tables.grid.exponent)
                   for L in range(1, max_L + 1)]
        if log:
            by_L = ", ".join(f"{c.err_p95:.1e}" for c in configs)
            log(f"{kind} {size}², p = {tables.grid.exponent:g}: bake {bake_s:.1f} s, p95 by L {by_L}")
        return configs, dom

    base_configs, _ = bake_and_measure("full", full_resolution)
    tried += base_configs
    best = min(c.err_p95 for c in base_configs)
    if target_p95 is None:
        baseline = next(c for c in base_configs if c.err_p95 <= 1.1 * best)
        target_p95 = baseline.err_p95
    else:
        meeting = [c for c in base_configs if c.err_p95 <= target_p95]
        baseline = meeting[0] if meeting else base_configs[-1]
    cover = 1.0
    for size in sizes:
        for exponent in exponents:
            configs, dom = bake_and_measure("scene", size, exponent)
            tried += configs
            if size == max(sizes):
                cover = min(cover, coverage(dom, *scene_uvw(wi, wv)))  # at the error's directions
        if size != full_resolution:
            tried += bake_and_measure("full", size)[0]

    def cheapest(kind):
        ok = [c for c in tried if c.kind == kind and c.err_p95 <= target_p95]
        return min(ok, key=lambda c: (c.bytes_float32, c.bake_s)) if ok else None

    return SceneGain(int(len(wi)), float(target_p95), baseline, cheapest("full"), cheapest("scene"), tried, cover)


def orbit_directions(azimuths: int = 72, elevations=(30.0, 35.0, 40.0, 45.0, 50.0, 55.0, 60.0),
                     light_elevation_deg: float = 70.0, light_azimuth_deg: float = 30.0, jitter_deg: float = 3.0,
                     seed: int = 0):
    """A synthetic scene: a camera orbiting at 30–60° elevation, one fixed light.

    The jitter spreads each view over ±``jitter_deg`` (the directions across a
    small object in the frame). Returns (ωi, ωv) of shape (P, 3).
    """
    rng = np.random.default_rng(seed)
    az = np.radians(np.repeat(np.linspace(0.0, 360.0, azimuths, endpoint=False), len(elevations)))
    el = np.radians(np.tile(np.asarray(elevations, dtype=np.float64), azimuths))
    az = az + np.radians(rng.uniform(-jitter_deg, jitter_deg, az.size))
    el = el + np.radians(rng.uniform(-jitter_deg, jitter_deg, el.size))
    wv = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1)
    le, la = math.radians(light_elevation_deg), math.radians(light_azimuth_deg)
    wi = np.tile([math.cos(le) * math.cos(la), math.cos(le) * math.sin(la), math.sin(le)], (len(wv), 1))
    return wi, wv


def synthetic_scene_report(field, illuminant: str = "E", full_resolution: int = 501, sizes=DEFAULT_SIZES,
                           max_L: int = 8, log=None) -> SceneGain:
    """The report's scene study: :func:`orbit_directions` through :func:`measure_scene_gain`."""
    wi, wv = orbit_directions(azimuths=360, elevations=tuple(np.linspace(30.0, 60.0, 31)), seed=0)
    ewi, ewv = orbit_directions(azimuths=120, elevations=tuple(np.linspace(30.0, 60.0, 13)), seed=1)
    gain = measure_scene_gain(field, wi, wv, illuminant, full_resolution, sizes, max_L, eval_wi=ewi, eval_wv=ewv,
                              log=log)
    gain.description = ("camera orbit at 30–60° elevation, light fixed at 70° elevation, 30° azimuth; fitted to "
                        "360 azimuths × 31 elevations (±3° jitter), error measured at 120 × 13 other views of the "
                        "same orbit")
    return gain


def _cfg_cells(c: Config | None) -> list:
    if c is None:
        return ["–"] * 6
    return [f"{c.resolution}² (E = {c.extent:.2f}, p = {c.exponent:g})", c.L, f"{c.bytes_float32 / 2**20:.2f}",
            f"{c.bake_s:.1f}", f"{c.err_p95 * 100:.2g} %", f"{c.mean_w_width:.2f}"]


def report_lines(gain: SceneGain) -> list[str]:
    out = ["## Scene-fitted tables (`precompute/scene_domain.py`, `analysis/scene_gain.py`)", "",
           f"Scene: {gain.description}. {gain.pairs} lit direction pairs for the error; error = p95 of |ΔXYZ| "
           f"relative to the p99.5 Y of Method BR at those pairs. Target: {gain.target_p95 * 100:.2g} % (the "
           f"paper-domain tables at {gain.baseline.resolution}² with the smallest L within 10 % of their best). The "
           f"largest scene-fitted grid's w intervals hold the w of {gain.coverage:.1%} of the error's direction pairs "
           f"(the rest clamp to the nearest end of the interval).", "",
           "| tables | grid | L | memory f32 (MiB) | bake (s) | error p95 | mean w width |",
           "|---|---|---|---|---|---|---|"]
    for name, c in (("paper domain, baseline", gain.baseline),
                    ("paper domain, cheapest meeting the target", gain.best_full),
                    ("scene-fitted, cheapest meeting the target", gain.best_scene)):
        out.append("| " + " | ".join([name] + [str(x) for x in _cfg_cells(c)]) + " |")
    s = gain.savings()
    if s:
        out += ["", f"Against the baseline the scene-fitted tables need {s['memory_ratio']:.1%} of the memory and "
                f"{s['bake_time_ratio']:.1%} of the bake time (L {s['tables'][0]} → {s['tables'][1]})."]
        s2 = gain.savings("best_full")
        if s2:
            out.append(f"Against the cheapest paper-domain tables that meet the same target: {s2['memory_ratio']:.1%} "
                       f"of the memory, {s2['bake_time_ratio']:.1%} of the bake time "
                       f"(L {s2['tables'][0]} → {s2['tables'][1]}).")
    out.append("")
    return out


def write_csv(gain: SceneGain, path: Path) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["kind", "resolution", "extent", "exponent", "L", "bytes_float32", "bake_s", "err_p95",
                         "err_max", "err_mean", "mean_w_width", "meets_target"])
        for c in gain.tried:
            writer.writerow([c.kind, c.resolution, f"{c.extent:.4f}", c.exponent, c.L, c.bytes_float32,
                             f"{c.bake_s:.3f}", f"{c.err_p95:.6g}", f"{c.err_max:.6g}", f"{c.err_mean:.6g}",
                             f"{c.mean_w_width:.4f}",
                             c.err_p95 <= gain.target_p95])
