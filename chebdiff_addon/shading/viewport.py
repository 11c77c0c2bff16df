"""Viewport preview of Diffraction Skin materials: a GLSL draw handler in the 3D viewport.

When ``scene.chebdiff.viewport_preview`` is on, every visible mesh object with a
Diffraction Skin material (tables readable through ``table_images.read_tables``) is
drawn once more after the scene (``POST_VIEW``) with ``shaders/chebdiff_functions.glsl``:
depth-tested against the scene (``LESS_EQUAL``, no depth writes, a tiny depth bias so
that the surface wins over itself), blended additively, lit by the lights the render uses
(the material's group's, :func:`material_shading`), with its strength and orientation.
This is the same runtime function the
OSL and node paths evaluate, checked against ``Tables.evaluate`` on real OpenGL by
``tests/test_glsl.py`` (the shader sources and the packing live in ``precompute/glsl.py``).

Design:
- One functions file, unchanged; Blender adds its declarations through
  ``GPUShaderCreateInfo`` (:func:`create_info`), the test harness through plain
  uniforms. Tables go into one ``sampler2DArray`` (RGBA32F): layer m holds
  (X, Y, Z, scales[m]), layer L the per-texel w domain when the tables have one
  (:func:`table_layers`). The bilinear filter is done in the shader with texelFetch,
  so GPU fixed-point filter weights never limit the accuracy. Push constants hold
  only the view (80 bytes, under Vulkan's guaranteed 128); every other parameter
  (L, method, grid, units, F0, strength, orientation, up to MAX_LIGHTS lights, the XYZ →
  working-space matrix) is one std140 uniform buffer (:func:`pack_params`).
- Lazy: nothing is compiled or uploaded until the preview is on and a view is drawn.
  GPU batches (world-space positions, normals, tangents from the UV map via
  ``mesh.calc_tangents``) are cached per object and rebuilt when a depsgraph update
  marks the object dirty (the mesh arrays are read by a one-shot ``bpy.app.timers``
  callback, since a draw callback may not write ID data; the old batch is drawn
  until the new one is ready); textures are cached per material and dropped when the
  material or an image changes. Everything is freed when the preview is turned off,
  on file load (``load_pre``) and on :func:`unregister`.
- In background mode (``bpy.app.background``) :func:`register` does nothing: the
  ``gpu`` module cannot draw there.

Colour: the shader writes the working space's linear RGB (XYZ through the file's matrix,
× light colour, mapped into the gamut as the render is, × strength) into the viewport's
framebuffer; Blender's view transform is not applied to draw-handler output.

The mesh arrays (:mod:`.mesh_arrays`) need no GPU and are tested in background bpy.
"""
from __future__ import annotations

import math

import bpy
import numpy as np

from ...precompute.glsl import (
    DEFINES,
    FRAGMENT_OUTPUTS,
    INTERFACE,
    MAX_LIGHTS,
    PUSH_CONSTANTS,
    SAMPLERS,
    TYPEDEF,
    UNIFORM_BUFS,
    VERTEX_INPUTS,
    VERTEX_MAIN,
    fragment_source,
    pack_params,
    table_layers,
    table_uniforms,
)
from .. import contract
from . import colour_space, light_data, skin_material, table_images
from .mesh_arrays import mesh_arrays


def create_info():
    """(GPUShaderCreateInfo, GPUStageInterfaceInfo) of the viewport shader.

    Building it compiles nothing (safe in background mode); keep the interface object
    alive until ``gpu.shader.create_from_info`` has run.
    """
    import gpu

    info = gpu.types.GPUShaderCreateInfo()
    for name, value in DEFINES:
        info.define(name, value)
    info.typedef_source(TYPEDEF)
    for slot, type_name, name in UNIFORM_BUFS:
        info.uniform_buf(slot, type_name, name)
    for kind, name, size in PUSH_CONSTANTS:
        info.push_constant(kind, name, size)
    for slot, kind, name in SAMPLERS:
        info.sampler(slot, kind, name)
    iface = gpu.types.GPUStageInterfaceInfo(INTERFACE[0])
    for qualifier, kind, name in INTERFACE[1]:
        getattr(iface, qualifier)(kind, name)
    for slot, kind, name in VERTEX_INPUTS:
        info.vertex_in(slot, kind, name)
    info.vertex_out(iface)
    for slot, kind, name in FRAGMENT_OUTPUTS:
        info.fragment_out(slot, kind, name)
    info.vertex_source(VERTEX_MAIN)
    info.fragment_source(fragment_source())
    return info, iface


