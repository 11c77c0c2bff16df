"""The figures' CSVs, slice images and page from :func:`.figures.run_figures`.

:func:`write_outputs` writes into one folder:

- ``figures.csv``: one row per (field, method, L) with the report's metrics
  (:func:`.report.measure_tables`) and the slice's off-specular share, asymmetry and
  upper / lower ratio; ``fields.csv``: one row per field (set-up, gains, smallest L per
  threshold, Born check, timings); ``figure5.csv``: one row per Figure 5 panel;
- ``{field}_{panel}_{paper|exposed}.png``: the slices at the converted paper exposure and
  at the exposed gain, block-averaged to ``image_size``; ``figure5_{panel}_{…}.png`` a strip
  of the oblique slice across the plane of incidence, at full resolution;
- ``figures.md``: the generated page, with the verdict on each of the paper's claims.

:func:`run_command` is ``python -m analysis figures``.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from precompute import validation as v
from precompute.slices import save_png, srgb_image

from .figures import (
    BORN_EPS,
    BORN_MIN_RADIUS,
    FIELDS,
    FIGURE_M_L,
    PAPER_ARTEFACT_L,
    PAPER_FIG5_GAIN_RU,
    PAPER_PATCH_UM,
    SPECULAR_RADIUS,
    THRESHOLDS,
    asymmetry,
    patch_factor,
    run_figures,
    upper_lower_ratio,
)
from .report_page import _md_table, _pct, write_csv

#: Palette size of the PNGs (adaptive, no dithering): half the bytes of full RGB.
PNG_COLORS = 256
#: Figure 5's strip: views within this distance of the plane of incidence (slice coordinates).
FIG5_STRIP_HALF_WIDTH = 0.3
#: "Two tables suffice": M's L = 2 meets the coarser threshold.
SUFFICE_THRESHOLD = THRESHOLDS[-1]
#: B with L = 3 counts as first-order Born when it matches BR's (:func:`.figures.born_check`) to this.
BORN_TOL = 1e-3
#: A set "lacks" BR's diffracted light when it holds less than this share of it.
LACKS_LIGHT = 0.01


def _panel_label(key: str) -> str:
    if key == "BR":
        return "Reference (BR)"
    if key == "B_2tables":
        return "B, 2 tables (w⁰, w¹ of L = 3)"
    method, L = key.split("_L")
    return f"{method}, L = {L}"


def resample(xyz: np.ndarray, size: int) -> np.ndarray:
    """XYZ image (S, S, 3) area-averaged to (size, size, 3): whole blocks, else Pillow's box filter."""
    s = xyz.shape[0]
    if size >= s:
        return xyz
    if s % size == 0:
        k = s // size
        return xyz.reshape(size, k, size, k, 3).mean(axis=(1, 3))
    from PIL import Image

    channels = [np.asarray(Image.fromarray(xyz[..., c].astype(np.float32), mode="F").resize(
        (size, size), Image.Resampling.BOX)) for c in range(3)]
    return np.stack(channels, axis=-1).astype(np.float64)


def _disc(inside: np.ndarray, xyz_inside: np.ndarray) -> np.ndarray:
    full = np.zeros(inside.shape + (3,))
    full[inside] = xyz_inside
    return full


def field_images(measured: dict, out: Path, image_size: int) -> dict[str, str]:
    """The field's slices at its two gains; returns {panel key: file stem}."""
    s = measured["summary"]
    inside = measured["setup"].inside
    stems = {}
    for key, xyz in measured["images"].items():
        if xyz is None:
            continue
        image = resample(_disc(inside, xyz), image_size)
        stem = f"{s['field']}_{key}"
        save_png(srgb_image(image, s["gain_ru"]), out / f"{stem}_paper.png", PNG_COLORS)
        save_png(srgb_image(image, s["exposed_gain_ru"]), out / f"{stem}_exposed.png", PNG_COLORS)
        stems[key] = stem
    return stems


