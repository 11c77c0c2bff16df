"""Method M and Method B tables against Method BR; the bake engine against the reference."""
from __future__ import annotations

import warnings
from itertools import pairwise

import numpy as np
import pytest

from precompute import error_metrics
from precompute.chebyshev import (
    bake_chebyshev,
    chebyshev_nodes,
    coefficient_decay,
    coefficients_from_nodes,
    evaluate_series,
    node_count,
)
from precompute.geometry import normal_incidence_view_grid
from precompute.gridspectrum import BakeCancelled, SpectrumGrid, grid_spectrum_sq, spectral_sum, wavelength_groups
from precompute.heightfield import HeightFieldWarning
from precompute.procedural import random_field
from precompute.readers import load_heightfield
from precompute.reference import spectrum_sq
from precompute.spectra import spectral_weights
from precompute.taylor import bake_taylor, bake_taylor_set
from precompute.texgrid import TexelGrid


def snapped_slice_error(tables, field, size=96, L=None):
    """|ΔXYZ| / p99.5(Y) on the normal-incidence slice with (u, v) snapped to texel centres.

    Snapping removes the (u, v) interpolation, leaving the w-approximation error.
    """
    return snapped_slice_errors(tables, field, size, [L])[L]


def snapped_slice_errors(tables, field, size, Ls):
    """:func:`snapped_slice_error` for several L, sharing one reference evaluation."""
    wi, wv, inside = normal_incidence_view_grid(size)
    wi, wv = wi[inside], wv[inside]
    weights = spectral_weights(tables.meta["illuminant"])
    ref = error_metrics.snapped_reference_xyz(field.heights_um, field.pixel_size_um, wi, wv, tables.grid, weights)
    scale = error_metrics.reference_scale(ref)
    return {L: error_metrics.relative_error(error_metrics.snapped_table_xyz(tables, wi, wv, L), ref, scale) for L in Ls}


@pytest.fixture(scope="module")
def sunbeam(sunbeam_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeightFieldWarning)
        return load_heightfield(sunbeam_path, pixel_size_um=0.1, height_um=0.44)


@pytest.fixture(scope="module")
def sunbeam_tables(sunbeam):
    return bake_chebyshev(sunbeam, max_L=8)


def test_chebyshev_transform_round_trip():
    x = chebyshev_nodes(12)
    coeffs = np.array([0.5, -0.2, 0.1, 0.03, 0.0, 0.001])
    values = evaluate_series(coeffs, x)
    got = coefficients_from_nodes(values)
    assert np.allclose(got[:6], coeffs, atol=1e-15) and np.allclose(got[6:], 0, atol=1e-15)
    assert np.allclose(values, np.polynomial.chebyshev.chebval(x, coeffs), atol=1e-15)


def test_node_count_grows_with_phase(sunbeam):
    weights = spectral_weights("E")
    h = sunbeam.centred() / np.ptp(sunbeam.centred())
    counts = [node_count(coefficient_decay(h * dh, weights), 8, 1e-6) for dh in (0.0, 0.05, 0.44, 2.0, 6.0)]
    assert counts == sorted(counts) and counts[0] == 9 and counts[-1] > 50


def test_coefficient_decay_bounds_a_two_level_field():
    """Heights ±0.15 µm in equal parts: half the pairs differ by 0.3 µm, so at the specular texel
    |S|² = ½ + ½ cos(2π (w/λ)·0.3), whose Chebyshev coefficients are J_n(2π·0.3/λ) (n ≥ 1)."""
    from scipy.special import jv

    h = np.where(np.arange(64) % 16 < 8, 0.15, -0.15)[None, :].repeat(8, axis=0)
    weights = spectral_weights("E")
    decay = coefficient_decay(h, weights)
    n = np.arange(len(decay))
    a = 2 * np.pi * 0.3 / weights.wavelengths_um  # the half-width of [−2, 0] is 1
    per_channel = np.abs(jv(n[:, None], a[None, :])) @ (weights.weights / weights.weights.sum(axis=0))
    exact = per_channel.max(axis=1)
    tail = (n > a.max() + 2) & (exact > 1e-200)  # where the node count is decided
    assert np.all(decay[tail] >= exact[tail]) and np.all(decay[tail] <= 2.5 * exact[tail])


@pytest.mark.parametrize("half_count", [60, 20])  # 121 texels: both FFTs in full; 41 ≤ 100/2: y pruned
def test_grid_engine_matches_reference(sunbeam, half_count):
    rng = np.random.default_rng(3)
    g = TexelGrid(half_count).samples()
    h = sunbeam.centred()
    kappas = np.array([-2.0, -1.1, -0.3]) / 0.52
    s2 = grid_spectrum_sq(h, 0.1, g, g, 0.52, kappas, 2.5)
    j, i = rng.integers(0, len(g), (2, 40))
    for k, kappa in enumerate(kappas):
        ref = spectrum_sq(h, 0.1, g[i], g[j], np.full(40, kappa * 0.52), np.array([0.52]), 2.5)[:, 0]
        assert np.abs(s2[k, j, i] - ref).max() <= 1e-6 * ref.max()


def test_wavelength_groups_cover_every_wavelength_once_in_even_groups():
    for count in (1, 7, 8, 9, 81):
        groups = wavelength_groups(count, 8)
        assert [i for g in groups for i in g] == list(range(count))
        assert max(map(len, groups)) <= 8 and max(map(len, groups)) - min(map(len, groups)) <= 1


