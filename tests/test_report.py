"""Error metrics, the error split, the L estimator (precompute.errorbound) and the report command."""
from __future__ import annotations

import csv
import subprocess
import sys
from itertools import pairwise

import numpy as np
import pytest
from conftest import ROOT

from analysis import cli, report
from analysis.report_page import pareto_front
from precompute import error_metrics
from precompute.chebyshev import bake_chebyshev
from precompute.errorbound import auto_L, estimate_error_by_L
from precompute.procedural import finger_nanostructure
from precompute.slices import srgb_image
from precompute.spectra import spectral_weights
from precompute.taylor import bake_taylor
from precompute.texgrid import TexelGrid


@pytest.fixture(scope="module")
def field():
    return finger_nanostructure(48, 0.1, ridge_spacing_um=0.8, height_um=0.35, seed=2)


@pytest.fixture(scope="module")
def cheb(field):
    return bake_chebyshev(field, 8, TexelGrid(12))


def test_estimate_bounds_measured_error_against_BR(field, cheb):
    """The estimator bounds the w-error at texel centres (BR), and is within a small factor of it."""
    ws = (-2.0, -1.6, -1.1, -0.7, -0.3, 0.0)
    ref = error_metrics.texel_centre_reference_xyz(field, cheb.grid, ws, spectral_weights("E"))
    peak = cheb.meta["peak_Y"]
    estimates = estimate_error_by_L(cheb)
    assert len(estimates) == cheb.count
    assert all(a >= b for a, b in pairwise(estimates))  # more tables, less error
    for L in range(1, cheb.count + 1):
        measured = max(float(np.abs(cheb.texel_centre_series(L, w)[..., 1] - ref[k][..., 1]).max())
                       for k, w in enumerate(ws)) / peak
        assert measured <= estimates[L - 1] * 1.01 + 1e-6, (L, measured, estimates[L - 1])
        if measured > 1e-5:
            assert estimates[L - 1] <= 20 * measured, (L, measured, estimates[L - 1])


def test_auto_L(cheb):
    est = estimate_error_by_L(cheb)
    for tol in (0.5, 1e-1, 1e-2, 1e-3):
        L = auto_L(cheb, tol)
        if est[-1] <= tol:
            assert est[L - 1] <= tol
            assert L == 1 or est[L - 2] > tol
    with pytest.warns(UserWarning, match="no L"):
        assert auto_L(cheb, 1e-30) == cheb.count


def test_auto_L_taylor_is_odd(field):
    tb = bake_taylor(field, 9, TexelGrid(6))
    assert auto_L(tb, 1e-3) % 2 == 1
    assert len(estimate_error_by_L(tb)) == 9


def test_metrics_basics():
    rng = np.random.default_rng(0)
    ref = rng.uniform(0, 1, (1000, 3))
    assert error_metrics.relative_error(ref, ref).max() == 0
    scale = error_metrics.reference_scale(ref)
    assert scale == pytest.approx(np.percentile(ref[:, 1], 99.5))
    s = error_metrics.Summary.of(np.arange(101.0))
    assert (s.mean, s.p95, s.max) == (50.0, 95.0, 100.0)
    assert np.abs(error_metrics.ciede2000(ref * 1e-3, ref * 1e-3, 1000.0)).max() < 1e-9
    assert error_metrics.ciede2000(ref * 1e-3, ref * 2e-3, 500.0).mean() > 1.0
    img = srgb_image(ref, 1.0)
    assert img.dtype == np.uint8 and img.shape == ref.shape


def test_snap_to_texels_is_exact_on_samples():
    grid = TexelGrid(20)
    g = grid.samples()
    assert np.array_equal(error_metrics.snap_to_texels(grid, g), g)
    mid = 0.5 * (g[:-1] + g[1:])
    snapped = error_metrics.snap_to_texels(grid, mid + 1e-12)
    assert np.all(np.isin(snapped, g))
    assert error_metrics.snap_to_texels(grid, np.array([5.0, -5.0])).tolist() == [2.0, -2.0]