def _strip(fig5: dict, image: np.ndarray) -> np.ndarray:
    """The columns (or rows) within :data:`FIG5_STRIP_HALF_WIDTH` of the plane of incidence."""
    size = image.shape[0]
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    keep = np.abs(c) < FIG5_STRIP_HALF_WIDTH
    azimuth = fig5["azimuth_deg"] % 180.0
    if math.isclose(azimuth, 90.0):
        return image[:, keep]
    if math.isclose(azimuth, 0.0):
        return image[keep[::-1], :]
    return image


def figure5_images(fig5: dict, out: Path) -> dict[str, str]:
    stems = {}
    for key, xyz in fig5["images"].items():
        image = _strip(fig5, _disc(fig5["inside"], xyz))
        stem = f"figure5_{key}"
        save_png(srgb_image(image, fig5["gain_ru"]), out / f"{stem}_paper.png", PNG_COLORS)
        save_png(srgb_image(image, fig5["exposed_gain_ru"]), out / f"{stem}_exposed.png", PNG_COLORS)
        stems[key] = stem
    return stems


# --------------------------------------------------------------------------
# Verdicts
# --------------------------------------------------------------------------

def _verdict(hits: int, total: int) -> str:
    return "confirmed" if total and hits == total else ("partly" if hits else "not confirmed")


def claim_two_tables(fields: list[dict]) -> tuple[str, list[str]]:
    """"Two tables suffice for all five": M's L = 2 meets :data:`SUFFICE_THRESHOLD` on each field."""
    lines, hits = [], 0
    for m in fields:
        s, r = m["summary"], m["M"].get(2)
        if r is None:
            continue
        ok = r["slice_err_p95"] <= SUFFICE_THRESHOLD
        hits += ok
        lines.append(f"  - {s['title']}: M L = 2 p95 {_pct(r['slice_err_p95'])}, mean {_pct(r['slice_err_mean'])}, "
                     f"ΔE00 p95 {r['slice_de2000_exposed_p95']:.1f} (exposed) / {r['slice_de2000_p95']:.1f} "
                     f"(paper exposure); smallest L for 2 %: {_L(s['M_L_for_2%'], max(m['M']))}, "
                     f"for 1 %: {_L(s['M_L_for_1%'], max(m['M']))}"
                     + ("" if ok else " — **L = 2 misses 2 %**"))
    return _verdict(hits, len(lines)), lines


def claim_born(fields: list[dict]) -> tuple[str, list[str]]:
    """"B with 3 tables is first-order Born" (and B needs 3 tables for any diffraction colour)."""
    lines, hits, total = [], 0, 0
    for m in fields:
        s, B = m["summary"], m["B"]
        if 3 not in B or "born_err_max" not in s:
            continue
        total += 1
        b2 = next((r for r in m["rows"] if r["variant"] == "w0_w1_of_L3"), None)
        br_asym = _reference_asymmetry(m)
        ok = s["born_err_max"] <= BORN_TOL and (b2 is None or b2["offspec_Y_ratio"] < LACKS_LIGHT)
        hits += ok
        lines.append(
            f"  - {s['title']}: B L = 3 vs first-order Born from BR(±εh) (ε = {BORN_EPS:g}, {s['born_pairs']} pairs "
            f"with |(u, v)| > {BORN_MIN_RADIUS:g}) "
            f"p95 {s['born_err_p95']:.1e}, max {s['born_err_max']:.1e}; asymmetry BR {br_asym:.2f}, "
            f"M L = 2 {m['M'][2]['asymmetry']:.2f}, B L = 3 {B[3]['asymmetry']:.2f}; upper / lower light BR "
            f"{_reference_upper_lower(m):.2f}, B L = 3 {B[3]['upper_lower_ratio']:.2f}"
            + (f"; B with 2 tables holds {_pct(b2['offspec_Y_ratio'])} of BR's off-specular light" if b2 else ""))
    return _verdict(hits, total), lines


def _reference_asymmetry(m: dict) -> float:
    return asymmetry(m["setup"].inside, m["setup"].ref_slice)


def _reference_upper_lower(m: dict) -> float:
    return upper_lower_ratio(m["setup"].inside, m["setup"].ref_slice)


