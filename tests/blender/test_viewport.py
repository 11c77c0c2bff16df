"""chebdiff_addon/shading/viewport.py in background Blender: registration, create info, mesh arrays, lights.

The GLSL it draws with (precompute/glsl.py) is run on moderngl by tests/test_glsl.py;
here the Blender side of the preview: the installed extension's module in real bpy.
"""
from __future__ import annotations

import importlib

import numpy as np
import pytest


@pytest.fixture(scope="module")
def bpy_viewport(extension, bpy_module):
    return bpy_module, importlib.import_module(f"{extension.__name__}.chebdiff_addon.shading.viewport")


def test_register_in_background_does_nothing(bpy_viewport):
    bpy, vp = bpy_viewport
    assert bpy.app.background
    handlers = bpy.app.handlers
    before = (list(handlers.depsgraph_update_post), list(handlers.load_pre))
    vp.register()
    assert not vp.is_active()
    assert (list(handlers.depsgraph_update_post), list(handlers.load_pre)) == before
    vp.unregister()
    vp.unregister()  # twice is harmless
    assert (list(handlers.depsgraph_update_post), list(handlers.load_pre)) == before
    assert vp._state.shader is None and not vp._state.batches and not vp._state.textures


def test_create_info_builds_in_background(bpy_viewport):
    """The create info (defines, typedef, UBO, push constants, sampler, interface,
    sources of precompute/glsl.py) is assembled without compiling."""
    _, vp = bpy_viewport
    info, iface = vp.create_info()
    assert info is not None and iface is not None