# ---------------------------------------------------------------------------
# What a material shows: its settings and the render's lights
# ---------------------------------------------------------------------------

def _read_tables(material):
    """The material's tables, or None (broken tables must not break the viewport)."""
    try:
        return table_images.read_tables(material)
    except Exception as exc:
        _warn_once(("tables", material.name_full), f"chebdiff viewport: cannot read tables of {material.name_full}: "
                                                   f"{exc}")
        return None


def material_shading(material, scene) -> dict:
    """Strength, F0, orientation (radians), L and the lights, as the material's group uses them."""
    s = material.chebdiff
    used, _ = skin_material.material_lights(scene, material)
    return {"strength": float(s.strength), "f0": float(s.f0), "angle": math.radians(s.orientation_deg),
            "L": int(s.L), "lights": used}


def light_terms(light_objects) -> tuple[np.ndarray, np.ndarray]:
    """(vectors, colours), each (MAX_LIGHTS, 4) float32, for the shader.

    A sun → (its +Z axis, the direction toward it, 0) with irradiance E = its power; any
    other light → (world location, 1) with E = its colour × power / (4π d²), the fall-off
    applied per fragment (an area light faces the surface: 4× a point light's irradiance,
    P/(π d²)). Spot cones and light shapes are left out of the preview. The colour
    multiplies the RGB after the XYZ conversion.
    """
    vectors = np.zeros((MAX_LIGHTS, 4), dtype=np.float32)
    colours = np.zeros((MAX_LIGHTS, 4), dtype=np.float32)
    for i, obj in enumerate(list(light_objects)[:MAX_LIGHTS]):
        light = obj.data
        m = np.array(obj.matrix_world, dtype=np.float64).reshape(4, 4)
        if light.type == "SUN":
            d = m[:3, 2]
            n = np.linalg.norm(d)
            vectors[i] = (*(d / n if n > 0 else (0.0, 0.0, 1.0)), 0.0)
        else:
            vectors[i] = (*m[:3, 3], 1.0)
        shape = 4.0 if light.type == "AREA" else 1.0
        visible = (not obj.hide_render) and obj.visible_glossy
        colours[i, :3] = np.array(light.color, dtype=np.float64) * light_data.effective_power(obj) * shape * visible
    return vectors, colours


def working_matrix() -> np.ndarray:
    """XYZ → the file's working space."""
    return np.asarray(colour_space.working_matrix(), dtype=np.float64)


# ---------------------------------------------------------------------------
# GPU state (only ever touched from the draw callback)
# ---------------------------------------------------------------------------

class _State:
    def __init__(self):
        self.draw_handle = None
        self.shader = None
        self.shader_failed = False
        self.batches = {}   # object name → {"batch": {mat_index: GPUBatch}, "dirty": bool}
        self.arrays = {}    # object name → mesh_arrays() result waiting to become batches
        self.pending = set()  # object names whose arrays the timer rebuilds
        self.timer_armed = False
        self.textures = {}  # material name → (GPUTexture, Tables) or None
        self.records = {}   # material name → its tables record (JSON text) when the texture was made
        self.uv_maps = {}   # material name → its uv_map setting when last seen
        self.dirty_all = True
        self.warned = set()

    def free(self):
        # GPU objects are freed by Python's reference counting once dropped.
        self.shader = None
        self.shader_failed = False
        self.batches.clear()
        self.arrays.clear()
        self.pending.clear()
        self.textures.clear()
        self.records.clear()
        self.uv_maps.clear()
        if self.timer_armed and bpy.app.timers.is_registered(_rebuild_pending):
            bpy.app.timers.unregister(_rebuild_pending)
        self.timer_armed = False
        self.dirty_all = True


_state = _State()


def _warn_once(key, message):
    if key not in _state.warned:
        _state.warned.add(key)
        print(message)


def free_resources():
    """Drop the shader, batches and textures (the preview rebuilds them lazily)."""
    _state.free()


def is_active() -> bool:
    """True while the draw handler is installed (never in background mode)."""
    return _state.draw_handle is not None


