"""The error of L tables estimated from the tables alone, and *Auto L*: the smallest L meeting a tolerance.

Both read only a table set (its metadata, or its stored coefficients), so the add-on
re-picks L after every bake and whenever the tolerance changes without touching the
height field. Errors are relative to the peak sample of Y (the specular peak of a
flat mirror is Y = 1, docs/MODEL.md §3); they cover the w-approximation at texel centres,
not the (u, v) interpolation, which depends on the texel grid (``analysis.report``
measures both against Method BR).
"""
from __future__ import annotations

import warnings

import numpy as np


def estimate_error_by_L(tables) -> list[float]:
    """Bound on the w-approximation error of L tables, L = 1…count, relative to the peak Y.

    Method M: ``meta['truncation_error_by_L'][L−1] + meta['sample_error']``. With
    |T_m(x)| ≤ 1 on the whole interval, Σ_{m≥L} |c_m| bounds |f − Σ_{m<L} c_m T_m|
    at every w, and the bake's sample error bounds what the converged series misses;
    the maximum over texels divided by the peak sample makes it a max-norm bound at
    texel centres, independent of how the tables are later looked up. Chebyshev
    coefficients of these smooth functions fall geometrically, so the bound is
    within a small factor of the true error (tests check both sides against BR).

    Method B (and tables without that metadata): the tail of the stored terms,
    Σ_{p≥L}^{count−1} |coefficient_p| (|w/2|^p ≤ 1), over the peak. It only sees the
    terms it has, so it is an estimate, not a bound; and Method B's truncated
    sets differ from sets baked at that L (the cross terms of high order).
    """
    meta = tables.meta or {}
    trunc = meta.get("truncation_error_by_L")
    if tables.method == "chebyshev" and trunc:
        sample = float(meta.get("sample_error", 0.0))
        out = [float(t) + sample for t in trunc[: tables.count]]
        return out + [sample] * (tables.count - len(out))
    coeffs = np.abs(tables.coefficients()[..., 1])  # (L, G, G)
    suffix = np.cumsum(coeffs[::-1], axis=0)[::-1]
    peak = meta.get("peak_Y")
    if not peak:
        peak = float(np.abs(tables.coefficients()[0, ..., 1]).max()) if tables.method == "taylor" else 1.0
    peak = max(float(peak), 1e-300)
    return [float(suffix[L].max()) / peak if L < len(suffix) else 0.0 for L in range(1, tables.count + 1)]


def auto_L(tables, tolerance: float) -> int:
    """Smallest L whose :func:`estimate_error_by_L` is within ``tolerance`` (relative to the peak).

    Method B sets hold only odd L, so for Method B the answer is rounded up to odd.
    If no L of the set meets the tolerance, warns (``UserWarning``) and returns the largest L.
    """
    estimates = estimate_error_by_L(tables)
    for L, err in enumerate(estimates, start=1):
        if err <= tolerance:
            if tables.method == "taylor" and L % 2 == 0:
                L = min(L + 1, tables.count)
            return L
    warnings.warn(
        f"no L ≤ {tables.count} meets the tolerance {tolerance:.1e} (best estimate {estimates[-1]:.2e}); "
        f"using L = {tables.count}", UserWarning, stacklevel=2)
    return tables.count
