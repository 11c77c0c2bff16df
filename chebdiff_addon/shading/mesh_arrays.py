"""World-space per-corner arrays of a mesh: positions, normals, UV tangents and triangles.

The viewport preview turns them into GPU batches and the scene analysis samples the
directions its corners see; both use this one reading of a mesh (main thread only:
``mesh.calc_tangents`` writes the mesh's tangent cache).
"""
from __future__ import annotations

import bpy
import numpy as np


def _foreach(collection, attr, count, width, dtype=np.float32):
    out = np.empty(count * width, dtype=dtype)
    collection.foreach_get(attr, out)
    return out.reshape(count, width) if width > 1 else out


def _needs_triangulation(mesh) -> bool:
    if not len(mesh.polygons):
        return False
    totals = _foreach(mesh.polygons, "loop_total", len(mesh.polygons), 1, np.int32)
    return bool(np.any(totals > 4))


def mesh_arrays(mesh, matrix_world=None, uv_map: str | None = None, in_place: bool = False) -> dict:
    """World-space per-corner arrays of a mesh for the preview batch.

    Returns ``{"pos": (C, 3), "nor": (C, 3), "tan": (C, 4), "tris": {material_index:
    (T, 3) corner indices}, "has_uv": bool}``, float32/uint32. Normals are the
    corner (split) normals through the inverse transpose of ``matrix_world``;
    tangents come from ``mesh.calc_tangents(uvmap=…)`` (MikkTSpace: U direction of
    the UV map, w = bitangent sign), through ``matrix_world``. A mesh without a UV
    map gets zero tangents (the shader then picks any frame). Ngons are triangulated
    first (calc_tangents only takes tris and quads): on a temporary copy, or with
    ``in_place`` on ``mesh`` itself (for the temporary mesh of ``Object.to_mesh()``,
    so that no ID is added to bpy.data); otherwise only the mesh's cached tangents change.
    """
    temporary = None
    try:
        if _needs_triangulation(mesh):
            import bmesh

            if not in_place:
                temporary = mesh.copy()
                mesh = temporary
            bm = bmesh.new()
            try:
                bm.from_mesh(mesh)
                bmesh.ops.triangulate(bm, faces=bm.faces[:])
                bm.to_mesh(mesh)
            finally:
                bm.free()
        return _mesh_arrays(mesh, matrix_world, uv_map)
    finally:
        if temporary is not None:
            bpy.data.meshes.remove(temporary)


def _mesh_arrays(mesh, matrix_world, uv_map):
    corners = len(mesh.loops)
    verts = len(mesh.vertices)
    co = _foreach(mesh.vertices, "co", verts, 3)
    corner_vert = _foreach(mesh.loops, "vertex_index", corners, 1, np.int32)
    pos = co[corner_vert].astype(np.float64) if corners else np.zeros((0, 3))
    if hasattr(mesh, "corner_normals"):  # Blender ≥ 4.1
        nor = _foreach(mesh.corner_normals, "vector", len(mesh.corner_normals), 3).astype(np.float64)
    else:  # pragma: no cover - older Blender
        mesh.calc_normals_split()
        nor = _foreach(mesh.loops, "normal", corners, 3).astype(np.float64)
    tan = np.zeros((corners, 4))
    has_uv = len(mesh.uv_layers) > 0
    if has_uv and corners:
        name = uv_map if uv_map and uv_map in mesh.uv_layers else None
        if name is None:
            active = mesh.uv_layers.active
            name = active.name if active is not None else mesh.uv_layers[0].name
        try:
            mesh.calc_tangents(uvmap=name)
            tan[:, :3] = _foreach(mesh.loops, "tangent", corners, 3)
            tan[:, 3] = _foreach(mesh.loops, "bitangent_sign", corners, 1)
        except RuntimeError:
            has_uv = False
            tan[:] = 0.0
    if matrix_world is not None:
        m = np.array(matrix_world, dtype=np.float64).reshape(4, 4)
        lin = m[:3, :3]
        pos = pos @ lin.T + m[:3, 3]
        try:
            normal_matrix = np.linalg.inv(lin).T
        except np.linalg.LinAlgError:
            normal_matrix = lin
        nor = nor @ normal_matrix.T
        tan[:, :3] = tan[:, :3] @ lin.T
        if np.linalg.det(lin) < 0:  # a mirroring transform flips the bitangent's handedness
            tan[:, 3] = -tan[:, 3]
    nor = _normalised(nor)
    tan[:, :3] = _normalised(tan[:, :3])
    mesh.calc_loop_triangles()
    ntri = len(mesh.loop_triangles)
    tri_loops = _foreach(mesh.loop_triangles, "loops", ntri, 3, np.int32) if ntri else np.zeros((0, 3), np.int32)
    tri_mat = (_foreach(mesh.loop_triangles, "material_index", ntri, 1, np.int32)
               if ntri else np.zeros(0, np.int32))
    tris = {int(k): tri_loops[tri_mat == k].astype(np.uint32) for k in np.unique(tri_mat)}
    return {
        "pos": pos.astype(np.float32),
        "nor": nor.astype(np.float32),
        "tan": tan.astype(np.float32),
        "tris": tris,
        "has_uv": has_uv,
    }


def _normalised(v: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(length > 1e-20, v / np.maximum(length, 1e-20), 0.0)
