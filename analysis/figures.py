"""The paper's Figures 3, 4 and 5 for its five test fields, with the error of each L against Method BR.

The paper (Dhillon & Ghosh 2016) rests its claims on five height fields: the Sunbeam and
Corn snake skins (measured), a strictly regular blazed grating, a quasi-random and a
random field (synthetic). :data:`FIELDS` holds this project's five, all 10 µm patches of
0.1 µm pixels. :func:`run_figures` bakes each once and measures, against Method BR, with
:func:`.report.measure_tables` (the report's metrics of :mod:`.errors`):

- the normal-incidence slice (paper Figs. 3–4): Method M with L = 1…``max_L`` from one
  bake, and Method B (:func:`.taylor.bake_taylor_set`) at odd L from 3 until it matches
  M's L = 2 error and 1 % and has converged or reached L = 25 (or ``taylor_max_L``), plus
  B's first two tables alone (the w⁰
  and w¹ terms, B at M's table count); p95 / mean |ΔXYZ| relative to the reference's
  p99.5 Y and ΔE00 at the converted paper exposure and at the exposed gain;
- per slice, the share of BR's light outside the specular lobe each set reproduces
  (:func:`offspecular_ratio`) and the slice's point asymmetry (:func:`asymmetry`): a real
  height field's first-order Born pattern obeys |S(−f)| = |S(f)|, so Method B with
  L = 3, which is exactly first-order Born, is point-symmetric away from the mirror lobe;
  :func:`born_check` compares its tables with first-order Born from BR of the field scaled by ±ε;
- the Corn snake at oblique incidence (paper Fig. 5, :func:`figure5`): BR, M and B with
  2 tables and B with 3, and the light each puts into the skin's diffraction orders;
- the patch-size factor between the paper's relative units and this project's
  (:func:`patch_factor`), checked on a random field at two patch sizes
  (:func:`patch_factor_check`).

:mod:`.figures_page` writes the CSVs, slice images and the generated page.
"""
from __future__ import annotations

import argparse
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from precompute import error_metrics
from precompute.coherence import default_sigma_s_um
from precompute.geometry import lookup_coordinates, normal_incidence_view_grid, slice_view_grid
from precompute.procedural import blazed_grating, builtin_field, random_field
from precompute.readers import load_heightfield
from precompute.texgrid import TexelGrid

from .report import DEFAULT_CONVERGE_TOL, Setup, SnappedReferences, exposure_gain, measure_tables, random_pairs

#: The paper's patch: 65 µm × 65 µm, 4σs = 65 µm (its Section 4, "Data").
PAPER_PATCH_UM = 65.0
#: The paper's exposures in its relative units: Figs. 3–4, the random field in Fig. 4, Fig. 5.
PAPER_GAIN_RU = 4000.0
PAPER_RANDOM_GAIN_RU = 20000.0
PAPER_FIG5_GAIN_RU = 1000.0
FIELD_SIZE_PX = 100
PIXEL_SIZE_UM = 0.1
#: M's L shown as slices (the paper's Fig. 3 shows L = 1…3; Fig. 4 two to four).
FIGURE_M_L = (1, 2, 3, 4)
#: Error thresholds (p95 of |ΔXYZ| / p99.5 Y) for "the smallest L that meets it".
THRESHOLDS = (0.01, 0.02)
#: Views with |(u, v)| below this belong to the mirror lobe (its 1/e half-width is λ ξf ≤ 0.05 here).
SPECULAR_RADIUS = 0.15
#: Half-width in (u, v) of the band around a diffraction order's line (Figure 5).
ORDER_HALF_WIDTH = 0.15
#: The Born check: heights scaled by ±ε; compared where |(u, v)| > this (the mirror lobe's tail
#: |A0| is below 1e-10 there).
BORN_EPS = 1e-4
BORN_MIN_RADIUS = 0.5
#: Errors within this fraction count as equal (as in :mod:`.report_page`).
EQUAL_ERROR_SLACK = 0.01
#: Method B's L, baked in groups (one :func:`.taylor.bake_taylor_set` each) until it meets its targets
#: and has either converged (w-only p95 ≤ ``converge_tol``: its Taylor remainder only falls from there)
#: or reached the L of the paper's artefacts.
TAYLOR_GROUPS = ((3, 5, 7, 9), (11, 13, 15, 17), (19, 21, 25), (29, 33, 37, 41))
PAPER_ARTEFACT_L = 25


