"""Directional albedo of a height field in physical units (docs/MODEL.md §7), from Method BR.

ρ(θi) = ∫ f_phys(ωi, ωv) cos θv dωv over the visible hemisphere is the fraction of the incident
light (luminance Y, or one wavelength for a laser line) that the surface reflects. A flat field
reflects R(θi) (Schlick) where its mirror lobe is narrow; a rough one scatters that energy into its
diffraction lobes. :func:`directional_albedo` also splits ρ into the specular cone (the mirror
lobe's width around the mirror direction) and the diffraction lobes outside it, and ρ/R(θi) into
the energy the lobes keep above the horizon and the formula's own departure (:class:`Albedo`).

Quadrature. docs/MODEL.md's identity du dv = cos θv dωv makes ρ = ∫ f du dv, but on the (u, v) disc the
integrand carries G ∝ 1/cos θv, an integrable singularity at the horizon where a wide lobe at
oblique incidence (σs = 1 µm, θi = 60°) keeps a large part of its energy: a (u, v) grid is still
1 % off there at a step of a quarter of the lobe's width. The nodes here sit on a uniform grid in the
Lambert azimuthal equal-area coordinates of ωv instead, where dωv = dx dy and the integrand f cos θv
is bounded; that map never narrows a lobe relative to (u, v), so the step that resolves the lobe in
(u, v) resolves it here, at twice the node count. Cells cut by the horizon carry their covered area,
with their node at the covered part's centroid. Directions that no lit DFT bin reaches at any
wavelength are left out, since Method BR returns 0 there: for a flat field all but a cap around the
mirror direction.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from precompute.coherence import band_halfwidth_bins, bin_offset, default_sigma_s_um, xi_f
from precompute.geometry import SKIN_F0, light_direction, shading_factor
from precompute.reference import REFERENCE_WINDOW_TOL, reference_xyz
from precompute.spectra import SpectralWeights, spectral_weights

#: Aliasing error allowed on the lobes, each wavelength weighted by its share of Y: the midpoint rule
#: on a 2-D Gaussian of standard deviation σ errs by about 4·exp(−2π²σ²/step²).
QUADRATURE_TOL = 1e-4
#: Largest step (Lambert coordinates, radius √2): wide lobes still see the horizon and the
#: smooth factors R(θd) and G/w² with this resolution.
MAX_STEP = 0.03
#: The specular cone holds all but this fraction of a flat field's mirror lobe at the longest wavelength.
SPECULAR_CONE_TOL = 1e-4
#: Sub-samples per axis that measure a horizon cell's covered area and centroid.
HORIZON_SUBSAMPLES = 16
#: DFT bins whose |F(κ)| stays below this for every κ count as dark when placing the nodes.
SUPPORT_TOL = 1e-12
#: Beyond this Taylor argument 2π κmax max|h| the support bound is not computed (every bin counts as lit).
SUPPORT_MAX_ARGUMENT = 500.0
#: Direction pairs per Method BR call, which bounds its working memory (about 40 kB per pair at 81 wavelengths).
PAIR_BATCH = 2048


@dataclass(frozen=True)
class Albedo:
    """Directional albedo at one incidence: fractions of the incident flux (Y, or one laser line)."""

    incidence_deg: float
    albedo: float  # ρ(θi) over the visible hemisphere
    specular: float  # the part inside the specular cone
    fresnel: float  # Schlick's R(θi), a flat mirror's albedo
    cone_radius_uv: float  # the specular cone: |(u, v)| below this around the mirror direction
    energy: float  # ∫ (4πσs²/λ²)|S|² du dv over the visible hemisphere: 1 − the share lost below the horizon

    @property
    def lobe_fraction(self) -> float:
        """The fraction of ρ in the diffraction lobes, outside the specular cone."""
        return (self.albedo - self.specular) / self.albedo if self.albedo > 0 else 0.0

    @property
    def ratio(self) -> float:
        """ρ / R(θi): 1 for a flat field with a narrow lobe."""
        return self.albedo / self.fresnel

    @property
    def departure(self) -> float:
        """(ρ − R(θi)·energy) / R(θi): the formula's own excess over a mirror's reflectance of the energy kept.

        It is 0 where the lobes are narrow; where they are wide or reach far from the mirror direction,
        R(θd)·G/w² differs from R(θi) across them (docs/MODEL.md §7): above it toward the normal at oblique
        incidence, below it toward the horizon.
        """
        return (self.albedo - self.fresnel * self.energy) / self.fresnel


def schlick_reflectance(cos_theta: np.ndarray | float, f0: float = SKIN_F0) -> np.ndarray | float:
    """Schlick's intensity reflectance R = F0 + (1 − F0)(1 − cos θ)⁵."""
    return f0 + (1.0 - f0) * (1.0 - np.clip(cos_theta, 0.0, 1.0)) ** 5


