"""Directional albedo in physical units (analysis.albedo, docs/MODEL.md §7): energy of flat and measured fields."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from analysis.albedo import (
    Albedo,
    directional_albedo,
    hemisphere_grid,
    quadrature_step,
    schlick_reflectance,
    spectrum_support_bins,
)
from precompute.chebyshev import bake_chebyshev
from precompute.geometry import SKIN_F0, light_direction
from precompute.procedural import random_field, sinusoidal_grating
from precompute.readers import load_heightfield
from precompute.spectra import line_weights, spectral_weights
from precompute.texgrid import TexelGrid

FLAT_SIZE_PX = 32
#: σs (µm) and incidence (°) where the flat field's lobe is too wide for ρ = R(θi): R(θd) and G/w² vary
#: across it and part of it falls below the horizon.
WIDE_LOBES = {(1.0, 60.0)}


def flat_model_albedo(incidence_deg: float, wavelength_um: float, sigma_s_um: float, f0: float = SKIN_F0) -> float:
    """docs/MODEL.md §7's BRDF of a flat field, |S|² = exp(−(u² + v²)/(λ ξf)²), times cos θv, integrated over the
    visible hemisphere by Gauss–Legendre panels in (θv, φv): independent of Method BR and of the module's grid."""
    nodes, node_weights = np.polynomial.legendre.leggauss(20)

    def panels(lo: float, hi: float, count: int) -> tuple[np.ndarray, np.ndarray]:
        edges = np.linspace(lo, hi, count + 1)
        half = np.diff(edges)[:, None] / 2.0
        return (((nodes + 1.0) * half + edges[:-1, None]).ravel(), (node_weights * half).ravel())

    theta, w_theta = panels(0.0, math.pi / 2.0, 16)
    phi, w_phi = panels(0.0, 2.0 * math.pi, 64)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    wv = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)
    wi = light_direction(incidence_deg)
    u, v, w = (-(wi + wv))[..., 0], (-(wi + wv))[..., 1], (-(wi + wv))[..., 2]
    reflectance = schlick_reflectance(np.sqrt(u * u + v * v + w * w) / 2.0, f0)
    g_over_w2 = (1.0 + wv @ wi) ** 2 / (wi[2] * wv[..., 2] * w * w)
    lobe = np.exp(-(u * u + v * v) * (2.0 * math.pi * sigma_s_um / wavelength_um) ** 2)
    f = reflectance * 4.0 * math.pi * sigma_s_um**2 / wavelength_um**2 * g_over_w2 * lobe
    return float((f * wv[..., 2] * np.sin(t) * w_theta[:, None] * w_phi[None, :]).sum())


def test_hemisphere_grid_covers_the_hemisphere():
    """The nodes' solid angles add up to 2π; ∫ cos θ dω = π to the midpoint rule's O(step²)."""
    wv, solid_angle = hemisphere_grid(0.02)
    assert solid_angle.sum() == pytest.approx(2.0 * math.pi, rel=1e-4)
    assert np.allclose(np.linalg.norm(wv, axis=1), 1.0) and (wv[:, 2] >= 0).all()
    assert (wv[:, 2] * solid_angle).sum() == pytest.approx(math.pi, rel=2e-4)


def test_step_resolves_the_shortest_wavelength_that_matters():
    """A laser line sets the step by its own lobe; white light's blue end, where ȳ is small, counts by its weight."""
    line = quadrature_step(line_weights(550.0), 5.0)
    assert 1.2 < line / (0.55 / (2.0 * math.pi * 5.0 * math.sqrt(2.0))) < 1.5
    white = quadrature_step(spectral_weights("E"), 5.0)
    assert quadrature_step(line_weights(380.0), 5.0) < white < line