def default_data_dir() -> Path:
    """``shared/data`` beside the repository (the measured snake skins; never copied in)."""
    return Path(__file__).resolve().parents[2] / "shared" / "data"


@dataclass(frozen=True)
class FigureField:
    """One of the paper's five test fields as this project makes it.

    ``make(data_dir)`` returns the :class:`~.heightfield.HeightField`; ``height_note`` says
    how its height was chosen; ``paper_gain_ru`` is the paper's exposure of its slice.
    """

    key: str
    title: str
    kind: str
    paper_gain_ru: float
    height_note: str
    make: Callable[[Path], object]


def _snake(file_name: str, height_um: float) -> Callable[[Path], object]:
    return lambda data_dir: load_heightfield(Path(data_dir) / file_name, pixel_size_um=PIXEL_SIZE_UM,
                                             height_um=height_um)


FIELDS: tuple[FigureField, ...] = (
    FigureField("sunbeam", "Sunbeam snake (Xenopeltis unicolor)", "measured", PAPER_GAIN_RU,
                "8-bit image, 255 → 0.44 µm (the thesis scripts' maximum height)",
                _snake("xenopeltis_unicolor_100.png", 0.44)),
    FigureField("corn", "Corn snake (Elaphe guttata)", "measured", PAPER_GAIN_RU,
                "8-bit image, 255 → 0.375 µm (the thesis scripts' maximum height)",
                _snake("elaphe_guttata_100.png", 0.375)),
    FigureField("blazed", "Blazed grating (strictly regular)", "synthetic", PAPER_GAIN_RU,
                "sawtooth, 10 periods of 1 µm (10 whole pixels each) along x, facet depth 0.275 µm = λ/2 at "
                "550 nm, which blazes order −1 at normal incidence",
                lambda _: blazed_grating(FIELD_SIZE_PX, PIXEL_SIZE_UM, periods=10, depth_um=0.275)),
    FigureField("quasirandom", "Quasi-random field", "synthetic", PAPER_GAIN_RU,
                "`builtin:quasirandom`: bumps 0.3 µm high on a hexagonal lattice 1 µm apart whose order is lost "
                "beyond 2 µm",
                lambda _: builtin_field("quasirandom", PIXEL_SIZE_UM, FIELD_SIZE_PX, 0.3)),
    FigureField("random", "Random field", "synthetic", PAPER_RANDOM_GAIN_RU,
                "`builtin:random`: Gaussian, correlation length 0.5 µm, RMS height 0.05 µm",
                lambda _: builtin_field("random", PIXEL_SIZE_UM, FIELD_SIZE_PX, 0.05)),
)


def patch_factor(patch_um: float, paper_patch_um: float = PAPER_PATCH_UM) -> float:
    """How much brighter this project's relative units are than the paper's for the same surface.

    In relative units a mirror's peak is 1 whatever the patch, and the mirror lobe covers
    ∫ du dv = λ²/(4π σs²) (docs/MODEL.md §7). By Parseval every field's windowed |S|² holds that
    same integral; a diffraction pattern spreads it over an extent set by the structure,
    not by σs, so its level in relative units scales as 1/σs². With σs = patch/4 on both
    sides the factor is (paper patch / patch)².
    """
    return (paper_patch_um / patch_um) ** 2


def project_gain(paper_gain_ru: float, patch_um: float) -> float:
    """The paper's exposure (its RU) as a gain in this project's RU for a patch of ``patch_um``."""
    return paper_gain_ru / patch_factor(patch_um)


# --------------------------------------------------------------------------
# Per-slice quantities
# --------------------------------------------------------------------------

def offspecular_mask(wi: np.ndarray, wv: np.ndarray, radius: float = SPECULAR_RADIUS) -> np.ndarray:
    """Pairs outside the mirror lobe: |(u, v)| > ``radius`` (the mirror sits at u = v = 0)."""
    u, v, _ = lookup_coordinates(wi, wv)
    return np.hypot(u, v) > radius