def claim_artefacts(fields: list[dict]) -> tuple[str, list[str]]:
    """"More tables than 3 bring artefacts (L = 25) until B converges (L = 67)".

    Confirmed where B's error rises above L = 3's for some larger L *and* B is still not
    converged at L = 25 on every field; partly where only one of the two holds anywhere.
    """
    lines, overshoots, unconverged = [], 0, 0
    for m in fields:
        s, B, M = m["summary"], m["B"], m["M"]
        if 3 not in B:
            continue
        worse = [L for L in sorted(B) if L > 3 and B[L]["slice_err_p95"] > B[3]["slice_err_p95"]]
        overshoots += bool(worse)
        floor = M[max(M)]["slice_err_p95"]
        text = (f"  - {s['title']}: B p95 " + ", ".join(f"L={L} {_pct(B[L]['slice_err_p95'])}" for L in sorted(B))
                + f"; above L = 3's at L = {', '.join(map(str, worse)) or 'none'}")
        if PAPER_ARTEFACT_L in B:
            r = B[PAPER_ARTEFACT_L]
            converged = r["slice_err_p95"] <= 1.1 * floor + 1e-4
            unconverged += not converged
            text += (f"; L = {PAPER_ARTEFACT_L}: p95 {_pct(r['slice_err_p95'])} (w-only {_pct(r['slice_werr_p95'])}) "
                     f"against M's converged {_pct(floor)}: " + ("converged" if converged else "**not converged**"))
        elif s.get("B_converged_L"):
            text += (f"; converged (w-only p95 ≤ {_pct(s['converge_tol'])}) from L = {s['B_converged_L']}, so at "
                     f"L = {PAPER_ARTEFACT_L} too (the Taylor remainder only falls from there)")
        lines.append(text)
    n = len(lines)
    verdict = ("confirmed" if n and overshoots == n and unconverged == n
               else "partly" if overshoots or unconverged else "not confirmed")
    return verdict, lines


def claim_corn(fig5: dict | None) -> tuple[str, list[str]]:
    """"M with 2 tables shows the Corn snake's secondary highlights; B cannot with few tables"."""
    if fig5 is None:
        return "not measured", []
    rows = {r["panel"]: r for r in fig5["rows"]}
    m2, b2, b3 = rows.get("M_L2"), rows.get("B_2tables"), rows.get("B_L3")
    lines = []
    for key, r in rows.items():
        if key == "BR":
            continue
        lines.append(f"  - {_panel_label(key)}: share of BR's light off the mirror {r['offspec_Y_ratio']:.3g}, "
                     f"in order 1 {r['order1_Y_ratio']:.3g}, in order 2 {r['order2_Y_ratio']:.3g}; p95 "
                     f"{_pct(r['err_p95'])}, ΔE00 p95 {r['de2000_p95']:.1f} ({PAPER_FIG5_GAIN_RU:g} paper RU) / "
                     f"{r['de2000_exposed_p95']:.1f} (exposed)")
    m2_ok = m2 is not None and all(abs(m2[f"{k}_Y_ratio"] - 1.0) <= 0.1 for k in ("offspec", "order1", "order2"))
    b_lacks = b2 is not None and b2["offspec_Y_ratio"] < LACKS_LIGHT
    if b3 is not None:
        lines.append(f"  - B needs L = 3 for any diffraction colour here, and L = 3 puts "
                     f"{b3['order1_Y_ratio']:.2f}× BR's light into order 1 and "
                     f"{b3['order2_Y_ratio']:.2f}× into order 2")
    return _verdict(int(m2_ok) + int(b_lacks), 2), lines


def claim_order_of_magnitude(fields: list[dict]) -> tuple[str, list[str]]:
    """"M needs an order of magnitude fewer tables than B" at equal error."""
    lines, hits = [], 0
    for m in fields:
        s = m["summary"]
        L_b = s["B_equal_error_L"]
        ratio = L_b / 2 if L_b else math.nan
        hits += bool(L_b and ratio >= 10)
        shown = f"L = {L_b} ({ratio:.1f}× the tables)" if L_b else f"more than {s['B_max_L']}"
        lines.append(f"  - {s['title']}: B needs {shown} to match M L = 2's "
                     f"{_pct(m['M'][2]['slice_err_p95'])}; for 1 %: M L {_Lrel(s['M_L_for_1%'], max(m['M']))}, "
                     f"B L {_Lrel(s['B_L_for_1%'], s['B_max_L'])}")
    return _verdict(hits, len(lines)), lines