def _plane(bpy, uv_of=None, co=None, faces=None, name="chebdiff_test_plane"):
    co = co if co is not None else [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)]
    faces = faces if faces is not None else [(0, 1, 2, 3)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(co, [], faces)
    mesh.update()
    if uv_of is not None:
        layer = mesh.uv_layers.new(name="UVMap")
        for loop in mesh.loops:
            layer.data[loop.index].uv = uv_of(np.array(mesh.vertices[loop.vertex_index].co))
    return mesh


@pytest.mark.parametrize("uv_name,uv_of,tangent,sign", [
    ("xy", lambda p: (p[0], p[1]), (1, 0, 0), 1.0),
    ("rotated", lambda p: (p[1], -p[0]), (0, 1, 0), 1.0),
    ("mirrored", lambda p: (-p[0], p[1]), (-1, 0, 0), -1.0),
])
def test_mesh_arrays_tangent_frame(bpy_viewport, uv_name, uv_of, tangent, sign):
    bpy, vp = bpy_viewport
    mesh = _plane(bpy, uv_of)
    try:
        data = vp.mesh_arrays(mesh)
        assert data["has_uv"]
        np.testing.assert_allclose(data["nor"], np.tile([0, 0, 1], (4, 1)), atol=1e-6)
        np.testing.assert_allclose(data["tan"][:, :3], np.tile(tangent, (4, 1)), atol=1e-6)
        np.testing.assert_allclose(data["tan"][:, 3], sign)
        assert sorted(data["tris"]) == [0] and data["tris"][0].shape == (2, 3)
        # the bitangent sign · N × T is the V direction of the UV map
        v_dir = sign * np.cross(data["nor"][0], data["tan"][0, :3])
        p0 = np.array(mesh.vertices[0].co)
        step = 1e-3
        du = np.array(uv_of(p0 + step * v_dir)) - np.array(uv_of(p0))
        assert du[1] > 0.9 * step and abs(du[0]) < 1e-9
    finally:
        bpy.data.meshes.remove(mesh)


def test_mesh_arrays_world_space(bpy_viewport):
    """Positions by matrix_world, normals by its inverse transpose, tangents by it."""
    bpy, vp = bpy_viewport
    from mathutils import Matrix

    s = np.sqrt(0.5)
    co = [(-1, -s, -s), (1, -s, -s), (1, s, s), (-1, s, s)]  # a plane tilted 45° about x
    mesh = _plane(bpy, lambda p: (p[0], p[1] + p[2]), co=co)
    try:
        world = Matrix.Translation((1, 2, 3)) @ Matrix.Rotation(np.pi / 2, 4, "Z") @ Matrix.Diagonal((1, 3, 1, 1))
        data = vp.mesh_arrays(mesh, world)
        m = np.array(world)
        pos = np.array(co) @ m[:3, :3].T + m[:3, 3]
        np.testing.assert_allclose(data["pos"][np.argsort(np.array([loop.vertex_index for loop in mesh.loops]))][:4],
                                   pos[sorted({loop.vertex_index for loop in mesh.loops})], atol=1e-5)
        edges = pos[[1, 3]] - pos[0]
        for n, t in zip(data["nor"], data["tan"][:, :3], strict=True):
            assert abs(np.linalg.norm(n) - 1) < 1e-5 and abs(np.linalg.norm(t) - 1) < 1e-5
            assert np.abs(edges @ n).max() < 1e-5  # normal ⟂ the transformed surface
            assert abs(t @ n) < 1e-5
        np.testing.assert_allclose(data["tan"][:, :3], np.tile([0, 1, 0], (4, 1)), atol=1e-5)  # x → y
    finally:
        bpy.data.meshes.remove(mesh)


def test_object_arrays_evaluated_world_space(bpy_viewport):
    """What the rebuild timer reads: the evaluated mesh of an object, in world space."""
    bpy, vp = bpy_viewport
    mesh = _plane(bpy, lambda p: (p[0], p[1]), name="chebdiff_object_plane")
    obj = bpy.data.objects.new("chebdiff_object_plane", mesh)
    bpy.context.scene.collection.objects.link(obj)
    try:
        obj.rotation_euler = (0.0, 0.0, np.pi / 2)
        obj.location = (0.0, 0.0, 5.0)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        depsgraph.update()
        data = vp.object_arrays(obj, depsgraph)
        np.testing.assert_allclose(data["tan"][:, :3], np.tile([0, 1, 0], (4, 1)), atol=1e-5)
        np.testing.assert_allclose(data["pos"][:, 2], 5.0, atol=1e-6)
        # an ngon is triangulated on the temporary evaluated mesh: no ID is added
        ring = [(np.cos(a), np.sin(a), 0.0) for a in np.linspace(0, 2 * np.pi, 7)[:-1]]
        hexagon = _plane(bpy, lambda p: (p[0], p[1]), co=ring, faces=[tuple(range(6))], name="chebdiff_hex_obj")
        obj.data = hexagon
        depsgraph.update()
        meshes = len(bpy.data.meshes)
        data = vp.object_arrays(obj, depsgraph)
        assert data["tris"][0].shape == (4, 3) and len(bpy.data.meshes) == meshes
        assert len(hexagon.polygons) == 1
        np.testing.assert_allclose(data["tan"][:, :3], np.tile([0, 1, 0], (len(data["tan"]), 1)), atol=1e-5)
        obj.data = mesh
        bpy.data.meshes.remove(hexagon)
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.meshes.remove(mesh)


def test_mesh_arrays_ngon_and_no_uv(bpy_viewport):
    bpy, vp = bpy_viewport
    ring = [(np.cos(a), np.sin(a), 0.0) for a in np.linspace(0, 2 * np.pi, 7)[:-1]]
    hexagon = _plane(bpy, lambda p: (p[0], p[1]), co=ring, faces=[tuple(range(6))], name="chebdiff_hexagon")
    bare = _plane(bpy, None, name="chebdiff_bare")
    try:
        data = vp.mesh_arrays(hexagon)
        assert data["has_uv"] and data["tris"][0].shape == (4, 3)
        np.testing.assert_allclose(data["tan"][:, :3], np.tile([1, 0, 0], (len(data["tan"]), 1)), atol=1e-5)
        assert len(hexagon.polygons) == 1, "the caller's mesh must not be triangulated"
        data = vp.mesh_arrays(bare)
        assert not data["has_uv"] and np.all(data["tan"] == 0)
        assert np.isfinite(data["nor"]).all()
    finally:
        bpy.data.meshes.remove(hexagon)
        bpy.data.meshes.remove(bare)


def test_light_terms(bpy_viewport):
    bpy, vp = bpy_viewport
    from mathutils import Euler

    sun_data = bpy.data.lights.new("chebdiff_sun", "SUN")
    sun_data.energy, sun_data.color = 3.0, (1.0, 0.5, 0.25)
    point_data = bpy.data.lights.new("chebdiff_point", "POINT")
    point_data.energy = 100.0
    sun = bpy.data.objects.new("chebdiff_sun", sun_data)
    point = bpy.data.objects.new("chebdiff_point", point_data)
    try:
        sun.rotation_euler = Euler((np.pi / 2, 0, 0))  # +Z axis → −y
        point.location = (1, 2, 3)
        for obj in (sun, point):
            obj.matrix_world = obj.matrix_basis
        vectors, colours = vp.light_terms([sun, point])
        np.testing.assert_allclose(vectors[0], (0, -1, 0, 0), atol=1e-6)
        np.testing.assert_allclose(colours[0, :3], (3.0, 1.5, 0.75), rtol=1e-6)
        np.testing.assert_allclose(vectors[1], (1, 2, 3, 1), atol=1e-6)
        np.testing.assert_allclose(colours[1, :3], (100, 100, 100), rtol=1e-6)
        assert np.all(vectors[2:] == 0) and np.all(colours[2:] == 0)
    finally:
        bpy.data.objects.remove(sun)
        bpy.data.objects.remove(point)
        bpy.data.lights.remove(sun_data)
        bpy.data.lights.remove(point_data)