def _shader():
    if _state.shader is None and not _state.shader_failed:
        import gpu

        try:
            info, _iface = create_info()
            _state.shader = gpu.shader.create_from_info(info)
        except Exception as exc:
            _state.shader_failed = True
            _warn_once("shader", f"chebdiff viewport: shader compilation failed: {exc}")
    return _state.shader


def _texture(material):
    key = material.name_full
    if key in _state.textures:  # None: no tables (until the material or an image changes)
        return _state.textures[key]
    tables = _read_tables(material)
    _state.records[key] = _record_text(material)
    if tables is None:
        _state.textures[key] = None
        return None
    import gpu

    layers = table_layers(tables)
    count, height, width, _ = layers.shape
    buffer = gpu.types.Buffer("FLOAT", layers.size, layers.ravel())
    texture = gpu.types.GPUTexture((width, height), layers=count, format="RGBA32F", data=buffer)
    _state.textures[key] = (texture, tables)
    return _state.textures[key]


def object_arrays(obj, depsgraph) -> dict:
    """:func:`mesh_arrays` of an object's evaluated mesh in world space (main thread, not in
    a draw callback: calc_tangents writes to the mesh). Works on the temporary mesh of
    ``to_mesh()`` only, so it never adds an ID (no depsgraph update, no rebuild loop)."""
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        uv_map = None
        for slot in obj.material_slots:
            if slot.material is not None:
                uv_map = slot.material.chebdiff.uv_map or uv_map
        return mesh_arrays(mesh, evaluated.matrix_world, uv_map, in_place=True)
    finally:
        evaluated.to_mesh_clear()


def _rebuild_pending():
    """Timer: mesh arrays of the objects the draw callback found stale (one shot)."""
    names, _state.pending = _state.pending, set()
    _state.timer_armed = False
    if not names:
        return None
    try:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    except Exception:
        return None
    for name in names:
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != "MESH":
            continue
        try:
            _state.arrays[name] = object_arrays(obj, depsgraph)
        except Exception as exc:
            _warn_once(("mesh", name, str(exc)), f"chebdiff viewport: cannot read the mesh of {name}: {exc}")
    _tag_redraw()
    return None


def _object_batches(obj, shader):
    """The object's GPU batches per material index, or None while its arrays are rebuilt.

    Arrays come from :func:`_rebuild_pending` (a timer: ID writes are not allowed in a
    draw callback); a stale batch keeps being drawn until the new arrays arrive."""
    from gpu_extras.batch import batch_for_shader

    key = obj.name_full
    entry = _state.batches.get(key)
    arrays = _state.arrays.pop(key, None)
    if arrays is not None:
        content = {"pos": arrays["pos"], "nor": arrays["nor"], "tan": arrays["tan"]}
        batches = {k: batch_for_shader(shader, "TRIS", content, indices=tris)
                   for k, tris in arrays["tris"].items() if len(tris)}
        entry = _state.batches[key] = {"batch": batches, "dirty": key in _state.pending}
    if entry is None or entry["dirty"] or _state.dirty_all:
        if entry is not None:
            entry["dirty"] = False
        _state.pending.add(key)
        if not _state.timer_armed:
            _state.timer_armed = True
            bpy.app.timers.register(_rebuild_pending, first_interval=0.0)
    return entry["batch"] if entry is not None else None


def _diffraction_materials(obj):
    """(material_index, material, texture entry) for the object's Diffraction Skin slots."""
    out = []
    for index, slot in enumerate(obj.material_slots):
        material = slot.material
        if not skin_material.is_skin(material):
            continue
        entry = _texture(material)
        if entry is not None:
            out.append((index, material, entry))
    return out


def _draw():
    context = bpy.context
    scene = getattr(context, "scene", None)
    settings = getattr(scene, "chebdiff", None) if scene is not None else None
    if settings is None or not getattr(settings, "viewport_preview", False):
        if _state.shader is not None or _state.batches or _state.textures:
            free_resources()
        return
    try:
        _draw_preview(context, scene)
    except Exception as exc:  # never let a draw callback raise into Blender's UI loop
        _warn_once(("draw", type(exc).__name__, str(exc)), f"chebdiff viewport: {type(exc).__name__}: {exc}")