CLAIMS = (
    ("Two tables suffice for all five fields (Figs. 3–4)", claim_two_tables),
    ("Method B with three tables is the first-order Born approximation (upper and lower blobs alike)", claim_born),
    ("Method B beyond three tables shows artefacts (L = 25) until it converges (L = 67)", claim_artefacts),
    ("An order of magnitude fewer tables than Method B", claim_order_of_magnitude),
)


def verdicts(result: dict) -> list[tuple[str, str, list[str]]]:
    """(claim, verdict, evidence lines) for each claim the page checks."""
    out = [(title, *judge(result["fields"])) for title, judge in CLAIMS]
    out.append(("The Corn snake's secondary highlights with two tables at 1000 RU (Fig. 5); B cannot with few",
                *claim_corn(result.get("figure5"))))
    return out


# --------------------------------------------------------------------------
# The page
# --------------------------------------------------------------------------

def _setup_lines(result: dict, args) -> list[str]:
    fields = result["fields"]
    header = ["field", "kind", "pixels", "patch", "height range", "max phase 4πΔh/λmin", "height chosen as"]
    table = [[s["title"], s["kind"], s["size_px"], f"{s['patch_um']:g} µm", f"{s['height_range_um']:.3f} µm",
              f"{s['max_phase_rad']:.1f} rad", m["spec"].height_note] for m in fields for s in [m["summary"]]]
    s0 = fields[0]["summary"] if fields else {}
    return (["# The paper's Figures 3, 4 and 5 for its five test fields", "",
             "Generated by `python -m analysis figures` "
             f"({result['seconds']:.0f} s). Every number below is in `figures.csv`, `fields.csv` and "
             "`figure5.csv`.", "",
             "## Set-up", ""] + _md_table(header, table) + ["",
            f"Pixel size 0.1 µm, σs = patch/4 = {s0.get('sigma_s_um', math.nan):g} µm, illuminant {args.illuminant}, "
            f"CIE 1931 2°, 380–780 nm in 5 nm steps. Tables on the paper's grid: {args.resolution}² texels, "
            f"u = 2 (i/N)⁵, Method M on w ∈ [−2, 0] with L = 1…{args.max_L} from one bake, Method B (mean-centred "
            f"heights, float64) at odd L up to {args.taylor_max_L}. Errors against Method BR on the normal-incidence "
            f"slice ({args.slice_size}², {len(fields[0]['setup'].ref_slice) if fields else 0} views) and on "
            f"{args.pairs} random (ωi, ωv) pairs: |ΔXYZ| over the reference's p99.5 Y of the same set; ΔE00 is "
            "CIEDE2000 of the displayed colours (XYZ × gain → sRGB, clipped). Off-specular: views with |(u, v)| > "
            f"{SPECULAR_RADIUS:g}.", ""])


def _units_lines(result: dict) -> list[str]:
    fields = result["fields"]
    patch = fields[0]["summary"]["patch_um"] if fields else 10.0
    factor = patch_factor(patch)
    pc = result["patch_check"]
    gains = [[s["title"], f"{s['paper_gain_ru']:g}", f"{s['gain_ru']:.3g}", f"{s['exposed_gain_ru']:.3g}",
              f"{s['scale_slice_ru']:.3g}"] for m in fields for s in [m["summary"]]]
    return ["## Exposure: the paper's relative units and this project's", "",
            f"The paper's patches are {PAPER_PATCH_UM:g} µm (4σs = {PAPER_PATCH_UM:g} µm, σs = "
            f"{PAPER_PATCH_UM / 4:g} µm); these are {patch:g} µm (σs = {patch / 4:g} µm). In relative units a mirror's "
            "peak is 1 for any patch, and its lobe covers ∫ du dv = λ²/(4πσs²) (docs/MODEL.md §7). By Parseval every "
            "field's windowed |S|² has that same integral (Σ|F|² = mean |p|² = 1), and a diffraction pattern spreads "
            "it over an angular extent set by the structure, not by σs. So the diffraction colours' level in "
            f"relative units scales as 1/σs²: here they are (σs,paper/σs)² = ({PAPER_PATCH_UM:g}/{patch:g})² = "
            f"**{factor:.2f}×** brighter than in the paper, and the paper's exposure G corresponds to G/{factor:.2f} "
            f"here: 4000 RU → {4000 / factor:.1f} RU, 20000 RU → {20000 / factor:.0f} RU, 1000 RU → "
            f"{1000 / factor:.1f} RU.", "",
            f"Measured: one random-field statistic (0.5 µm correlation, 0.05 µm RMS) at {pc['patches_um'][0]:g} and "
            f"{pc['patches_um'][1]:g} µm patches has mean off-specular Y {pc['mean_offspec_Y'][0]:.3g} and "
            f"{pc['mean_offspec_Y'][1]:.3g} RU: ratio **{pc['measured_ratio']:.2f}**, predicted "
            f"{pc['predicted_ratio']:.2f}.", "",
            "The slices are shown at that converted paper exposure and at the *exposed* gain, which maps the "
            "reference's 99.5th-percentile Y to display white (as `analysis/report.py` does).", ""] + _md_table(
        ["field", "paper (its RU)", "converted (RU here)", "exposed (RU)", "reference p99.5 Y (RU)"], gains) + [""]


