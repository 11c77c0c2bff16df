"""Numerical stability: the numbers ``studies/stability.py`` measures, against expectations of their own.

The study measures; every bound here comes from outside the code under test: docs/MODEL.md's
facts (a flat field is a mirror with Y = 1 at its peak; every output is finite, ≥ 0 and 0
below the horizon), Method BR as the reference, the grating equation u = −nλ/d, float16's
range, and the command line's contract (exit 2, a message naming the file, nothing written).
"""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from precompute.chebyshev import ConvergenceWarning, bake_chebyshev
from precompute.texgrid import TexelGrid
from studies import stability

#: A grating order's position in u may miss u = −nλ/d by this much (6 % of the lobe width
#: λ/(2π σs) ≈ 0.026 at 532 nm on the study's 12.8 µm grating; a line moved by 2 nm misses by 2.5e-3).
ORDER_TOL_U = 1.5e-3
FLOAT16_MAX = float(np.finfo(np.float16).max)


def _by_name(cases) -> dict:
    return {c.name: c.numbers for c in cases}


@pytest.fixture(scope="module")
def stiff():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cases = stability.stiff_cases()
    m = [c.numbers for c in cases if c.name.startswith("Method M")]
    b = [c.numbers for c in cases if c.name.startswith("Method B")]
    assert [n["phase"] for n in m] == [n["phase"] for n in b] == list(stability.STIFF_PHASES)
    return m, b


def test_method_m_nodes_grow_with_the_phase(stiff):
    m, _ = stiff
    nodes = [n["node_count"] for n in m]
    assert nodes == sorted(nodes) and nodes[-1] > 2 * nodes[0], nodes  # more phase, more nodes
    for n in m:
        assert n["attempts"] == sorted(n["attempts"]) and n["attempts"][-1] == n["node_count"]


def test_method_m_sample_error_meets_the_tolerance_or_warns(stiff):
    m, _ = stiff
    for n in m:
        assert math.isfinite(n["sample_error"]) and n["sample_error"] >= 0
        assert n["sample_error"] <= n["tol"] or n["warned"], n


def test_method_m_bound_holds_against_method_br(stiff):
    """The L = 8 bound is never below the error measured against BR, and within 20× of it."""
    m, _ = stiff
    for n in m:
        assert math.isfinite(n["bound"]) and 0 <= n["measured"] <= n["bound"] * 1.01 + 1e-6, n
        if n["measured"] > 1e-5:
            assert n["bound"] <= 20 * n["measured"], n
    # Against BR itself: 8 tables reach 1e-3 of the peak at 1 rad, not at 100 rad, and the bound says both.
    assert m[0]["measured"] < 1e-3 and m[0]["bound"] <= 1e-3
    assert m[-1]["measured"] > 1e-3 and m[-1]["bound"] > 1e-3


def test_method_b_is_accurate_or_refused(stiff):
    """Method B (L = 25) is never silently wrong: against BR it is accurate, or plan_storage refuses it."""
    _, b = stiff
    for n in b:
        assert math.isfinite(n["digits_lost64"]) and n["digits_lost64"] >= 0
        assert n["error"] <= 1e-2 or not n["plan_ok"], n
    assert b[0]["error"] < 1e-4 and b[0]["plan_ok"]  # 1 rad: the Taylor series has converged
    for n in b:
        if n["phase"] >= 30:  # diverged (error ≫ the signal) and refused
            assert n["error"] > 1.0 and not n["plan_ok"], n


def test_convergence_warning_when_the_tolerance_is_out_of_reach(tmp_path):
    """A tolerance below the float32 engine's noise: nodes grow to the cap, then a ConvergenceWarning."""
    laser = stability.write_laser_csv(tmp_path / "l.csv", 550.0)
    field = stability.stiff_field(3.0, size=32)
    with pytest.warns(ConvergenceWarning):
        tables = bake_chebyshev(field, 2, TexelGrid(2), str(laser), tol=1e-14)
    counts = [a[0] for a in tables.meta["node_attempts"]]
    assert counts == sorted(counts) and len(counts) > 2
    assert tables.meta["sample_error"] > 1e-14


def test_extreme_geometry_is_finite_non_negative_and_dark_below_the_horizon():
    """docs/MODEL.md §2: finite, ≥ 0 for every input; 0 where n·ωi ≤ 0 or n·ωv ≤ 0 (no floating-point error)."""
    cases = _by_name(stability.geometry_cases())
    edge = cases.pop("lookups beyond |u| = 2")
    assert set(cases) == {"BR", "M paper", "M reachable", "M scene", "B L=9"}
    for name, n in cases.items():
        assert n["pairs"] > 1000
        assert n["fp_error"] is None, (name, n["fp_error"])
        assert n["nonfinite"] == 0 and n["min"] >= 0.0 and n["max_below_horizon"] == 0.0, (name, n)
    assert edge["nonfinite"] == 0 and edge["edge_difference"] == 0.0  # |u| > 2 clamps to the edge texel