def test_error_split_converged_tables_have_tiny_w_error(field, cheb):
    """With converged tables the w-only error vanishes; what is left is interpolation."""
    wi, wv = report.random_pairs(300, seed=4, max_theta_deg=60)
    weights = spectral_weights("E")
    from precompute.reference import reference_xyz

    ref = reference_xyz(field.heights_um, field.pixel_size_um, wi, wv, weights)
    snap = error_metrics.snapped_reference_xyz(field.heights_um, field.pixel_size_um, wi, wv, cheb.grid, weights)
    scale = error_metrics.reference_scale(ref)
    split = error_metrics.table_error_split(cheb, 8, wi, wv, ref, snap, scale)
    assert split["w"].max() < 2e-3
    assert split["total"].max() > 10 * split["w"].max()  # a 25² grid interpolates badly
    coarse = error_metrics.table_error_split(cheb, 1, wi, wv, ref, snap, scale)
    assert np.percentile(coarse["w"], 95) > np.percentile(split["w"], 95)


def test_pareto_front():
    cost = np.array([1.0, 2.0, 3.0, 4.0, 2.5])
    err = np.array([0.5, 0.2, 0.3, 0.05, 0.1])
    assert pareto_front(cost, err).tolist() == [0, 1, 4, 3]


def test_report_command_writes_everything(tmp_path, sunbeam_path):
    out = tmp_path / "rep"
    rc = cli.main(["report", str(sunbeam_path), "--pixel-size-um", "0.1", "--height-um", "0.44", "--resolution", "41",
                   "--interp-resolutions", "21,41", "--slice-size", "32", "--pairs", "100", "--max-L", "3",
                   "--taylor-max-L", "5", "--albedo-angles", "0", "--no-scene", "--quiet", "--out", str(out)])
    assert rc == 0
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    got = {(r["method"], int(r["L"]), int(r["resolution"])) for r in rows}
    assert {("chebyshev", L, res) for L in (1, 2, 3) for res in (21, 41)} <= got
    assert {("taylor", 3, 41), ("taylor", 5, 41)} <= got
    for r in rows:
        for key in ("slice_err_p95", "pairs_err_max", "slice_werr_p95", "slice_de2000_p95", "shader_cost",
                    "bytes_float16"):
            assert np.isfinite(float(r[key]))
        assert int(r["bytes_float16"]) * 2 == int(r["bytes_float32"])
    text = (out / "report.md").read_text()
    albedo = list(csv.DictReader(open(out / "albedo.csv")))
    assert [float(r["incidence_deg"]) for r in albedo] == [0.0]
    assert 0.8 < float(albedo[0]["ratio"]) <= 1.01 and 0.0 < float(albedo[0]["lobe_fraction"]) < 1.0
    assert "## Physical brightness: directional albedo" in text
    for name in ("slice_reference.png", "slice_M_L1.png", "slice_B_L3.png", "error_vs_memory.png",
                 "error_vs_runtime.png", "error_split.png"):
        assert name in text
        assert (out / name).stat().st_size > 100


def test_report_refuses_bad_input(tmp_path):
    bad = tmp_path / "bad.npy"
    a = np.zeros((32, 32))
    a[1, 1] = np.nan
    np.save(bad, a)
    out = tmp_path / "out"
    assert cli.main(["report", str(bad), "--pixel-size-um", "0.1", "--out", str(out)]) == 2
    assert not out.exists()
    assert cli.main(["report", "builtin:finger", "--height-um", "0.3", "--albedo-angles", "0,90",
                     "--out", str(out)]) == 2
    assert not out.exists()


def test_cli_has_report_subcommand():
    proc = subprocess.run([sys.executable, "-m", "analysis", "report", "--help"], capture_output=True, text=True,
                          cwd=str(ROOT), timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "--taylor-max-L" in proc.stdout