def _slice_lines(result: dict, stems: dict[str, dict]) -> list[str]:
    out = ["## The slices (paper Figs. 3–4): light along the normal, views over the hemisphere", ""]
    for m in result["fields"]:
        s = m["summary"]
        keys = [k for k in stems[s["field"]]]
        out += [f"### {s['title']}", "", "| | " + " | ".join(_panel_label(k) for k in keys) + " |",
                "|---|" + "|".join("---" for _ in keys) + "|"]
        for gain_key, label in (("paper", f"{s['paper_gain_ru']:g} paper RU = {s['gain_ru']:.3g} RU"),
                                ("exposed", f"exposed, {s['exposed_gain_ru']:.3g} RU")):
            out.append(f"| {label} | " + " | ".join(f"![]({stems[s['field']][k]}_{gain_key}.png)" for k in keys)
                       + " |")
        out.append("")
    return out


def _error_lines(result: dict) -> list[str]:
    header = ["method", "L", "slice p95", "slice mean", "w-only p95", "pairs p95", "ΔE00 p95 / mean (paper exp.)",
              "ΔE00 p95 / mean (exposed)", "off-spec. light / BR", "asymmetry"]
    out = ["## Error of each L against Method BR", "",
           "Slice and pair errors are |ΔXYZ| relative to p99.5 Y; w-only is the series at the nearest texel against BR "
           "there (no interpolation). Off-spec. light: Σ Y off the mirror lobe over BR's. Asymmetry: "
           "Σ|Y(x, y) − Y(−x, −y)| / Σ(Y(x, y) + Y(−x, −y)) off the mirror lobe (BR's is in the first row).", ""]
    for m in result["fields"]:
        s = m["summary"]
        table = [["BR", "–", "0", "0", "0", "0", "0", "0", "1", f"{_reference_asymmetry(m):.3f}"]]
        for r in m["rows"]:
            label = "B (2 of L = 3)" if r["variant"] else ("M" if r["method"] == "chebyshev" else "B")
            table.append([label, r["L"], _pct(r["slice_err_p95"]), _pct(r["slice_err_mean"]),
                          _pct(r["slice_werr_p95"]), _pct(r["pairs_err_p95"]),
                          f"{r['slice_de2000_p95']:.2f} / {r['slice_de2000_mean']:.2f}",
                          f"{r['slice_de2000_exposed_p95']:.2f} / {r['slice_de2000_exposed_mean']:.2f}",
                          f"{r['offspec_Y_ratio']:.3g}",
                          f"{r['asymmetry']:.3f}" if r["offspec_Y_ratio"] >= LACKS_LIGHT else "– (no light)"])
        out += [f"### {s['title']}", ""] + _md_table(header, table) + [""]
    return out


