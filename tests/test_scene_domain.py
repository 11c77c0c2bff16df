"""Scene-fitted domains (precompute/scene_domain.py)."""
from __future__ import annotations

import numpy as np
import pytest

from analysis import scene_gain as sg
from precompute import scene_domain as sd
from precompute.chebyshev import bake_chebyshev
from precompute.error_metrics import reference_scale, relative_error
from precompute.procedural import finger_nanostructure
from precompute.reference import reference_xyz
from precompute.spectra import spectral_weights
from precompute.texgrid import TexelGrid


@pytest.fixture(scope="module")
def orbit():
    return sg.orbit_directions(azimuths=36, elevations=(30.0, 40.0, 50.0, 60.0), seed=0)


@pytest.fixture(scope="module")
def field():
    return finger_nanostructure(48, 0.1, ridge_spacing_um=0.8, height_um=0.3)


def test_fit_covers_every_sample_and_crops(orbit):
    u, v, w = sd.scene_uvw(*orbit)
    dom = sd.fit_scene_domain(u, v, w, 41, margin=0.02)
    assert dom.extent == pytest.approx(max(np.abs(u).max(), np.abs(v).max()) + 0.02)
    assert dom.extent < 1.5
    assert dom.grid.extent == dom.extent and dom.grid.size == 41
    assert dom.w_range.shape == (41, 41, 2)
    lo, hi = dom.w_range[..., 0], dom.w_range[..., 1]
    assert (lo <= hi).all() and (hi <= 0).all() and (lo >= -2).all()
    assert sd.coverage(dom, u, v, w) == 1.0
    # Narrow intervals where the scene is: the orbit's w lies within about [−1.83, −1.39].
    assert dom.mean_w_width < 0.6
    # The rim's lookups stay within the reachable range of the neighbourhood.
    g = dom.grid.samples()
    r2 = g[None, :] ** 2 + g[:, None] ** 2
    assert (lo[r2 < 1] >= -np.sqrt(4 - r2[r2 < 1]) - 0.2).all()


def test_fit_covers_nearby_directions_of_the_same_scene():
    """Densely sampled (as the add-on samples cameras and lights), other views of the orbit fall inside."""
    dense = sg.orbit_directions(azimuths=240, elevations=tuple(np.linspace(30, 60, 16)), seed=0)
    other = sg.orbit_directions(azimuths=50, elevations=(31.0, 44.0, 58.0), seed=5)
    for size, exponent in ((41, 5.0), (101, 2.0)):
        dom = sd.fit_scene_domain(*sd.scene_uvw(*dense), size, exponent=exponent)
        assert sd.coverage(dom, *sd.scene_uvw(*other)) > 0.99


def test_full_hemisphere_keeps_extent_two():
    rng = np.random.default_rng(0)
    u = rng.uniform(-1.99, 1.99, 500)
    v = rng.uniform(-1, 1, 500)
    w = -np.sqrt(np.clip(4 - u * u - v * v, 0, None)) * rng.uniform(0, 1, 500) - 1e-3
    dom = sd.fit_scene_domain(u, v, w, 21, margin=0.1)
    assert dom.extent == 2.0


def test_fit_rejects_empty_and_mismatched():
    with pytest.raises(ValueError):
        sd.fit_scene_domain(np.zeros(3), np.zeros(3), np.zeros(3), 11)  # w = 0 only: nothing lit
    with pytest.raises(ValueError):
        sd.fit_scene_domain(np.zeros(3), np.zeros(2), -np.ones(3), 11)


def test_scene_tables_beat_paper_tables_at_equal_size(orbit, field):
    """At the same texel count and L, the scene-fitted tables are more accurate on the scene's directions."""
    wi, wv = orbit
    ewi, ewv = sg.orbit_directions(azimuths=40, elevations=(33.0, 47.0, 57.0), seed=2)
    ref = reference_xyz(field.heights_um, field.pixel_size_um, ewi, ewv, spectral_weights("E"))
    scale = reference_scale(ref)
    dom = sd.fit_scene_domain(*sd.scene_uvw(wi, wv), 31, exponent=2.0)
    scene = dom.bake(field, 3)
    paper = bake_chebyshev(field, 3, TexelGrid.from_size(31))
    for L in (1, 2, 3):
        e_scene = np.percentile(relative_error(scene.evaluate(ewi, ewv, L), ref, scale), 95)
        e_paper = np.percentile(relative_error(paper.evaluate(ewi, ewv, L), ref, scale), 95)
        assert e_scene < e_paper, (L, e_scene, e_paper)
    assert scene.domain == "scene" and scene.w_range.shape == (31, 31, 2)


def test_measure_scene_gain(orbit, field):
    wi, wv = orbit
    ewi, ewv = sg.orbit_directions(azimuths=30, elevations=(35.0, 55.0), seed=3)
    gain = sg.measure_scene_gain(field, wi, wv, full_resolution=41, sizes=(21, 41), max_L=4, eval_wi=ewi,
                                 eval_wv=ewv)
    assert {c.exponent for c in gain.tried if c.kind == "scene"} == {5.0, 2.0}
    assert gain.baseline.kind == "full" and gain.baseline.resolution == 41
    assert gain.best_scene is not None and gain.best_scene.err_p95 <= gain.target_p95
    assert gain.best_scene.bytes_float32 <= gain.baseline.bytes_float32
    assert gain.coverage > 0.9  # sparse samples here; see the dense test above
    s = gain.savings()
    assert 0 < s["memory_ratio"] <= 1
    lines = sg.report_lines(gain)
    assert any("scene-fitted" in line for line in lines)


def test_write_csv(tmp_path, orbit, field):
    gain = sg.measure_scene_gain(field, *orbit, full_resolution=21, sizes=(21,), max_L=2, exponents=(2.0,))
    sg.write_csv(gain, tmp_path / "scene.csv")
    assert (tmp_path / "scene.csv").read_text().count("\n") == 1 + len(gain.tried)
