"""Procedural height fields (docs/MODEL.md §1 conventions) and the catalogue of built-in fields.

Generators: :func:`sinusoidal_grating` (docs/MODEL.md oracle 1, Jacobi–Anger),
:func:`blazed_grating` (oracle 2, a tilted mirror per facet), :func:`random_field`
(Gaussian autocorrelation), :func:`quasirandom_field` (bumps on a hexagonal lattice whose
order is lost beyond a correlation length) and :func:`finger_nanostructure` (snake-skin-like
ridges).
All lengths are µm; every field is periodic across the patch and deterministic.

:data:`BUILTIN_FIELDS` is the one catalogue of named fields: the command line's
``builtin:NAME`` and the add-on's built-in "finger" source both make their field with
:func:`builtin_field`. NumPy only, so the add-on's built-in field needs no SciPy.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .heightfield import HeightField, HeightFieldError, centred_coordinates_um, rescale_to_range
from .validation import check_field_size_px, check_height_um, check_pixel_size_um

SizePx = int | tuple[int, int]


def _parse_size_px(size_px: SizePx) -> tuple[int, int]:
    """``(Nx, Ny)`` from an int (square) or a 2-sequence ``(Nx, Ny)``."""
    if isinstance(size_px, (int, np.integer)) and not isinstance(size_px, bool):
        return int(size_px), int(size_px)
    try:
        nx, ny = size_px  # type: ignore[misc]
    except (TypeError, ValueError):
        raise ValueError(f"size_px must be an int or (Nx, Ny), got {size_px!r}") from None
    if any(isinstance(n, bool) or int(n) != n for n in (nx, ny)):
        raise ValueError(f"size_px must hold integers, got {size_px!r}")
    return int(nx), int(ny)


def _along_um(nx: int, ny: int, pixel_size_um: float, angle_deg: float) -> np.ndarray:
    """Coordinate along the direction at ``angle_deg`` from +x (towards +y), shape (Ny, Nx)."""
    x, y = centred_coordinates_um(nx, ny, pixel_size_um)
    theta = math.radians(angle_deg)
    c, s = math.cos(theta), math.sin(theta)
    if angle_deg % 360 == 0:  # keep the exact coordinates for the unrotated case
        c, s = 1.0, 0.0
    return c * x[None, :] + s * y[:, None]


def _resolve_period_um(nx: int, pixel_size_um: float, period_um: float | None,
                       periods: float | None) -> float:
    """Period from ``period_um`` or from ``periods`` whole periods across ``Lx``."""
    if (period_um is None) == (periods is None):
        raise ValueError("give exactly one of period_um and periods")
    if periods is not None:
        if not periods > 0:
            raise ValueError(f"periods must be > 0, got {periods!r}")
        period_um = nx * pixel_size_um / periods
    if not (math.isfinite(period_um) and period_um > 0):
        raise ValueError(f"period_um must be positive and finite, got {period_um!r}")
    return float(period_um)


def sinusoidal_grating(size_px: SizePx, pixel_size_um: float,
                       period_um: float | None = None, amplitude_um: float = 0.1,
                       angle_deg: float = 0.0, *, periods: float | None = None
                       ) -> HeightField:
    """``h = a·sin(2π x'/d)``, ``x' = x cos θ + y sin θ``, x, y from the patch centre.

    Give either ``period_um`` (d) or ``periods``: the number of whole periods
    across the patch width ``Lx = Nx·dx`` (then ``d = Lx/periods``). With a
    whole number of periods along x (and ``angle_deg = 0``) the field is
    periodic across the patch, the case of docs/MODEL.md's Jacobi–Anger oracle; with
    ``period_um`` that holds when ``Nx·dx`` is a multiple of d.
    """
    nx, ny = _parse_size_px(size_px)
    dx = check_pixel_size_um(pixel_size_um, "sinusoidal_grating: pixel size", HeightFieldError)
    d = _resolve_period_um(nx, dx, period_um, periods)
    if not (math.isfinite(amplitude_um) and amplitude_um >= 0):
        raise ValueError(f"amplitude_um must be finite and ≥ 0, got {amplitude_um!r}")
    heights = amplitude_um * np.sin(2.0 * np.pi * _along_um(nx, ny, dx, angle_deg) / d)
    source = (f"sinusoidal_grating(size_px=({nx}, {ny}), pixel_size_um={dx:g}, "
              f"period_um={d:g}, amplitude_um={amplitude_um:g}, angle_deg={angle_deg:g})")
    return HeightField(heights, dx, source)


def blazed_grating(size_px: SizePx, pixel_size_um: float,
                   period_um: float | None = None, depth_um: float = 0.1,
                   angle_deg: float = 0.0, *, periods: float | None = None
                   ) -> HeightField:
    """Sawtooth ``h = depth·frac(x'/d)``: facets rise along +x' then drop by ``depth``.

    ``x'`` as in :func:`sinusoidal_grating`; a facet starts (h = 0) at the
    patch centre. Heights lie in ``[0, depth_um)``. By docs/MODEL.md oracle 2 it
    throws its light towards −x.
    """
    nx, ny = _parse_size_px(size_px)
    dx = check_pixel_size_um(pixel_size_um, "blazed_grating: pixel size", HeightFieldError)
    d = _resolve_period_um(nx, dx, period_um, periods)
    if not (math.isfinite(depth_um) and depth_um >= 0):
        raise ValueError(f"depth_um must be finite and ≥ 0, got {depth_um!r}")
    t = _along_um(nx, ny, dx, angle_deg) / d
    fraction = np.clip(t - np.floor(t + 1e-9), 0.0, 1.0)  # snap round-off at facet starts
    source = (f"blazed_grating(size_px=({nx}, {ny}), pixel_size_um={dx:g}, "
              f"period_um={d:g}, depth_um={depth_um:g}, angle_deg={angle_deg:g})")
    return HeightField(depth_um * fraction, dx, source)


def periodic_gaussian_filter(values: np.ndarray, sigma_px: float) -> np.ndarray:
    """Gaussian blur of a periodic array (std ``sigma_px`` pixels), exact in Fourier space.

    NumPy only, so the add-on's built-in field needs no SciPy.
    """
    fy = np.fft.fftfreq(values.shape[0])[:, None]
    fx = np.fft.rfftfreq(values.shape[1])[None, :]
    transfer = np.exp(-2.0 * (np.pi * sigma_px) ** 2 * (fx * fx + fy * fy))
    return np.fft.irfft2(np.fft.rfft2(values) * transfer, s=values.shape)


def _smoothstep(t: np.ndarray) -> np.ndarray:
    """Cubic smoothstep of t clipped to [0, 1]."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def finger_nanostructure(size_px: SizePx = 256, pixel_size_um: float = 0.1,
                         ridge_spacing_um: float = 1.2, height_um: float = 0.3,
                         seed: int = 0, *, ridge_axis: str = "y") -> HeightField:
    """Quasi-periodic finger-like ridges resembling snake-skin nanostructure.

    The patch is cut into bands across the ridges' length (each band about
    2.5 spacings long, jittered); in every band, rounded ridges ("fingers")
    run along ``ridge_axis`` at a jittered spacing of about
    ``ridge_spacing_um`` with a small random tilt, each with its own start,
    end (ending short of the band so that seams appear), height and a gentle
    rise towards its tip, and the result is smoothed slightly. The field is
    periodic across the patch (the band and ridge counts are whole numbers),
    deterministic for a ``seed``, and spans exactly ``[0, height_um]``.

    ``ridge_axis="y"`` (default): ridges elongated along y, stacked along x.
    ``"x"`` swaps the roles (the measured Xenopeltis sample in
    ``shared/data`` has its fingers along x). A faint smoothed roughness (4 %
    of the ridge height) breaks the regularity. Vectorised: a 256² field takes
    a few tens of milliseconds.
    """
    nx, ny = _parse_size_px(size_px)
    dx = check_pixel_size_um(pixel_size_um, "finger_nanostructure: pixel size", HeightFieldError)
    if not (math.isfinite(ridge_spacing_um) and ridge_spacing_um > 0):
        raise ValueError(f"ridge_spacing_um must be > 0, got {ridge_spacing_um!r}")
    if not (math.isfinite(height_um) and height_um >= 0):
        raise ValueError(f"height_um must be finite and ≥ 0, got {height_um!r}")
    if ridge_axis not in ("x", "y"):
        raise ValueError(f"ridge_axis must be 'x' or 'y', got {ridge_axis!r}")
    rng = np.random.default_rng(seed)

    # a: along the ridges, b: across them (stacking direction).
    n_a, n_b = (ny, nx) if ridge_axis == "y" else (nx, ny)
    length_a, length_b = n_a * dx, n_b * dx
    a = (np.arange(n_a) + 0.5) * dx
    b = (np.arange(n_b) + 0.5) * dx

    # Bands along a, ~2.5 spacings long, tiling the patch periodically.
    n_bands = max(1, int(round(length_a / (2.5 * ridge_spacing_um))))
    band_len = rng.uniform(0.75, 1.25, n_bands)
    band_len *= length_a / band_len.sum()
    band_start = np.concatenate(([0.0], np.cumsum(band_len)[:-1]))
    shift = rng.uniform(0.0, length_a)
    a_rel = np.mod(a - shift, length_a)
    band = np.clip(np.searchsorted(band_start, a_rel, side="right") - 1, 0, n_bands - 1)
    t_um = a_rel - band_start[band]                 # position inside the band, (n_a,)

    # Ridges across b: a whole number per patch so that the field is periodic.
    n_ridges = max(1, int(round(length_b / ridge_spacing_um)))
    spacing = length_b / n_ridges
    phase = rng.uniform(0.0, 1.0, n_bands)          # per-band offset, in spacings
    jitter = np.clip(rng.normal(0.0, 0.08, (n_bands, n_ridges)), -0.2, 0.2)
    tilt = np.clip(rng.normal(0.0, 0.03, (n_bands, n_ridges)), -0.06, 0.06)  # per spacing
    start_um = rng.uniform(0.0, 0.2, (n_bands, n_ridges)) * spacing
    end_short_um = rng.uniform(0.05, 0.45, (n_bands, n_ridges)) * spacing
    peak = rng.uniform(0.75, 1.0, (n_bands, n_ridges))
    half_width = 0.42                                # ridge half-width, in spacings
    tip_round_um = 0.3 * spacing

    b_rel = b[None, :] / spacing - phase[band][:, None]   # (n_a, n_b), in spacings
    k0 = np.floor(b_rel).astype(np.int64)
    t = t_um[:, None]
    lengths = band_len[band][:, None]
    heights = np.zeros((n_a, n_b))
    for k in (k0, k0 + 1):
        idx = (band[:, None], np.mod(k, n_ridges))
        centre = k + jitter[idx] + tilt[idx] * (t / spacing)
        across = np.abs(b_rel - centre) / half_width
        profile = _smoothstep((1.0 - across) / 0.7)           # rounded, flat-topped
        s0, s1 = start_um[idx], lengths - end_short_um[idx]
        ends = _smoothstep((t - s0) / tip_round_um) * _smoothstep((s1 - t) / tip_round_um)
        rise = 0.55 + 0.45 * np.clip((t - s0) / np.maximum(s1 - s0, 1e-12), 0.0, 1.0)
        heights = np.maximum(heights, peak[idx] * profile * ends * rise)
    roughness = rng.standard_normal((n_a, n_b))
    roughness = periodic_gaussian_filter(roughness, sigma_px=0.1 * spacing / dx)
    roughness *= 0.04 / max(float(roughness.std()), 1e-12)
    heights = periodic_gaussian_filter(heights + roughness, sigma_px=0.06 * spacing / dx)
    if ridge_axis == "x":
        heights = heights.T                          # (n_a, n_b) = (Nx, Ny) -> (Ny, Nx)
    heights = rescale_to_range(heights, height_um)
    source = (f"finger_nanostructure(size_px=({nx}, {ny}), pixel_size_um={dx:g}, "
              f"ridge_spacing_um={ridge_spacing_um:g}, height_um={height_um:g}, "
              f"seed={seed}, ridge_axis={ridge_axis!r})")
    return HeightField(heights, dx, source)


def random_field(size_px: SizePx, pixel_size_um: float, correlation_length_um: float,
                 rms_height_um: float, seed: int = 0) -> HeightField:
    """Gaussian random field with Gaussian autocorrelation, zero mean, exact RMS.

    White noise is filtered in Fourier space so that the autocorrelation is
    ``rms² · exp(−r²/ℓ²)`` (ℓ = ``correlation_length_um``: the lag at which
    it falls to 1/e), i.e. power spectrum ``∝ exp(−π² ℓ² f²)``. The result is
    periodic across the patch, mean-subtracted and scaled so that its sample
    RMS is exactly ``rms_height_um``. Deterministic for a ``seed``.
    """
    nx, ny = _parse_size_px(size_px)
    dx = check_pixel_size_um(pixel_size_um, "random_field: pixel size", HeightFieldError)
    if not (math.isfinite(correlation_length_um) and correlation_length_um > 0):
        raise ValueError(f"correlation_length_um must be > 0, got {correlation_length_um!r}")
    if not (math.isfinite(rms_height_um) and rms_height_um >= 0):
        raise ValueError(f"rms_height_um must be finite and ≥ 0, got {rms_height_um!r}")
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((ny, nx))
    fx = np.fft.fftfreq(nx, d=dx)
    fy = np.fft.fftfreq(ny, d=dx)
    f2 = fx[None, :] ** 2 + fy[:, None] ** 2
    amplitude = np.exp(-0.5 * np.pi ** 2 * correlation_length_um ** 2 * f2)
    heights = np.fft.ifft2(np.fft.fft2(noise) * amplitude).real
    heights -= heights.mean()
    rms = float(np.sqrt(np.mean(heights ** 2)))
    heights = heights * (rms_height_um / rms) if rms > 0 else np.zeros_like(heights)
    source = (f"random_field(size_px=({nx}, {ny}), pixel_size_um={dx:g}, "
              f"correlation_length_um={correlation_length_um:g}, "
              f"rms_height_um={rms_height_um:g}, seed={seed})")
    return HeightField(heights, dx, source)


def quasirandom_field(size_px: SizePx, pixel_size_um: float, spacing_um: float = 1.0,
                      correlation_length_um: float = 2.0, disorder: float = 0.3, height_um: float = 0.3,
                      seed: int = 0, *, bump_radius: float = 0.45) -> HeightField:
    """Rounded bumps on a hexagonal lattice whose order holds over a correlation length only.

    Construction: the sites of a hexagonal lattice of spacing a = ``spacing_um`` (rows
    a·√3/2 apart, every other row shifted by a/2; the column and even row counts are
    rounded so that whole cells tile the patch and the field is periodic) are moved by a
    smooth random displacement field. Each of its two components is a
    :func:`random_field` with Gaussian autocorrelation of 1/e length ξ =
    ``correlation_length_um`` and RMS ``disorder``·a, sampled at the site. Sites closer
    than ξ move together, so they keep the lattice's spacing and orientation; sites
    farther apart than ξ move independently by about √2·``disorder``·a, so the long-range
    order is gone. A cos² cap of radius ``bump_radius``·a and random peak height
    (uniform 0.7…1) sits on every site; the field is the maximum over the caps (no
    spikes where two overlap), rescaled to span exactly ``[0, height_um]``.

    Its power spectrum shows the lattice's first shell, six peaks at |f| = 2/(√3 a),
    spread around that ring by the disorder: ξ at least the patch size translates the
    lattice as a whole (sharp Bragg peaks), ξ of a few spacings leaves short-range order
    only (a ring with six broad maxima), ξ ≲ a an almost isotropic ring, like a liquid.
    Deterministic for a ``seed``; NumPy only.
    """
    nx, ny = _parse_size_px(size_px)
    dx = check_pixel_size_um(pixel_size_um, "quasirandom_field: pixel size", HeightFieldError)
    for name, value in (("spacing_um", spacing_um), ("correlation_length_um", correlation_length_um),
                        ("bump_radius", bump_radius)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be > 0, got {value!r}")
    if not (math.isfinite(disorder) and disorder >= 0):
        raise ValueError(f"disorder must be finite and ≥ 0, got {disorder!r}")
    if not (math.isfinite(height_um) and height_um >= 0):
        raise ValueError(f"height_um must be finite and ≥ 0, got {height_um!r}")
    rng = np.random.default_rng(seed)
    length_x, length_y = nx * dx, ny * dx
    cols = max(1, int(round(length_x / spacing_um)))
    rows = max(2, 2 * int(round(length_y / (spacing_um * math.sqrt(3.0)))))
    step_x, step_y = length_x / cols, length_y / rows
    col, row = np.meshgrid(np.arange(cols), np.arange(rows))
    site_x = (col + 0.5 * (row % 2)).ravel() * step_x
    site_y = row.ravel() * step_y
    if disorder > 0:
        seeds = rng.integers(0, 2**31, 2)
        shift = [random_field((nx, ny), dx, correlation_length_um, disorder * spacing_um, seed=int(s)).heights_um
                 for s in seeds]
        ix = np.mod(np.rint(site_x / dx).astype(np.intp), nx)
        iy = np.mod(np.rint(site_y / dx).astype(np.intp), ny)
        site_x = site_x + shift[0][iy, ix]
        site_y = site_y + shift[1][iy, ix]
    peak = rng.uniform(0.7, 1.0, site_x.size)
    radius = bump_radius * spacing_um
    reach = int(math.ceil(radius / dx)) + 1
    offsets = np.arange(-reach, reach + 1)
    heights = np.zeros((ny, nx))
    for x0, y0, p in zip(site_x, site_y, peak, strict=True):
        cx, cy = int(round(x0 / dx)), int(round(y0 / dx))
        px, py = cx + offsets, cy + offsets  # pixel indices before wrapping; centres at index·dx
        r = np.hypot((px * dx - x0)[None, :], (py * dx - y0)[:, None]) / radius
        cap = p * np.cos(0.5 * np.pi * np.clip(r, 0.0, 1.0)) ** 2
        block = np.ix_(np.mod(py, ny), np.mod(px, nx))
        heights[block] = np.maximum(heights[block], cap)
    heights = rescale_to_range(heights, height_um)
    source = (f"quasirandom_field(size_px=({nx}, {ny}), pixel_size_um={dx:g}, spacing_um={spacing_um:g}, "
              f"correlation_length_um={correlation_length_um:g}, disorder={disorder:g}, height_um={height_um:g}, "
              f"seed={seed}, bump_radius={bump_radius:g})")
    return HeightField(heights, dx, source)


# --------------------------------------------------------------------------
# The catalogue of built-in fields
# --------------------------------------------------------------------------

#: How a command line names a built-in field in place of a file.
BUILTIN_PREFIX = "builtin:"


@dataclass(frozen=True)
class BuiltinField:
    """A named procedural field: ``make(size_px, pixel_size_um, height_um)`` and its default height.

    ``height_um`` is the field's own height scale (µm), as ``description`` says.
    """

    description: str
    default_height_um: float
    make: Callable[[SizePx, float, float], HeightField]


BUILTIN_FIELDS: dict[str, BuiltinField] = {
    "finger": BuiltinField(
        "snake-skin-like finger ridges along y, 1.2 µm apart; height: the ridge height (the field spans [0, h])",
        0.3, lambda size, dx, h: finger_nanostructure(size, dx, ridge_spacing_um=1.2, height_um=h, seed=0)),
    "grating": BuiltinField(
        "sinusoidal grating, 16 periods along x; height: peak to valley (twice the amplitude)",
        0.2, lambda size, dx, h: sinusoidal_grating(size, dx, periods=16, amplitude_um=h / 2)),
    "blazed": BuiltinField(
        "blazed (sawtooth) grating, 16 periods along x, facets rising along +x; height: the facet depth",
        0.2, lambda size, dx, h: blazed_grating(size, dx, periods=16, depth_um=h)),
    "random": BuiltinField(
        "Gaussian random field, correlation length 0.5 µm; height: the RMS height",
        0.05, lambda size, dx, h: random_field(size, dx, correlation_length_um=0.5, rms_height_um=h, seed=0)),
    "quasirandom": BuiltinField(
        "bumps on a hexagonal lattice 1 µm apart, order lost beyond a correlation length of 2 µm "
        "(displacement RMS 0.3 spacing); height: the bump height (the field spans [0, h])",
        0.3, lambda size, dx, h: quasirandom_field(size, dx, spacing_um=1.0, correlation_length_um=2.0,
                                                   disorder=0.3, height_um=h, seed=0)),
}


def builtin_field(name: str, pixel_size_um: float = 0.1, size_px: SizePx = 256,
                  height_um: float | None = None) -> HeightField:
    """The built-in field ``name`` of :data:`BUILTIN_FIELDS` at this pixel size (µm) and size (pixels).

    ``height_um`` None takes the field's default height scale. Raises
    :class:`~.heightfield.HeightFieldError` for an unknown name and for settings
    :mod:`.validation` refuses (pixel size, height, a side outside 16–4096 px).
    """
    entry = BUILTIN_FIELDS.get(name)
    source = f"{BUILTIN_PREFIX}{name}"
    if entry is None:
        raise HeightFieldError(f"{source}: unknown built-in field (choose from {', '.join(BUILTIN_FIELDS)})")
    try:
        for side in _parse_size_px(size_px):
            check_field_size_px(side)
        height = entry.default_height_um if height_um is None else check_height_um(height_um)
    except ValueError as exc:  # validation's InputError, or a malformed size
        raise HeightFieldError(f"{source}: {exc}") from None
    return entry.make(size_px, check_pixel_size_um(pixel_size_um, f"{source}: pixel size", HeightFieldError), height)
