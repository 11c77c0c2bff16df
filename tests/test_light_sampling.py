"""Lights of visible size and the BRDF's importance sampling, against Monte-Carlo references of docs/MODEL.md §6.

The references integrate ``Tables.evaluate`` over each light's exact shape with many
stratified samples (no importance sampling); the shaders' estimators
(:mod:`precompute.light_sampling`) must converge to them.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from precompute import importance, light_sampling as ls
from precompute.chebyshev import bake_chebyshev
from precompute.procedural import finger_nanostructure
from precompute.texgrid import TexelGrid

L = 3
PIXELS = 12


@pytest.fixture(scope="module")
def tables():
    field = finger_nanostructure(96, 0.1, ridge_spacing_um=1.2, height_um=0.3, seed=0)
    return bake_chebyshev(field, max_L=4, grid=TexelGrid.from_size(251), units="physical")


@pytest.fixture(scope="module")
def flat_tables():
    field = finger_nanostructure(96, 0.1, height_um=0.0)
    return bake_chebyshev(field, max_L=4, grid=TexelGrid.from_size(251), units="physical")


def scene_points():
    """Shading points on the plane z = 0 seen by a camera above it, with a frame turned by 20°."""
    xs = np.linspace(-1.2, 1.2, PIXELS)
    x, y = np.meshgrid(xs, xs)
    points = np.stack([x, y, np.zeros_like(x)], -1).reshape(-1, 3)
    view = np.array([0.0, -2.5, 2.0]) - points
    view /= np.linalg.norm(view, axis=-1, keepdims=True)
    a = math.radians(20.0)
    frame = np.broadcast_to(np.array([[math.cos(a), math.sin(a), 0.0], [-math.sin(a), math.cos(a), 0.0],
                                      [0.0, 0.0, 1.0]]), (len(points), 3, 3))
    return points, frame, ls.to_local(view, frame)


def area_reference(tables, light: ls.AreaLight, points, frame, view, n: int = 100):
    """∫ L_e (f cos θi) dω over the rectangle: stratified points, dω = cos θl dA / d²."""
    grid = (np.arange(n) + 0.5) / n * 2.0 - 1.0
    total = np.zeros(points.shape)
    for s in grid:
        for t in grid:
            to_light = light.point(np.array(s), np.array(t)) - points
            distance = np.linalg.norm(to_light, axis=-1)
            direction = to_light / distance[:, None]
            cos_l = np.clip(-(direction @ light.emit), 0.0, None)
            solid_angle = cos_l * light.area / n**2 / distance**2
            total += tables.evaluate(ls.to_local(direction, frame), view, L) * (light.radiance * solid_angle)[:, None]
    return total


def large_area_light() -> ls.AreaLight:
    """A 1.5 m × 1 m light 2 m above the plane, tilted by 30°, facing down: its footprint is sheared."""
    tilt = math.radians(30.0)
    axis_v = np.array([0.0, math.cos(tilt), math.sin(tilt)])
    return ls.AreaLight(np.array([0.2, 1.2, 2.0]), np.array([1.0, 0.0, 0.0]), axis_v, 1.5, 1.0, 100.0)


def p95_relative_to_peak(estimate, reference) -> float:
    scale = np.quantile(reference[:, 1], 0.995)
    return float(np.quantile(np.abs(estimate - reference).max(axis=-1), 0.95) / scale)


def test_sampling_density_is_the_procedure_s_own(tables):
    """The drawn (u, v) follow pdf: the histogram over cells matches pdf × area, and pdf integrates to 1."""
    sampling = importance.build(tables, row_oversampling=8, column_slots=512)
    edges = sampling.edges
    area = np.diff(edges)[:, None] * np.diff(edges)[None, :]
    assert (sampling.pdf * area).sum() == pytest.approx(1.0, abs=1e-12)
    rng = np.random.default_rng(0)
    u, v, density = importance.sample(sampling, rng.random((400_000, 4)))
    assert np.allclose(density, importance.pdf_at(sampling, u, v))
    a, b = importance.cell_index(tables.grid, u), importance.cell_index(tables.grid, v)
    counts = np.bincount(b * (len(edges) - 1) + a, minlength=area.size).reshape(area.shape)
    expected = sampling.pdf * area * len(u)
    busy = expected > 200
    assert np.abs(counts[busy] - expected[busy]).max() < 5.0 * np.sqrt(expected[busy]).max()
    assert counts[expected == 0].sum() == 0


def test_choice_grid_is_the_mixture_s_mean_over_equal_cells(tables):
    """The light choice's coarse density: each equal cell holds the mixture's mean there (against a
    16 × 16 point average of the exact density per cell), the square keeps the mixture's mass, and a
    point beyond the square reads the edge cell."""
    sampling = importance.build(tables)
    cells, extent = sampling.choice.shape[0], tables.grid.extent
    assert sampling.choice.shape == sampling.pdf.shape
    fine = 16
    x = (np.arange(cells * fine) + 0.5) / (cells * fine) * 2.0 * extent - extent
    u, v = np.meshgrid(x, x)
    share = importance.HEMISPHERE_SHARE
    exact = (1.0 - share) * importance.pdf_at(sampling, u, v) + share / np.pi
    brute = exact.reshape(cells, fine, cells, fine).mean(axis=(1, 3))
    assert np.abs(sampling.choice - brute).sum() / brute.sum() < 0.01
    cell_area = (2.0 * extent / cells) ** 2
    assert (sampling.choice * cell_area).sum() == pytest.approx(1.0 - share + share / np.pi * (2.0 * extent) ** 2,
                                                                rel=1e-12)
    centres = (np.arange(cells) + 0.5) / cells * 2.0 * extent - extent
    cu, cv = np.meshgrid(centres, centres)
    assert np.array_equal(importance.choice_density_at(sampling, cu, cv), sampling.choice)
    assert importance.choice_density_at(sampling, 3.0 * extent, -3.0 * extent) == sampling.choice[0, -1]


def test_choice_density_follows_the_lobe(tables):
    """The coarse density the choice weights lights by ranks directions as the exact one does: beside
    the specular peak ((u, v) = (−0.01, −0.01)) it is far above the hemisphere's share, and it is 0
    below the horizon."""
    sampling = importance.build(tables)
    view = np.array([0.0, -0.6, 0.8])
    mirror = np.array([0.01, 0.61, math.sqrt(1.0 - 0.01**2 - 0.61**2)])
    aside = np.array([0.8, 0.0, 0.6])
    coarse = ls.choice_density(sampling, np.stack([mirror, aside]), view)
    exact = ls.brdf_density(sampling, np.stack([mirror, aside]), view)
    assert coarse[0] > 10.0 * coarse[1] and exact[0] > 10.0 * exact[1]
    assert ls.choice_density(sampling, np.array([0.0, 0.6, -0.8]), view) == 0.0


def test_brdf_draws_reach_the_whole_hemisphere(tables):
    """The hemisphere share gives every direction a density: a white world integrates to the albedo."""
    sampling = importance.build(tables)
    rng = np.random.default_rng(1)
    view = np.broadcast_to(np.array([0.3, 0.1, math.sqrt(1 - 0.1)]), (200_000, 3))
    light, density = ls.brdf_sample(sampling, view, rng.random((len(view), 5)))
    assert (density[light[:, 2] > 0] > 0).all()
    estimate = ls.world_xyz(tables, view, (light, density), np.ones(len(view)), L)[:, 1].mean()
    cosine = rng.random((400_000, 2))  # an independent estimate: cosine-weighted hemisphere draws
    x, y = ls.concentric_disk(cosine[:, 0], cosine[:, 1])
    wi = np.stack([x, y, np.sqrt(np.clip(1 - x * x - y * y, 0, None))], -1)
    reference = (tables.evaluate(wi, np.broadcast_to(view[0], wi.shape), L)[:, 1] * math.pi
                 / np.maximum(wi[:, 2], 1e-12)).mean()
    assert estimate == pytest.approx(reference, rel=0.03)


@pytest.mark.parametrize("field", ["finger", "flat"])
def test_area_light_mis_converges_to_the_integral(tables, flat_tables, field):
    """The shader's estimator, averaged over 8192 render samples, within 3 % (p95 of p99.5) of the integral."""
    tab = tables if field == "finger" else flat_tables
    points, frame, view = scene_points()
    light = large_area_light()
    reference = area_reference(tab, light, points, frame, view)
    sampling = importance.build(tab)
    rng = np.random.default_rng(2)
    total = np.zeros(points.shape)
    runs = 8192
    for _ in range(runs):
        brdf = ls.brdf_sample(sampling, view, rng.random((len(points), 5)))
        total += ls.light_mis(tab, sampling, points, frame, view, light, rng.random((len(points), 2)), brdf, L)
    error = p95_relative_to_peak(total / runs, reference)
    print(f"area light, {field} field: MIS p95 error {error:.2%} of p99.5 after {runs} samples")
    assert error <= 0.03
    assert (total / runs)[:, 1].sum() == pytest.approx(reference[:, 1].sum(), rel=0.02)