def offspecular_ratio(test_xyz: np.ndarray, reference_xyz: np.ndarray, mask: np.ndarray) -> float:
    """Σ Y of the test over ``mask`` / Σ Y of the reference (1: all of BR's diffracted light)."""
    ref = float(np.asarray(reference_xyz)[mask, 1].sum())
    return float(np.asarray(test_xyz)[mask, 1].sum()) / ref if ref > 0 else math.nan


def _in_disc(inside: np.ndarray, xyz_inside: np.ndarray) -> np.ndarray:
    full = np.zeros(inside.shape + (3,))
    full[inside] = xyz_inside
    return full


def asymmetry(inside: np.ndarray, xyz_inside: np.ndarray, radius: float = SPECULAR_RADIUS) -> float:
    """Point asymmetry of a normal-incidence slice outside the mirror lobe, in [0, 1].

    Σ |Y(x, y) − Y(−x, −y)| / Σ (Y(x, y) + Y(−x, −y)) over views with |(x, y)| > ``radius``;
    the slice's pixel grid is symmetric, so (−x, −y) is the image turned by 180°. 0 for
    a point-symmetric pattern (first-order Born), larger where the two sides differ.
    """
    y = _in_disc(inside, xyz_inside)[..., 1]
    size = inside.shape[0]
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    mask = inside & (np.hypot(c[None, :], c[:, None]) > radius)
    turned = y[::-1, ::-1]
    total = float((y + turned)[mask].sum())
    return float(np.abs(y - turned)[mask].sum()) / total if total > 0 else 0.0


def upper_lower_ratio(inside: np.ndarray, xyz_inside: np.ndarray, radius: float = SPECULAR_RADIUS) -> float:
    """Σ Y of the upper half (view y > ``radius``) / Σ Y of the lower half (y < −``radius``)."""
    y = _in_disc(inside, xyz_inside)[..., 1]
    size = inside.shape[0]
    c = ((np.arange(size) + 0.5) / size * 2.0 - 1.0)[::-1]  # row 0 is +y
    upper = float(y[c > radius].sum())
    lower = float(y[c < -radius].sum())
    return upper / lower if lower > 0 else math.nan


def dominant_frequency(field) -> np.ndarray:
    """The strongest non-zero spatial frequency (fx, fy) of the centred heights, µm⁻¹ (fy ≥ 0)."""
    power = np.abs(np.fft.fft2(field.centred())) ** 2
    fy = np.fft.fftfreq(field.ny, d=field.pixel_size_um)
    fx = np.fft.fftfreq(field.nx, d=field.pixel_size_um)
    lowest = 2.0 / min(field.size_um)  # skip the bins next to DC
    power[np.hypot(fx[None, :], fy[:, None]) < lowest] = 0.0
    j, i = np.unravel_index(np.argmax(power), power.shape)
    f = np.array([fx[i], fy[j]])
    return -f if f[1] < 0 or (f[1] == 0 and f[0] < 0) else f


def order_masks(wi: np.ndarray, wv: np.ndarray, frequency: np.ndarray, wavelengths_um: np.ndarray,
                orders=(1, 2)) -> dict[int, np.ndarray]:
    """Views in each diffraction order's band: order n lies at (u, v) = ±n λ f for λ in the spectrum.

    Along f̂: n |f| λmin ≤ |(u, v)·f̂| < n |f| λmax (the lower order keeps the small overlap);
    across it within :data:`ORDER_HALF_WIDTH`.
    """
    u, v, _ = lookup_coordinates(wi, wv)
    norm = float(np.hypot(*frequency))
    along = np.abs(u * frequency[0] + v * frequency[1]) / norm
    across = np.abs(-u * frequency[1] + v * frequency[0]) / norm
    lo, hi = float(wavelengths_um.min()) * norm, float(wavelengths_um.max()) * norm
    masks, taken = {}, np.zeros(np.shape(u), dtype=bool)
    for n in orders:
        band = (across < ORDER_HALF_WIDTH) & (along >= n * lo) & (along < n * hi) & ~taken
        masks[n] = band
        taken |= band
    return masks


