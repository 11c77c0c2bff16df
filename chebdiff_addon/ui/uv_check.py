"""Does the UV map orient the nanostructure consistently across the object?

The diffraction group orients the nanostructure by the UV map's U direction. A layout of
islands rotated against each other (Smart UV Project, for one) turns the structure by the
same angles across the seams, a patchwork of orientations a real skin does not have.
:func:`tangent_jumps` measures it: the share of the mesh's interior edges across which the
face tangents turn by more than :data:`JUMP_DEG` (after carrying one face's tangent into the
other's plane). The operators run it when a skin is applied or baked and keep the result
per object for the panel (writing the mesh's tangents is not allowed while a panel draws).
"""
from __future__ import annotations

import numpy as np

#: A turn of the tangent across an edge larger than this counts as a jump (degrees).
JUMP_DEG = 30.0
#: The panel warns above this share of jumping edges.
WARN_SHARE = 0.02

_results: dict[tuple, float] = {}


def face_tangents(corner_tangents: np.ndarray, loop_start: np.ndarray, loop_total: np.ndarray) -> np.ndarray:
    """Unit mean of each face's corner tangents, shape (F, 3)."""
    sums = np.add.reduceat(corner_tangents, loop_start, axis=0) if len(loop_start) else np.zeros((0, 3))
    sums[loop_total == 0] = 0.0
    norm = np.linalg.norm(sums, axis=1, keepdims=True)
    return np.where(norm > 1e-12, sums / np.maximum(norm, 1e-12), 0.0)


def tangent_jumps(face_tangent: np.ndarray, face_normal: np.ndarray, corner_edge: np.ndarray,
                  corner_face: np.ndarray) -> float:
    """Share of the edges shared by two faces across which the tangent turns by more than JUMP_DEG."""
    order = np.argsort(corner_edge, kind="stable")
    edges, faces = corner_edge[order], corner_face[order]
    starts = np.flatnonzero(np.r_[True, edges[1:] != edges[:-1]])
    counts = np.diff(np.r_[starts, len(edges)])
    pairs = starts[counts == 2]
    if not len(pairs):
        return 0.0
    a, b = faces[pairs], faces[pairs + 1]
    ta, tb, nb = face_tangent[a], face_tangent[b], face_normal[b]
    carried = ta - nb * np.sum(ta * nb, axis=1, keepdims=True)  # a's tangent in b's plane
    carried /= np.maximum(np.linalg.norm(carried, axis=1, keepdims=True), 1e-12)
    valid = (np.linalg.norm(ta, axis=1) > 0) & (np.linalg.norm(tb, axis=1) > 0)
    cos = np.clip(np.sum(carried * tb, axis=1), -1.0, 1.0)
    jumps = (cos < np.cos(np.radians(JUMP_DEG))) & valid
    return float(jumps.sum() / max(valid.sum(), 1))


def mesh_tangent_jumps(mesh, uv_map: str | None = None) -> float:
    """:func:`tangent_jumps` of a Blender mesh (computes its tangents: not inside a panel's draw)."""
    if not len(mesh.uv_layers) or not len(mesh.polygons):
        return 0.0
    name = uv_map if uv_map and uv_map in mesh.uv_layers else mesh.uv_layers.active.name
    try:
        mesh.calc_tangents(uvmap=name)
    except RuntimeError:  # n-gons: MikkTSpace takes triangles and quads only
        return 0.0
    corners, faces = len(mesh.loops), len(mesh.polygons)

    def get(collection, attr, count, width, dtype=np.float64):
        out = np.empty(count * width, dtype=dtype)
        collection.foreach_get(attr, out)
        return out.reshape(count, width) if width > 1 else out

    tangent = get(mesh.loops, "tangent", corners, 3)
    loop_start = get(mesh.polygons, "loop_start", faces, 1, np.int64)
    loop_total = get(mesh.polygons, "loop_total", faces, 1, np.int64)
    normal = get(mesh.polygons, "normal", faces, 3)
    corner_edge = get(mesh.loops, "edge_index", corners, 1, np.int64)
    corner_face = np.repeat(np.arange(faces), loop_total)
    return tangent_jumps(face_tangents(tangent, loop_start, loop_total), normal, corner_edge, corner_face)


def check_object(obj, uv_map: str | None = None) -> float:
    """Measure ``obj``'s mesh and remember the result for :func:`warning`."""
    share = mesh_tangent_jumps(obj.data, uv_map) if obj.type == 'MESH' else 0.0
    _results[(obj.name_full, obj.data.name_full if obj.data else "")] = share
    return share


def warning(obj) -> str:
    """One sentence for the panel when ``obj``'s last check found rotated UV islands, else ""."""
    share = _results.get((obj.name_full, obj.data.name_full if obj.data else ""))
    if share is None or share <= WARN_SHARE:
        return ""
    return f"UV islands are rotated: the structure turns across {share:.0%} of the edges"


def skin_warnings(objects, uv_map: str = "") -> list[str]:
    """What applying a skin to ``objects`` should warn about: meshes without a UV map, and meshes
    whose UV islands turn the nanostructure (runs :func:`check_object`)."""
    no_uv = [obj.name for obj in objects if obj.type == 'MESH' and len(obj.data.uv_layers) == 0]
    found = [f"{', '.join(no_uv)}: no UV map, which orients the nanostructure: add one (UV > Unwrap)"] if no_uv else []
    return found + [f"{obj.name}: {warning(obj)} (rotated UV islands; a single unwrap with aligned islands keeps "
                    "one direction)" for obj in objects
                    if obj.type == 'MESH' and obj.name not in no_uv and check_object(obj, uv_map) > WARN_SHARE]
