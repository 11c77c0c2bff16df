"""The report's page: ``metrics.csv``, ``albedo.csv``, slice images, plots and ``report.md`` from
:func:`.report.run_measurements`.

:func:`write_outputs` writes everything into one folder. Errors are fractions of the
reference's 99.5th-percentile Y (shown as %), memory in MiB, bake times in seconds;
the shader-cost column is in the units its ``shader_cost_kind`` names. Extra sections
(Markdown lines, e.g. the stability cases of ``studies/stability.py``) come from the
caller and are placed after the summary.
"""
from __future__ import annotations

import csv
import json
import math
import warnings
from pathlib import Path

import numpy as np

from precompute.coherence import default_sigma_s_um
from precompute.errorbound import auto_L
from precompute.geometry import SKIN_F0
from precompute.slices import save_png, srgb_image

from .albedo import SPECULAR_CONE_TOL
from .report import FIGURE_B_L, FIGURE_M_L, Setup, exposure_gain

#: Errors within this fraction count as equal (converged tables share the interpolation floor).
EQUAL_ERROR_SLACK = 0.01


def write_csv(rows: list[dict], path: Path) -> None:
    """``metrics.csv``: one row per (method, L, resolution), every key of every row as a column."""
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
    """Error against memory, against shader cost (with the Pareto front) and the error split; file names."""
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
            for r, xi, yi in zip(sel, x, y, strict=True):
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
    """A fraction as a percentage with two significant digits ("–" for none)."""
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
    """Bytes as MiB."""
    return f"{b / 2**20:.1f}"


def _md_table(header: list[str], lines: list[list]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in line) + " |" for line in lines]
    return out


def write_report(result: dict, args, out: Path, plots: list[str], sections: tuple[list[str], ...] = ()) -> Path:
    """``report.md`` in ``out``; ``sections`` (Markdown lines each) follow the summary."""
    lines = _setup_lines(result, args)
    lines += _slice_lines(result, args)
    lines += _error_table_lines(result, args, plots)
    lines += _resolution_lines(result, args)
    lines += _estimator_lines(result, args)
    lines += albedo_lines(result, args)
    lines += summary_lines(result, args)
    for section in sections:
        lines += section
    if "scene" in result:
        from . import scene_gain

        lines += scene_gain.report_lines(result["scene"])
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _main_rows(result: dict, args) -> tuple[dict, dict]:
    """(Method M rows, Method B rows) at the main resolution, by L."""
    main = [r for r in result["rows"] if r["resolution"] == args.resolution]
    M = {r["L"]: r for r in main if r["method"] == "chebyshev"}
    B = {r["L"]: r for r in main if r["method"] == "taylor"}
    return M, B


def _setup_lines(result: dict, args) -> list[str]:
    setup, field, res = result["setup"], result["field"], args.resolution
    name = Path(args.heightfield).name
    return [f"# Error report: {name}", "", (
        f"Height field `{name}`: {field.nx} × {field.ny} px, pixel {field.pixel_size_um:g} µm, "
        f"height range {field.height_range_um:.3f} µm (full scale {args.height_um} µm). Illuminant {args.illuminant}, "
        f"tables {res} × {res} (paper grid, u = 2 (i/N)^5), Method M domain `{args.domain}`, gain {args.gain:g} RU. "
        f"Errors against Method BR: the normal-incidence slice ({args.slice_size}² image, "
        f"{len(setup.ref_slice)} view directions inside the disc) and {len(setup.ref_pairs)} random (ωi, ωv) pairs "
        f"(each uniform in solid angle, θ ≤ 80°). |ΔXYZ| is relative to the reference's 99.5th-percentile Y over "
        f"the same set (slice: {setup.scale_slice:.3g} RU, pairs: {setup.scale_pairs:.3g} RU). ΔE00 is CIEDE2000 of "
        f"the displayed slice (XYZ × gain → sRGB, clipped). BR took {result['br_time_s']:.0f} s for all of them."), ""]