# --------------------------------------------------------------------------
# One field
# --------------------------------------------------------------------------

def _no_shader_cost(tables, L: int) -> tuple[float, str]:
    """The figures do not time shaders (the Sunbeam report does)."""
    return math.nan, "not_measured"


def make_setup(field, weights, gain: float, slice_size: int, pairs: int, seed: int) -> tuple[Setup, float]:
    """The report's :class:`~.report.Setup` at normal incidence, and the seconds BR took."""
    from precompute.reference import reference_xyz

    wi, wv, inside = normal_incidence_view_grid(slice_size)
    pwi, pwv = random_pairs(pairs, seed)
    t0 = time.perf_counter()
    ref_slice = reference_xyz(field.heights_um, field.pixel_size_um, wi[inside], wv[inside], weights)
    ref_pairs = reference_xyz(field.heights_um, field.pixel_size_um, pwi, pwv, weights)
    seconds = time.perf_counter() - t0
    return Setup(field, weights, gain, wi[inside], wv[inside], inside, pwi, pwv, ref_slice, ref_pairs,
                 error_metrics.reference_scale(ref_slice), error_metrics.reference_scale(ref_pairs)), seconds


def _slice_extras(setup: Setup, test: np.ndarray, offspec: np.ndarray) -> dict:
    return {"offspec_Y_ratio": offspecular_ratio(test, setup.ref_slice, offspec),
            "asymmetry": asymmetry(setup.inside, test), "upper_lower_ratio": upper_lower_ratio(setup.inside, test)}


def equal_error_L(rows: dict[int, dict], target: float, key: str = "slice_err_p95") -> int | None:
    """Smallest L in ``rows`` whose ``key`` is at most ``target`` (within :data:`EQUAL_ERROR_SLACK`)."""
    for L in sorted(rows):
        if rows[L][key] <= target * (1.0 + EQUAL_ERROR_SLACK):
            return L
    return None


def smallest_L(rows: dict[int, dict], threshold: float, key: str = "slice_err_p95") -> int | None:
    """Smallest L in ``rows`` whose ``key`` is at most ``threshold`` (None if none)."""
    return next((L for L in sorted(rows) if rows[L][key] <= threshold), None)


def born_check(field, taylor3, setup: Setup, eps: float = BORN_EPS, min_radius: float = BORN_MIN_RADIUS) -> dict:
    """Method B with L = 3 against first-order Born computed by BR from the field scaled by ±ε.

    |S(ε h)|² = |A0|² + 2ε Re(A0* i k w A1) + ε² [(k w)² |A1|² + 2 Re(A0* (i k w)² A2)] + O(ε³), so the
    symmetric difference (|S(ε h)|² + |S(−ε h)|² − 2 |S(0)|²) / (2ε²) is the ε² bracket to O(ε²); B's
    three tables are |A0 + i k w A1|². Away from the mirror lobe (|A0| < 1e-10) both are (k w)² |A1|².
    Both sides at the same texel-snapped (u, v), so there is no interpolation in the comparison;
    the error is relative to the p99.5 of the Born values.
    """
    mask = offspecular_mask(setup.pairs_wi, setup.pairs_wv, min_radius) & (setup.ref_pairs[:, 1] > 0)
    if not mask.any():
        return {"born_pairs": 0, "born_err_p95": math.nan, "born_err_max": math.nan}
    wi, wv = setup.pairs_wi[mask], setup.pairs_wv[mask]

    def br(scale: float) -> np.ndarray:
        return error_metrics.snapped_reference_xyz(field.heights_um * scale, field.pixel_size_um, wi, wv, taylor3.grid,
                                            setup.weights)

    born = (br(eps) + br(-eps) - 2.0 * br(0.0)) / (2.0 * eps**2)
    tables = error_metrics.snapped_table_xyz(taylor3, wi, wv, 3)
    err = error_metrics.relative_error(tables, born, error_metrics.reference_scale(born))
    return {"born_pairs": int(mask.sum()), "born_err_p95": float(np.percentile(err, 95)),
            "born_err_max": float(err.max())}


