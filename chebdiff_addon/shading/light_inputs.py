"""What every light node group and the OSL light script take from a light: one table.

The node path's light groups (:mod:`.light_groups`) declare their sockets from :data:`LIGHT_INPUTS`, in
its order, between the shading point's frame and the draw's inputs; the OSL light script
(``shaders/osl/chebdiff_light.osl``) has a parameter for every row, named without the spaces
(:func:`osl_name`), of the socket's type; :mod:`.light_data` drives the light properties the table
names. ``tests/test_shader_constants.py`` (the script's source) and ``tests/blender/test_light_inputs.py``
(the built groups and the compiled script) fail when either differs from it.

Plain literals and no imports, so the tests read it without Blender.
"""
from __future__ import annotations

#: The light group each Blender light type uses: a sun's cone, a sphere (point and spot lights), an area.
GROUP_OF_TYPE = {"SUN": "SUN", "POINT": "SPHERE", "SPOT": "SPHERE", "AREA": "AREA"}

#: One row per input: (socket name, socket type, the groups that take it, the light property it is driven
#: from, "" for one computed from several, the group socket's default, None for the type's own).
#: Location, Rotation and Scale are the object's transform; Power the light's energy × 2^exposure ×
#: specular factor × visibility; Is Spot and Is Ellipse are 1.0 or 0.0 from the light's type and shape.
LIGHT_INPUTS = (
    ("Location", "NodeSocketVector", ("SPHERE", "AREA"), "", None),
    ("Rotation", "NodeSocketVector", ("SUN", "SPHERE", "AREA"), "", None),
    ("Scale", "NodeSocketVector", ("SPHERE", "AREA"), "", None),
    ("Power", "NodeSocketFloat", ("SUN", "SPHERE", "AREA"), "", None),
    ("Radius", "NodeSocketFloat", ("SPHERE",), "shadow_soft_size", None),
    ("Size X", "NodeSocketFloat", ("AREA",), "size", None),
    ("Size Y", "NodeSocketFloat", ("AREA",), "size_y", None),
    ("Normalize", "NodeSocketFloat", ("SPHERE", "AREA"), "normalize", 1.0),
    ("Is Spot", "NodeSocketFloat", ("SPHERE",), "", None),
    ("Spot Size", "NodeSocketFloat", ("SPHERE",), "spot_size", None),
    ("Spot Blend", "NodeSocketFloat", ("SPHERE",), "spot_blend", None),
    ("Is Ellipse", "NodeSocketFloat", ("AREA",), "", None),
    ("Angle", "NodeSocketFloat", ("SUN",), "angle", None),
)


def group_rows(group: str) -> list[tuple]:
    """The rows of :data:`LIGHT_INPUTS` light group ``group`` ('SUN', 'SPHERE', 'AREA') takes, in order."""
    return [row for row in LIGHT_INPUTS if group in row[2]]


def sockets(group: str) -> list[tuple]:
    """Group ``group``'s light sockets as :func:`.nodes.versioned_group` takes them: (name, type[, default])."""
    return [(name, socket) if default is None else (name, socket, default)
            for name, socket, _, _, default in group_rows(group)]


def input_names(light_type: str) -> list[str]:
    """The light inputs of a Blender light type ('SUN', 'POINT', 'SPOT', 'AREA'), in the group's order."""
    return [row[0] for row in group_rows(GROUP_OF_TYPE[light_type])]


def driven_properties(light_type: str) -> list[str]:
    """The light datablock properties a light of this type's inputs are driven from, in the table's order
    (those a type lacks, a point light's spot size, are left to :mod:`.light_data` to skip)."""
    return [row[3] for row in group_rows(GROUP_OF_TYPE[light_type]) if row[3]]


def osl_name(name: str) -> str:
    """The OSL light script's parameter for input ``name``: the name without spaces (``Spot Size`` → ``SpotSize``)."""
    return name.replace(" ", "")