def lobe_std_uv(wavelength_um: float, sigma_s_um: float) -> float:
    """Standard deviation in u (and v) of one windowed spectral peak |S|²: λ ξf / √2 = λ / (2√2 π σs)."""
    return wavelength_um * xi_f(sigma_s_um) / math.sqrt(2.0)


def specular_cone_radius(wavelength_um: float, sigma_s_um: float, tol: float = SPECULAR_CONE_TOL) -> float:
    """Radius in (u, v) around the mirror direction beyond which a flat field's lobe
    exp(−(u² + v²)/(λ ξf)²) keeps only ``tol`` of its integral."""
    return wavelength_um * xi_f(sigma_s_um) * math.sqrt(math.log(1.0 / tol))


def hemisphere_grid(step: float, subsamples: int = HORIZON_SUBSAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """Quadrature nodes ωv (P, 3) and their solid angles (P,) in sr over the visible hemisphere.

    A square grid of side ``step`` in the Lambert equal-area coordinates x (|x| ≤ √2,
    ωv = (x √(1 − |x|²/4), 1 − |x|²/2), dωv = dx dy). The solid angles add up to 2π.
    """
    radius = math.sqrt(2.0)
    n = int(math.ceil(2.0 * radius / step))
    centres = (np.arange(n) - (n - 1) / 2.0) * step
    x, y = (a.ravel() for a in np.meshgrid(centres, centres))
    corner = np.hypot(np.abs(x) + step / 2, np.abs(y) + step / 2)
    inner = corner <= radius
    cut = ~inner & (np.hypot(np.maximum(np.abs(x) - step / 2, 0.0), np.maximum(np.abs(y) - step / 2, 0.0)) < radius)
    offsets = ((np.arange(subsamples) + 0.5) / subsamples - 0.5) * step
    ox, oy = (a.ravel() for a in np.meshgrid(offsets, offsets))
    sx, sy = x[cut, None] + ox, y[cut, None] + oy
    covered = sx * sx + sy * sy < 2.0
    count = covered.sum(axis=1)
    keep = count > 0
    cx = (sx * covered).sum(axis=1)[keep] / count[keep]
    cy = (sy * covered).sum(axis=1)[keep] / count[keep]
    px = np.concatenate([x[inner], cx])
    py = np.concatenate([y[inner], cy])
    area = np.concatenate([np.full(int(inner.sum()), step * step), count[keep] * (step / subsamples) ** 2])
    r2 = px * px + py * py
    scale = np.sqrt(1.0 - r2 / 4.0)
    return np.stack([px * scale, py * scale, 1.0 - r2 / 2.0], axis=-1), area


def quadrature_step(weights: SpectralWeights, sigma_s_um: float, tol: float = QUADRATURE_TOL) -> float:
    """Grid step (Lambert coordinates) that resolves the lobes of ``weights`` for coherence σs (µm).

    The largest step whose aliasing error on the lobes, 4·exp(−2π²σλ²/step²) with σλ =
    :func:`lobe_std_uv`, averaged with the Y weights, is at most ``tol``; so an illuminant's
    blue end, where ȳ is small, does not set the step alone. At most :data:`MAX_STEP`.
    """
    y_share = np.abs(weights.weights[:, 1]) / np.abs(weights.weights[:, 1]).sum()
    std = np.array([lobe_std_uv(lam, sigma_s_um) for lam in weights.wavelengths_um])
    steps = std.min() * np.linspace(1.0, 4.0, 301)
    error = (y_share * 4.0 * np.exp(-2.0 * math.pi**2 * std**2 / steps[:, None] ** 2)).sum(axis=1)
    return min(float(steps[error <= tol].max()), MAX_STEP)


def spectrum_support_bins(heights_um: np.ndarray, kappa_max_um: float,
                          tol: float = SUPPORT_TOL) -> tuple[int, int, int, int]:
    """(s_lo, s_hi, t_lo, t_hi): the centred DFT bins (docs/MODEL.md §3) where |F(ξs, ξt)| can exceed ``tol``
    for some |κ| ≤ ``kappa_max_um`` (µm⁻¹), as a bounding box.

    From the Taylor series of exp(2πiκh) term by term, |F_st(κ)| ≤ Σ_n x^n/n! · |DFT{(h/max|h|)^n}_st|
    with x = 2π κmax max|h| (mean-centred heights), summed until the rest, below 2·x^n/n! once
    n + 1 > 2x, is below ``tol``. A flat field lights only (0, 0); a grating along x, one row of bins.
    """
    h = np.asarray(heights_um, dtype=np.float64)
    h = h - h.mean()
    ny, nx = h.shape
    h_max = float(np.abs(h).max())
    x = 2.0 * math.pi * kappa_max_um * h_max
    full = (-bin_offset(nx), nx - 1 - bin_offset(nx), -bin_offset(ny), ny - 1 - bin_offset(ny))
    if x > SUPPORT_MAX_ARGUMENT:  # x^n/n! would overflow; such a field lights every bin anyway
        return full
    scaled = h / h_max if h_max > 0 else h
    bound = np.zeros(h.shape)
    power, coef, n = np.ones(h.shape), 1.0, 0
    while True:
        bound += coef * np.abs(np.fft.fftshift(np.fft.ifft2(power)))
        n += 1
        coef *= x / n
        power = power * scaled
        if n + 1 > 2.0 * x and 2.0 * coef < tol:  # the tail is below 2·x^n/n! once n + 1 > 2x
            break
    rows, cols = np.nonzero(bound > tol)
    return (int(cols.min()) - bin_offset(nx), int(cols.max()) - bin_offset(nx),
            int(rows.min()) - bin_offset(ny), int(rows.max()) - bin_offset(ny))


def reaches_support(uv: np.ndarray, wavelengths_um: np.ndarray, support: tuple[int, int, int, int],
                    size_um: tuple[float, float], sigma_s_um: float) -> np.ndarray:
    """Whether the coherence window at frequency (u, v)/λ touches the support box at some wavelength (µm).

    Method BR reads bins within the window's half-width (weights above its ``REFERENCE_WINDOW_TOL``);
    a direction that reaches none of the lit bins at any wavelength is dark. ``uv``: (P, 2) → (P,) bool.
    """
    half_x, half_y = (band_halfwidth_bins(sigma_s_um, length, REFERENCE_WINDOW_TOL) for length in size_um)
    bounds = ((support[0] - half_x, support[1] + half_x), (support[2] - half_y, support[3] + half_y))
    reach = np.zeros(len(uv), dtype=bool)
    for lam in np.asarray(wavelengths_um, dtype=np.float64):
        hits = np.ones(len(uv), dtype=bool)
        for axis, (lo, hi) in enumerate(bounds):
            centre_bin = uv[:, axis] / lam * size_um[axis]  # continuous bin coordinate, as in the window
            hits &= (centre_bin >= lo) & (centre_bin <= hi)
        reach |= hits
    return reach


def directional_albedo(
    heights_um: np.ndarray,
    pixel_size_um: float,
    incidence_deg: float,
    weights: SpectralWeights | None = None,
    f0: float = SKIN_F0,
    sigma_s_um: float | None = None,
    azimuth_deg: float = 90.0,
) -> Albedo:
    """ρ(θi) of a height field (µm) in physical units, luminance Y of ``weights`` (default white E).

    With a single laser line (:func:`.spectra.line_weights`) the result is that wavelength's albedo.
    The light comes from polar angle ``incidence_deg`` and azimuth ``azimuth_deg``
    (:func:`.geometry.light_direction`); σs defaults to min(Lx, Ly)/4 as everywhere.
    """
    weights = spectral_weights("E") if weights is None else weights
    ny, nx = heights_um.shape
    size_um = (nx * pixel_size_um, ny * pixel_size_um)
    sigma = default_sigma_s_um(size_um) if sigma_s_um is None else sigma_s_um
    wi = light_direction(incidence_deg, azimuth_deg)
    wv, solid_angle = hemisphere_grid(quadrature_step(weights, sigma))
    uv = -(wi[:2] + wv[:, :2])
    # Only directions some diffraction order reaches go to Method BR: a flat field's lobe is a tiny cap.
    kappa_max = (1.0 + wi[2]) / float(weights.wavelengths_um.min())
    lit = reaches_support(uv, weights.wavelengths_um, spectrum_support_bins(heights_um, kappa_max), size_um, sigma)
    wv, solid_angle, uv = wv[lit], solid_angle[lit], uv[lit]
    # reference_xyz returns f·cos θi per pair; the albedo integrand is f·cos θv.
    f_cos_v = np.empty(len(wv))
    for lo in range(0, len(wv), PAIR_BATCH):
        part = wv[lo : lo + PAIR_BATCH]
        xyz = reference_xyz(heights_um, pixel_size_um, wi, part, weights, f0, sigma, units="physical")
        f_cos_v[lo : lo + PAIR_BATCH] = xyz[:, 1] / wi[2] * part[:, 2]
    contribution = f_cos_v * solid_angle
    cone = specular_cone_radius(float(weights.wavelengths_um.max()), sigma)
    in_cone = np.hypot(uv[:, 0], uv[:, 1]) < cone
    # f = R(θd)·(G/w²)·(4πσs²/λ²)|S|²: without its leading factor the integrand is the lobes' energy.
    leading = shading_factor(wi, wv, f0, "physical") / wi[2]
    energy = float((contribution / leading).sum())
    return Albedo(float(incidence_deg), float(contribution.sum()), float(contribution[in_cone].sum()),
                  float(schlick_reflectance(wi[2], f0)), cone, energy)