def measure_field(spec: FigureField, field, args, log=print) -> dict:
    """Every row and slice of one field: M L = 1…max_L, B until it meets its targets, B's 2 tables."""
    from precompute.chebyshev import bake_chebyshev
    from precompute.spectra import spectral_weights
    from precompute.taylor import bake_taylor_set

    weights = spectral_weights(args.illuminant)
    gain = project_gain(spec.paper_gain_ru, min(field.size_um))
    setup, br_s = make_setup(field, weights, gain, args.slice_size, args.pairs, args.seed)
    log(f"{spec.key}: BR at {len(setup.ref_slice) + len(setup.ref_pairs)} pairs in {br_s:.1f} s")
    snapped = SnappedReferences(setup)
    offspec = offspecular_mask(setup.slice_wi, setup.slice_wv)
    grid = TexelGrid.from_size(args.resolution)
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cheb = bake_chebyshev(field, args.max_L, grid, args.illuminant)
    m_bake = time.perf_counter() - t0
    base = {"field": spec.key}
    M, B, images = {}, {}, {"BR": setup.ref_slice}
    for L in range(1, args.max_L + 1):
        row, test = measure_tables(setup, snapped, cheb, L, {
            **base, "variant": "", "bake_s": m_bake, "node_count": cheb.meta["node_count"],
            "convergence_warning": bool(caught)}, _no_shader_cost)
        row.update(_slice_extras(setup, test, offspec))
        M[L] = row
        if L in FIGURE_M_L:
            images[f"M_L{L}"] = test
    log(f"{spec.key}: M bake {m_bake:.1f} s ({cheb.meta['node_count']} nodes), "
        f"p95 " + ", ".join(f"L={L} {M[L]['slice_err_p95']:.2%}" for L in M))
    target = M[min(2, args.max_L)]["slice_err_p95"]
    b_tests, taylor3, b2_row, b_bake = {}, None, None, 0.0
    for group in TAYLOR_GROUPS:
        group = [L for L in group if L <= args.taylor_max_L]
        if not group:
            break
        t0 = time.perf_counter()
        tables = bake_taylor_set(field, group, grid, args.illuminant)
        seconds = time.perf_counter() - t0
        b_bake += seconds
        for L in group:
            row, test = measure_tables(setup, snapped, tables[L], L, {
                **base, "variant": "", "bake_s": seconds, "digits_lost": tables[L].meta.get("digits_lost")},
                _no_shader_cost)
            row.update(_slice_extras(setup, test, offspec))
            B[L], b_tests[L] = row, test
        if 3 in tables:
            taylor3 = tables[3]
            row, test = measure_tables(setup, snapped, taylor3.truncated(2), 2, {
                **base, "variant": "w0_w1_of_L3", "bake_s": seconds}, _no_shader_cost)
            row.update(_slice_extras(setup, test, offspec))
            b2_row, images["B_2tables"] = row, test
        log(f"{spec.key}: B L={group} baked in {seconds:.1f} s, p95 "
            + ", ".join(f"L={L} {B[L]['slice_err_p95']:.2%}" for L in group))
        met = equal_error_L(B, target) is not None and smallest_L(B, THRESHOLDS[0]) is not None
        converged = smallest_L(B, args.converge_tol, "slice_werr_p95") is not None
        if met and (converged or max(B) >= min(PAPER_ARTEFACT_L, args.taylor_max_L)):
            break
    b_equal = equal_error_L(B, target)
    images["B_L3"] = b_tests.get(3)
    if b_equal is not None:
        images[f"B_L{b_equal}"] = b_tests[b_equal]
    rows = [M[L] for L in sorted(M)] + ([b2_row] if b2_row else []) + [B[L] for L in sorted(B)]
    summary = {
        "field": spec.key, "title": spec.title, "kind": spec.kind,
        "source": Path(field.source).name if Path(field.source).is_file() else field.source,
        "size_px": f"{field.nx}×{field.ny}", "pixel_size_um": field.pixel_size_um,
        "patch_um": min(field.size_um), "sigma_s_um": default_sigma_s_um(field.size_um),
        "height_range_um": field.height_range_um,
        "max_phase_rad": 4.0 * math.pi * field.height_range_um / float(weights.wavelengths_um.min()),
        "paper_gain_ru": spec.paper_gain_ru, "gain_ru": gain, "exposed_gain_ru": exposure_gain(setup),
        "scale_slice_ru": setup.scale_slice, "br_s": br_s, "M_bake_s": m_bake, "B_bake_s": b_bake,
        "node_count": cheb.meta["node_count"], "B_equal_error_L": b_equal, "B_max_L": max(B) if B else None,
        "B_converged_L": smallest_L(B, args.converge_tol, "slice_werr_p95"), "converge_tol": args.converge_tol,
    }
    for t in THRESHOLDS:
        summary[f"M_L_for_{t:.0%}"] = smallest_L(M, t)
        summary[f"B_L_for_{t:.0%}"] = smallest_L(B, t)
    if taylor3 is not None:
        summary.update(born_check(field, taylor3, setup))
    return {"spec": spec, "field": field, "setup": setup, "rows": rows, "M": M, "B": B, "images": images,
            "summary": summary, "cheb": cheb, "taylor3": taylor3}


