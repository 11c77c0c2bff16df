"""Importance sampling of the tables: directions drawn where the BRDF can be large.

Lights of finite size and the world are integrated in the shaders by multiple importance
sampling (docs/MODEL.md §6; Veach 1997, the power heuristic): one direction is drawn from the
light, one from the BRDF. This module is the BRDF half: a mixture of a piecewise-constant
density over the cells of the texel grid, drawn with table lookups and no search, and a
cosine-weighted hemisphere (so that every direction can be drawn):

- the table density of cell (a, b) (between samples a, a+1 in u and b, b+1 in v) is
  proportional to the mean over its corners of Σ_m |c_m^Y|, which bounds the series
  |Σ_m c_m^Y T_m(x)| at every w (|T_m| ≤ 1, and |(w/2)^p| ≤ 1 for Method B);
- a row b is drawn from ``row_slots`` (equal slots, as many per row as its share), then
  a column a from that row's ``column_slots``, then a point uniformly inside the cell; the
  density of this procedure in (u, v) is exactly ``pdf[b, a] = n_b n_{a|b} / (K_row K_col ·
  area_ab)``, n the slot counts (a cell without slots has density 0);
- with probability :data:`HEMISPHERE_SHARE` the direction is drawn cosine-weighted over the
  hemisphere instead, i.e. uniformly over the unit disk of ωi's (x, y): density 1/π in (u, v)
  over the disk |(u, v) + ωv_xy| < 1;
- for choosing among lights, the same mixture's mean density over equal cells of the grid's square
  (:func:`choice_grid`), read as one texel where the exact cell takes the grid's power law.

A direction ωi follows from (u, v) = −(ωi + ωv)_xy, and du dv = cos θi dωi, so its density
in solid angle is the (u, v) density × cos θi (:func:`mixture_pdf`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tables import Tables
from .texgrid import TexelGrid

DEFAULT_ROW_OVERSAMPLING = 8
DEFAULT_COLUMN_SLOTS = 2048
#: The share of BRDF samples drawn cosine-weighted over the hemisphere.
HEMISPHERE_SHARE = 0.1


@dataclass
class SamplingTables:
    """The sampling structure of a table set (see the module docstring)."""

    grid: TexelGrid
    row_slots: np.ndarray  # (K_row,) int: the row b of each slot
    column_slots: np.ndarray  # (rows, K_col) int: the column a of each slot of row b
    pdf: np.ndarray  # (rows, columns) float64: density in (u, v) of cell (a, b), [b, a]
    choice: np.ndarray  # (rows, columns) float64: :func:`choice_grid` of ``pdf``, [j, i]

    @property
    def edges(self) -> np.ndarray:
        """The cell boundaries in u (and v): the grid's samples."""
        return self.grid.samples()


def _slots(probabilities: np.ndarray, count: int) -> np.ndarray:
    """Slot counts summing to ``count`` in proportion to ``probabilities`` (largest remainder)."""
    share = probabilities / probabilities.sum() * count
    counts = np.floor(share).astype(np.int64)
    counts[np.argsort(counts - share)[: count - counts.sum()]] += 1
    return counts


def cell_weights(tables: Tables) -> np.ndarray:
    """(rows, columns) weights [b, a]: the corners' mean of Σ_m |c_m^Y|."""
    envelope = np.abs(tables.coefficients()[..., 1]).sum(axis=0)  # (G, G): [v, u]
    return 0.25 * (envelope[:-1, :-1] + envelope[1:, :-1] + envelope[:-1, 1:] + envelope[1:, 1:])


def build(tables: Tables, row_oversampling: int = DEFAULT_ROW_OVERSAMPLING,
          column_slots: int = DEFAULT_COLUMN_SLOTS) -> SamplingTables:
    """The sampling structure of ``tables``."""
    edges = tables.grid.samples()
    widths = np.diff(edges)
    area = widths[:, None] * widths[None, :]  # [b, a]
    mass = np.maximum(cell_weights(tables), 0.0) * area
    if not mass.sum() > 0:
        mass = area  # flat tables: uniform over the grid
    rows = mass.shape[0]
    row_counts = _slots(mass.sum(axis=1), rows * row_oversampling)
    column_counts = np.zeros(mass.shape, dtype=np.int64)
    for b in np.flatnonzero(row_counts):
        column_counts[b] = _slots(mass[b], column_slots)
    row_slots = np.repeat(np.arange(rows), row_counts)
    column_slot_index = np.zeros((rows, column_slots), dtype=np.int64)
    for b in np.flatnonzero(row_counts):
        column_slot_index[b] = np.repeat(np.arange(mass.shape[1]), column_counts[b])
    probability = (row_counts[:, None] / row_slots.size) * (column_counts / column_slots)
    pdf = probability / area
    return SamplingTables(tables.grid, row_slots, column_slot_index, pdf, choice_grid(pdf, edges))


