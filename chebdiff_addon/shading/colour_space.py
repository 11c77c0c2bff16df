"""The open file's working colour space and its XYZ (white E) → RGB matrix (Blender side).

The matrices themselves are pure NumPy in :mod:`..precompute.working_space`; this module
only asks Blender which working space the file uses.
"""
from __future__ import annotations

import bpy
import numpy as np

from ...precompute.working_space import luminance_weights, xyz_to_working_matrix


def scene_working_space() -> str:
    """Name of the scene-linear working space (Blender 5.0 has one per file; 4.2: Rec.709)."""
    try:
        colorspace = getattr(bpy.data, "colorspace", None)
        space = getattr(colorspace, "working_space", None)
        if space:
            return str(space)
    except Exception:  # a Blender that cannot tell (bpy.data not available yet): the 4.2 default
        pass
    return "Linear Rec.709"


def working_matrix() -> np.ndarray:
    """The XYZ_E → working space matrix of the open file."""
    return xyz_to_working_matrix(scene_working_space())


def working_luminance() -> np.ndarray:
    """The luminance weights of the open file's working space (:func:`luminance_weights`)."""
    return luminance_weights(scene_working_space())