# --------------------------------------------------------------------------
# Figure 5: the Corn snake at oblique incidence
# --------------------------------------------------------------------------

def figure5(measured: dict, args, log=print) -> dict:
    """BR, M with 2 tables, B with 2 tables (w⁰, w¹ of L = 3) and B with L = 3 at oblique incidence.

    The light lies in the plane of the skin's strongest grating vector (``args.azimuth_deg``,
    default across the Corn snake's ridges) at ``args.incidence_deg``. Per panel: the error
    against BR, ΔE00 at the converted Figure 5 exposure and at the exposed gain, and the share of
    BR's light off the mirror lobe and in the first two diffraction orders.
    """
    from precompute.reference import reference_xyz

    field, setup = measured["field"], measured["setup"]
    wi, wv, inside = slice_view_grid(args.slice_size, args.incidence_deg, args.azimuth_deg)
    wi, wv = wi[inside], wv[inside]
    t0 = time.perf_counter()
    ref = reference_xyz(field.heights_um, field.pixel_size_um, wi, wv, setup.weights)
    log(f"figure 5: BR at {len(ref)} views in {time.perf_counter() - t0:.1f} s")
    scale = error_metrics.reference_scale(ref)
    gain = project_gain(PAPER_FIG5_GAIN_RU, min(field.size_um))
    panels = {"BR": ref, "M_L2": measured["cheb"].evaluate(wi, wv, 2)}
    if measured["taylor3"] is not None:
        panels["B_2tables"] = measured["taylor3"].truncated(2).evaluate(wi, wv, 2)
        panels["B_L3"] = measured["taylor3"].evaluate(wi, wv, 3)
    frequency = dominant_frequency(field)
    masks = {"offspec": offspecular_mask(wi, wv)}
    masks.update({f"order{n}": m for n, m in order_masks(wi, wv, frequency, setup.weights.wavelengths_um).items()})
    rows = []
    for key, xyz in panels.items():
        err = error_metrics.relative_error(xyz, ref, scale)
        row = {"panel": key, **error_metrics.Summary.of(err).as_dict("err"),
               "de2000_p95": float(np.percentile(error_metrics.ciede2000(xyz, ref, gain), 95)),
               "de2000_exposed_p95": float(np.percentile(error_metrics.ciede2000(xyz, ref, 1.0 / scale), 95))}
        row.update({f"{name}_Y_ratio": offspecular_ratio(xyz, ref, m) for name, m in masks.items()})
        rows.append(row)
    return {"rows": rows, "images": panels, "inside": inside, "gain_ru": gain, "exposed_gain_ru": 1.0 / scale,
            "frequency_per_um": frequency, "incidence_deg": args.incidence_deg, "azimuth_deg": args.azimuth_deg,
            "field": measured["spec"].key}


# --------------------------------------------------------------------------
# The patch-size factor, measured
# --------------------------------------------------------------------------