@pytest.mark.parametrize("threads", [1, 3])
def test_spectral_sum_equals_the_weighted_sum_of_each_wavelength(sunbeam, threads):
    """Items of wavelength groups × κ stacks, on several threads, add up to Σ_λ weights · |S|² of
    each wavelength alone (float64), over more wavelengths than one group and more κ than one stack."""
    g = TexelGrid(20).samples()
    h = sunbeam.centred()
    w = np.array([-1.9, -1.3, -0.8, -0.4, -0.05])
    lams = np.linspace(0.40, 0.70, 19)
    weights = np.random.default_rng(5).uniform(0.0, 1.0, (len(lams), 3))
    grid = SpectrumGrid.prepare(h, 0.1, g, g, 2.5, memory_budget_bytes=1, threads=threads)  # one κ per stack
    assert grid.stack == 1
    total = spectral_sum(grid, w, lams, weights, threads=threads)
    direct = sum(np.einsum("c,kvu->ckvu", weights[i], grid_spectrum_sq(h, 0.1, g, g, lam, w / lam, 2.5))
                 for i, lam in enumerate(lams))
    assert np.abs(total - direct).max() <= 1e-6 * direct.max()


def test_tables_equal_reference_at_texel_centres(sunbeam):
    """The whole bake (phasors, FFTs, window, spectral sum, DCT) against Method BR, near float32 precision."""
    tables = bake_chebyshev(sunbeam, max_L=12, grid=TexelGrid(16))
    rng = np.random.default_rng(11)
    d = rng.normal(size=(2, 600, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    d[..., 2] = np.abs(d[..., 2])
    d = d[:, (d[..., 2] > 0.3).all(axis=0)]  # away from grazing, where C·(n·ωi) magnifies everything
    ref = error_metrics.snapped_reference_xyz(sunbeam.heights_um, sunbeam.pixel_size_um, d[0], d[1], tables.grid,
                                       spectral_weights("E"))
    got = error_metrics.snapped_table_xyz(tables, d[0], d[1])
    assert np.abs(got - ref).max() <= 1e-6 * ref[:, 1].max()


def test_method_m_sunbeam_two_tables_within_three_percent(sunbeam, sunbeam_tables):
    err = snapped_slice_error(sunbeam_tables, sunbeam, L=2)
    assert np.percentile(err, 95) <= 0.03


def test_method_m_error_falls_as_L_grows(sunbeam, sunbeam_tables):
    errors = snapped_slice_errors(sunbeam_tables, sunbeam, 64, range(1, 9))
    p95 = [np.percentile(errors[L], 95) for L in range(1, 9)]
    assert all(b < a for a, b in pairwise(p95))
    assert p95[-1] < 1e-4
    bound = sunbeam_tables.meta["truncation_error_by_L"]
    assert all(b <= a for a, b in pairwise(bound))


def test_method_m_samples_converge(sunbeam_tables):
    assert sunbeam_tables.meta["sample_error"] <= 1e-6
    assert sunbeam_tables.meta["node_count"] >= 9


def test_reachable_domain_matches_reference_at_least_as_well(sunbeam, sunbeam_tables):
    reach = bake_chebyshev(sunbeam, max_L=3, grid=TexelGrid(100), domain="reachable")
    paper = bake_chebyshev(sunbeam, max_L=3, grid=TexelGrid(100))
    assert reach.w_range is not None and reach.w_range.shape == (201, 201, 2)
    e_reach = np.percentile(snapped_slice_error(reach, sunbeam, size=64), 95)
    e_paper = np.percentile(snapped_slice_error(paper, sunbeam, size=64), 95)
    assert e_reach <= e_paper * 1.05


def test_method_b_equals_reference_for_small_heights():
    field = random_field(64, 0.1, correlation_length_um=0.4, rms_height_um=0.002, seed=2)
    tables = bake_taylor(field, L=3, grid=TexelGrid(40))
    err = snapped_slice_error(tables, field, size=48)
    assert np.percentile(err, 95) < 2e-3


def test_method_b_approaches_reference_as_L_grows(sunbeam):
    tables = bake_taylor_set(sunbeam, [3, 9, 17, 25], grid=TexelGrid(40))
    p95 = [np.percentile(snapped_slice_error(tables[L], sunbeam, size=48), 95) for L in (3, 9, 17, 25)]
    assert all(b < a for a, b in pairwise(p95))
    assert p95[-1] < 1e-3
    # A set bake equals the single bake of the same L.
    single = bake_taylor(sunbeam, L=9, grid=TexelGrid(40))
    assert np.allclose(single.coefficients(), tables[9].coefficients(), rtol=1e-12, atol=1e-300)


def test_bake_cancel_raises_and_returns_nothing(sunbeam):
    calls = []

    def cancelled():
        calls.append(1)
        return len(calls) > 3

    with pytest.raises(BakeCancelled):
        bake_chebyshev(sunbeam, max_L=2, grid=TexelGrid(20), cancelled=cancelled)


def test_progress_reaches_one(sunbeam):
    seen = []
    bake_chebyshev(sunbeam, max_L=2, grid=TexelGrid(20), progress=lambda f, m: seen.append(f))
    assert seen[-1] == pytest.approx(1.0) and all(b >= a for a, b in pairwise(seen))