def choice_grid(pdf: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(cells, cells) [j, i]: the mixture's density in (u, v) averaged over each of the equal cells
    that split the grid's square [−E, E]² as ``edges`` (the grid's samples, E = edges[-1]) split it
    unequally: (1 − α)·(the mean of ``pdf`` over cell (i, j)) + α/π, α = :data:`HEMISPHERE_SHARE`.

    The mean keeps each cell's probability, so a lobe narrower than a cell is spread over it rather
    than lost."""
    equal = np.linspace(edges[0], edges[-1], len(edges))
    overlap = np.clip(np.minimum(equal[1:, None], edges[None, 1:]) - np.maximum(equal[:-1, None], edges[None, :-1]),
                      0.0, None)  # [i, a]: the length cell i of ``equal`` shares with cell a of ``edges``
    width = np.diff(equal)
    mean = overlap @ pdf @ overlap.T / (width[:, None] * width[None, :])
    return (1.0 - HEMISPHERE_SHARE) * mean + HEMISPHERE_SHARE / np.pi


def choice_density_at(sampling: SamplingTables, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """:func:`choice_grid`'s value at (u, v): the equal cell holding it, the edge cells beyond the square."""
    cells, extent = sampling.choice.shape[0], sampling.grid.extent

    def index(x):
        return np.clip(np.floor((np.asarray(x) + extent) / (2.0 * extent) * cells).astype(np.int64), 0, cells - 1)

    return sampling.choice[index(v), index(u)]


def sample(sampling: SamplingTables, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, pdf) for random numbers ``xi`` (..., 4) in [0, 1)."""
    xi = np.asarray(xi, dtype=np.float64)
    k_row, k_col = len(sampling.row_slots), sampling.column_slots.shape[1]
    b = sampling.row_slots[np.minimum((xi[..., 0] * k_row).astype(np.int64), k_row - 1)]
    a = sampling.column_slots[b, np.minimum((xi[..., 1] * k_col).astype(np.int64), k_col - 1)]
    edges = sampling.edges
    u = edges[a] + xi[..., 2] * (edges[a + 1] - edges[a])
    v = edges[b] + xi[..., 3] * (edges[b + 1] - edges[b])
    return u, v, sampling.pdf[b, a]


def cell_index(grid: TexelGrid, u: np.ndarray) -> np.ndarray:
    """The cell a with u_a ≤ u < u_{a+1}, from the grid's continuous texel coordinate."""
    x = grid.texture_coordinate(u) * grid.size - 0.5  # texel coordinate in [0, 2N]
    return np.clip(np.floor(x).astype(np.int64), 0, grid.size - 2)


def pdf_at(sampling: SamplingTables, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The procedure's density in (u, v) at (u, v); 0 beyond the grid's extent."""
    extent = sampling.grid.extent
    inside = (np.abs(u) <= extent) & (np.abs(v) <= extent)
    density = sampling.pdf[cell_index(sampling.grid, v), cell_index(sampling.grid, u)]
    return np.where(inside, density, 0.0)


def hemisphere_sample(view: np.ndarray, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) of a cosine-weighted direction: ωi_xy uniform over the unit disk (concentric map)."""
    a = 2.0 * np.asarray(xi[..., 0], dtype=np.float64) - 1.0
    b = 2.0 * np.asarray(xi[..., 1], dtype=np.float64) - 1.0
    first = np.abs(a) > np.abs(b)
    radius = np.where(first, a, b)
    angle = np.where(first, (np.pi / 4) * b / np.where(a == 0, 1.0, a),
                     np.pi / 2 - (np.pi / 4) * a / np.where(b == 0, 1.0, b))
    x, y = radius * np.cos(angle), radius * np.sin(angle)
    return -(x + view[..., 0]), -(y + view[..., 1])


def mixture_pdf(sampling: SamplingTables, u, v, view: np.ndarray) -> np.ndarray:
    """Density in (u, v) of the BRDF strategy: the table's and the hemisphere's, mixed."""
    x, y = -np.asarray(u) - view[..., 0], -np.asarray(v) - view[..., 1]
    on_disk = (x * x + y * y) < 1.0
    return (1.0 - HEMISPHERE_SHARE) * pdf_at(sampling, u, v) + HEMISPHERE_SHARE * np.where(on_disk, 1.0 / np.pi, 0.0)
