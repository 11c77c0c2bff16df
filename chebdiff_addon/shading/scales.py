"""Per-scale variation: a snake's skin is a mosaic of scales, each with its nanostructure turned
its own way, a little brighter or dimmer than its neighbours, and slightly domed.

The scales are the cells of a Voronoi texture of the UV map (``Scale Size`` in UV units). Each
cell's random colour (r, g) ∈ [0, 1)² gives

- its orientation: Orientation + Orientation Jitter · (2r − 1) (radians, uniform within ± the jitter),
- its strength: Strength · (1 + Strength Variation · (2g − 1)) (the mean kept),
- its normal: the group's normal tilted toward the cell's rim as on a dome over the cell, by
  ``Scale Bump`` × the distance from the cell's centre (in cells).

With Orientation Jitter, Strength Variation and Scale Bump at 0 the three are the group's own
values bit for bit (x + 0·a, x · (1 + 0·a), a select of 0), and the cells feed nothing else, so the
term is the one without them; Cycles folds multiplications by a constant 0 away, and the cells
then cost nothing measurable.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from . import nodes

#: The group inputs of the variation, after the group's own (see :data:`.diffraction_group.INPUTS`).
INPUTS = [
    ("Scale Size", "NodeSocketFloat", 0.02,
     {"min_value": 1e-5, "max_value": 1.0,
      "description": "Size of one scale in the UV map's units (1: the whole map), for the variations below"}),
    ("Orientation Jitter", "NodeSocketFloat", 0.0,
     {"subtype": "ANGLE", "min_value": 0.0, "max_value": math.pi,
      "description": "Each scale's nanostructure turns by a random angle within ± this about the normal "
                     "(0: every scale follows Orientation)"}),
    ("Strength Variation", "NodeSocketFloat", 0.0,
     {"min_value": 0.0, "max_value": 1.0, "subtype": "FACTOR",
      "description": "Each scale's brightness is Strength × a random factor within 1 ± this (0: all alike)"}),
    ("Scale Bump", "NodeSocketFloat", 0.0,
     {"min_value": 0.0, "max_value": 1.0, "subtype": "FACTOR",
      "description": "How much each scale's dome tilts the diffraction's normal toward its rim (0: flat)"}),
]

#: Names of the nodes whose outputs the rest of the group reads (the variation's seam).
ORIENTATION_NODE, STRENGTH_NODE, NORMAL_NODE = "Scale Orientation", "Scale Strength", "Scale Normal"


@dataclass
class Variation:
    """Sockets of the shading point's scale: its orientation (radians), its strength (× the
    group's Strength) and its normal (not normalised; the group's Normal, else the shading normal)."""
    orientation: object
    strength: object
    normal: object


def variation(b: nodes.Builder, gin) -> Variation:
    """The scale's orientation, strength and normal from the group's inputs (``gin``: Group Input)."""
    inputs = gin.outputs
    in_cells = b.vmath("DIVIDE", b.node("ShaderNodeTexCoord").outputs["UV"],
                       b.combine(inputs["Scale Size"], inputs["Scale Size"], 1.0))
    cells = b.node("ShaderNodeTexVoronoi", [("Vector", in_cells), ("Scale", 1.0)], voronoi_dimensions="2D",
                   feature="F1", name="Scale Cells")
    r, g, _ = b.separate(cells.outputs["Color"])
    orientation = b.math("ADD", inputs["Orientation"],
                         b.math("MULTIPLY", inputs["Orientation Jitter"], _symmetric(b, r)))
    factor = b.math("ADD", 1.0, b.math("MULTIPLY", inputs["Strength Variation"], _symmetric(b, g)))
    strength = b.math("MULTIPLY", inputs["Strength"], factor)
    normal = _normal(b, inputs, b.vmath("SUBTRACT", in_cells, cells.outputs["Position"]))
    orientation.node.name, strength.node.name, normal.node.name = ORIENTATION_NODE, STRENGTH_NODE, NORMAL_NODE
    return Variation(orientation, strength, normal)


def _symmetric(b: nodes.Builder, unit):
    """2u − 1: a random number of [0, 1) spread over [−1, 1)."""
    return b.math("SUBTRACT", b.math("MULTIPLY", unit, 2.0), 1.0)


def _normal(b: nodes.Builder, inputs, offset):
    """The group's Normal (the shading normal when unlinked), tilted by the scale's dome where
    Scale Bump is above 0: N + bump · (dx T + dy B), (dx, dy) the point's ``offset`` from the cell's
    centre in cells and (T, B) the group's tangent frame, the slope of a paraboloid over the cell
    whatever the scale's size on the object."""
    geometry = b.node("ShaderNodeNewGeometry")
    normal_in, tangent_in = inputs["Normal"], inputs["Tangent"]
    has_normal = b.math("GREATER_THAN", b.vmath("LENGTH", normal_in), 0.0)
    normal = b.vselect(has_normal, normal_in, geometry.outputs["Normal"])
    n = b.vmath("NORMALIZE", normal)
    has_tangent = b.math("GREATER_THAN", b.vmath("LENGTH", tangent_in), 0.0)
    tangent = b.vselect(has_tangent, tangent_in, geometry.outputs["Tangent"])
    t = b.vmath("NORMALIZE", b.vmath("SUBTRACT", tangent, b.vmath("SCALE", n, scale=b.vmath("DOT_PRODUCT", n,
                                                                                              tangent))))
    dx, dy, _ = b.separate(offset)
    slope = b.vmath("ADD", b.vmath("SCALE", t, scale=dx), b.vmath("SCALE", b.vmath("CROSS_PRODUCT", n, t), scale=dy))
    domed = b.vmath("ADD", n, b.vmath("SCALE", slope, scale=inputs["Scale Bump"]))
    return b.vselect(b.math("GREATER_THAN", inputs["Scale Bump"], 0.0), domed, normal)
