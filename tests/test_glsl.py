"""The GLSL runtime function (shaders/chebdiff_functions.glsl) on real OpenGL.

A moderngl standalone EGL context (Mesa llvmpipe here) renders one full-screen
triangle into an RGBA32F framebuffer; each pixel evaluates one (ωi, ωv) pair read
from float32 textures, with small tables baked by the real precompute, and the pixels
are compared with ``Tables.evaluate`` (× matrix × gain).

Agreement criterion (the "relative error" every number below refers to): per pixel
and channel ``|gpu − ref| / max(|ref|, 1e-3 · block max |ref|)`` ≤ 1e-3, where a block
is one light direction with its grid of views (or the group of degenerate cases:
grazing n·ω = 1e-6…0, below the horizon, w → 0, |u|, |v| → 2 and beyond a cropped
extent, zero and non-finite vectors), ``ref`` is the float64 evaluator fed the same
float32 directions. The 1e-3 floor keeps the relative measure meaningful where the
colour is ~0 after the clamp at 0. Everywhere: no NaN, no Inf, never negative (XYZ).
One documented exception: the per-texel "reachable" domain in the degenerate group
(both directions grazing at the rim, where the float32 rounding of u = −(ωi + ωv) is
amplified by the steep domain) agrees to 1e-2 with Tables.evaluate and to 1e-3 with
Tables.series fed the float32 (u, v, w).
"""
from __future__ import annotations

import os

import numpy as np
import pytest
from glsl_harness import ViewportRenderer

from benchmarks.glsl_runner import VERTEX_SHADER, GlslEvaluator, create_context
from precompute import glsl
from precompute.chebyshev import bake_chebyshev
from precompute.geometry import shading_factor
from precompute.procedural import finger_nanostructure
from precompute.taylor import bake_taylor
from precompute.texgrid import TexelGrid
from precompute.working_space import into_gamut

TOLERANCE = 1e-3
FLOOR = 1e-3
VIEWS = 48  # views per axis in one block


@pytest.fixture(scope="module")
def ctx():
    try:
        context = create_context()
    except Exception as exc:  # no EGL / no OpenGL 3.3 on this machine
        message = f"no standalone OpenGL context through EGL: {type(exc).__name__}: {exc}"
        if os.environ.get("CI"):  # CI installs Mesa (scripts/setup.sh): the GLSL path must be tested there
            pytest.fail(message)
        pytest.skip(message)
    yield context
    context.release()


@pytest.fixture(scope="module")
def field():
    return finger_nanostructure(64, 0.1, 1.2, 0.3, seed=1)


@pytest.fixture(scope="module")
def tables(field):
    grid = TexelGrid(50)
    return {
        "paper": bake_chebyshev(field, max_L=4, grid=grid),
        "reachable": bake_chebyshev(field, max_L=4, grid=grid, domain="reachable"),
        "cropped": bake_chebyshev(field, max_L=4, grid=TexelGrid(50, 5.0, 1.0)),
        "taylor3": bake_taylor(field, L=3, grid=grid),
        "taylor7": bake_taylor(field, L=7, grid=grid),
        "physical": bake_chebyshev(field, max_L=4, grid=grid, units="physical"),
        "physical_taylor5": bake_taylor(field, L=5, grid=grid, units="physical"),
    }


def _unit(theta, phi):
    return np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])


def _grazing(nz, phi):
    """Unit vector with n·ω = nz exactly (to float32) at azimuth phi."""
    s = np.sqrt(max(0.0, 1.0 - nz * nz))
    return np.array([s * np.cos(phi), s * np.sin(phi), nz])


def view_block(size=VIEWS):
    """Views over the whole sphere: the disk r < 1 is the upper hemisphere (as in
    geometry.normal_incidence_view_grid), 1 ≤ r < √2 dips below the horizon."""
    centres = (np.arange(size) + 0.5) / size * 2.8 - 1.4
    x, y = np.meshgrid(centres, centres)
    r2 = x * x + y * y
    z = np.where(r2 < 1.0, np.sqrt(np.clip(1.0 - r2, 0.0, None)), 1.0 - r2)
    v = np.stack([x, y, z], axis=-1)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


