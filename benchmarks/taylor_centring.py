"""Why the paper's Method B needs about 67 tables on the Sunbeam snake and ours about 25.

    .venv/bin/python benchmarks/taylor_centring.py [--resolution 201]

docs/MODEL.md §5 has Method B expand p = exp(i k w h) around the *mean* height. An 8-bit
height image stores heights from zero, and expanding around 0 makes the Taylor
argument k|w|·max|h| about 2.4× larger on this sample. This bakes Method B both ways
(same grid, same spectrum) and prints the w-only slice error (p95 of |ΔXYZ| relative to
the reference's p99.5 Y, (u, v) snapped to texel centres) for each L.
"""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from precompute import error_metrics  # noqa: E402
from precompute.geometry import normal_incidence_view_grid  # noqa: E402
from precompute.heightfield import HeightFieldWarning  # noqa: E402
from precompute.readers import load_heightfield  # noqa: E402
from precompute.spectra import spectral_weights  # noqa: E402
from precompute.taylor import bake_taylor_set  # noqa: E402
from precompute.texgrid import TexelGrid  # noqa: E402

SUNBEAM = ROOT.parent / "shared" / "data" / "xenopeltis_unicolor_100.png"
LS = (3, 9, 13, 19, 25, 33, 41, 49, 57, 67)


class FromZero:
    """The same field, but expanded around h = 0 instead of the mean (as the image stores it)."""

    def __init__(self, field):
        self._field = field

    def __getattr__(self, name):
        return getattr(self._field, name)

    def centred(self) -> np.ndarray:
        return np.array(self._field.heights_um)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=201, help="texels per axis (odd)")
    args = parser.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", HeightFieldWarning)
        field = load_heightfield(SUNBEAM, pixel_size_um=0.1, height_um=0.44)
    grid = TexelGrid.from_size(args.resolution)
    wi, wv, inside = normal_incidence_view_grid(64)
    wi, wv = wi[inside], wv[inside]
    reference = error_metrics.snapped_reference_xyz(field.heights_um, field.pixel_size_um, wi, wv, grid,
                                             spectral_weights("E"))
    scale = error_metrics.reference_scale(reference)
    h = np.asarray(field.heights_um)
    print(f"Sunbeam, {grid.size}² texels; max|h − mean| = {np.abs(h - h.mean()).max():.3f} µm, "
          f"max|h| = {np.abs(h).max():.3f} µm")
    print("expansion   " + "".join(f"{'L=' + str(L):>10}" for L in LS))
    for label, source in (("mean", field), ("zero", FromZero(field))):
        tables = bake_taylor_set(source, LS, grid=grid)
        p95 = [np.percentile(error_metrics.relative_error(error_metrics.snapped_table_xyz(tables[L], wi, wv), reference,
                                                          scale), 95)
               for L in LS]
        print(f"{label:<12}" + "".join(f"{e:>10.1e}" for e in p95))


if __name__ == "__main__":
    main()