def summary_table_lines(result: dict) -> list[str]:
    """One line per field: M's p95 at L = 1…4, B's at L = 3, the smallest L per threshold."""
    header = (["field"] + [f"M L = {L}" for L in FIGURE_M_L] + ["B L = 3", "B at M L = 2's error"]
              + [f"smallest M L ≤ {t:.0%}" for t in THRESHOLDS] + [f"smallest B L ≤ {t:.0%}" for t in THRESHOLDS])
    table = []
    for m in result["fields"]:
        s, M, B = m["summary"], m["M"], m["B"]
        L_b = s["B_equal_error_L"]
        table.append([s["title"]] + [_pct(M[L]["slice_err_p95"]) if L in M else "–" for L in FIGURE_M_L]
                     + [_pct(B[3]["slice_err_p95"]) if 3 in B else "–",
                        f"L = {L_b} ({_pct(B[L_b]['slice_err_p95'])})" if L_b else f"> {s['B_max_L']}"]
                     + [_L(s[f"M_L_for_{t:.0%}"], max(M)) for t in THRESHOLDS]
                     + [_L(s[f"B_L_for_{t:.0%}"], s["B_max_L"]) for t in THRESHOLDS])
    return ["## Summary: slice error p95 per L", ""] + _md_table(header, table) + [""]


def _L(value, largest) -> str:
    return str(value) if value is not None else f"> {largest}"


def _Lrel(value, largest) -> str:
    """"= L" or "> largest" after the letter L."""
    return f"= {value}" if value is not None else f"> {largest}"


def _figure5_lines(result: dict, stems: dict[str, str]) -> list[str]:
    fig5 = result.get("figure5")
    if fig5 is None:
        return []
    f = fig5["frequency_per_um"]
    keys = list(stems)
    header = ["panel", "p95", "mean", "ΔE00 p95 (paper exp.)", "ΔE00 p95 (exposed)", "off-spec. light / BR",
              "order 1 / BR", "order 2 / BR"]
    table = [[_panel_label(r["panel"]), _pct(r["err_p95"]), _pct(r["err_mean"]), f"{r['de2000_p95']:.2f}",
              f"{r['de2000_exposed_p95']:.2f}", f"{r['offspec_Y_ratio']:.3g}", f"{r['order1_Y_ratio']:.3g}",
              f"{r['order2_Y_ratio']:.3g}"] for r in fig5["rows"]]
    return (["## Figure 5: the Corn snake's secondary highlights at oblique incidence", "",
             f"Light at θi = {fig5['incidence_deg']:g}°, azimuth {fig5['azimuth_deg']:g}° (in the plane of the skin's "
             f"strongest grating vector f = ({f[0]:.2g}, {f[1]:.2g}) µm⁻¹, i.e. across its ridges); the images are "
             f"the strip of views within {FIG5_STRIP_HALF_WIDTH:g} of the plane of incidence (mirror direction "
             "lower, the light's side upper). Order n: views with (u, v) on ±n λ f for λ in the spectrum "
             "(within 0.15 across it). Exposures: the paper's 1000 RU = "
             f"{fig5['gain_ru']:.3g} RU here, and exposed {fig5['exposed_gain_ru']:.3g} RU.", "",
             "| | " + " | ".join(_panel_label(k) for k in keys) + " |", "|---|" + "|".join("---" for _ in keys) + "|"]
            + [f"| {label} | " + " | ".join(f"![]({stems[k]}_{g}.png)" for k in keys) + " |"
               for g, label in (("paper", f"{PAPER_FIG5_GAIN_RU:g} paper RU"), ("exposed", "exposed"))]
            + [""] + _md_table(header, table) + [""])


def _claim_lines(result: dict) -> list[str]:
    out = ["## The paper's claims", ""]
    for n, (title, verdict, evidence) in enumerate(verdicts(result), 1):
        out += [f"{n}. **{title}**: *{verdict}*."] + evidence
    return out + [""]


