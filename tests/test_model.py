"""Method BR against the analytic facts of docs/MODEL.md §3 and a direct double sum."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.special import jv

from precompute.coherence import default_sigma_s_um
from precompute.geometry import normal_incidence_view_grid
from precompute.heightfield import HeightField, HeightFieldWarning
from precompute.procedural import blazed_grating, sinusoidal_grating
from precompute.readers import load_heightfield
from precompute.reference import reference_xyz, spectrum_sq
from precompute.spectra import spectral_weights


def direct_spectrum_sq(h, dx, u, v, w, lam, sigma_s_um=None):
    """|S|² straight from the definitions: phase, full DFT double sum, window over every bin."""
    ny, nx = h.shape
    x = (np.arange(nx) - nx / 2) * dx
    y = (np.arange(ny) - ny / 2) * dx
    lx, ly = nx * dx, ny * dx
    sigma = sigma_s_um or min(lx, ly) / 4
    xi_f = 1 / (2 * np.pi * sigma)
    p = np.exp(2j * np.pi * (w / lam) * h)
    s = np.arange(-(nx // 2), nx - nx // 2)
    t = np.arange(-(ny // 2), ny - ny // 2)
    ex = np.exp(2j * np.pi * s[:, None] * x[None, :] / lx)  # (s, i)
    ey = np.exp(2j * np.pi * t[:, None] * y[None, :] / ly)  # (t, j)
    F = ey @ p @ ex.T / (nx * ny)  # (t, s)
    gs = np.exp(-((u / lam - s / lx) ** 2) / (2 * xi_f**2))
    gt = np.exp(-((v / lam - t / ly) ** 2) / (2 * xi_f**2))
    return abs(gt @ F @ gs) ** 2


@pytest.mark.parametrize("order", [-3, -2, -1, 0, 1, 2, 3])
@pytest.mark.parametrize("lam_um, w", [(0.45, -2.0), (0.6, -1.3), (0.75, -0.4)])
def test_sinusoidal_grating_orders_are_bessel(order, lam_um, w):
    field = sinusoidal_grating(128, 0.1, periods=8, amplitude_um=0.08)
    d = field.size_um[0] / 8
    u = np.array([-order * lam_um / d])
    s2 = spectrum_sq(field.heights_um, field.pixel_size_um, u, np.zeros(1), np.array([w]), np.array([lam_um]))[0, 0]
    expected = jv(order, 2 * np.pi * w * 0.08 / lam_um) ** 2
    assert s2 == pytest.approx(expected, rel=1e-6, abs=1e-14)


def test_tilted_mirror_peak_at_minus_w_alpha():
    alpha = 0.08
    n = 128
    x = (np.arange(n) - n / 2) * 0.1
    field = HeightField(np.tile(alpha * x, (n, 1)), 0.1, "tilt")
    lam = np.array([0.55])
    u = np.linspace(-0.5, 0.5, 2001)
    for w in (-2.0, -1.2):
        s2 = spectrum_sq(field.heights_um, 0.1, u, np.zeros_like(u), np.full_like(u, w), lam)[:, 0]
        assert u[np.argmax(s2)] == pytest.approx(-w * alpha, abs=lam[0] / field.size_um[0])
    # Normal incidence: the brightest view has ωv,x = −2α.
    wi, wv, inside = normal_incidence_view_grid(101)
    y = reference_xyz(field.heights_um, 0.1, wi[inside], wv[inside])[:, 1]
    assert wv[inside][np.argmax(y), 0] == pytest.approx(-2 * alpha, abs=0.02)


def test_blazed_grating_rising_along_x_throws_light_toward_minus_x():
    field = blazed_grating(128, 0.1, periods=8, depth_um=0.25)
    wi, wv, inside = normal_incidence_view_grid(81)
    off_specular = inside & (np.hypot(wv[..., 0], wv[..., 1]) > 0.15)
    y = reference_xyz(field.heights_um, 0.1, wi[off_specular], wv[off_specular])[:, 1]
    left = y[wv[off_specular][:, 0] < 0].sum()
    right = y[wv[off_specular][:, 0] > 0].sum()
    assert left > 5 * right


@pytest.mark.parametrize("offset_um", [0.0, 0.37, 12.5])
def test_constant_field_is_a_mirror(offset_um):
    field = HeightField(np.full((64, 64), offset_um), 0.1, "flat")
    wi = np.array([[0.0, 0.0, 1.0]])
    xyz = reference_xyz(field.heights_um, 0.1, wi, wi)
    assert xyz[0, 1] == pytest.approx(1.0, abs=1e-12)
    # Far from the specular direction (many window widths away) there is nothing.
    wv = np.array([[0.8, 0.0, 0.6]])
    assert reference_xyz(field.heights_um, 0.1, wi, wv)[0, 1] < 1e-12


def test_reference_matches_direct_double_sum(sunbeam_path):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeightFieldWarning)
        field = load_heightfield(sunbeam_path, pixel_size_um=0.1, height_um=0.44)
    rng = np.random.default_rng(7)
    for _ in range(4):
        u, v = rng.uniform(-1.2, 1.2, 2)
        w = -rng.uniform(0.2, 2.0)
        lam = rng.uniform(0.38, 0.78)
        ours = spectrum_sq(field.heights_um, 0.1, np.array([u]), np.array([v]), np.array([w]), np.array([lam]))[0, 0]
        assert ours == pytest.approx(direct_spectrum_sq(field.heights_um, 0.1, u, v, w, lam), rel=1e-9)


def test_white_mirror_normal_incidence_y_is_one_for_every_illuminant():
    field = HeightField(np.zeros((32, 32)), 0.1, "flat")
    wi = np.array([[0.0, 0.0, 1.0]])
    for name in ("E", "D65", "A"):
        assert reference_xyz(field.heights_um, 0.1, wi, wi, spectral_weights(name))[0, 1] == pytest.approx(1.0)


def test_default_coherence_spans_the_patch():
    assert default_sigma_s_um((10.0, 6.0)) == 1.5