def _slice_lines(result: dict, args) -> list[str]:
    panels = [("reference", "Reference (BR)")] + [(f"M_L{L}", f"M, L = {L}") for L in FIGURE_M_L if L <= args.max_L]
    panels += [(f"B_L{L}", f"B, L = {L}") for L in FIGURE_B_L if f"B_L{L}" in result["images"]]
    return ["## BRDF slices (normal incidence, like the paper's Figures 3–4)", "",
            "| " + " | ".join(t for _, t in panels) + " |", "|" + "|".join("---" for _ in panels) + "|",
            "| " + " | ".join(f"![{t}](slice_{k}.png)" for k, t in panels) + " |",
            "| " + " | ".join(f"![{t}, exposed](slice_{k}_exposed.png)" for k, t in panels) + " |", "",
            f"Top row: gain {args.gain:g} RU. Bottom row: gain {exposure_gain(result['setup']):.3g} RU, which maps "
            f"the reference's 99.5th-percentile Y to display white (in this project's units, docs/MODEL.md §3, "
            f"a gain of {args.gain:g} RU clips most of the slice to white).", ""]


def _shader_cost_note(kind: str) -> str:
    if kind.startswith("numpy"):
        return (" — the NumPy evaluator (`Tables.evaluate`, the shaders' specification) on this CPU "
                "(`python -m analysis report`; `studies/full_report.py` times the GLSL shader instead), so these "
                "are CPU numbers and only their ratios between L carry over to a GPU.")
    return (" — `benchmarks/glsl_speed.frame_time_s`: seconds per 1024² frame of the GLSL shader (median of 5 "
            "frames). Where the OpenGL context is Mesa llvmpipe (the project's machines) that is CPU software "
            "rendering, so only the ratios between L carry over to a GPU.")


def _error_table_lines(result: dict, args, plots: list[str]) -> list[str]:
    M, B = _main_rows(result, args)
    header = ["method", "L", "memory f32 / f16 (MiB)", "bake (s)", "shader cost", "slice mean", "slice p95",
              "slice max", "ΔE00 mean / p95", "ΔE00 p95 exposed", "pairs mean", "pairs p95", "pairs max",
              "w-only slice p95", "w-only pairs p95", "interp. slice p95 (total − w)"]
    rows = [M[L] for L in sorted(M)] + [B[L] for L in sorted(B)]
    table = []
    for r in rows:
        table.append([
            "M" if r["method"] == "chebyshev" else "B", r["L"],
            f"{_mb(r['bytes_float32'])} / {_mb(r['bytes_float16'])}", f"{r['bake_s']:.1f}",
            f"{r['shader_cost']:.3g}", _pct(r["slice_err_mean"]), _pct(r["slice_err_p95"]), _pct(r["slice_err_max"]),
            f"{r['slice_de2000_mean']:.2f} / {r['slice_de2000_p95']:.2f}", f"{r['slice_de2000_exposed_p95']:.2f}",
            _pct(r["pairs_err_mean"]), _pct(r["pairs_err_p95"]), _pct(r["pairs_err_max"]), _pct(r["slice_werr_p95"]),
            _pct(r["pairs_werr_p95"]), _pct(r["slice_interp_p95"])])
    kind = rows[0]["shader_cost_kind"] if rows else ""
    return (["## Error against L", ""] + _md_table(header, table)
            + ["", f"Shader cost: `{kind}`" + _shader_cost_note(kind),
               "Method M's bake time is one bake that serves every L ≤ max L; Method B's is one `bake_taylor(L)` "
               "per row.", "",
               f"![error vs memory]({plots[0]}) ![error vs run time]({plots[1]})", "", f"![error split]({plots[2]})",
               ""])


def _resolution_lines(result: dict, args) -> list[str]:
    header = ["resolution", "L", "total slice p95", "w-only slice p95", "interp. slice p95", "total pairs p95",
              "w-only pairs p95", "ΔE00 p95", "ΔE00 p95 exposed"]
    table = []
    cheb_rows = (r for r in result["rows"] if r["method"] == "chebyshev")
    for r in sorted(cheb_rows, key=lambda r: (r["L"], r["resolution"])):
        if r["L"] in (1, 2, 3, args.max_L):
            table.append([r["resolution"], r["L"], _pct(r["slice_err_p95"]), _pct(r["slice_werr_p95"]),
                          _pct(r["slice_interp_p95"]), _pct(r["pairs_err_p95"]), _pct(r["pairs_werr_p95"]),
                          f"{r['slice_de2000_p95']:.2f}", f"{r['slice_de2000_exposed_p95']:.2f}"])
    return (["## The two error sources against texel resolution (Method M)", "",
             "w-only: the series at the texel nearest each direction against BR at that texel's (u, v) and the true "
             "w (no interpolation). Interpolation: total − w-only. With the converged tables (largest L) the total "
             "error is the interpolation error alone.", ""]
            + _md_table(header, table) + [""])


