"""The add-on's data contract: the names by which the add-on finds its data in a .blend file,
and the limits and defaults that shape what it writes there.

A file made with chebdiff renders on a Blender without it, and the add-on finds its tables,
groups and nodes again in a file it saved, so these names are part of the file format:
``docs/ARCHITECTURE.md`` ("Data contract") lists the same entries one to one, which
``tests/test_structure.py`` checks. Nothing here imports ``bpy``.
"""
from __future__ import annotations

from ..precompute import geometry

#: Custom property (JSON) on a material and on its first table image: what the tables are.
TABLES_PROPERTY = "chebdiff_tables"
#: Custom properties of every table image: its index (m ≥ 0: table m, −1: the w-domain image,
#: −2: a sampling image) and its scale.
INDEX_PROPERTY = "chebdiff_index"
SCALE_PROPERTY = "chebdiff_scale"
#: Custom property (JSON) on a diffraction node group and on a table-lookup group: what its inside was built from.
GROUP_PROPERTY = "chebdiff_group"
#: Custom property (int) on a helper node group: the version of its builder.
VERSION_PROPERTY = "chebdiff_version"
#: Custom property (JSON) on a Diffraction Screen material: its patch, beam and tables.
SCREEN_PROPERTY = "chebdiff_screen"
#: Custom property (JSON) on a material's group node: what the add-on did to the shader it adds
#: to (the link it made into the group's Normal, the base's specular level it set to 0), so
#: that the normal keeps following the base and Remove restores the base.
BASE_PROPERTY = "chebdiff_base"

#: Table images: ``chebdiff.<material>.T00`` … (the tables), ``….domain`` (per-texel w interval),
#: ``….rows``, ``….columns``, ``….pdf`` (the BRDF's importance sampling).
IMAGE_PREFIX = "chebdiff."
TABLE_SUFFIX = "T"
DOMAIN_SUFFIX = "domain"
SAMPLING_SUFFIXES = ("rows", "columns", "pdf")
#: The captured world (equirectangular radiance) and its custom properties: what it was
#: captured from, and its brightest value (0: a black world, left out of the diffraction term).
WORLD_IMAGE = IMAGE_PREFIX + "world"
WORLD_SIGNATURE_PROPERTY = "chebdiff_world"
WORLD_PEAK_PROPERTY = "chebdiff_world_peak"

#: The node group artists compose with, and the nodes the add-on owns in a material.
DIFFRACTION_GROUP = "Diffraction (chebdiff)"
OWNED_NODES = {
    "group": "chebdiff Diffraction",
    "base": "chebdiff Base",
    "add": "chebdiff Add",
    "tangent": "chebdiff Tangent",
    "output": "chebdiff Output",
    "eevee_add": "chebdiff EEVEE Add",
    "eevee_output": "chebdiff EEVEE Output",
}

#: Lights one diffraction group evaluates; beyond it the brightest at the object are kept.
MAX_LIGHTS = 16
#: Default shading values of a new Diffraction Skin.
DEFAULT_STRENGTH = 1.0
DEFAULT_SKIN_F0 = geometry.SKIN_F0  # keratin and chitin: n ≈ 1.54–1.56
#: The clamp ε of n·ωi, n·ωv and w² in the runtime function, the NumPy specification's own value.
GRAZING_EPS = geometry.GRAZING_EPS
#: Length (m) of a shadow ray toward a sun or the world (``CHEBDIFF_FAR`` in shaders/osl/chebdiff.h).
FAR_DISTANCE = 1.0e6
#: How far (m) a shadow ray starts off the surface, along the shading normal, so that it does not meet
#: the surface it leaves (the OSL path's ``trace`` skips the same first 1e-4 m).
SHADOW_RAY_OFFSET = 1.0e-4