def cone_reference(tables, cone: ls.ConeLight, frame, view, n: int = 48):
    """∫ L_e (f cos θi) dω over each point's cone: a polar grid of 2n² equal solid-angle cells."""
    axis = cone.axis
    helper = np.where(np.abs(axis[:, :1]) > 0.9, [0.0, 1.0, 0.0], [1.0, 0.0, 0.0])
    p = np.cross(axis, helper)
    p /= np.linalg.norm(p, axis=-1, keepdims=True)
    q = np.cross(axis, p)
    cos_a = np.cos(cone.half_angle)
    i, j = np.meshgrid(np.arange(n), np.arange(2 * n), indexing="ij")
    fraction, phi = ((i + 0.5) / n).ravel()[:, None], (2 * math.pi * (j + 0.5) / (2 * n)).ravel()[:, None]
    cos_t = 1 - fraction * (1 - cos_a)
    sin_t = np.sqrt(1 - cos_t**2)
    d = (cos_t[..., None] * axis + (sin_t * np.cos(phi))[..., None] * p + (sin_t * np.sin(phi))[..., None] * q)
    local = ls.to_local(d, np.broadcast_to(frame, d.shape[:2] + (3, 3)))
    values = tables.evaluate(local, np.broadcast_to(view, d.shape), L).mean(axis=0)
    return (cone.radiance * 2 * np.pi * (1 - cos_a))[:, None] * values