LIGHTS = {
    "normal": _unit(0.0, 0.0),
    "30deg": _unit(np.radians(30), 0.3),
    "60deg": _unit(np.radians(60), np.radians(45)),
    "85deg": _unit(np.radians(85), np.radians(200)),
    "grazing 1e-6": _grazing(1e-6, 1.0),
    "horizon 0": _grazing(0.0, 2.0),
    "below -0.2": _grazing(-0.2, 0.5),
}


def special_pairs():
    """Degenerate and edge cases, one (ωi, ωv) pair per entry."""
    pairs = []
    for c in (1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 0.0):
        s = np.sqrt(1.0 - c * c)
        pairs.append((np.array([s, 0.0, c]), np.array([-s, 0.0, c])))         # mirror, w → 0
        pairs.append((np.array([s, 0.0, c]), np.array([s, 0.0, c])))          # same side: u → −2
        pairs.append((np.array([0.0, s, c]), np.array([0.0, s * 0.999, np.sqrt(1 - (s * 0.999) ** 2)])))  # v ≈ −2
        pairs.append((np.array([0.6, 0.0, 0.8]), np.array([s, 0.0, c])))     # grazing view
        pairs.append((np.array([0.6, 0.0, 0.8]), np.array([s, 0.0, -c])))    # view below
    for a in np.linspace(0.0, 2 * np.pi, 13):
        pairs.append((_grazing(1e-6, a), _grazing(1e-6, a + 0.01)))          # both grazing, near u² + v² = 4
        pairs.append((_grazing(0.3, a), _grazing(0.2, a + 0.2)))             # |u|, |v| beyond a cropped extent
    pairs.append((np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0])))     # backscatter
    pairs.append((np.zeros(3), np.array([0.0, 0.0, 1.0])))                    # zero vectors
    pairs.append((np.array([0.0, 0.0, 1.0]), np.zeros(3)))
    pairs.append((np.array([np.nan, 0.0, 1.0]), np.array([0.0, 0.0, 1.0])))  # not finite
    pairs.append((np.array([0.0, 0.0, 1.0]), np.array([np.inf, 0.0, 1.0])))
    pairs.append((np.array([0.0, 0.0, np.inf]), np.array([0.0, 0.0, 1.0])))
    return pairs


