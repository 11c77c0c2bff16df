"""Light sources as the shaders sample them: where a light is and how much of it arrives.

The executable specification of the add-on's light node groups
(``chebdiff_addon/shading/light_groups.py`` and ``diffraction_group.py``), docs/MODEL.md §6. Every
input is an array broadcast over shading points (positions in metres, powers in watts,
angles in radians, directions as unit vectors, a frame as rows T, B, N).

Conventions follow Cycles (``intern/cycles/scene/light.cpp``): a sun of strength S gives
the irradiance S facing it, its disk of half-angle a the radiance S/(π sin²a); a point or
spot light of power P has intensity P/(4π), its sphere of radius r the radiance
P/(4π²r²); a spot's cone is smoothstep((z − cos(size/2)) / ((1 − cos(size/2))·blend)), z the
direction's −Z component in the light's scaled frame; an area light emits the radiance
P/(π·A) toward its −Z axis, A its area (π/4 of the rectangle for a disk or an ellipse).

A light too small to matter (:func:`point_xyz`) is evaluated at its centre: E⊥ ·
:meth:`Tables.evaluate`, deterministic. A light of visible size — a sun's disk, a sphere, an
area light — is integrated by multiple importance sampling (:func:`light_mis`; Veach 1997,
the power heuristic): one point drawn on the light, one direction drawn from the BRDF
(:mod:`.importance`), each weighted; the average over render samples converges to the
exact integral over the light's shape. The world is seen through the same BRDF draws
(:func:`world_xyz`). With *Light Sampling: Sampled* a render sample evaluates only some of the
lights, chosen by their estimated share of the reflection (:func:`light_choice`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import importance
from .tables import Tables


def to_local(vectors: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """World vectors (..., 3) in the frame (..., 3, 3) whose rows are T, B, N."""
    return np.einsum("...ij,...j->...i", frame, vectors)


def to_world(vectors: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Local vectors (..., 3) back in world space."""
    return np.einsum("...ji,...j->...i", frame, vectors)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-30)


def spot_mask(direction_from_light_local: np.ndarray, spot_size: float, blend: float) -> np.ndarray:
    """Cycles' spot cone for unit directions from the light, in the light's scaled local frame."""
    z = -direction_from_light_local[..., 2]
    cos_half = math.cos(0.5 * spot_size)
    ramp = np.clip((z - cos_half) / max((1.0 - cos_half) * blend, 1e-9), 0.0, 1.0)
    return ramp * ramp * (3.0 - 2.0 * ramp)


def concentric_disk(xi_a, xi_b) -> tuple[np.ndarray, np.ndarray]:
    """Shirley–Chiu concentric map of [0, 1)² onto the unit disk (uniform area density)."""
    a = 2.0 * np.asarray(xi_a, dtype=np.float64) - 1.0
    b = 2.0 * np.asarray(xi_b, dtype=np.float64) - 1.0
    first = np.abs(a) > np.abs(b)
    radius = np.where(first, a, b)
    angle = np.where(first, (math.pi / 4) * b / np.where(a == 0, 1.0, a),
                     math.pi / 2 - (math.pi / 4) * a / np.where(b == 0, 1.0, b))
    return radius * np.cos(angle), radius * np.sin(angle)


def point_xyz(tables: Tables, light_local: np.ndarray, view_local: np.ndarray, irradiance, L: int | None = None,
              f0: float = 0.04) -> np.ndarray:
    """A light evaluated at its centre: E⊥ · (f cos θi)."""
    return np.asarray(irradiance)[..., None] * tables.evaluate(light_local, view_local, L, f0)