def _timing_lines(result: dict) -> list[str]:
    header = ["field", "total (s)", "BR, slice + pairs (s)", "M bake (s)", "B bakes (s)",
              "rest: BR at texel centres, measuring each L (s)", "M nodes"]
    table = [[s["title"], f"{s['seconds']:.0f}", f"{s['br_s']:.0f}", f"{s['M_bake_s']:.1f}", f"{s['B_bake_s']:.0f}",
              f"{s['seconds'] - s['br_s'] - s['M_bake_s'] - s['B_bake_s']:.0f}", s["node_count"]]
             for m in result["fields"] for s in [m["summary"]]]
    extra = []
    if "figure5" in result and "seconds" in result["figure5"]:
        extra.append(f"Figure 5 (its BR slice): {result['figure5']['seconds']:.0f} s.")
    if "seconds" in result["patch_check"]:
        extra.append(f"Patch-size check: {result['patch_check']['seconds']:.0f} s.")
    return (["## Run time", "", f"Whole run: {result['seconds']:.0f} s. " + " ".join(extra), ""]
            + _md_table(header, table) + [""])


def write_page(result: dict, args, out: Path, stems: dict, fig5_stems: dict) -> Path:
    lines = _setup_lines(result, args) + _units_lines(result) + summary_table_lines(result)
    lines += _claim_lines(result) + _slice_lines(result, stems) + _figure5_lines(result, fig5_stems)
    lines += _error_lines(result) + _timing_lines(result)
    path = out / "figures.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def write_outputs(result: dict, args, log=print) -> Path:
    """Every file into ``args.out``; returns the page's path."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv([r for m in result["fields"] for r in m["rows"]], out / "figures.csv")
    write_csv([m["summary"] for m in result["fields"]], out / "fields.csv")
    stems = {m["summary"]["field"]: field_images(m, out, args.image_size) for m in result["fields"]}
    fig5_stems = {}
    if "figure5" in result:
        fig5 = result["figure5"]
        write_csv([{"field": fig5["field"], "incidence_deg": fig5["incidence_deg"],
                    "azimuth_deg": fig5["azimuth_deg"], **r} for r in fig5["rows"]], out / "figure5.csv")
        fig5_stems = figure5_images(fig5, out)
    path = write_page(result, args, out, stems, fig5_stems)
    log(f"wrote {path}")
    return path


def check_figures(args) -> None:
    """Every option of ``figures`` against the rules, before its run of minutes (raises InputError)."""
    v.check_output_folder(args.out, "--out")
    if not Path(args.data_dir).is_dir():
        raise v.InputError(f"--data-dir {args.data_dir}: no such folder (it holds the snake skins)")
    unknown = set(args.fields or ()) - {f.key for f in FIELDS}
    if unknown:
        raise v.InputError(f"--fields: unknown field(s) {', '.join(sorted(unknown))}; choose from "
                           + ", ".join(f.key for f in FIELDS))
    v.check_illuminant(args.illuminant, "--illuminant")
    max_L = v.check_max_L(args.max_L, "chebyshev", "--max-L")
    taylor_L = v.check_max_L(args.taylor_max_L, "taylor", "--taylor-max-L")
    if max_L < max(FIGURE_M_L):
        raise v.InputError(f"--max-L {max_L}: the figures show Method M with L = {min(FIGURE_M_L)}–{max(FIGURE_M_L)}")
    if taylor_L < 3:
        raise v.InputError(f"--taylor-max-L {taylor_L}: the figures show Method B with 3 tables at least")
    v.check_resolution(args.resolution, "taylor", taylor_L, name="--resolution")
    for flag in ("slice_size", "image_size", "check_slice_size"):
        v.check_slice_size(getattr(args, flag), v.slice_bytes_per_pixel(max_L), "--" + flag.replace("_", "-"))
    if args.pairs < 1:
        raise v.InputError(f"--pairs {args.pairs}: at least one direction pair is needed")
    v.check_tolerance(args.converge_tol, "--converge-tol")
    v.check_incidence_deg(args.incidence_deg, "--incidence-deg")
    if not math.isfinite(args.azimuth_deg):
        raise v.InputError(f"--azimuth-deg {args.azimuth_deg:g}: must be a finite angle in degrees")


def run_command(args) -> int:
    """``python -m analysis figures``: every option checked, then measure and write; progress on stderr
    unless quiet."""
    check_figures(args)
    quiet = getattr(args, "quiet", False)
    log = (lambda message: None) if quiet else (lambda message: print(message, file=sys.stderr, flush=True))
    write_outputs(run_figures(args, log), args, log)
    return 0