def test_spectrum_support_holds_every_lit_bin():
    """The support box holds every bin where |F(κ)| exceeds the tolerance at sampled κ; a flat field
    lights only (0, 0), a grating along x one row."""
    assert spectrum_support_bins(np.zeros((16, 24)), 5.0) == (0, 0, 0, 0)
    grating = sinusoidal_grating((32, 24), 0.1, amplitude_um=0.1, periods=4)
    assert spectrum_support_bins(grating.heights_um, 5.0)[2:] == (0, 0)
    field = random_field(24, 0.1, 1.0, 0.02, seed=1)
    s_lo, s_hi, t_lo, t_hi = spectrum_support_bins(field.heights_um, 3.0)
    assert s_hi - s_lo < 23 and t_hi - t_lo < 23  # a smooth, shallow field leaves the outer bins dark
    h = field.heights_um - field.heights_um.mean()
    for kappa in np.linspace(-3.0, 3.0, 13):
        spectrum = np.abs(np.fft.fftshift(np.fft.ifft2(np.exp(2j * math.pi * kappa * h))))
        rows, cols = np.nonzero(spectrum > 1e-11)
        assert s_lo <= cols.min() - 12 and cols.max() - 12 <= s_hi
        assert t_lo <= rows.min() - 12 and rows.max() - 12 <= t_hi


@pytest.mark.parametrize("wavelength_nm", [400.0, 550.0, 700.0])
@pytest.mark.parametrize("sigma_s_um", [1.0, 5.0, 20.0])
@pytest.mark.parametrize("incidence_deg", [0.0, 30.0, 60.0])
def test_flat_field_reflects_fresnel(wavelength_nm, sigma_s_um, incidence_deg):
    """A flat field's directional albedo is Schlick's R(θi) within 1 %, at every wavelength and σs.

    Except where the lobe is wide (σs = 1 µm at θi = 60°): there R(θd) and G/w² vary across it and part
    of it falls below the horizon, so docs/MODEL.md §7's formula itself gives +7.6 % (400 nm) to +17 % (700 nm)
    over R(θi). There the albedo is compared with that formula's own integral over the visible hemisphere
    (:func:`flat_model_albedo`), not with R(θi). Elsewhere the formula's departure is at most +0.98 %
    (σs = 1 µm, 30°, 700 nm). All of the light lies in the specular cone.
    """
    heights = np.zeros((FLAT_SIZE_PX, FLAT_SIZE_PX))
    pixel_size_um = 4.0 * sigma_s_um / FLAT_SIZE_PX  # the default σs, a quarter of the patch
    got = directional_albedo(heights, pixel_size_um, incidence_deg, line_weights(wavelength_nm), sigma_s_um=sigma_s_um)
    assert got.fresnel == pytest.approx(schlick_reflectance(math.cos(math.radians(incidence_deg))))
    if (sigma_s_um, incidence_deg) in WIDE_LOBES:
        expected = flat_model_albedo(incidence_deg, wavelength_nm * 1e-3, sigma_s_um)
        assert expected > 1.05 * got.fresnel  # the departure the docstring names
        assert got.departure > 0.05 and got.energy <= 1.0 + 2e-3  # a red lobe reaches below the horizon
    else:
        expected = got.fresnel
        assert got.energy == pytest.approx(1.0, abs=2e-3)  # Parseval: the mirror lobe holds the incident energy
    assert got.albedo == pytest.approx(expected, rel=0.01)
    assert got.lobe_fraction < 1e-3


def test_wide_lobes_follow_the_formula_closely():
    """Where σs is small the module reproduces the formula's integral far inside the 1 % tolerance."""
    for incidence_deg in (0.0, 30.0, 60.0):
        got = directional_albedo(np.zeros((FLAT_SIZE_PX, FLAT_SIZE_PX)), 4.0 / FLAT_SIZE_PX, incidence_deg,
                                 line_weights(700.0), sigma_s_um=1.0)
        assert got.albedo == pytest.approx(flat_model_albedo(incidence_deg, 0.7, 1.0), rel=1e-4)


@pytest.fixture(scope="module")
def flat_white_60() -> Albedo:
    """The flat field at the snakes' σs (2.5 µm) under white light at 60°: the model's own departure from R."""
    return directional_albedo(np.zeros((100, 100)), 0.1, 60.0)


