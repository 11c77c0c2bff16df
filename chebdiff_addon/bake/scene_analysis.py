"""Which (u, v, w) a scene produces: its cameras and lights over the frame range.

The analysis samples, on the main thread, the frames of the scene (every k-th frame,
at most ``max_frames`` samples; ``scene.frame_set`` and the frame is restored after),
the lights the render uses (:func:`.light_data.render_lights`) and the objects wearing the material (their
evaluated meshes through the depsgraph, at most ``max_vertices`` corners per object,
the same corners every frame). For every sampled corner P, light and camera:

- ωi: a sun's +Z axis (it shines along −Z); a point, spot or area light:
  ``normalize(light − P)`` (the light's centre);
- ωv: ``normalize(camera − P)``; an orthographic camera: its +Z axis (the view
  direction reversed);
- both in the corner's local frame exactly as the diffraction group builds it
  (:mod:`.diffraction_group`):
  N the corner normal, T the UV tangent made orthogonal to N, B = N × T (whatever the
  bitangent sign), then rotated by the orientation angle a:
  ``T' = cos a·T + sin a·B``, ``B' = cos a·B − sin a·T``; local = (d·T', d·B', d·N).

Pairs are kept when P is visible from the camera (n·ωv > 0 and, optionally, inside
the camera's frustum); :func:`precompute.scene_domain.scene_uvw` then keeps the lit
ones (n·ωi > 0) and gives (u, v, w). The geometry is plain NumPy
(:func:`local_frames`, :func:`direction_pairs`, ...), so it is testable without bpy.

:func:`fit_domain` turns the samples into a :class:`precompute.scene_domain.SceneDomain`
plus the metadata the tables record (``meta["scene_fit"]``: extent, frames analysed,
sample count, ...). :func:`scene_outside_baked_domain` is the cheap check of the
current frame against what was baked (used by the "Check Coverage" button and,
throttled, on frame changes: :func:`on_frame_change`).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import bpy
import numpy as np

from ...precompute.scene_domain import fit_scene_domain, scene_uvw
from ...precompute.texgrid import TexelGrid, bilinear_lookup
from .. import contract
from ..shading import skin_material, table_images
from ..shading.mesh_arrays import mesh_arrays

DEFAULT_MAX_FRAMES = 24
DEFAULT_MAX_VERTICES = 2000
#: Corners per object for the coverage check of the current frame.
CHECK_MAX_VERTICES = 400
#: The frame-change coverage check runs at most this often (seconds) ...
CHECK_THROTTLE_S = 1.0
#: ... and only while one check costs less than this (seconds); otherwise only on demand.
CHECK_CHEAP_S = 0.05
#: Slack on w and on the extent when deciding "outside": a lookup that clamps w by less
#: than this changes the colour little (and the float32 domain image rounds anyway).
OUTSIDE_TOL = 0.01
#: The panel warns above this fraction of directions outside the baked domain.
OUTSIDE_WARN = 0.01
#: The add-on's fit: per-texel w intervals widened by this on both sides and dilated by
#: :func:`fit_dilate` texels, so that directions *between* the sampled vertices and frames
#: stay inside. Measured on demo.blend (benchmarks/scene_fit_gain.py, error at the frames
#: half-way between the analysed ones): with fit_scene_domain's defaults (0.02, 1 texel) the
#: intervals of a 501² grid hold 88 % of those directions and the error stalls at 0.5 %;
#: with 0.05 and 2 / 4 / 8 texels, 93 / 98 / 99.6 % and 0.43 / 0.25 / 0.23 %.
FIT_W_MARGIN = 0.05


def fit_dilate(resolution: int) -> int:
    """Texels of dilation for a grid of ``resolution``: about one per 100 (at least 2)."""
    return max(2, int(round(resolution / 100)))
SHADEABLE = {"MESH", "CURVE", "SURFACE", "FONT", "META"}


# ---------------------------------------------------------------------------
# Pure geometry (NumPy only)
# ---------------------------------------------------------------------------

def _normalise(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-20, v / np.maximum(n, 1e-20), 0.0)


def local_frames(normals, tangents, angle: float = 0.0):
    """(T', B', N) per point, the convention of the diffraction group's frame."""
    n = _normalise(np.asarray(normals, dtype=np.float64).reshape(-1, 3))
    tan = np.asarray(tangents, dtype=np.float64).reshape(len(n), -1)[:, :3]
    t = tan - n * np.sum(n * tan, axis=-1, keepdims=True)
    t = _normalise(t)
    # No usable tangent (no UV map): any frame, as the GLSL path picks one.
    bad = np.linalg.norm(t, axis=-1) < 0.5
    if np.any(bad):
        a = np.where(np.abs(n[bad, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        t[bad] = _normalise(a - n[bad] * np.sum(n[bad] * a, axis=-1, keepdims=True))
    b = np.cross(n, t)
    c, s = math.cos(angle), math.sin(angle)
    return c * t + s * b, c * b - s * t, n


def to_local(d, T, B, N) -> np.ndarray:
    d = np.asarray(d, dtype=np.float64)
    return np.stack([np.sum(d * T, -1), np.sum(d * B, -1), np.sum(d * N, -1)], axis=-1)


def light_directions(points, kind: str, matrix) -> np.ndarray:
    """World-space ωi at ``points`` for a light of type ``kind`` with world ``matrix`` (4×4)."""
    m = np.asarray(matrix, dtype=np.float64).reshape(4, 4)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if kind == "SUN":
        return np.broadcast_to(_normalise(m[:3, 2]), points.shape).copy()
    return _normalise(m[:3, 3] - points)


def view_directions(points, matrix, ortho: bool) -> np.ndarray:
    """World-space ωv at ``points`` for a camera with world ``matrix`` (4×4)."""
    m = np.asarray(matrix, dtype=np.float64).reshape(4, 4)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if ortho:
        return np.broadcast_to(_normalise(m[:3, 2]), points.shape).copy()
    return _normalise(m[:3, 3] - points)


def frustum_mask(points, view_projection) -> np.ndarray:
    """Points inside the clip volume of a 4×4 view-projection matrix (OpenGL clip space)."""
    vp = np.asarray(view_projection, dtype=np.float64).reshape(4, 4)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    clip = p @ vp[:3, :3].T + vp[:3, 3]
    w = p @ vp[3, :3] + vp[3, 3]
    return (w > 0) & np.all(np.abs(clip) <= w[:, None] * (1 + 1e-9), axis=-1)


def direction_pairs(points, normals, tangents, angle, light_list, camera_list):
    """Local (ωi, ωv) of every (point, light, camera) with the point visible from the camera.

    ``light_list``: [(kind, matrix)]; ``camera_list``: [(ortho, matrix, view_projection or
    None)]. Returns (wi, wv, point_index), arrays of shape (P, 3), (P, 3), (P,).
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    T, B, N = local_frames(normals, tangents, angle)
    wis, wvs, idx = [], [], []
    index = np.arange(len(points))
    for ortho, cam_matrix, view_projection in camera_list:
        wv = to_local(view_directions(points, cam_matrix, ortho), T, B, N)
        visible = wv[:, 2] > 0
        if view_projection is not None:
            visible &= frustum_mask(points, view_projection)
        if not np.any(visible):
            continue
        for kind, light_matrix in light_list:
            wi = to_local(light_directions(points[visible], kind, light_matrix), T[visible], B[visible], N[visible])
            wis.append(wi)
            wvs.append(wv[visible])
            idx.append(index[visible])
    if not wis:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.intp)
    return np.concatenate(wis), np.concatenate(wvs), np.concatenate(idx)


def frame_samples(frame_start: int, frame_end: int, max_frames: int = DEFAULT_MAX_FRAMES, step: int = 0) -> list[int]:
    """Every ``step``-th frame of the range (0: the step that gives at most ``max_frames``)."""
    frame_end = max(frame_end, frame_start)
    count = frame_end - frame_start + 1
    max_frames = max(1, int(max_frames))
    if step <= 0:
        step = max(1, math.ceil(count / max_frames))
    frames = list(range(frame_start, frame_end + 1, step))[:max_frames]
    return frames


def subset_indices(count: int, limit: int) -> np.ndarray:
    """At most ``limit`` evenly spread indices of ``range(count)`` (deterministic)."""
    if count <= limit:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, max(int(limit), 1)).round().astype(np.intp))


@dataclass
class SceneSamples:
    """Sampled direction pairs of a scene (local frame), one row per (corner, light, camera, frame)."""

    wi: np.ndarray
    wv: np.ndarray
    positions: np.ndarray  # world-space P of each pair
    frames: np.ndarray  # frame of each pair
    frames_analysed: list = field(default_factory=list)
    frame_step: int = 1
    cameras: list = field(default_factory=list)
    lights: list = field(default_factory=list)
    objects: list = field(default_factory=list)
    corners_per_frame: int = 0
    seconds: float = 0.0

    @property
    def lit(self) -> np.ndarray:
        """The mask :func:`scene_uvw` applies (n·ωi > 0 and n·ωv > 0)."""
        return (self.wi[:, 2] > 0) & (self.wv[:, 2] > 0)

    def uvw(self):
        return scene_uvw(self.wi, self.wv)

    @property
    def count(self) -> int:
        return int(np.count_nonzero(self.lit))

    def meta(self) -> dict:
        return {
            "frame_start": int(min(self.frames_analysed)) if self.frames_analysed else None,
            "frame_end": int(max(self.frames_analysed)) if self.frames_analysed else None,
            "frame_step": int(self.frame_step),
            "frames": [int(f) for f in self.frames_analysed],
            "samples": self.count,
            "pairs_visible": int(len(self.wi)),
            "corners_per_frame": int(self.corners_per_frame),
            "cameras": list(self.cameras),
            "lights": list(self.lights),
            "objects": list(self.objects),
            "analysis_seconds": round(float(self.seconds), 3),
        }


class SceneAnalysisError(Exception):
    """The scene gives nothing to fit (no camera, no light, no visible lit surface)."""


# ---------------------------------------------------------------------------
# Blender side (main thread)
# ---------------------------------------------------------------------------

def rendered_objects_wearing(scene, material) -> list:
    """The scene's objects that wear ``material`` and render (shadeable, not hidden from the render), by name."""
    found = []
    for obj in scene.objects:
        if obj.type not in SHADEABLE or obj.hide_render:
            continue
        if any(slot.material == material for slot in obj.material_slots):
            found.append(obj)
    return sorted(found, key=lambda o: o.name)


def scene_cameras(scene) -> list:
    """The scene camera plus any camera bound to a timeline marker."""
    cams = [scene.camera] if scene.camera is not None else []
    for marker in scene.timeline_markers:
        if marker.camera is not None and marker.camera not in cams:
            cams.append(marker.camera)
    return [c for c in cams if c.type == 'CAMERA']


def _matrix(m) -> np.ndarray:
    return np.array([list(row) for row in m], dtype=np.float64)


def _camera_entry(scene, depsgraph, camera, frustum: bool):
    cam = camera.evaluated_get(depsgraph)
    matrix = _matrix(cam.matrix_world)
    view_projection = None
    if frustum:
        render = scene.render
        x = max(1, int(render.resolution_x * render.resolution_percentage / 100))
        y = max(1, int(render.resolution_y * render.resolution_percentage / 100))
        projection = cam.calc_matrix_camera(depsgraph, x=x, y=y, scale_x=render.pixel_aspect_x,
                                            scale_y=render.pixel_aspect_y)
        view_projection = _matrix(projection) @ np.linalg.inv(matrix)
    return (cam.data.type == 'ORTHO', matrix, view_projection)


def _uv_map(material) -> str | None:
    name = getattr(material.chebdiff, "uv_map", "") or ""
    return name or None


def object_corners(obj, depsgraph, material, max_vertices: int):
    """World positions, normals, tangents of up to ``max_vertices`` corners wearing ``material``."""
    obj_eval = obj.evaluated_get(depsgraph)
    slots = [i for i, slot in enumerate(obj.material_slots) if slot.material == material]
    mesh = obj_eval.to_mesh()
    try:
        if mesh is None or len(mesh.loops) == 0:
            return None
        arrays = mesh_arrays(mesh, obj_eval.matrix_world, _uv_map(material), in_place=True)
    finally:
        obj_eval.to_mesh_clear()
    tris = [arrays["tris"][k] for k in slots if k in arrays["tris"]]
    if not tris:
        return None
    corners = np.unique(np.concatenate([t.ravel() for t in tris]).astype(np.intp))
    corners = corners[subset_indices(len(corners), max_vertices)]
    return (arrays["pos"][corners].astype(np.float64), arrays["nor"][corners].astype(np.float64),
            arrays["tan"][corners].astype(np.float64))


def _depsgraph(scene):
    context = bpy.context
    if getattr(context, "scene", None) == scene:
        return context.evaluated_depsgraph_get()
    view_layer = scene.view_layers[0]
    depsgraph = view_layer.depsgraph
    depsgraph.update()
    return depsgraph


def _sample_current(scene, material, depsgraph, objects, light_objs, cameras, max_vertices, frustum):
    angle = math.radians(float(material.chebdiff.orientation_deg))
    light_list = []
    for light in light_objs:
        le = light.evaluated_get(depsgraph)
        light_list.append((le.data.type, _matrix(le.matrix_world)))
    camera_list = [_camera_entry(scene, depsgraph, cam, frustum) for cam in cameras]
    out_wi, out_wv, out_p, corners = [], [], [], 0
    for obj in objects:
        data = object_corners(obj, depsgraph, material, max_vertices)
        if data is None:
            continue
        pos, nor, tan = data
        corners += len(pos)
        wi, wv, idx = direction_pairs(pos, nor, tan, angle, light_list, camera_list)
        out_wi.append(wi)
        out_wv.append(wv)
        out_p.append(pos[idx])
    if not out_wi:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), corners
    return np.concatenate(out_wi), np.concatenate(out_wv), np.concatenate(out_p), corners


def analyse_scene(scene, material, max_frames: int = DEFAULT_MAX_FRAMES, frame_step: int = 0,
                  max_vertices: int = DEFAULT_MAX_VERTICES, frustum: bool = True, frames=None) -> SceneSamples:
    """Sample the scene's direction pairs for ``material`` over its frame range (main thread)."""
    t0 = time.perf_counter()
    objects = rendered_objects_wearing(scene, material)
    if not objects:
        raise SceneAnalysisError(f"no object in scene {scene.name!r} wears {material.name!r}")
    light_objs = skin_material.material_lights(scene, material)[0]
    if not light_objs:
        raise SceneAnalysisError(f"scene {scene.name!r} has no lights that render (add a light, or unhide one)")
    if frames is None:
        frames = frame_samples(scene.frame_start, scene.frame_end, max_frames, frame_step)
    step = frame_step if frame_step > 0 else (frames[1] - frames[0] if len(frames) > 1 else 1)
    original = (scene.frame_current, scene.frame_subframe)
    wis, wvs, ps, fs, cam_names, corners = [], [], [], [], [], 0
    try:
        for frame in frames:
            scene.frame_set(int(frame))
            cameras = scene_cameras(scene)
            if scene.camera is not None and scene.camera.type == 'CAMERA':
                cameras = [scene.camera]  # the camera that renders this frame
            cam_names += [c.name for c in cameras if c.name not in cam_names]
            depsgraph = _depsgraph(scene)
            wi, wv, p, corners = _sample_current(scene, material, depsgraph, objects, light_objs, cameras,
                                                 max_vertices, frustum)
            wis.append(wi)
            wvs.append(wv)
            ps.append(p)
            fs.append(np.full(len(wi), int(frame)))
    finally:
        scene.frame_set(original[0], subframe=original[1])
    if not cam_names:
        raise SceneAnalysisError(f"scene {scene.name!r} has no camera")
    samples = SceneSamples(np.concatenate(wis), np.concatenate(wvs), np.concatenate(ps), np.concatenate(fs),
                           [int(f) for f in frames], int(step), cam_names, [o.name for o in light_objs],
                           [o.name for o in objects], corners, time.perf_counter() - t0)
    if samples.count == 0:
        raise SceneAnalysisError(f"no lit surface of {material.name!r} is visible from the camera in the "
                                 f"frames analysed ({frames[0]}…{frames[-1]})")
    return samples


def current_samples(scene, material, max_vertices: int = CHECK_MAX_VERTICES, frustum: bool = True) -> SceneSamples:
    """The direction pairs of the current frame only (no frame change)."""
    t0 = time.perf_counter()
    objects = rendered_objects_wearing(scene, material)
    light_objs = skin_material.material_lights(scene, material)[0]
    cameras = [scene.camera] if scene.camera is not None and scene.camera.type == 'CAMERA' else []
    if not objects or not light_objs or not cameras:
        empty = np.zeros((0, 3))
        return SceneSamples(empty, empty, empty, np.zeros(0), [scene.frame_current])
    depsgraph = _depsgraph(scene)
    wi, wv, p, corners = _sample_current(scene, material, depsgraph, objects, light_objs, cameras,
                                         max_vertices, frustum)
    return SceneSamples(wi, wv, p, np.full(len(wi), scene.frame_current), [scene.frame_current], 1,
                        [c.name for c in cameras], [o.name for o in light_objs], [o.name for o in objects],
                        corners, time.perf_counter() - t0)


@dataclass
class SceneFit:
    """A fitted domain and what the tables record about it (``meta['scene_fit']``)."""

    domain: object  # precompute.scene_domain.SceneDomain
    meta: dict


def fit_domain(samples: SceneSamples, resolution: int, exponent: float = 2.0, w_margin: float = FIT_W_MARGIN,
               dilate: int | None = None, **kwargs) -> SceneFit:
    dilate = fit_dilate(resolution) if dilate is None else int(dilate)
    u, v, w = samples.uvw()
    domain = fit_scene_domain(u, v, w, resolution, exponent=exponent, w_margin=w_margin, dilate=dilate, **kwargs)
    meta = samples.meta()
    width = domain.w_range[..., 1] - domain.w_range[..., 0]
    meta.update({
        "extent": float(domain.extent),
        "grid_exponent": float(domain.grid.exponent),
        "w_min": float(np.min(w)),
        "w_max": float(np.max(w)),
        "mean_w_width": float(domain.mean_w_width),
        "max_w_width": float(width.max()),
        "supported_texels": int(np.count_nonzero(domain.supported)),
        "w_margin": float(w_margin),
        "dilate": int(dilate),
    })
    return SceneFit(domain, meta)


# ---------------------------------------------------------------------------
# Coverage of the current frame
# ---------------------------------------------------------------------------

_domain_cache: dict = {}


def _baked_w_range(material, record):
    """The (G, G, 2) w_range of the material's domain image (cached per tables record)."""
    name = record.get("domain_image")
    if not name:
        return None
    key = (material.name, name)
    text = material.get(contract.TABLES_PROPERTY, "")
    hit = _domain_cache.get(key)
    if hit is not None and hit[0] == text:
        return hit[1]
    image = bpy.data.images.get(name)
    if image is None:
        return None
    width, height = image.size
    flat = np.empty(width * height * 4, dtype=np.float32)
    image.pixels.foreach_get(flat)
    w_range = flat.reshape(height, width, 4)[..., :2].astype(np.float64)
    _domain_cache[key] = (text, w_range)
    return w_range


def outside_fraction(record: dict, w_range, u, v, w) -> float:
    """Fraction of (u, v, w) outside the baked extent or the looked-up [w_lo, w_hi]."""
    u, v, w = (np.asarray(a, dtype=np.float64).ravel() for a in (u, v, w))
    if u.size == 0:
        return 0.0
    extent = float(record.get("grid_extent", 2.0))
    outside = np.maximum(np.abs(u), np.abs(v)) > extent + OUTSIDE_TOL
    if w_range is not None and record.get("method", "chebyshev") == "chebyshev":
        grid = TexelGrid(int(record["grid_half_count"]), float(record["grid_exponent"]), extent)
        bounds = bilinear_lookup(w_range, grid.texture_coordinate(u), grid.texture_coordinate(v))
        outside |= (w < bounds[:, 0] - OUTSIDE_TOL) | (w > bounds[:, 1] + OUTSIDE_TOL)
    return float(np.count_nonzero(outside)) / u.size


def scene_outside_baked_domain(scene, material, max_vertices: int = CHECK_MAX_VERTICES) -> float:
    """Fraction of the current frame's sampled (u, v, w) outside what the tables were baked for.

    Outside: max(|u|, |v|) beyond the grid's extent, or w beyond the bilinearly looked-up
    [w_lo, w_hi] of the domain image, by more than :data:`OUTSIDE_TOL`. Costs one
    evaluated mesh per object and a few array operations (no frame change, no bake).
    0 for tables without a cropped or per-texel domain (the paper's covers every
    direction) and when the scene shows nothing of the material.
    """
    record = table_images.tables_record(material)
    if record is None:
        return 0.0
    if float(record.get("grid_extent", 2.0)) >= 2.0 and not record.get("domain_image"):
        return 0.0
    samples = current_samples(scene, material, max_vertices)
    if samples.count == 0:
        return 0.0
    u, v, w = samples.uvw()
    return outside_fraction(record, _baked_w_range(material, record), u, v, w)


def check_coverage(scene, material, max_vertices: int = CHECK_MAX_VERTICES) -> float:
    """Run :func:`scene_outside_baked_domain` and store the result on ``material.chebdiff``."""
    t0 = time.perf_counter()
    fraction = scene_outside_baked_domain(scene, material, max_vertices)
    s = material.chebdiff
    s.scene_outside = fraction
    s.scene_outside_frame = scene.frame_current
    s.scene_check_seconds = time.perf_counter() - t0
    return fraction


# --------------------------------------------------------------------------- frame changes

class _Throttle:
    last = 0.0
    armed = False


def _scene_fitted_materials():
    for material in bpy.data.materials:
        s = getattr(material, "chebdiff", None)
        if s is None or not s.scene_check_on_frame_change or contract.TABLES_PROPERTY not in material:
            continue
        record = table_images.tables_record(material)
        if record and record.get("domain") == "scene":
            yield material


def _deferred_check():
    _Throttle.armed = False
    now = time.perf_counter()
    if now - _Throttle.last < CHECK_THROTTLE_S:
        _arm(CHECK_THROTTLE_S - (now - _Throttle.last))
        return None
    _Throttle.last = now
    scene = bpy.context.scene
    if scene is None:
        return None
    for material in list(_scene_fitted_materials()):
        s = material.chebdiff
        if s.scene_check_seconds > CHECK_CHEAP_S:  # too slow to run unasked: the button still works
            continue
        try:
            check_coverage(scene, material)
        except Exception as exc:  # never break playback over a check
            print(f"chebdiff: coverage check of {material.name!r} skipped: {exc}")
    for window in getattr(bpy.context.window_manager, "windows", []):
        for area in (window.screen.areas if window.screen is not None else []):
            if area.type in {'PROPERTIES', 'VIEW_3D'}:
                area.tag_redraw()
    return None


def _arm(delay: float = 0.25):
    if not _Throttle.armed:
        _Throttle.armed = True
        bpy.app.timers.register(_deferred_check, first_interval=max(delay, 0.05))


def _rendering() -> bool:
    is_job_running = getattr(bpy.app, "is_job_running", None)
    try:
        return bool(is_job_running and is_job_running("RENDER"))
    except (TypeError, ValueError):
        return False


def on_frame_change(scene, depsgraph=None):
    """Frame changed (:mod:`.handlers`): arm the throttled coverage check of scene-fitted tables.

    Only a timer is armed here: the check reads evaluated meshes, which a frame-change
    handler (possibly during a render) should not do.
    """
    if bpy.app.background or _rendering():
        return
    if any(True for _ in _scene_fitted_materials()):
        _arm()


def cancel_pending_check():
    if bpy.app.timers.is_registered(_deferred_check):
        bpy.app.timers.unregister(_deferred_check)
    _Throttle.armed = False
    _domain_cache.clear()