@dataclass
class ConeLight:
    """A light seen as a cone of directions: a sun's disk, or a sphere light seen from each point.

    ``axis`` (..., 3): the unit direction to the cone's centre; ``half_angle`` (...): a;
    ``radiance`` (...): the light's radiance; ``distance`` (...): how far the light is (a
    sun: 10⁶ m, for the shadow ray). Drawn uniformly over the cone, density 1/(2π(1 − cos a)).
    """

    axis: np.ndarray
    half_angle: np.ndarray
    radiance: np.ndarray
    distance: np.ndarray

    @property
    def density(self) -> np.ndarray:
        return 1.0 / (4.0 * np.pi * np.maximum(np.sin(0.5 * self.half_angle) ** 2, 1e-300))  # 1/(2π(1 − cos a))

    def sample(self, points, xi) -> tuple[np.ndarray, np.ndarray]:
        """(a direction drawn uniformly over the cone, its density)."""
        cos_a = np.cos(self.half_angle)
        cos_t = 1.0 - np.asarray(xi[..., 0]) * (1.0 - cos_a)
        sin_t = np.sqrt(np.maximum(1.0 - cos_t * cos_t, 0.0))
        phi = 2.0 * np.pi * np.asarray(xi[..., 1])
        helper = np.where(np.abs(self.axis[..., :1]) > 0.9, [0.0, 1.0, 0.0], [1.0, 0.0, 0.0])
        p = _unit(np.cross(self.axis, helper))
        q = np.cross(self.axis, p)
        direction = (cos_t[..., None] * self.axis + (sin_t * np.cos(phi))[..., None] * p
                     + (sin_t * np.sin(phi))[..., None] * q)
        return direction, self.density

    def hit(self, points, direction) -> tuple[np.ndarray, np.ndarray]:
        """(does a direction fall inside the cone?, the light's density there)."""
        inside = np.sum(direction * self.axis, axis=-1) > np.cos(self.half_angle)
        return inside, np.where(inside, self.density, 0.0)


def sun_cone(direction, strength: float, angle: float, shape) -> ConeLight:
    """A sun of angle 2a toward ``direction``: radiance S/(π sin²a) (Cycles' sun)."""
    a = 0.5 * angle
    axis = np.broadcast_to(_unit(np.asarray(direction, dtype=np.float64)), shape + (3,))
    return ConeLight(axis, np.full(shape, a), np.full(shape, strength / (math.pi * math.sin(a) ** 2)),
                     np.full(shape, 1.0e6))


def sphere_cone(points, location, power: float, radius: float, normalize: bool = True,
                spot: tuple | None = None) -> ConeLight:
    """A sphere light of radius r: the cone asin(r/d) toward its centre, radiance P/(4π²r²) (× a spot's
    cone, with ``spot`` = (world 3×3 matrix of the light's scaled axes, size, blend))."""
    to_light = np.asarray(location, dtype=np.float64) - points
    d = np.maximum(np.linalg.norm(to_light, axis=-1), 1e-12)
    axis = to_light / d[..., None]
    radiance = power * (1.0 if normalize else 4.0 * math.pi * radius * radius) / (4.0 * math.pi**2 * radius * radius)
    mask = 1.0
    if spot is not None:
        axes, size, blend = spot
        local = np.linalg.solve(np.asarray(axes, dtype=np.float64), (-axis).reshape(-1, 3).T).T.reshape(axis.shape)
        mask = spot_mask(_unit(local), size, blend)
    return ConeLight(axis, np.arcsin(np.minimum(radius / d, 0.999)), radiance * mask * np.ones_like(d), d)


@dataclass
class AreaLight:
    """A rectangle (or, with ``ellipse``, the ellipse inscribed in it) of Blender's area light.

    ``axis_u``, ``axis_v``: unit vectors along its sides (its local X, Y in world space); it
    emits toward −(axis_u × axis_v); radiance P/(π·A) (with ``normalize``, else P/π). Drawn
    uniformly by area (a disk through the concentric map): solid-angle density d²/(A cos θl).
    """

    location: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray
    size_x: float
    size_y: float
    power: float
    ellipse: bool = False
    normalize: bool = True

    @property
    def area(self) -> float:
        return self.size_x * self.size_y * (math.pi / 4.0 if self.ellipse else 1.0)

    @property
    def radiance(self) -> float:
        return self.power / ((max(self.area, 1e-12) if self.normalize else 1.0) * math.pi)

    @property
    def emit(self) -> np.ndarray:
        return -_unit(np.cross(self.axis_u, self.axis_v))

    def point(self, s, t) -> np.ndarray:
        """The point at (s, t) ∈ [−1, 1]² of the light's rectangle."""
        return (np.asarray(self.location, dtype=np.float64) + np.asarray(s)[..., None] * (0.5 * self.size_x)
                * self.axis_u + np.asarray(t)[..., None] * (0.5 * self.size_y) * self.axis_v)

    def sample(self, points, xi) -> tuple[np.ndarray, np.ndarray]:
        """(the direction to a point drawn on the light, its density; 0 where the light faces away)."""
        if self.ellipse:
            s, t = concentric_disk(xi[..., 0], xi[..., 1])
        else:
            s, t = 2.0 * xi[..., 0] - 1.0, 2.0 * xi[..., 1] - 1.0
        to_light = self.point(s, t) - points
        distance = np.maximum(np.linalg.norm(to_light, axis=-1), 1e-12)
        direction = to_light / distance[..., None]
        cos_l = -np.sum(direction * self.emit, axis=-1)
        return direction, np.where(cos_l > 0, distance**2 / (self.area * np.maximum(cos_l, 1e-12)), 0.0)

    def hit(self, points, direction) -> tuple[np.ndarray, np.ndarray]:
        """(does the ray P + t ω meet the light's front?, the light's density there)."""
        facing = np.sum(direction * self.emit, axis=-1)
        t = np.sum((np.asarray(self.location) - points) * self.emit, axis=-1) / np.where(facing < 0, facing, -1.0)
        rel = points + t[..., None] * direction - np.asarray(self.location)
        s = np.sum(rel * self.axis_u, axis=-1) / (0.5 * self.size_x)
        r = np.sum(rel * self.axis_v, axis=-1) / (0.5 * self.size_y)
        inside = (s * s + r * r <= 1.0) if self.ellipse else ((np.abs(s) <= 1.0) & (np.abs(r) <= 1.0))
        hit = (facing < 0) & (t > 0) & inside
        return hit, np.where(hit, t * t / (self.area * np.maximum(-facing, 1e-12)), 0.0)


