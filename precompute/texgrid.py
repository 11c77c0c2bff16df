"""The non-linear (u, v) texel grid of docs/MODEL.md §4 and the shader's lookup.

``2N+1`` samples per axis at ``u_i = E (i/N)^p``, ``i = −N…N`` (paper: p = 5,
N = 250, extent E = 2). A lookup maps u to the normalised texture coordinate
``s = (N + N sign(u) (min(|u|, E)/E)^(1/p) + 0.5) / (2N + 1)`` so that texel
centres sit exactly on the samples, then filters bilinearly with clamp-to-edge,
exactly as a GPU sampler does. A scene that only reaches |u|, |v| ≤ E < 2 may bake
a cropped grid with finer texels; lookups beyond E clamp to the edge.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_HALF_COUNT = 250
DEFAULT_EXPONENT = 5.0
U_MAX = 2.0


@dataclass(frozen=True)
class TexelGrid:
    """``half_count`` = N (2N+1 texels per axis), ``exponent`` = p, ``extent`` = E."""

    half_count: int = DEFAULT_HALF_COUNT
    exponent: float = DEFAULT_EXPONENT
    extent: float = U_MAX

    @property
    def size(self) -> int:
        return 2 * self.half_count + 1

    def samples(self) -> np.ndarray:
        """u (or v) at the texel centres, shape (2N+1,), ascending from −E to E."""
        i = np.arange(-self.half_count, self.half_count + 1, dtype=np.float64)
        return self.extent * np.sign(i) * np.abs(i / self.half_count) ** self.exponent

    def texture_coordinate(self, u: np.ndarray) -> np.ndarray:
        """Normalised texture coordinate in [0, 1] of lookup coordinate u (|u| > E clamps)."""
        u = np.clip(np.asarray(u, dtype=np.float64), -self.extent, self.extent)
        n = self.half_count
        return (n + n * np.sign(u) * (np.abs(u) / self.extent) ** (1.0 / self.exponent) + 0.5) / self.size

    @classmethod
    def from_size(cls, size: int, exponent: float = DEFAULT_EXPONENT, extent: float = U_MAX) -> TexelGrid:
        if size < 3 or size % 2 == 0:
            raise ValueError(f"table resolution must be odd and at least 3 (2N+1), got {size}")
        if not 0 < extent <= U_MAX:
            raise ValueError(f"grid extent must lie in (0, 2], got {extent}")
        return cls(half_count=(size - 1) // 2, exponent=exponent, extent=extent)


def bilinear_lookup(image: np.ndarray, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Sample ``image[row=t, col=s, ...]`` at normalised coordinates like a GPU sampler.

    ``image`` has shape (H, W, ...) with row 0 at t = 0 (the bottom row in Blender's
    and OpenGL's convention); texel centres at ``(k + 0.5)/W``; clamp-to-edge.
    """
    height, width = image.shape[:2]
    x = np.asarray(s, dtype=np.float64) * width - 0.5
    y = np.asarray(t, dtype=np.float64) * height - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = x - x0
    fy = y - y0
    x0 = x0.astype(np.intp)
    y0 = y0.astype(np.intp)
    xa, xb = np.clip(x0, 0, width - 1), np.clip(x0 + 1, 0, width - 1)
    ya, yb = np.clip(y0, 0, height - 1), np.clip(y0 + 1, 0, height - 1)
    # Weights broadcast over the image's trailing (channel) axes.
    channels = (1,) * (image.ndim - 2)
    fx = fx.reshape(fx.shape + channels)
    fy = fy.reshape(fy.shape + channels)
    top = image[ya, xa] * (1 - fx) + image[ya, xb] * fx
    bottom = image[yb, xa] * (1 - fx) + image[yb, xb] * fx
    return top * (1 - fy) + bottom * fy


#: The paper's grid (docs/MODEL.md §4): 501² texels at u = 2 (i/250)^5.
PAPER_GRID = TexelGrid()
