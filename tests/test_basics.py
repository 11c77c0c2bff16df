"""Spectra, geometry and the texel grid: the conventions every path shares."""
from __future__ import annotations

import numpy as np
import pytest

from precompute.geometry import GRAZING_EPS, lookup_coordinates, shading_factor
from precompute.spectra import SpectrumError, cie1931_cmfs, spectral_weights, wavelengths_nm
from precompute.texgrid import TexelGrid, bilinear_lookup


def test_wavelength_grid():
    lam = wavelengths_nm()
    assert len(lam) == 81 and lam[0] == 380 and lam[-1] == 780 and np.allclose(np.diff(lam), 5)


@pytest.mark.parametrize("name", ["E", "D65", "A"])
def test_weights_normalise_luminance(name):
    weights = spectral_weights(name)
    assert weights.weights[:, 1].sum() == pytest.approx(1.0)
    assert weights.count == 81 and (weights.weights >= 0).all()


def test_equal_energy_white_has_nearly_equal_xyz():
    total = spectral_weights("E").weights.sum(axis=0)
    assert np.allclose(total, 1.0, atol=2e-4)


def test_laser_line_uses_one_wavelength(tmp_path):
    csv = tmp_path / "laser.csv"
    csv.write_text("nm,power\n531,0\n532,1\n533,0\n")
    weights = spectral_weights(str(csv))
    assert weights.count == 1 and weights.wavelengths_um[0] == pytest.approx(0.532)
    assert weights.weights[0, 1] == pytest.approx(1.0)
    # On a grid sample it is the same delta, reached through the sampled spectrum.
    on_grid = tmp_path / "on_grid.csv"
    on_grid.write_text("530,1\n")
    weights = spectral_weights(str(on_grid))
    assert weights.count == 1 and weights.wavelengths_um[0] == pytest.approx(0.530)
    cmf = cie1931_cmfs()[30]
    assert weights.weights[0] == pytest.approx(cmf / cmf[1])


def test_bad_spectra_name_the_file(tmp_path):
    with pytest.raises(SpectrumError, match="nope.csv"):
        spectral_weights(str(tmp_path / "nope.csv"))
    bad = tmp_path / "bad.csv"
    bad.write_text("380,1,2\n")
    with pytest.raises(SpectrumError, match="bad.csv"):
        spectral_weights(str(bad))
    negative = tmp_path / "neg.csv"
    negative.write_text("500,-1\n600,1\n")
    with pytest.raises(SpectrumError, match="non-negative"):
        spectral_weights(str(negative))


def test_factor_is_one_at_normal_incidence_mirror():
    n = np.array([0.0, 0.0, 1.0])
    assert shading_factor(n, n) == pytest.approx(1.0)
    assert lookup_coordinates(n, n) == (0.0, 0.0, -2.0)


def test_factor_is_one_for_mirror_directions_at_any_angle_up_to_fresnel():
    theta = np.radians(40)
    wi = np.array([np.sin(theta), 0, np.cos(theta)])
    wv = np.array([-np.sin(theta), 0, np.cos(theta)])
    f0 = 0.04
    fresnel = f0 + (1 - f0) * (1 - np.cos(theta)) ** 5
    # C = (F/F0)² at mirror reflection; the factor carries n·ωi.
    assert shading_factor(wi, wv, f0) == pytest.approx((fresnel / f0) ** 2 * np.cos(theta))


def test_factor_is_finite_and_non_negative_everywhere():
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(20000, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    special = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1], [1, 0, 1e-9], [-1, 0, 1e-9], [0, 0, 0.0]])
    dirs = np.concatenate([dirs, special])
    wi = dirs[rng.integers(0, len(dirs), 40000)]
    wv = np.concatenate([dirs[rng.integers(0, len(dirs), 39993)], -special])  # includes ωv = −ωi
    k = shading_factor(wi, wv)
    assert np.isfinite(k).all() and (k >= 0).all()
    assert (k[(wi[:, 2] <= 0) | (wv[:, 2] <= 0)] == 0).all()
    assert GRAZING_EPS == 1e-4


def test_texel_centres_sit_on_samples():
    grid = TexelGrid(250)
    g = grid.samples()
    s = grid.texture_coordinate(g)
    assert np.allclose(s * grid.size - 0.5, np.arange(grid.size), atol=1e-9)
    assert g[0] == -2 and g[-1] == 2 and g[250] == 0 and g[500] == pytest.approx(2.0)
    assert grid.texture_coordinate(np.array([5.0, -7.0])) == pytest.approx([s[-1], s[0]])


def test_cropped_grid_extent():
    grid = TexelGrid.from_size(101, extent=0.5)
    assert grid.samples()[-1] == pytest.approx(0.5)
    with pytest.raises(ValueError):
        TexelGrid.from_size(100)


def test_bilinear_lookup_matches_gpu_convention():
    image = np.arange(12, dtype=float).reshape(3, 4)  # rows = t, cols = s
    # Texel centres return texels exactly; midway between two averages them; edges clamp.
    assert bilinear_lookup(image, np.array([0.625]), np.array([0.5]))[0] == 6.0
    assert bilinear_lookup(image, np.array([0.5]), np.array([0.5]))[0] == 5.5
    assert bilinear_lookup(image, np.array([0.0]), np.array([0.0]))[0] == 0.0
    assert bilinear_lookup(image, np.array([1.0]), np.array([1.0]))[0] == 11.0


def test_bilinear_lookup_takes_any_coordinate_shape():
    image = np.random.default_rng(1).random((5, 6, 3))
    s = np.random.default_rng(2).random((4, 7))
    t = np.random.default_rng(3).random((4, 7))
    grid_result = bilinear_lookup(image, s, t)
    flat_result = bilinear_lookup(image, s.ravel(), t.ravel())
    assert grid_result.shape == (4, 7, 3) and np.array_equal(grid_result.reshape(-1, 3), flat_result)


def test_runtime_modules_leave_scipy_and_colour_unloaded():
    """Loading tables, evaluating them and choosing L need NumPy only; SciPy waits for a bake."""
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import sys\n"
        "import precompute.tables, precompute.tablefile, precompute.errorbound, precompute.readers\n"
        "import precompute.procedural, precompute.glsl, precompute.working_space, analysis.report\n"
        "print(sorted(m for m in ('scipy', 'colour', 'OpenEXR') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[1],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


def test_working_space_matrices_match_colour_science():
    """XYZ (white E) → Linear Rec.709 and ACEScg, Bradford-adapted, as colour-science computes them."""
    cs = pytest.importorskip("colour")
    from precompute.working_space import xyz_to_working

    xyz = np.random.default_rng(1).random((20, 3))
    illuminant = cs.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["E"]
    expected = cs.XYZ_to_RGB(xyz, "sRGB", illuminant=illuminant, chromatic_adaptation_transform="Bradford")
    assert np.abs(xyz_to_working(xyz) - expected).max() < 1e-9
    aces = cs.XYZ_to_RGB(xyz, "ACEScg", illuminant=illuminant, chromatic_adaptation_transform="Bradford")
    assert np.abs(xyz_to_working(xyz, "ACEScg") - aces).max() < 1e-9