def _draw_preview(context, scene):
    import gpu

    region_data = context.region_data
    if region_data is None:
        return
    shader = _shader()
    if shader is None:
        return
    view_projection = region_data.perspective_matrix
    view_inverse = region_data.view_matrix.inverted()
    if region_data.is_perspective:
        view = (*view_inverse.translation, 1.0)
    else:
        view = (*view_inverse.col[2][:3], 0.0)
    seen = set()
    work = []
    for obj in context.visible_objects:
        if obj.type != "MESH":
            continue
        materials = _diffraction_materials(obj)
        if not materials:
            continue
        seen.add(obj.name_full)
        work.append((obj, materials))
    for stale in set(_state.batches) - seen:
        del _state.batches[stale]
    if not work:
        return
    gpu.state.depth_test_set("LESS_EQUAL")
    gpu.state.depth_mask_set(False)
    gpu.state.blend_set("ADDITIVE")
    try:
        shader.bind()
        shader.uniform_float("chebdiff_view_projection", view_projection)
        shader.uniform_float("chebdiff_view", view)
        matrix = working_matrix()
        ubos = []  # alive until the draws are done
        for obj, materials in work:
            batches = _object_batches(obj, shader)
            if batches is None:
                continue
            for index, material, (texture, tables) in materials:
                batch = batches.get(index)
                if batch is None:
                    continue
                shading = material_shading(material, scene)
                vectors, colours = light_terms(shading["lights"])
                params = pack_params(table_uniforms(tables, shading["L"] if shading["L"] > 0 else None),
                                     shading["f0"], shading["strength"], shading["angle"], vectors, colours,
                                     min(len(shading["lights"]), MAX_LIGHTS), matrix)
                ubo = gpu.types.GPUUniformBuf(params)
                ubos.append(ubo)
                shader.uniform_block("chebdiff_params", ubo)
                shader.uniform_sampler("chebdiff_tables", texture)
                batch.draw(shader)
        _state.dirty_all = False
    finally:
        gpu.state.blend_set("NONE")
        gpu.state.depth_mask_set(True)
        gpu.state.depth_test_set("NONE")


# ---------------------------------------------------------------------------
# Handlers (installed by :mod:`.handlers`) and the draw handler
# ---------------------------------------------------------------------------

def _record_text(material):
    """The material's tables record (JSON text), or None."""
    value = material.get(contract.TABLES_PROPERTY)
    return None if value is None else str(value)


def on_depsgraph_update(scene, depsgraph):
    """Mark what changed: an object's geometry or transform → its batch; a material's
    tables record → its texture; its UV map setting → every batch; an image → every
    texture. Light moves and shading settings rebuild nothing: they are read at every draw."""
    if not (_state.batches or _state.textures):
        return
    changed = False
    for update in depsgraph.updates:
        data = update.id
        original = getattr(data, "original", None) or data
        if isinstance(data, bpy.types.Object):
            entry = _state.batches.get(original.name_full)
            if entry is not None and (update.is_updated_geometry or update.is_updated_transform):
                entry["dirty"] = changed = True
            elif original.type == "LIGHT":
                changed = True
        elif isinstance(data, bpy.types.Material):
            key = original.name_full
            if key in _state.textures and _state.records.get(key) != _record_text(original):
                _state.textures.pop(key, None)
            uv_map = original.chebdiff.uv_map
            if _state.uv_maps.get(key, uv_map) != uv_map:
                _state.dirty_all = True
            _state.uv_maps[key] = uv_map
            changed = True
        elif isinstance(data, bpy.types.Image):
            _state.textures.clear()
            changed = True
    if changed:
        _tag_redraw()


def on_load_pre(*_args):
    free_resources()


def _tag_redraw():
    wm = getattr(bpy.context, "window_manager", None)
    if wm is None:
        return
    for window in wm.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def register():
    """Install the draw handler (nothing in background mode, where the gpu module cannot draw)."""
    if bpy.app.background or _state.draw_handle is not None:
        return
    _state.draw_handle = bpy.types.SpaceView3D.draw_handler_add(_draw, (), "WINDOW", "POST_VIEW")


def unregister():
    """Remove the draw handler and free the GPU resources."""
    if _state.draw_handle is not None:
        try:
            bpy.types.SpaceView3D.draw_handler_remove(_state.draw_handle, "WINDOW")
        except (ValueError, RuntimeError):
            pass
        _state.draw_handle = None
    free_resources()
