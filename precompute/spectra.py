"""Spectral sampling: wavelengths, CIE 1931 2° colour matching functions, illuminants.

docs/MODEL.md §1: 380…780 nm in 5 nm steps (81 samples), trapezoid rule, XYZ normalised
by ∫ I ȳ dλ so that a white mirror at normal incidence has Y = 1 (relative units, §3).
Physical tables (§7) fold the factor 4πσs²/λ² of the energy-conserving BRDF into the
same weights (:func:`physical_weights`): it belongs inside the spectral integral.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .validation import KNOWN_ILLUMINANTS, VISIBLE_RANGE_NM, InputError, read_spectrum_csv

WAVELENGTH_MIN_NM, WAVELENGTH_MAX_NM = VISIBLE_RANGE_NM
WAVELENGTH_STEP_NM = 5.0
BUILTIN_ILLUMINANTS = KNOWN_ILLUMINANTS


class SpectrumError(InputError):
    """A user spectrum file that cannot be used; the message names the file."""


def wavelengths_nm() -> np.ndarray:
    """The 81 sample wavelengths in nm."""
    count = int(round((WAVELENGTH_MAX_NM - WAVELENGTH_MIN_NM) / WAVELENGTH_STEP_NM)) + 1
    return np.linspace(WAVELENGTH_MIN_NM, WAVELENGTH_MAX_NM, count)


def _spectral_shape():
    import colour

    return colour.SpectralShape(WAVELENGTH_MIN_NM, WAVELENGTH_MAX_NM, WAVELENGTH_STEP_NM)


def cie1931_cmfs() -> np.ndarray:
    """CIE 1931 2° x̄, ȳ, z̄ at :func:`wavelengths_nm`, shape (81, 3)."""
    import colour

    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"].copy()
    return np.asarray(cmfs.align(_spectral_shape()).values, dtype=np.float64)


def illuminant_spd(name_or_path: str) -> np.ndarray:
    """Relative spectral power at :func:`wavelengths_nm` (shape (81,)).

    ``name_or_path`` is one of :data:`BUILTIN_ILLUMINANTS` or a CSV file of
    ``wavelength_nm, value`` rows (a header line is allowed), linearly interpolated
    and zero outside its range. Lines narrower than the 5 nm grid (a laser) are not
    a sampled spectrum: :func:`spectral_weights` keeps them at their own wavelengths,
    and here they raise.
    """
    if name_or_path in BUILTIN_ILLUMINANTS:
        import colour

        sd = colour.SDS_ILLUMINANTS[name_or_path].copy()
        return np.asarray(sd.align(_spectral_shape()).values, dtype=np.float64)
    path = Path(name_or_path)
    lam, value = _read_spectrum_csv(path)
    spd = np.interp(wavelengths_nm(), lam, value, left=0.0, right=0.0)
    if not spd.any():
        raise SpectrumError(f"{path}: the spectrum has no power on the 5 nm grid over 380–780 nm")
    return spd


def _read_spectrum_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(wavelength_nm, value) rows of a user spectrum, sorted (:func:`.validation.read_spectrum_csv`)."""
    try:
        return read_spectrum_csv(path)
    except InputError as exc:
        raise SpectrumError(str(exc)) from None


def _narrow_lines(name_or_path: str) -> tuple[np.ndarray, np.ndarray] | None:
    """A user spectrum that is only lines between grid samples: (wavelength_nm, power), else None."""
    if name_or_path in BUILTIN_ILLUMINANTS:
        return None
    path = Path(name_or_path)
    lam, value = _read_spectrum_csv(path)
    if np.interp(wavelengths_nm(), lam, value, left=0.0, right=0.0).any():
        return None
    lit = (value > 0) & (lam >= WAVELENGTH_MIN_NM) & (lam <= WAVELENGTH_MAX_NM)  # some: the file was checked
    return lam[lit], value[lit]


def cie1931_cmfs_at(lam_nm: np.ndarray) -> np.ndarray:
    """CIE 1931 2° x̄, ȳ, z̄ at arbitrary wavelengths (linear between the 1 nm table's samples)."""
    import colour

    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    return np.stack([np.interp(lam_nm, cmfs.wavelengths, cmfs.values[:, c]) for c in range(3)], axis=-1)


def trapezoid_weights(count: int, step: float) -> np.ndarray:
    """Trapezoid-rule quadrature weights for ``count`` equally spaced samples."""
    weights = np.full(count, step, dtype=np.float64)
    weights[[0, -1]] *= 0.5
    return weights


@dataclass(frozen=True)
class SpectralWeights:
    """Per-wavelength XYZ weights: XYZ = Σ_λ |S(λ)|² · weights[λ].

    ``weights[λ, c] = Δλ_trap · I(λ) · Γ_c(λ) / ∫ I ȳ dλ``; wavelengths where the
    illuminant is zero are dropped, since they contribute nothing.
    """

    wavelengths_um: np.ndarray  # (Λ,)
    weights: np.ndarray  # (Λ, 3)
    illuminant: str

    @property
    def count(self) -> int:
        return len(self.wavelengths_um)


def physical_weights(weights: SpectralWeights, sigma_s_um: float) -> SpectralWeights:
    """``weights`` × 4πσs²/λ² per wavelength: the physical BRDF's spectral factor (docs/MODEL.md §7).

    With it a flat field reflects exactly R(θi) of the incident light at every wavelength
    and coherence length σs (µm); the illuminant stays normalised to ∫ I ȳ dλ = 1.
    """
    factor = 4.0 * np.pi * float(sigma_s_um) ** 2 / weights.wavelengths_um**2
    return SpectralWeights(weights.wavelengths_um, weights.weights * factor[:, None], weights.illuminant)


def line_weights(wavelengths_nm, power=None, name: str = "lines") -> SpectralWeights:
    """XYZ weights of spectral lines (lasers) at their own wavelengths (nm), ``power`` 1 each by default.

    Normalised like every illuminant (Σ power·ȳ = 1), so one line's Y weight is 1: a Y computed
    with it is the quantity at that wavelength.
    """
    lam_nm = np.atleast_1d(np.asarray(wavelengths_nm, dtype=np.float64))
    power = np.ones_like(lam_nm) if power is None else np.atleast_1d(np.asarray(power, dtype=np.float64))
    weighted = power[:, None] * cie1931_cmfs_at(lam_nm)
    norm = weighted[:, 1].sum()
    if norm <= 0:
        raise SpectrumError(f"{name}: the lines have no luminance (ȳ = 0 at {lam_nm} nm)")
    return SpectralWeights(lam_nm * 1e-3, weighted / norm, name)


def spectral_weights(illuminant: str = "E") -> SpectralWeights:
    """XYZ quadrature weights for ``illuminant`` (name or CSV path).

    A spectrum of lines between the grid's samples (a laser) is integrated exactly
    as a sum of deltas at the lines' own wavelengths.
    """
    lines = _narrow_lines(illuminant)
    if lines is not None:
        return line_weights(*lines, name=str(illuminant))
    lam_nm = wavelengths_nm()
    spd = illuminant_spd(illuminant)
    cmfs = cie1931_cmfs()
    quad = trapezoid_weights(len(lam_nm), WAVELENGTH_STEP_NM)
    weighted = (quad * spd)[:, None] * cmfs
    norm = weighted[:, 1].sum()
    if norm <= 0:
        raise SpectrumError(f"{illuminant}: the illuminant has no luminance (∫ I ȳ dλ = 0)")
    keep = spd > 0
    return SpectralWeights(lam_nm[keep] * 1e-3, weighted[keep] / norm, str(illuminant))