def direction_image():
    """(ωi, ωv) as (H, W, 3) float32 images and the block index of every pixel."""
    views = view_block()
    wi_blocks, wv_blocks, ids = [], [], []
    for k, light in enumerate(LIGHTS.values()):
        wi_blocks.append(np.broadcast_to(light, views.shape))
        wv_blocks.append(views)
        ids.append(np.full(views.shape[:2], k))
    pairs = special_pairs()
    rows = -(-len(pairs) // VIEWS)
    wi_s = np.tile(np.array([0.0, 0.0, -1.0]), (rows * VIEWS, 1))
    wv_s = wi_s.copy()
    for n, (a, b) in enumerate(pairs):
        wi_s[n], wv_s[n] = a, b
    wi_blocks.append(wi_s.reshape(rows, VIEWS, 3))
    wv_blocks.append(wv_s.reshape(rows, VIEWS, 3))
    ids.append(np.full((rows, VIEWS), len(LIGHTS)))
    wi = np.concatenate(wi_blocks).astype(np.float32)
    wv = np.concatenate(wv_blocks).astype(np.float32)
    return wi, wv, np.concatenate(ids)


def reference(tables, wi, wv, L, gain=1.0, matrix=None, float32_uvw=False):
    """Tables.evaluate on the same float32 directions (non-finite inputs → 0, as the shader).

    ``float32_uvw``: feed Tables.series the (u, v, w) = −(ωi + ωv) rounded to float32, as
    any float32 shader forms it, instead of the exact float64 sum (factor unchanged)."""
    wi64 = wi.astype(np.float64).reshape(-1, 3)
    wv64 = wv.astype(np.float64).reshape(-1, 3)
    finite = np.isfinite(wi64).all(axis=1) & np.isfinite(wv64).all(axis=1)
    out = np.zeros_like(wi64)
    if float32_uvw:
        h = (-(wi.reshape(-1, 3)[finite] + wv.reshape(-1, 3)[finite])).astype(np.float64)
        series = tables.series(h[:, 0], h[:, 1], h[:, 2], L)
        out[finite] = shading_factor(wi64[finite], wv64[finite], units=tables.units)[:, None] * np.maximum(series, 0.0)
    else:
        out[finite] = tables.evaluate(wi64[finite], wv64[finite], L=L)
    out *= gain
    if matrix is not None:
        out = out @ np.asarray(matrix).T
    return out.reshape(wi.shape)


def relative_error(gpu, ref, blocks, per_pixel=False):
    """The test's error measure (module docstring), per pixel and channel.

    ``per_pixel`` (RGB after the XYZ → RGB matrix): relative to the pixel's brightest
    channel instead of each channel, since the matrix cancels in the dim channels."""
    rel = np.zeros_like(ref)
    size = np.abs(ref).max(axis=-1, keepdims=True) if per_pixel else np.abs(ref)
    size = np.broadcast_to(size, ref.shape)
    for b in np.unique(blocks):
        sel = blocks == b
        floor = FLOOR * np.abs(ref[sel]).max()
        if floor == 0:
            floor = 1e-30
        rel[sel] = np.abs(gpu[sel] - ref[sel]) / np.maximum(size[sel], floor)
    return rel


CASES = [("paper", L) for L in (1, 2, 3, 4)] + [("reachable", L) for L in (1, 2, 3, 4)] + \
    [("cropped", 2), ("cropped", 4), ("taylor3", 3), ("taylor7", 7), ("taylor7", 5), ("physical", 2),
     ("physical", 4), ("physical_taylor5", 5)]


@pytest.fixture(scope="module")
def inputs():
    return direction_image()


@pytest.fixture(scope="module")
def evaluators(ctx, tables):
    made = {}

    def get(name, hardware=False):
        key = (name, hardware)
        if key not in made:
            made[key] = GlslEvaluator(ctx, tables[name], hardware_filter=hardware)
        return made[key]

    yield get
    for ev in made.values():
        ev.release()


@pytest.mark.parametrize("name,L", CASES, ids=[f"{n}-L{L}" for n, L in CASES])
def test_glsl_matches_evaluator(evaluators, tables, inputs, name, L):
    wi, wv, blocks = inputs
    gpu = evaluators(name).evaluate(wi, wv, L=L)
    assert np.isfinite(gpu).all(), "NaN or Inf in the shader output"
    assert (gpu >= 0).all(), "negative XYZ"
    ref = reference(tables[name], wi, wv, L)
    rel = relative_error(gpu, ref, blocks)
    rel32 = relative_error(gpu, reference(tables[name], wi, wv, L, float32_uvw=True), blocks)
    degenerate = blocks == len(LIGHTS)
    print(f"{name} L={L}: max relative error {rel[~degenerate].max():.2e} (degenerate cases "
          f"{rel[degenerate].max():.2e}; with float32 (u, v, w) {rel32.max():.2e})")

    def where(r):
        k = np.unravel_index(np.argmax(r), r.shape)[:2]
        return f"pixel {k}: gpu {gpu[k]}, ref {ref[k]}, ωi {wi[k]}, ωv {wv[k]}"

    # The shader computes what the evaluator computes from the same float32 (u, v, w).
    assert rel32.max() <= TOLERANCE, f"{name} L={L}: {rel32.max():.3e} at {where(rel32)}"
    # Against the evaluator proper; only the per-texel ("reachable") domain at the rim,
    # where w_lo = −sqrt(4 − u² − v²) is steep and u = −(ωi + ωv) carries float32
    # rounding (1e-7 of 2), gets 1e-2 in the degenerate group (both directions grazing).
    assert rel[~degenerate].max() <= TOLERANCE, f"{name} L={L}: {rel.max():.3e} at {where(rel)}"
    limit = 1e-2 if tables[name].w_range is not None else TOLERANCE
    assert rel[degenerate].max() <= limit, f"{name} L={L}: {rel[degenerate].max():.3e} at {where(rel)}"


def test_glsl_gain_and_working_space(evaluators, tables, inputs):
    """× gain (RU) and the XYZ → Linear Rec.709 mat3: RGB may be negative, never NaN."""
    wi, wv, blocks = inputs
    gain = 4000.0
    gpu = evaluators("paper").evaluate(wi, wv, L=3, gain=gain, matrix=glsl.XYZ_TO_REC709)
    assert np.isfinite(gpu).all()
    ref = reference(tables["paper"], wi, wv, 3, gain=gain, matrix=glsl.XYZ_TO_REC709)
    # per pixel, relative to its brightest channel: the matrix cancels in dim channels
    rel = relative_error(gpu, ref, blocks, per_pixel=True)
    print(f"paper L=3 × 4000 RU → Rec.709: max relative error {rel.max():.2e}")
    assert rel.max() <= TOLERANCE


def test_xyz_to_rec709_matches_colour_science():
    colour = pytest.importorskip("colour")
    white = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["E"]
    expected = colour.XYZ_to_RGB(np.eye(3), "sRGB", illuminant=white,
                                 chromatic_adaptation_transform="Bradford", apply_cctf_encoding=False).T
    np.testing.assert_allclose(glsl.XYZ_TO_REC709, expected, atol=1e-7)


@pytest.mark.parametrize("name,L", [("paper", 4), ("taylor7", 7)])
def test_hardware_filter_agrees_on_this_driver(evaluators, tables, inputs, name, L):
    """The optional CHEBDIFF_HARDWARE_FILTER path (GL_LINEAR sampler). On llvmpipe's
    float path it agrees like the manual filter; GPUs with 8-bit sub-texel weights
    do not promise that, which is why the manual filter is the default."""
    wi, wv, blocks = inputs
    gpu = evaluators(name, hardware=True).evaluate(wi, wv, L=L)
    assert np.isfinite(gpu).all() and (gpu >= 0).all()
    rel = relative_error(gpu, reference(tables[name], wi, wv, L), blocks)
    print(f"{name} L={L} hardware filter: max relative error {rel.max():.2e}")
    assert rel.max() <= TOLERANCE


def test_sub_texel_weight_resolution(ctx):
    """Measure the driver's bilinear weight resolution (documented, not required):
    a 2-texel ramp 0 → 1 sampled at 1000 positions between the texel centres."""
    import moderngl

    weights = _sample_ramp(ctx, moderngl.LINEAR)
    expected = np.linspace(0.0, 1.0, len(weights))
    error = np.abs(weights - expected).max()
    print(f"hardware bilinear weight error on {ctx.info['GL_RENDERER']}: {error:.2e} "
          f"(8-bit weights would give up to {0.5 / 256:.1e})")
    assert error < 0.5 / 64  # sanity: it is a bilinear filter at all


def _sample_ramp(ctx, flt, count=1000):
    import moderngl

    tex = ctx.texture((2, 1), 1, data=np.array([0.0, 1.0], np.float32).tobytes(), dtype="f4")
    tex.filter = (flt, flt)
    tex.repeat_x = tex.repeat_y = False
    prog = ctx.program(vertex_shader=VERTEX_SHADER, fragment_shader="""
        #version 330 core
        uniform sampler2D ramp; uniform float count; out vec4 o;
        void main() {
          float k = floor(gl_FragCoord.x);
          float s = (0.5 + k / (count - 1.0)) / 2.0;
          o = vec4(texture(ramp, vec2(s, 0.5)).r, 0.0, 0.0, 1.0);
        }""")
    prog["ramp"].value = 0
    prog["count"].value = float(count)
    colour = ctx.texture((count, 1), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[colour])
    fbo.use()
    ctx.viewport = (0, 0, count, 1)
    tex.use(0)
    vao = ctx.vertex_array(prog, [])
    vao.render(moderngl.TRIANGLES, vertices=3)
    out = np.frombuffer(fbo.read(components=4, dtype="f4"), np.float32).reshape(count, 4)[:, 0].copy()
    for obj in (vao, fbo, colour, prog, tex):
        obj.release()
    return out


def test_viewport_resources_fit_vulkan_and_keep_the_functions_file():
    """Push constants within Vulkan's guaranteed 128 bytes; the fragment source is the
    functions file unchanged plus main()."""
    sizes = {"MAT4": 64, "VEC4": 16}
    assert sum(sizes[k] * max(n, 1) for k, _, n in glsl.PUSH_CONSTANTS) <= 128
    assert glsl.fragment_source().startswith(glsl.functions_source())


def test_functions_file_has_no_host_declarations():
    """The functions file is shared: no #version, no uniform/in/out declarations, no main."""
    import re

    src = glsl.functions_source()
    code = re.sub(r"/\*.*?\*/", "", src, flags=re.S)
    code = re.sub(r"//[^\n]*", "", code)
    assert "#version" not in code
    assert not re.search(r"^\s*(uniform|in|out|layout)\b", code, flags=re.M)
    assert not re.search(r"\bvoid\s+main\s*\(", code)


# ---------------------------------------------------------------------------
# The viewport shader (precompute/glsl.py, as chebdiff_addon/shading/viewport.py declares it), end to end on moderngl
# ---------------------------------------------------------------------------

def _look_at(eye, target, up=(0.0, 0.0, 1.0)):
    eye, target, up = (np.asarray(x, dtype=np.float64) for x in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = r, u, -f
    view[:3, 3] = -view[:3, :3] @ eye
    return view


def _perspective(fov_deg, aspect, near, far):
    t = 1.0 / np.tan(np.radians(fov_deg) / 2)
    p = np.zeros((4, 4))
    p[0, 0], p[1, 1] = t / aspect, t
    p[2, 2], p[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    p[3, 2] = -1.0
    return p


def test_viewport_shader_end_to_end(ctx, tables):
    """viewport.py's vertex + fragment shader (declared as Blender declares its create
    info) on a UV-rotated plane under a sun and a point light, against the evaluator,
    mapped into the gamut by the independent NumPy map."""
    tab = tables["paper"]
    size = 96
    renderer = ViewportRenderer(ctx, tab, size, size)
    alpha, angle = 0.4, 0.3  # tangent direction in the plane, material orientation
    tangent = np.array([np.cos(alpha), np.sin(alpha), 0.0])
    arrays = {
        "pos": np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32),
        "nor": np.tile(np.array([0, 0, 1], np.float32), (4, 1)),
        "tan": np.tile(np.array([*tangent, 1.0], np.float32), (4, 1)),
        "tris": {0: np.array([[0, 1, 2], [0, 2, 3]], np.uint32)},
    }
    eye = np.array([0.5, -0.8, 2.2])
    view_projection = _perspective(55.0, 1.0, 0.1, 10.0) @ _look_at(eye, (0.1, 0.1, 0.0))
    sun = np.array([-0.1, 0.35, 1.0]) / np.linalg.norm([-0.1, 0.35, 1.0])
    point = np.array([-0.6, 0.5, 1.4])
    vectors = np.zeros((glsl.MAX_LIGHTS, 4), np.float32)
    colours = np.zeros((glsl.MAX_LIGHTS, 4), np.float32)
    vectors[0], colours[0, :3] = (*sun, 0.0), np.array([1.0, 0.9, 0.8]) * 3.0
    vectors[1], colours[1, :3] = (*point, 1.0), np.array([0.7, 0.8, 1.0]) * 100.0
    gain, f0 = 1000.0, 0.04
    params = glsl.pack_params(glsl.table_uniforms(tab), f0, gain, angle, vectors, colours, 2, glsl.XYZ_TO_REC709)
    try:
        positions = renderer.render(arrays, view_projection, (*eye, 1.0), params, which="position")
        shaded = renderer.render(arrays, view_projection, (*eye, 1.0), params)
    finally:
        renderer.release()
    covered = positions[..., 3] > 0.5
    assert covered.mean() > 0.3, "the plane should fill much of the frame"
    assert np.isfinite(shaded).all() and (shaded[..., :3] >= 0).all()
    assert np.all(shaded[~covered, :3] == 0)
    P = positions[covered, :3].astype(np.float64)
    n = np.array([0.0, 0.0, 1.0])
    b0 = np.cross(n, tangent)
    t_r = np.cos(angle) * tangent + np.sin(angle) * b0
    b_r = np.cos(angle) * b0 - np.sin(angle) * tangent
    frame = np.stack([t_r, b_r, n])  # rows: local x, y, z

    def local(d):
        d = d / np.linalg.norm(d, axis=-1, keepdims=True)
        return d @ frame.T

    wv = local(eye - P)
    expected = np.zeros_like(P)
    luminance = np.linalg.inv(glsl.XYZ_TO_REC709)[1]
    out_of_gamut = np.zeros(len(P), dtype=bool)
    for vec, colour in ((vectors[0], colours[0]), (vectors[1], colours[1])):
        if vec[3] > 0.5:
            to_light = vec[:3].astype(np.float64) - P
            falloff = 1.0 / (4 * np.pi * np.sum(to_light**2, axis=-1))
        else:
            to_light = np.broadcast_to(vec[:3].astype(np.float64), P.shape)
            falloff = np.ones(len(P))
        xyz = tab.evaluate(local(to_light), wv) * falloff[:, None]
        rgb = (xyz @ glsl.XYZ_TO_REC709.T) * colour[:3].astype(np.float64)
        out_of_gamut |= rgb.min(axis=-1) < 0
        expected += into_gamut(rgb, luminance)  # each light's term into the gamut
    assert out_of_gamut.any(), "the test view should hold out-of-gamut colours"
    expected = gain * expected
    got = shaded[covered, :3].astype(np.float64)
    # RGB: relative to the pixel's brightest channel (the XYZ → RGB matrix cancels, so a
    # dim channel of a bright pixel carries the bright channels' float32 rounding).
    floor = FLOOR * np.abs(expected).max()
    scale = np.maximum(np.abs(expected).max(axis=-1, keepdims=True), floor)
    rel = np.abs(got - expected) / scale
    print(f"viewport shader end to end: max relative error {rel.max():.2e} over {covered.sum()} pixels, "
          f"peak {expected.max():.3g}")
    assert expected.max() > 0
    assert rel.max() <= 1e-3


def test_viewport_shader_degenerate_inputs_stay_finite(ctx, tables):
    """Zero normals and tangents, a point light on the surface, a sun below it, the
    camera in the plane, absurd gain and power: finite, non-negative pixels."""
    size = 48
    for name in ("paper", "taylor7"):
        renderer = ViewportRenderer(ctx, tables[name], size, size)
        arrays = {
            "pos": np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], np.float32),
            "nor": np.array([[0, 0, 0], [0, 0, 1], [0, 0, 0], [0, 0, 1e-30]], np.float32),
            "tan": np.array([[0, 0, 0, 0], [0, 0, 1, 1], [1, 0, 0, -1], [0, 0, 0, 1]], np.float32),
            "tris": {0: np.array([[0, 1, 2], [0, 2, 3]], np.uint32)},
        }
        vectors = np.zeros((glsl.MAX_LIGHTS, 4), np.float32)
        colours = np.zeros((glsl.MAX_LIGHTS, 4), np.float32)
        vectors[0], colours[0, :3] = (0, 0, 0, 1), 1e30          # point light on the plane
        vectors[1], colours[1, :3] = (0, 0, -1, 0), 1.0          # sun below the horizon
        vectors[2], colours[2, :3] = (0.3, 0.2, 1e-7, 1), 1e20   # grazing point light
        vectors[3], colours[3, :3] = (0, 0, 0, 0), 1.0           # zero direction
        params = glsl.pack_params(glsl.table_uniforms(tables[name]), 0.0, 1e30, 1e4, vectors, colours, 4)
        # rasterise from above; the shader's own view vector is the degenerate one
        view_projection = _perspective(60.0, 1.0, 0.1, 10.0) @ _look_at((0, -1, 2.5), (0, 0, 0))
        try:
            covered = renderer.render(arrays, view_projection, (0, 0, 1, 0), params, which="position")[..., 3] > 0.5
            assert covered.mean() > 0.2
            for view in ((0, -3, 1e-6, 1), (0, 0, 0, 1), (0, 0, 0, 0), (0.5, 0.5, 1e-3, 1)):
                out = renderer.render(arrays, view_projection, view, params)
                assert np.isfinite(out).all() and (out[..., :3] >= 0).all(), (name, view)
        finally:
            renderer.release()