def _estimator_lines(result: dict, args) -> list[str]:
    cheb = result["cheb_main"]
    M, _ = _main_rows(result, args)
    table = []
    for L in sorted(M):
        e, m = M[L]["estimated_err"], M[L]["texel_Y_err_max_rel_peak"]
        table.append([L, f"{e:.2e}", f"{m:.2e}", f"{e / m:.1f}" if m > 0 else "–"])
    with warnings.catch_warnings():  # a tolerance no L meets is part of the table, not a problem
        warnings.simplefilter("ignore")
        picks = ", ".join(f"tolerance {t:g} → L = {auto_L(cheb, t)}" for t in (1e-1, 1e-2, 1e-3, 1e-4))
    return (["## Choosing L from the tables alone (`estimate_error_by_L`, `auto_L`)", "",
             "The estimate is the Chebyshev tail bound Σ_{m≥L} |c_m| (max over texels, Y) plus the bake's sample "
             "error, relative to the peak sample (`meta['truncation_error_by_L']`, `meta['sample_error']`, "
             f"`meta['peak_Y']` = {cheb.meta['peak_Y']:.3g}). It bounds the w-approximation at every texel centre "
             "and every w; it says nothing about the (u, v) interpolation, which depends on the resolution. "
             "Measured: max over the slice's texel centres of |ΔY| (without the factor C·n·ωi) relative to the same "
             "peak.", ""]
            + _md_table(["L", "estimate (bound)", "measured max at texels", "ratio"], table)
            + ["", f"auto_L: {picks}", ""])


def albedo_rows(albedos: list) -> list[dict]:
    """``albedo.csv``: one row per incidence angle (:class:`.albedo.Albedo`), fractions of the incident light."""
    return [{"incidence_deg": a.incidence_deg, "albedo": a.albedo, "fresnel": a.fresnel, "ratio": a.ratio,
             "energy": a.energy, "departure": a.departure, "specular": a.specular, "lobe_fraction": a.lobe_fraction,
             "cone_radius_uv": a.cone_radius_uv}
            for a in albedos]


def albedo_lines(result: dict, args) -> list[str]:
    """The "Physical brightness" section: the directional albedo per incidence angle (none: no section)."""
    albedos = result["albedo"]
    if not albedos:
        return []
    field = result["field"]
    sigma = default_sigma_s_um(field.size_um)
    table = [[f"{a.incidence_deg:g}°", f"{a.albedo:.4f}", f"{a.fresnel:.4f}", f"{a.ratio:.3f}", f"{a.energy:.3f}",
              f"{a.departure:+.3f}", _pct(a.lobe_fraction)] for a in albedos]
    return (["## Physical brightness: directional albedo", "",
             f"ρ(θi) = ∫ f cos θv dωv of the physical BRDF (docs/MODEL.md §7: R(θd)·(4πσs²/λ²)·(G/w²)·|S|², Schlick R "
             f"with F0 = {SKIN_F0:g}, σs = {sigma:g} µm), luminance Y of illuminant {args.illuminant}, by Method BR "
             "over the visible hemisphere (`analysis.albedo`, light at azimuth 90° as in the slices): the fraction "
             "of the incident light the patch reflects. R(θi) is a flat mirror's. *In the lobes*: the part of ρ "
             f"outside the specular cone |(u, v)| < {albedos[0].cone_radius_uv:.3f} around the mirror direction, "
             f"which holds all but {SPECULAR_CONE_TOL:g} of a flat field's lobe. ρ/R = energy + departure. *Energy*: "
             "the share of the incident light the lobes (4πσs²/λ²)|S|² keep above the horizon; the rest is "
             "diffracted below it and lost. *Departure*: the formula's own excess, since it weighs each direction by "
             "R(θd)·G/w² rather than R(θi): above it toward the normal at oblique incidence and far from the mirror "
             "direction, 0 for a flat field with a narrow lobe.", ""]
            + _md_table(["θi", "ρ(θi)", "R(θi)", "ρ / R", "energy", "departure", "in the lobes"], table) + [""])


