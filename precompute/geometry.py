"""Direction geometry of docs/MODEL.md §2: lookup coordinates (u, v, w) and the factor C·(n·ωi).

All functions take unit vectors in the local frame (+z the normal) as arrays of
shape (..., 3) and are safe for every input: below the horizon the factor is 0,
at grazing angles the denominators are floored at :data:`GRAZING_EPS`, so no NaN
or Inf is ever produced. The shaders use the same floor.
"""
from __future__ import annotations

import numpy as np

#: Floor for n·ωi, n·ωv and |w| in the denominators of C (shared with every shader).
GRAZING_EPS = 1e-4
#: Relative units (the paper's: a mirror's peak is 1) or the physical, energy-conserving BRDF.
UNITS = ("relative", "physical")
DEFAULT_F0 = 0.04
#: F0 of keratin and chitin (n ≈ 1.54–1.56): snake scales and insect cuticle, the physical tables' default.
SKIN_F0 = 0.045


def lookup_coordinates(wi: np.ndarray, wv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, w) = −(ωi + ωv): w ∈ [−2, 0] above the horizon."""
    h = -(np.asarray(wi, dtype=np.float64) + np.asarray(wv, dtype=np.float64))
    return h[..., 0], h[..., 1], h[..., 2]


def shading_factor(wi: np.ndarray, wv: np.ndarray, f0: float = DEFAULT_F0, units: str = "relative") -> np.ndarray:
    """C(ωi, ωv) · (n·ωi), the factor in front of every BRDF evaluation.

    C = ratio · (1 + ωi·ωv)² / ((n·ωi)(n·ωv) w²) with Schlick's F at cos θd = ωi·ĥ =
    |ωi + ωv|/2; ratio = (F/F0)² in relative units (docs/MODEL.md §2), F itself for physical
    tables (§7, the intensity reflectance applied once); 0 where n·ωi ≤ 0 or n·ωv ≤ 0.
    """
    wi = np.asarray(wi, dtype=np.float64)
    wv = np.asarray(wv, dtype=np.float64)
    n_wi = wi[..., 2]
    n_wv = wv[..., 2]
    u, v, w = lookup_coordinates(wi, wv)
    half_len_sq = u * u + v * v + w * w  # |ωi + ωv|² = 2 (1 + ωi·ωv)
    cos_theta_d = np.sqrt(half_len_sq) * 0.5
    fresnel = f0 + (1.0 - f0) * (1.0 - np.clip(cos_theta_d, 0.0, 1.0)) ** 5
    geometry = (0.5 * half_len_sq) ** 2 / (
        np.maximum(n_wi, GRAZING_EPS) * np.maximum(n_wv, GRAZING_EPS) * np.maximum(w * w, GRAZING_EPS**2)
    )
    ratio = fresnel if units == "physical" else (fresnel / f0) ** 2
    factor = ratio * geometry * np.maximum(n_wi, 0.0)
    return np.where((n_wi > 0) & (n_wv > 0), factor, 0.0)


def light_direction(incidence_deg: float = 0.0, azimuth_deg: float = 90.0) -> np.ndarray:
    """Unit ωi at polar angle θi = ``incidence_deg`` from the normal, azimuth φi from +x towards +y."""
    theta, phi = np.radians(incidence_deg), np.radians(azimuth_deg)
    if incidence_deg == 0:
        return np.array([0.0, 0.0, 1.0])
    return np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])


def slice_view_grid(size: int, incidence_deg: float = 0.0,
                    azimuth_deg: float = 90.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A BRDF slice: the light fixed at (θi, φi) (:func:`light_direction`), views over the hemisphere.

    Pixel (row, col) of a ``size``×``size`` slice maps to ``(x, y) = (sin θv cos φv,
    sin θv sin φv)`` on [−1, 1]², row 0 at the top (+y). Returns (ωi, ωv, inside)
    with ωi, ωv of shape (size, size, 3); ``inside`` marks x² + y² < 1. The mirror
    direction of a light at azimuth φi lies at φi + 180°.
    """
    centres = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, y = np.meshgrid(centres, centres[::-1])
    r2 = x * x + y * y
    inside = r2 < 1.0
    z = np.sqrt(np.clip(1.0 - r2, 0.0, None))
    wv = np.stack([x, y, z], axis=-1)
    wv[~inside] = (0.0, 0.0, 1.0)
    wi = np.broadcast_to(light_direction(incidence_deg, azimuth_deg), wv.shape).copy()
    return wi, wv, inside


def normal_incidence_view_grid(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Light straight down the normal, views over the hemisphere (paper Figs. 3–4).

    :func:`slice_view_grid` at θi = 0: ωi = (0, 0, 1) exactly.
    """
    return slice_view_grid(size, 0.0)