def patch_factor_check(sizes_px=(100, 200), slice_size: int = 48, illuminant: str = "E") -> dict:
    """Mean off-specular Y of one random-field statistic at two patch sizes, against :func:`patch_factor`.

    The field is :func:`.procedural.random_field` (0.5 µm correlation, 0.05 µm RMS) at 0.1 µm
    pixels; each patch's σs is a quarter of it, as everywhere here.
    """
    from precompute.reference import reference_xyz
    from precompute.spectra import spectral_weights

    weights = spectral_weights(illuminant)
    wi, wv, inside = normal_incidence_view_grid(slice_size)
    wi, wv = wi[inside], wv[inside]
    mask = offspecular_mask(wi, wv)
    means = []
    for n in sizes_px:
        field = random_field(n, PIXEL_SIZE_UM, correlation_length_um=0.5, rms_height_um=0.05, seed=0)
        xyz = reference_xyz(field.heights_um, field.pixel_size_um, wi, wv, weights)
        means.append(float(xyz[mask, 1].mean()))
    small, large = (n * PIXEL_SIZE_UM for n in sizes_px)
    return {"patches_um": (small, large), "mean_offspec_Y": tuple(means), "measured_ratio": means[0] / means[1],
            "predicted_ratio": patch_factor(small, paper_patch_um=large)}


# --------------------------------------------------------------------------
# The whole run
# --------------------------------------------------------------------------

def run_figures(args, log=print) -> dict:
    """Every field of :data:`FIELDS` (or ``args.fields``), Figure 5 and the patch-factor check."""
    start = time.perf_counter()
    wanted = [f for f in FIELDS if not args.fields or f.key in args.fields]
    fields = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        made = [(spec, spec.make(Path(args.data_dir))) for spec in wanted]
    for spec, field in made:
        t0 = time.perf_counter()
        measured = measure_field(spec, field, args, log)
        measured["summary"]["seconds"] = time.perf_counter() - t0
        fields.append(measured)
    result = {"fields": fields}
    corn = next((m for m in fields if m["spec"].key == "corn"), None)
    if corn is not None:
        t0 = time.perf_counter()
        result["figure5"] = figure5(corn, args, log)
        result["figure5"]["seconds"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    result["patch_check"] = patch_factor_check(slice_size=args.check_slice_size, illuminant=args.illuminant)
    result["patch_check"]["seconds"] = time.perf_counter() - t0
    log(f"patch-size factor check: {result['patch_check']['seconds']:.1f} s")
    result["seconds"] = time.perf_counter() - start
    return result


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``python -m analysis figures`` (what :func:`run_figures` reads)."""
    parser.add_argument("--out", required=True, help="output folder (images, CSVs, figures.md)")
    parser.add_argument("--data-dir", default=str(default_data_dir()),
                        help="folder holding the snake skins (default: shared/data beside the repository)")
    parser.add_argument("--fields", type=lambda s: [t for t in s.split(",") if t],
                        help="comma-separated subset of " + ",".join(f.key for f in FIELDS))
    parser.add_argument("--illuminant", default="E", help="E, D65, A or a 'nm, value' CSV file")
    parser.add_argument("--resolution", type=int, default=501, help="table resolution 2N+1 (default 501)")
    parser.add_argument("--slice-size", type=int, default=256, help="slice size for the errors (default 256)")
    parser.add_argument("--image-size", type=int, default=96, help="size of the slice PNGs (default 96)")
    parser.add_argument("--pairs", type=int, default=1000, help="random (ωi, ωv) pairs (default 1000)")
    parser.add_argument("--max-L", type=int, default=8, help="Method M: L = 1…max-L from one bake (default 8)")
    parser.add_argument("--taylor-max-L", type=int, default=25, help="Method B: largest L tried (default 25)")
    parser.add_argument("--converge-tol", type=float, default=DEFAULT_CONVERGE_TOL,
                        help="Method B counts as converged when its w-only slice error p95 is below this")
    parser.add_argument("--incidence-deg", type=float, default=30.0, help="Figure 5: light's polar angle")
    parser.add_argument("--azimuth-deg", type=float, default=90.0,
                        help="Figure 5: light's azimuth from +x (default 90: across the Corn snake's ridges)")
    parser.add_argument("--check-slice-size", type=int, default=48, help="slice size of the patch-factor check")
    parser.add_argument("--seed", type=int, default=0)
