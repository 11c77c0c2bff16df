"""Ensemble mode: |S|² averaged over overlapping tiles (coherence cells), against direct sums."""
from __future__ import annotations

import numpy as np
import pytest

from precompute import error_metrics, heightfield as hf
from precompute.chebyshev import bake_chebyshev
from precompute.coherence import coherence_model
from precompute.geometry import normal_incidence_view_grid
from precompute.gridspectrum import grid_spectrum_sq
from precompute.procedural import random_field
from precompute.reference import spectrum_sq
from precompute.spectra import spectral_weights
from precompute.taylor import bake_taylor
from precompute.texgrid import TexelGrid

DX = 0.1


@pytest.fixture(scope="module")
def field():
    return random_field((96, 80), DX, correlation_length_um=0.5, rms_height_um=0.08, seed=1)


@pytest.fixture(scope="module")
def small_field():
    """15 tiles of 24² px at σs = 0.6 µm."""
    return random_field((64, 48), DX, correlation_length_um=0.5, rms_height_um=0.08, seed=4)


def direct_tile_average(h, dx, u, v, w, lam, sigma_s_um, tile_px, starts_x, starts_y):
    """(1/T) Σ_t |S_t|² from the definitions: each tile's own centred coordinates, full DFT, every bin."""
    n = tile_px
    x = (np.arange(n) - n / 2) * dx
    s = np.arange(-(n // 2), n - n // 2)
    e = np.exp(2j * np.pi * s[:, None] * x[None, :] / (n * dx))  # (bin, sample), both axes alike
    xi_f = 1 / (2 * np.pi * sigma_s_um)
    gs = np.exp(-((u / lam - s / (n * dx)) ** 2) / (2 * xi_f**2))
    gt = np.exp(-((v / lam - s / (n * dx)) ** 2) / (2 * xi_f**2))
    total = 0.0
    for j0 in starts_y:
        for i0 in starts_x:
            p = np.exp(2j * np.pi * (w / lam) * h[j0 : j0 + n, i0 : i0 + n])
            F = e @ p @ e.T / n**2  # (t, s)
            total += abs(gt @ F @ gs) ** 2
    return total / (len(starts_x) * len(starts_y))


def test_tile_layout_rules():
    # Default σs spans the field: one window, whatever the size.
    sigma, tiling = coherence_model((400, 400), DX)
    assert sigma == pytest.approx(10.0) and tiling.count == 1 and tiling.size_px == (400, 400)
    # σs = 5 µm on a 40 µm scan: tiles of 4σs = 20 µm, half overlapping, from edge to edge.
    sigma, tiling = coherence_model((400, 400), DX, 5.0)
    assert tiling.size_px == (200, 200) and tiling.starts_x == (0, 100, 200) and tiling.count == 9
    assert tiling.meta(DX)["overlap"] == [0.5, 0.5] and tiling.meta(DX)["size_um"] == [20.0, 20.0]
    # Shorter than two tiles per axis: one window.
    assert coherence_model((300, 300), DX, 5.0)[1].count == 1
    # N tiles along the shorter axis, σs a quarter of a tile; the longer axis gets as many as it needs.
    sigma, tiling = coherence_model((200, 300), DX, None, 3)
    assert len(tiling.starts_y) == 3 and tiling.size_px == (100, 100) and len(tiling.starts_x) == 5
    assert sigma == pytest.approx(2.5) and tiling.starts_x[-1] + 100 == 300 and tiling.starts_y[-1] + 100 == 200
    assert coherence_model((200, 300), DX, 5.0, 1)[1].count == 1
    with pytest.raises(ValueError):
        coherence_model((64, 64), DX, None, 9)


def test_tile_average_equals_direct_average(field):
    sigma, tiling = coherence_model(field.heights_um.shape, DX, 0.6)
    assert tiling.count == 42 and tiling.size_px == (24, 24)
    h = field.centred()
    g = TexelGrid(30).samples()
    lam, kappas = 0.5, np.array([-1.9, -0.6]) / 0.5
    engine = grid_spectrum_sq(h, DX, g, g, lam, kappas, sigma, tiling)
    rng = np.random.default_rng(5)
    j, i = rng.integers(0, len(g), (2, 12))
    for k, kappa in enumerate(kappas):
        w = kappa * lam
        direct = np.array([direct_tile_average(h, DX, g[a], g[b], w, lam, sigma, 24, tiling.starts_x,
                                               tiling.starts_y) for a, b in zip(i, j, strict=True)])
        br = spectrum_sq(h, DX, g[i], g[j], np.full(len(i), w), np.array([lam]), sigma)[:, 0]
        assert np.abs(br - direct).max() <= 1e-9 * direct.max()
        assert np.abs(engine[k, j, i] - direct).max() <= 1e-6 * direct.max()


def test_tiled_tables_match_tiled_reference(small_field):
    field = small_field
    tables = bake_chebyshev(field, max_L=12, grid=TexelGrid(12), sigma_s_um=0.6)
    assert tables.meta["tiles"]["mode"] == "ensemble" and tables.meta["tiles"]["count"] == 15
    wi, wv, inside = normal_incidence_view_grid(16)
    wi, wv = wi[inside], wv[inside]
    ref = error_metrics.snapped_reference_xyz(field.heights_um, DX, wi, wv, tables.grid, spectral_weights("E"), 0.6)
    got = error_metrics.snapped_table_xyz(tables, wi, wv)
    assert np.abs(got - ref).max() <= 1e-5 * ref[:, 1].max()


def test_taylor_tiles_are_the_mean_of_the_tiles_tables(small_field):
    field = small_field
    grid = TexelGrid(12)
    tiled = bake_taylor(field, L=5, grid=grid, sigma_s_um=0.6)
    _, tiling = coherence_model(field.heights_um.shape, DX, 0.6)
    singles = [bake_taylor(hf.HeightField(t.copy(), DX, "tile"), L=5, grid=grid, sigma_s_um=0.6, tiles=1)
               for t in tiling.tiles(field.heights_um)]
    mean = np.mean([s.coefficients() for s in singles], axis=0)
    assert np.abs(tiled.coefficients() - mean).max() <= 1e-6 * np.abs(mean).max()