def test_laser_lines_keep_their_wavelength(tmp_path):
    """One line, its own wavelength (not the 5 nm grid's); orders at u = −nλ/d; a mirror's Y = 1."""
    period_um = 256 * 0.05 / 8  # the study's grating: 8 periods across 256 pixels of 0.05 µm
    cases = stability.spectra_cases(tmp_path)
    assert [c.numbers["nm"] for c in cases] == list(stability.LASER_LINES_NM)
    for c in cases:
        n = c.numbers
        lam_um = n["nm"] * 1e-3
        assert n["used_nm"] == [pytest.approx(n["nm"], abs=1e-9)] and n["bake_wavelengths"] == 1
        assert n["period_um"] == pytest.approx(period_um)
        assert sorted(n["peaks"]) == [k for k in (1, 2, 3) if k * lam_um / period_um < 0.95]
        for order, u in n["peaks"].items():
            assert abs(u + order * lam_um / period_um) < ORDER_TOL_U, (n["nm"], order, u)
        assert n["y_mirror"] == pytest.approx(1.0, abs=1e-9)
        assert not n["warned"] and n["node_count"] <= 16 and n["nonfinite"] == 0, n


def test_degenerate_fields(tmp_path):
    cases = _by_name(stability.degenerate_cases(tmp_path))
    mirror = cases["constant field (mirror)"]  # docs/MODEL.md oracle 3: a constant field is a mirror
    assert mirror["theta_deg"][:3] == [0.0, 5.0, 10.0]
    for key, peak_tol, far_tol in (("br_y", 1e-9, 1e-9), ("m_y", 1e-5, 1e-6), ("b_y", 1e-5, 1e-6)):
        y = mirror[key]
        assert min(y) >= 0 and y[0] == pytest.approx(1.0, abs=peak_tol) and max(y[2:]) < far_tol, (key, y)
    spike = cases["single-pixel spike"]  # one pixel of 64²: the specular peak loses at most a few pixels' share
    assert spike["nonfinite"] == 0 and spike["reference_min"] >= 0
    assert 1.0 - 8.0 / spike["pixels"] < spike["specular_y"] <= 1.0
    assert spike["error"] < 1e-4  # Method M against BR at texel centres
    tiny = cases["16 × 16 field"]
    assert tiny["nonfinite"] == 0 and tiny["error_m"] < 1e-4 and tiny["error_b"] < 1e-4
    rect = cases["non-square 48 × 32"]  # 48 × 32 pixels of 0.25 µm, four periods each way: 3 µm and 2 µm
    assert (rect["period_x_um"], rect["period_y_um"]) == (3.0, 2.0)
    assert abs(rect["u"] + rect["wavelength_um"] / 3.0) < 2e-3
    assert abs(rect["v"] + rect["wavelength_um"] / 2.0) < 2e-3


def test_large_field_memory_stays_bounded(tmp_path):
    (case,) = stability.large_field_case(4096, tmpdir=tmp_path)
    assert case.numbers["returncode"] == 0, case.measured
    assert case.numbers["finite"] and case.numbers["rss_bytes"] < 1.5e9


def test_storage_precision():
    cases = _by_name(stability.storage_cases())
    trip = cases["Method M float16 round trip"]
    assert trip["plan_ok"] and trip["precision"] == "half"
    assert trip["error_pairs"] < 4 * 2.0**-11  # four units of float16 round-off (2⁻¹¹ ≈ 4.9e-4)
    assert trip["subnormal_planned"] < trip["subnormal_at_unit"]  # the per-table scales lift values out of it
    big = cases["values beyond float16's range"]
    assert big["max_before"] > FLOAT16_MAX
    assert big["plan_ok"] and big["precision"] == "half" and big["max_after"] <= FLOAT16_MAX
    for phase in (30.0, 100.0):
        assert not cases[f"Method B, stiff field ({phase:g} rad)"]["plan_ok"]


def test_bad_files_are_refused_by_name(tmp_path):
    cases = stability.bad_file_cases(tmp_path)
    heightfields = [c for c in cases if c.name.startswith("height field:")]
    commands = [c for c in cases if c.name.startswith("`python -m precompute bake`")]
    assert len(heightfields) == len(commands) == 7
    for c in heightfields:
        assert c.numbers["error"] is not None and c.numbers["path"] in c.numbers["error"], c.name
    for c in commands:  # the command line's contract: exit 2, "error: <file>: …", no file
        n = c.numbers
        assert n["returncode"] == 2 and "error:" in n["stderr"] and n["path"] in n["stderr"], c.name
        assert n["written"] == [], c.name
    named = _by_name(cases)
    for name in ("tables: truncated .exr", "tables: channels of the wrong shape"):
        assert named[name]["error"] is not None and named[name]["path"] in named[name]["error"]
    assert named["save_tables with NaN"]["error"] is not None and named["save_tables with NaN"]["written"] == []
    missing = named["save into a missing folder"]
    assert missing["error"] is not None and not missing["folder_created"]


def test_report_lines_and_csv(tmp_path):
    cases = [stability.Case("g", "n|x", "e", "m", {"a": 1.0}), stability.Case("g", "b", "e", "m")]
    lines = stability.report_lines(cases)
    assert any("n\\|x" in line for line in lines) and lines[0] == "## Stability"
    stability.write_csv(cases, tmp_path / "s.csv")
    assert (tmp_path / "s.csv").read_text().count("\n") == 3
