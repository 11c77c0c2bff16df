"""Issue 5: numerical stability cases. Each case states its expectation in precompute/stability.py."""
from __future__ import annotations

import warnings

import numpy as np
import pytest

from precompute import stability
from precompute.chebyshev import ConvergenceWarning, bake_chebyshev
from precompute.texgrid import TexelGrid


def _assert_cases(cases):
    failed = [c for c in cases if not c.passed and not c.numbers.get("informational")]
    assert not failed, "\n".join(f"{c.group}/{c.name}: expected {c.expected}; measured {c.measured}" for c in failed)


@pytest.fixture(scope="module")
def stiff():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return stability.stiff_cases()


def test_stiff_fields(stiff):
    _assert_cases(stiff)
    m = [c.numbers for c in stiff if c.name.startswith("Method M")]
    nodes = [n["node_count"] for n in m]
    assert nodes == sorted(nodes) and nodes[-1] > 2 * nodes[0]  # more phase, more nodes
    assert all(n["sample_error"] <= 1e-6 or n["warned"] for n in m)
    assert m[0]["reaches"] and not m[-1]["reaches"]  # 100 rad: 8 tables cannot reach 1e-3, and it says so
    b = [c.numbers for c in stiff if c.name.startswith("Method B")]
    assert b[0]["error"] < 1e-4 and b[0]["plan_ok"]
    assert all(not n["plan_ok"] for n in b if n["phase"] >= 30)  # the stiff ones are flagged


def test_convergence_warning_when_the_tolerance_is_out_of_reach(tmp_path):
    """A tolerance below the float32 engine's noise: nodes grow to the cap, then a ConvergenceWarning."""
    laser = stability._write_laser(tmp_path / "l.csv", 550.0)
    field = stability.stiff_field(3.0, size=32)
    with pytest.warns(ConvergenceWarning):
        tables = bake_chebyshev(field, 2, TexelGrid(2), str(laser), tol=1e-14)
    counts = [a[0] for a in tables.meta["node_attempts"]]
    assert counts == sorted(counts) and len(counts) > 2
    assert tables.meta["sample_error"] > 1e-14


def test_extreme_geometry():
    _assert_cases(stability.geometry_cases())


def test_extreme_spectra(tmp_path):
    cases = stability.spectra_cases(tmp_path)
    _assert_cases(cases)
    laser = [c for c in cases if c.name == "laser line 532 nm"][0].numbers
    assert laser["used_nm"] == pytest.approx(532.0)  # an off-grid line keeps its own wavelength
    assert laser["dev_nominal"] < stability.ORDER_TOL_U


def test_degenerate_fields(tmp_path):
    _assert_cases(stability.degenerate_cases(tmp_path))


def test_large_field_memory_stays_bounded(tmp_path):
    (case,) = stability.large_field_case(4096, tmpdir=tmp_path)
    assert case.passed, case.measured
    assert case.numbers["rss_bytes"] < 1.5e9


def test_storage_cases():
    _assert_cases(stability.storage_cases())


def test_bad_files(tmp_path):
    _assert_cases(stability.bad_file_cases(tmp_path))


def test_report_lines_and_csv(tmp_path):
    cases = [stability.Case("g", "n|x", "e", "m", True), stability.Case("g", "b", "e", "m", False)]
    lines = stability.report_lines(cases)
    assert any("n\\|x" in line for line in lines) and any("✘" in line for line in lines)
    stability.write_csv(cases, tmp_path / "s.csv")
    assert (tmp_path / "s.csv").read_text().count("\n") == 3