#: Height of full scale (µm) of the shared samples, as in every test and in shared/data/README.md.
SNAKE_HEIGHT_UM = {"sunbeam": 0.44, "corn": 0.375}
#: Where the formula's departure outweighs the energy lost below the horizon, so that ρ > R(θi) (light at
#: azimuth 90°): the Sunbeam's orders toward the normal, where R(θd)·G/w² ≈ 1.2 R(60°).
ABOVE_FRESNEL = {("sunbeam", 60.0)}


def snake_field(snake: str, request):
    path = request.getfixturevalue(f"{snake}_path")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # 0.1 µm pixels: frequencies past Nyquist go dark, as in every test
        return load_heightfield(path, pixel_size_um=0.1, height_um=SNAKE_HEIGHT_UM[snake])


@pytest.mark.parametrize("snake", ["sunbeam", "corn"])
@pytest.mark.parametrize("incidence_deg", [0.0, 30.0, 60.0])
def test_snake_keeps_at_most_the_incident_energy(snake, incidence_deg, flat_white_60, request):
    """A measured field's lobes keep at most the incident energy above the horizon (docs/MODEL.md §7, white light E,
    luminance Y): ρ/R(θi) = energy + departure with energy ≤ 1, the rest diffracted below the horizon.

    The departure is the formula's own weighting R(θd)·G/w² against R(θi), +1.9 % already for a flat field
    at 60° (docs/MODEL.md: "+2 % at 60° for σs = 2.5 µm"). So ρ ≤ R(θi) + 1 % holds where the energy lost outweighs
    it, everywhere but the Sunbeam at 60° (:data:`ABOVE_FRESNEL`; the product's own tables confirm that
    integral in :func:`test_tables_reproduce_the_formulas_albedo`).
    """
    got = directional_albedo(snake_field(snake, request).heights_um, 0.1, incidence_deg)
    print(f"{snake} at {incidence_deg:g}°: ρ/R = {got.ratio:.3f} = energy {got.energy:.3f} + departure "
          f"{got.departure:+.3f}; {got.lobe_fraction:.0%} of ρ in the lobes")
    assert flat_white_60.departure == pytest.approx(0.019, abs=2e-3) and flat_white_60.energy == pytest.approx(1.0,
                                                                                                               abs=2e-3)
    assert got.energy <= 1.0 + 2e-3
    assert got.departure > 0.0  # diffracted light meets R(θd) > R(θi): Schlick rises away from the mirror direction
    if (snake, incidence_deg) in ABOVE_FRESNEL:
        assert got.departure > 1.0 - got.energy and got.ratio < 1.05
    else:
        assert got.albedo <= 1.01 * got.fresnel
    assert 0.0 < got.specular < got.albedo


@pytest.mark.parametrize("snake, incidence_deg", [("sunbeam", 60.0), ("corn", 0.0)])
def test_tables_reproduce_the_formulas_albedo(snake, incidence_deg, request):
    """The physical Chebyshev tables (FFTs, the window, the w series: Method M), integrated over the hemisphere
    by reciprocity (ρ(θi) = ∫ f(ωi, ωv) cos θi dωi with ωv at θi), give Method BR's albedo within 0.3 %: the
    Sunbeam's ρ > R(60°) is the formula's, not a quadrature's."""
    field = snake_field(snake, request)
    got = directional_albedo(field.heights_um, field.pixel_size_um, incidence_deg)
    tables = bake_chebyshev(field, max_L=8, grid=TexelGrid.from_size(501), units="physical")
    wi, solid_angle = hemisphere_grid(0.004)
    view = np.broadcast_to(light_direction(incidence_deg), wi.shape)
    from_tables = float((tables.evaluate(wi, view, 8, SKIN_F0)[:, 1] * solid_angle).sum())
    print(f"{snake} at {incidence_deg:g}°: ρ/R = {got.ratio:.4f} (Method BR), {from_tables / got.fresnel:.4f} (tables)")
    assert from_tables == pytest.approx(got.albedo, rel=3e-3)