@pytest.mark.parametrize("light", ["sun", "sphere"])
def test_cone_lights_by_mis_converge_to_the_integral(tables, light):
    """A 5° sun and a sphere light 15 cm wide at about 2 m: within 3 % (p95 of p99.5) after 4096 samples,
    where their centre alone is off by far more."""
    points, frame, view = scene_points()
    if light == "sun":
        cone = ls.sun_cone(np.array([0.0, 0.6, 0.8]), 1.0, math.radians(5.0), (len(points),))
    else:
        cone = ls.sphere_cone(points, (0.3, 0.8, 1.9), 100.0, 0.15)
    reference = cone_reference(tables, cone, frame, view)
    sampling = importance.build(tables)
    rng = np.random.default_rng(4)
    runs, total = 4096, np.zeros(points.shape)
    for _ in range(runs):
        brdf = ls.brdf_sample(sampling, view, rng.random((len(points), 5)))
        total += ls.light_mis(tables, sampling, points, frame, view, cone, rng.random((len(points), 2)), brdf, L)
    irradiance = cone.radiance * 2 * np.pi * (1 - np.cos(cone.half_angle))
    centre = ls.point_xyz(tables, ls.to_local(cone.axis, frame), view, irradiance, L)
    error, centre_error = p95_relative_to_peak(total / runs, reference), p95_relative_to_peak(centre, reference)
    print(f"{light}: MIS p95 error {error:.2%} of p99.5 after {runs} samples; its centre alone {centre_error:.2%}")
    assert error <= 0.03 < centre_error