def equal_error_L(B: dict, target: float, key: str) -> int | None:
    """Smallest B L whose ``key`` error is at most ``target`` (within 1 %; None if none)."""
    for L in sorted(B):
        if B[L][key] <= target * (1.0 + EQUAL_ERROR_SLACK):
            return L
    return None


def summary_lines(result: dict, args) -> list[str]:
    """The "Summary in numbers" section: Method M at L = 2 and the equal-error Method B L."""
    M, B = _main_rows(result, args)
    out = ["## Summary in numbers", ""]
    if 2 in M:
        m2 = M[2]
        out.append(f"- Method M with L = 2: slice error p95 {_pct(m2['slice_err_p95'])} "
                   f"(w-only {_pct(m2['slice_werr_p95'])}), ΔE00 p95 {m2['slice_de2000_p95']:.2f} "
                   f"(exposed: {m2['slice_de2000_exposed_p95']:.2f}), pairs p95 {_pct(m2['pairs_err_p95'])}; "
                   f"{_mb(m2['bytes_float32'])} MiB in float32.")
        for key, what in (("slice_werr_p95", "w-only slice error"), ("slice_err_p95", "total slice error")):
            L_b = equal_error_L(B, m2[key], key)
            needed = L_b if L_b else f"> {max(B) if B else 0}"
            out.append(f"- Method B needs L = {needed} to match M L = 2's {what} ({_pct(m2[key])}).")
    if M and B:
        out += ["", "Equal error: for each Method M L, the smallest Method B L whose total slice error p95 is no "
                "larger (within 1 %, at the same texel grid), and what it costs.", ""]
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
                          f"{b['bytes_float32'] / m['bytes_float32']:.1f}×",
                          f"{b['shader_cost'] / m['shader_cost']:.1f}×", f"{b['bake_s'] / m['bake_s']:.1f}×"])
        out += _md_table(header, table) + [""]
    if B:
        conv = result["taylor_converged_at"]
        out.append(f"- Method B reaches a w-only slice error p95 ≤ {args.converge_tol:g} at L = {conv}." if conv else
                   f"- Method B did not reach a w-only slice error p95 ≤ {args.converge_tol:g} up to L = {max(B)}.")
    out.append("")
    return out


def write_outputs(result: dict, args, log=print, sections: tuple[list[str], ...] = ()) -> Path:
    """Every file of the report into ``args.out``; returns the path of ``report.md``."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(result["rows"], out / "metrics.csv")
    if result["albedo"]:
        write_csv(albedo_rows(result["albedo"]), out / "albedo.csv")
    for key, xyz in result["images"].items():
        image = _slice_image(result["setup"], xyz)
        save_png(srgb_image(image, args.gain), out / f"slice_{key}.png")
        save_png(srgb_image(image, exposure_gain(result["setup"])), out / f"slice_{key}_exposed.png")
    plots = make_plots(result["rows"], args.resolution, out)
    extra = {"taylor_converged_at": result["taylor_converged_at"], "br_time_s": result["br_time_s"],
             "scale_slice": result["setup"].scale_slice, "scale_pairs": result["setup"].scale_pairs}
    if "scene" in result:
        from . import scene_gain

        scene_gain.write_csv(result["scene"], out / "scene.csv")
    (out / "summary.json").write_text(json.dumps(extra, indent=1))
    path = write_report(result, args, out, plots, sections)
    log(f"wrote {path}")
    return path



def _slice_image(setup: Setup, xyz_inside: np.ndarray) -> np.ndarray:
    """The slice's XYZ inside the disc placed into its square image (0 outside)."""
    full = np.zeros(setup.inside.shape + (3,))
    full[setup.inside] = xyz_inside
    return full