def brdf_sample(sampling, view_local: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ωi local, its solid-angle density) drawn by :mod:`.importance`'s mixture; density 0 if
    the drawn (u, v) leaves the hemisphere. ``xi`` (..., 5) in [0, 1): the last picks the hemisphere."""
    u, v, _ = importance.sample(sampling, xi[..., :4])
    hu, hv = importance.hemisphere_sample(view_local, xi[..., 2:4])
    hemisphere = xi[..., 4] < importance.HEMISPHERE_SHARE
    u, v = np.where(hemisphere, hu, u), np.where(hemisphere, hv, v)
    x, y = -u - view_local[..., 0], -v - view_local[..., 1]
    z2 = 1.0 - x * x - y * y
    light = np.stack([x, y, np.sqrt(np.maximum(z2, 0.0))], axis=-1)
    density = importance.mixture_pdf(sampling, u, v, view_local) * light[..., 2]
    return light, np.where(z2 > 0, density, 0.0)


def brdf_density(sampling, light_local: np.ndarray, view_local: np.ndarray) -> np.ndarray:
    """The BRDF strategy's solid-angle density of direction ωi (0 below the horizon)."""
    u = -(light_local[..., 0] + view_local[..., 0])
    v = -(light_local[..., 1] + view_local[..., 1])
    return importance.mixture_pdf(sampling, u, v, view_local) * np.maximum(light_local[..., 2], 0.0)


def choice_density(sampling, light_local: np.ndarray, view_local: np.ndarray) -> np.ndarray:
    """The BRDF strategy's density toward ωi as the light choice estimates it: its mean over an equal
    cell (:func:`.importance.choice_grid`) × max(n·ωi, 0); :func:`brdf_density` takes the exact cell."""
    u = -(light_local[..., 0] + view_local[..., 0])
    v = -(light_local[..., 1] + view_local[..., 1])
    return importance.choice_density_at(sampling, u, v) * np.maximum(light_local[..., 2], 0.0)


def light_mis(tables: Tables, sampling, points: np.ndarray, frame: np.ndarray, view_local: np.ndarray, light,
              xi_light: np.ndarray, brdf: tuple, L: int | None = None, f0: float = 0.04) -> np.ndarray:
    """One sample of a light's reflected XYZ by multiple importance sampling (power heuristic).

    ``light``: an :class:`AreaLight` or :class:`ConeLight`. A direction drawn from the light,
    weighted p_l/(p_l² + p_b²); and the BRDF's draw ``brdf`` = (ωi local, density), if it meets
    the light, weighted p_b/(p_b² + p_l²). Each counts L_e · (f cos θi), f cos θi =
    :meth:`Tables.evaluate`.
    """
    direction, p_light = light.sample(points, xi_light)
    light_local = to_local(direction, frame)
    p_brdf = brdf_density(sampling, light_local, view_local)
    weight = np.where(p_light > 0, p_light / np.maximum(p_light**2 + p_brdf**2, 1e-300), 0.0)
    total = (light.radiance * weight)[..., None] * tables.evaluate(light_local, view_local, L, f0)
    brdf_local, p_b = brdf
    hit, p_l = light.hit(points, to_world(brdf_local, frame))
    weight_b = np.where(hit & (p_b > 0), p_b / np.maximum(p_b**2 + p_l**2, 1e-300), 0.0)
    return total + (light.radiance * weight_b)[..., None] * tables.evaluate(brdf_local, view_local, L, f0)