def test_spot_mask_is_cycles_smoothstep():
    """Inside the cone 1, outside 0, across the blend Cycles' smoothstep of the cosine."""
    size, blend = math.radians(60.0), 0.2
    cos_half = math.cos(size / 2)
    for angle, expected in ((0.0, 1.0), (math.radians(31.0), 0.0)):
        d = np.array([[math.sin(angle), 0.0, -math.cos(angle)]])
        assert ls.spot_mask(d, size, blend)[0] == pytest.approx(expected)
    z = cos_half + 0.5 * (1 - cos_half) * blend  # half way through the blend
    d = np.array([[math.sqrt(1 - z * z), 0.0, -z]])
    assert ls.spot_mask(d, size, blend)[0] == pytest.approx(0.5)


def test_light_choice_is_unbiased_and_bounded():
    """The lights a sample evaluates: the bright ones always (fewer than 1/ALWAYS_SHARE of them), one
    of the rest drawn by its probability; the estimator Σ_always c + c_j/p_j averages to Σ c for any
    contributions c, and the pool's probabilities are a distribution with the even share's floor."""
    rng = np.random.default_rng(3)
    estimates = rng.lognormal(0.0, 2.0, (2000, 7)) * (rng.random((2000, 7)) < 0.8)
    estimates[:20] = 0.0  # no estimate at all: every light in the pool, evenly
    always, probability = ls.light_choice(estimates)
    pooled = ~always
    assert always.sum(axis=-1).max() == math.ceil(1 / ls.ALWAYS_SHARE) - 1  # above a share a: fewer than 1/a
    assert always.any() and pooled.all(axis=-1)[:20].all()
    with_pool = pooled.any(axis=-1)
    assert np.allclose(probability.sum(axis=-1)[with_pool], 1.0)
    floor = ls.EVEN_CHOICE_SHARE / pooled.sum(axis=-1, keepdims=True).clip(1)
    assert (probability[pooled] >= np.broadcast_to(floor, pooled.shape)[pooled] - 1e-12).all()
    assert np.allclose(probability[:20], 1.0 / 7.0)
    # Contributions that follow the estimates only roughly: the expectation over the pool's draw is exact.
    contributions = estimates * rng.uniform(0.2, 5.0, estimates.shape) + rng.uniform(0.0, 0.1, estimates.shape)
    expected = contributions.sum(axis=-1)
    draws = 4000
    xi = rng.random((draws, 1, 1))
    upper = np.cumsum(probability, axis=-1)
    picked = (xi >= upper - probability) & (xi < upper) & pooled
    sampled = (contributions * always).sum(axis=-1) + (picked * contributions / np.where(pooled, probability, 1.0)
                                                       ).sum(axis=-1)
    assert abs(sampled.mean() / expected.mean() - 1.0) < 0.01


def test_choice_estimate_follows_each_light_type():
    """A sun's power is its irradiance at any distance; a point light's is P/(4π d²), an area light's
    P/(π d²); × the luminance and the BRDF's density, and never negative."""
    d2, luminance, density = 4.0, 0.5, 0.3
    assert ls.choice_estimate(2.0, "SUN", d2, luminance, density) == pytest.approx(2.0 * 0.5 * 0.3)
    assert ls.choice_estimate(2.0, "POINT", d2, luminance, density) == pytest.approx(2.0 / (4 * np.pi * 4) * 0.15)
    assert ls.choice_estimate(2.0, "AREA", d2, luminance, density) == pytest.approx(2.0 / (np.pi * 4) * 0.15)
    assert ls.choice_estimate(-1.0, "SPOT", d2, luminance, density) == 0.0
