"""Spectral sampling: wavelengths, CIE 1931 2° colour matching functions, illuminants.

MODEL.md §1: 380…780 nm in 5 nm steps (81 samples), trapezoid rule, XYZ normalised
by ∫ I ȳ dλ so that a white mirror at normal incidence has Y = 1.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

WAVELENGTH_MIN_NM = 380.0
WAVELENGTH_MAX_NM = 780.0
WAVELENGTH_STEP_NM = 5.0
BUILTIN_ILLUMINANTS = ("E", "D65", "A")


class SpectrumError(ValueError):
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
    ``wavelength_nm, value`` rows (a header line is allowed). User spectra are
    linearly interpolated and zero outside their range, so a single laser line
    (e.g. only 532 nm non-zero) stays a single line.
    """
    if name_or_path in BUILTIN_ILLUMINANTS:
        import colour

        sd = colour.SDS_ILLUMINANTS[name_or_path].copy()
        return np.asarray(sd.align(_spectral_shape()).values, dtype=np.float64)
    return _read_spectrum_csv(Path(name_or_path))


def _read_spectrum_csv(path: Path) -> np.ndarray:
    if not path.is_file():
        raise SpectrumError(
            f"{path}: no such illuminant file (built-in illuminants: {', '.join(BUILTIN_ILLUMINANTS)})"
        )
    try:
        rows = np.genfromtxt(path, delimiter=",", comments="#", invalid_raise=True)
    except (ValueError, OSError) as exc:
        raise SpectrumError(f"{path}: cannot read the spectrum as 'nm, value' CSV: {exc}") from exc
    rows = np.atleast_2d(rows)
    rows = rows[~np.isnan(rows).all(axis=1)]  # a header line parses as NaN
    if rows.ndim != 2 or rows.shape[1] != 2 or len(rows) == 0:
        raise SpectrumError(f"{path}: expected two columns 'wavelength_nm, value', got shape {rows.shape}")
    if not np.isfinite(rows).all():
        raise SpectrumError(f"{path}: the spectrum holds NaN or Inf values")
    if (rows[:, 1] < 0).any():
        raise SpectrumError(f"{path}: spectral power must be non-negative")
    order = np.argsort(rows[:, 0])
    lam, value = rows[order, 0], rows[order, 1]
    spd = np.interp(wavelengths_nm(), lam, value, left=0.0, right=0.0)
    # A line narrower than the 5 nm grid lands on the grid sample nearest to it.
    if not spd.any():
        nearest = np.abs(wavelengths_nm()[:, None] - lam[None, :]).argmin(axis=0)
        np.add.at(spd, nearest, value)
    if not spd.any():
        raise SpectrumError(f"{path}: the spectrum is zero over 380–780 nm")
    return spd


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


def spectral_weights(illuminant: str = "E") -> SpectralWeights:
    """XYZ quadrature weights for ``illuminant`` (name or CSV path)."""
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