#: A light whose choice estimate is above this share of all the lights' is evaluated at every render
#: sample (:func:`light_choice`): at most one, the light a narrow lobe mostly sees, which would
#: otherwise carry most of the choice's noise.
ALWAYS_SHARE = 0.5
#: The share of the others' choice spread evenly over them, so that a light its estimate underrates
#: still comes up at least this often (÷ their count).
EVEN_CHOICE_SHARE = 0.25


def falloff(light_type: str) -> float:
    """F in a light's irradiance facing it at distance d, power / (F d²), cones ignored: 4π for a point
    or spot light (intensity P/(4π)), π for an area light (radiance P/(πA) seen face on), 0 for a sun,
    whose power is its irradiance at every distance."""
    return {"SUN": 0.0, "AREA": math.pi}.get(light_type, 4.0 * math.pi)


def choice_estimate(power, light_type: str, distance2, luminance, density) -> np.ndarray:
    """What the light choice weights a light by: its irradiance facing it (:func:`falloff`; ``distance2``
    in m², ignored for a sun) × its colour's luminance × the BRDF strategy's density toward its
    centre (:func:`choice_density`), which stands for the lobe's share of it: a narrow lobe takes its
    light from the few lights it faces.

    The density is the coarse one, one texel read per light: the estimate only sets the choice's
    probabilities, which the 1/probability weight makes unbiased whatever they are, and a shader
    evaluates it for every light at every sample."""
    spread = falloff(light_type)
    irradiance = np.maximum(power, 0.0) / (spread * np.maximum(distance2, 1e-12)) if spread else np.maximum(power, 0.0)
    return irradiance * np.maximum(luminance, 0.0) * density


def light_choice(estimates: np.ndarray, always_share: float = ALWAYS_SHARE,
                 even_share: float = EVEN_CHOICE_SHARE) -> tuple[np.ndarray, np.ndarray]:
    """Which lights a render sample evaluates, from their :func:`choice_estimate` (..., n).

    Returns (always (..., n): the lights whose estimate is above ``always_share`` of the sum, evaluated
    at every sample with weight 1; probability (..., n): for each other light, the pool, the
    probability that it is the one more evaluated, (1 − s)·E_k/ΣE_pool + s/m (s = ``even_share``, m
    the pool's size; 1/m where the pool's estimates are all 0), weighted 1/probability; 0 for the
    former). The sum Σ_always c_k + c_j/p_j over a light j drawn from the pool is unbiased.
    """
    e = np.maximum(np.asarray(estimates, dtype=np.float64), 0.0)
    always = e > always_share * e.sum(axis=-1, keepdims=True)
    pooled = ~always
    pool_total = np.where(pooled, e, 0.0).sum(axis=-1, keepdims=True)
    count = np.maximum(pooled.sum(axis=-1, keepdims=True), 1)
    probability = np.where(pool_total > 0, (1.0 - even_share) * e / np.maximum(pool_total, 1e-300)
                           + even_share / count, 1.0 / count)
    return always, np.where(pooled, probability, 0.0)


def world_xyz(tables: Tables, view_local: np.ndarray, brdf: tuple, radiance, L: int | None = None,
              f0: float = 0.04) -> np.ndarray:
    """One BRDF-drawn sample of the world's reflected XYZ: L_world(ωi) · (f cos θi) / p(ωi).

    ``radiance``: the world's radiance in the drawn direction (0 where the draw met a light or
    geometry), a scalar per point or three channels."""
    light_local, density = brdf
    weight = np.where(density > 0, 1.0 / np.maximum(density, 1e-300), 0.0)
    radiance = np.asarray(radiance, dtype=np.float64)
    radiance = radiance[..., None] if radiance.ndim == weight.ndim else radiance
    return radiance * weight[..., None] * tables.evaluate(light_local, view_local, L, f0)
