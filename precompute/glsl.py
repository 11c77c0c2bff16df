"""GLSL of the runtime function: the shader sources and the packing of tables and parameters (no bpy, no GPU).

``shaders/chebdiff_functions.glsl`` holds functions only (ARCHITECTURE.md, GLSL). The
Blender viewport (``chebdiff_addon/shading/viewport.py``) declares around it what this module
lists in GPUShaderCreateInfo terms (:data:`DEFINES`, :data:`TYPEDEF`, :data:`UNIFORM_BUFS`,
:data:`PUSH_CONSTANTS`, :data:`SAMPLERS`, :data:`VERTEX_INPUTS`, :data:`INTERFACE`,
:data:`FRAGMENT_OUTPUTS`) with :data:`VERTEX_MAIN` and :func:`fragment_source`; the
moderngl harness (``benchmarks/glsl_runner.py``, ``tests/glsl_harness.py``) declares the
same lists as plain OpenGL 3.3.

Data: tables travel as one ``sampler2DArray`` (RGBA32F): layer m holds (X, Y, Z,
scales[m]), layer L the per-texel w domain when the tables have one (:func:`table_layers`).
Push constants hold only the view (80 bytes, under Vulkan's guaranteed 128); every other
parameter (L, method, grid, units, F0, strength, orientation in radians, up to
:data:`MAX_LIGHTS` lights, the XYZ → working-space matrix) is one std140 uniform buffer
(:func:`pack_params`). Colour: :data:`XYZ_TO_REC709` is
:data:`.working_space.XYZ_E_TO_REC709` (Bradford E → D65, then IEC 61966-2-1).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .working_space import XYZ_E_TO_REC709

SHADER_DIR = Path(__file__).resolve().parent.parent / "shaders"
FUNCTIONS_PATH = SHADER_DIR / "chebdiff_functions.glsl"

#: Lights the shader loops over (uniform-buffer arrays); the add-on keeps the brightest.
MAX_LIGHTS = 16
#: XYZ (white E) → Linear Rec.709: rgb = XYZ_TO_REC709 @ xyz.
XYZ_TO_REC709 = XYZ_E_TO_REC709

#: Clip-space depth bias (× w) so the preview passes LESS_EQUAL over the same triangles.
DEPTH_BIAS = 2e-6

METHOD_CODES = {"chebyshev": 0, "taylor": 1}


def functions_source() -> str:
    """The GLSL functions file, as shipped (shared by the viewport and the moderngl harness)."""
    return FUNCTIONS_PATH.read_text(encoding="utf-8")


def table_layers(tables) -> np.ndarray:
    """float32 (layers, G, G, 4) texture-array data for a ``precompute.tables.Tables``.

    Layer m < L: RGBA = (X, Y, Z stored values, scales[m]); layer L, only for a
    per-texel domain: RG = (w_lo, w_hi). Row 0 is v = −E (bottom), as in the tables
    and in OpenGL/Blender textures.
    """
    images = np.asarray(tables.images, dtype=np.float32)
    count, height, width, _ = images.shape
    has_domain = tables.method == "chebyshev" and tables.w_range is not None
    layers = np.zeros((count + int(has_domain), height, width, 4), dtype=np.float32)
    layers[:count, ..., :3] = images
    scales = np.asarray(tables.scales, dtype=np.float64)
    if not np.all(np.isfinite(scales)) or np.any(np.abs(scales) > 3.0e38):
        raise ValueError("table scales do not fit float32")
    layers[:count, ..., 3] = scales.astype(np.float32)[:, None, None]
    if has_domain:
        layers[count, ..., :2] = np.asarray(tables.w_range, dtype=np.float32)
    return layers


def table_uniforms(tables, L: int | None = None) -> dict:
    """The functions file's integer/float parameters for a table set (f0 excluded)."""
    grid = tables.grid
    count = tables.count if L is None else max(1, min(int(L), tables.count))
    return {
        "chebdiff_count": int(count),
        "chebdiff_method": METHOD_CODES[tables.method],
        "chebdiff_domain": int(tables.method == "chebyshev" and tables.w_range is not None),
        "chebdiff_grid_n": int(grid.half_count),
        "chebdiff_grid_exponent": float(grid.exponent),
        "chebdiff_grid_extent": float(grid.extent),
        "chebdiff_units": int(tables.units == "physical"),
    }


VERTEX_MAIN = """
void main()
{
  chebdiff_P = pos;
  chebdiff_N = nor;
  chebdiff_T = tan;
  gl_Position = chebdiff_view_projection * vec4(pos, 1.0);
  gl_Position.z -= CHEBDIFF_DEPTH_BIAS * gl_Position.w;
}
"""

FRAGMENT_MAIN = """
void main()
{
  vec3 T, B, N;
  /* B = N × T whatever the bitangent sign, as the node group's light frame does (diffraction_group.py). */
  chebdiff_frame(chebdiff_N, vec4(chebdiff_T.xyz, 1.0), chebdiff_angle, T, B, N);
  vec3 to_view = chebdiff_view.w > 0.5 ? chebdiff_view.xyz - chebdiff_P : chebdiff_view.xyz;
  vec3 wv = chebdiff_local(chebdiff_safe_normalize(to_view), T, B, N);
  vec3 rgb = vec3(0.0);
  for (int i = 0; i < CHEBDIFF_MAX_LIGHTS; ++i) {
    if (i >= chebdiff_light_count) {
      break;
    }
    vec4 light = chebdiff_light_vector[i];
    vec3 to_light = light.w > 0.5 ? light.xyz - chebdiff_P : light.xyz;
    /* irradiance: sun E = strength; point, spot, area E = power / (4π d²) (the colour carries the rest) */
    float falloff = light.w > 0.5 ? 1.0 / (12.566370614359172 * max(dot(to_light, to_light), 1e-12)) : 1.0;
    vec3 wi = chebdiff_local(chebdiff_safe_normalize(to_light), T, B, N);
    vec3 rgb_i = chebdiff_to_working(chebdiff_xyz_to_rgb, falloff * chebdiff_xyz(wi, wv));
    /* each light's term into the gamut, as the node group does; clamped on the way in and per
       step, so no ±Inf meets its opposite (NaN) even for absurd inputs */
    vec3 term = clamp(chebdiff_light_colour[i].rgb * rgb_i, vec3(-CHEBDIFF_MAX_VALUE), vec3(CHEBDIFF_MAX_VALUE));
    rgb = min(rgb + chebdiff_into_gamut(term, chebdiff_luminance), vec3(CHEBDIFF_MAX_VALUE));
  }
  rgb = clamp(chebdiff_strength * rgb, vec3(0.0), vec3(CHEBDIFF_MAX_VALUE));
  chebdiff_colour = vec4(rgb, 1.0);
}
"""


def fragment_source(functions: str | None = None) -> str:
    """Functions file (unchanged) + the viewport's main()."""
    return (functions_source() if functions is None else functions) + FRAGMENT_MAIN


#: The viewport shader's resources, in GPUShaderCreateInfo terms. ``chebdiff_addon.shading.viewport.create_info``
#: turns them into Blender's create info; ``tests/glsl_harness.py`` turns the same lists into
#: plain GLSL declarations to compile and run this exact shader on moderngl.
#: Push constants are kept under Vulkan's guaranteed 128 bytes (here 80); everything
#: else travels in one std140 uniform buffer, ``chebdiff_params`` (:func:`pack_params`),
#: whose fields the functions file reaches through the macros below.
PUSH_CONSTANTS = (
    ("MAT4", "chebdiff_view_projection", 0),
    ("VEC4", "chebdiff_view", 0),  # camera position (w = 1) or direction toward the viewer (w = 0)
)
TYPEDEF = """
struct ChebdiffParams {
  vec4 light_vector[CHEBDIFF_MAX_LIGHTS]; /* xyz position (w = 1) or direction toward a sun (w = 0) */
  vec4 light_colour[CHEBDIFF_MAX_LIGHTS]; /* rgb = colour × power (point) or × strength (sun) */
  vec4 xyz_to_rgb[3];                     /* the columns of the XYZ → working-space matrix */
  ivec4 tables;                           /* L, method, domain, N */
  vec4 grid;                              /* exponent p, extent E, F0, strength */
  ivec4 lights;                           /* light count, units (0 relative, 1 physical), 0, 0 */
  vec4 misc;                              /* orientation angle (radians), luminance weights of the space */
};
"""
UNIFORM_BUFS = ((0, "ChebdiffParams", "chebdiff_params"),)
#: std140 size of ChebdiffParams in 4-byte words.
PARAMS_WORDS = 4 * (2 * MAX_LIGHTS + 3 + 4)
DEFINES = (
    ("CHEBDIFF_MAX_LIGHTS", str(MAX_LIGHTS)),
    ("CHEBDIFF_DEPTH_BIAS", repr(float(DEPTH_BIAS))),
    ("chebdiff_count", "chebdiff_params.tables.x"),
    ("chebdiff_method", "chebdiff_params.tables.y"),
    ("chebdiff_domain", "chebdiff_params.tables.z"),
    ("chebdiff_grid_n", "chebdiff_params.tables.w"),
    ("chebdiff_grid_exponent", "chebdiff_params.grid.x"),
    ("chebdiff_grid_extent", "chebdiff_params.grid.y"),
    ("chebdiff_f0", "chebdiff_params.grid.z"),
    ("chebdiff_strength", "chebdiff_params.grid.w"),
    ("chebdiff_light_count", "chebdiff_params.lights.x"),
    ("chebdiff_units", "chebdiff_params.lights.y"),
    ("chebdiff_angle", "chebdiff_params.misc.x"),
    ("chebdiff_luminance", "chebdiff_params.misc.yzw"),
    ("chebdiff_light_vector", "chebdiff_params.light_vector"),
    ("chebdiff_light_colour", "chebdiff_params.light_colour"),
    ("chebdiff_xyz_to_rgb", "mat3(chebdiff_params.xyz_to_rgb[0].xyz, chebdiff_params.xyz_to_rgb[1].xyz, "
                            "chebdiff_params.xyz_to_rgb[2].xyz)"),
)
SAMPLERS = ((0, "FLOAT_2D_ARRAY", "chebdiff_tables"),)
VERTEX_INPUTS = ((0, "VEC3", "pos"), (1, "VEC3", "nor"), (2, "VEC4", "tan"))
INTERFACE = ("chebdiff_viewport_iface", (("smooth", "VEC3", "chebdiff_P"), ("smooth", "VEC3", "chebdiff_N"),
                                         ("smooth", "VEC4", "chebdiff_T")))
FRAGMENT_OUTPUTS = ((0, "VEC4", "chebdiff_colour"),)


def pack_params(tables_uniforms: dict, f0: float, strength: float, angle: float,
                light_vectors: np.ndarray, light_colours: np.ndarray, light_count: int,
                matrix=XYZ_TO_REC709) -> np.ndarray:
    """The ``ChebdiffParams`` uniform buffer (std140) as float32 words (ints bit-cast).

    The luminance weights of the gamut map are the Y row of ``matrix``'s inverse.
    """
    words = np.zeros(PARAMS_WORDS, dtype=np.float32)
    ints = words.view(np.int32)
    k = 0
    words[k:k + 4 * MAX_LIGHTS] = np.asarray(light_vectors, np.float32).reshape(-1)[:4 * MAX_LIGHTS]
    k += 4 * MAX_LIGHTS
    words[k:k + 4 * MAX_LIGHTS] = np.asarray(light_colours, np.float32).reshape(-1)[:4 * MAX_LIGHTS]
    k += 4 * MAX_LIGHTS
    columns = np.zeros((3, 4), np.float32)
    columns[:, :3] = np.asarray(matrix, dtype=np.float64).T  # column j = M[:, j]
    words[k:k + 12] = columns.ravel()
    k += 12
    u = tables_uniforms
    ints[k:k + 4] = (u["chebdiff_count"], u["chebdiff_method"], u["chebdiff_domain"], u["chebdiff_grid_n"])
    k += 4
    words[k:k + 4] = (u["chebdiff_grid_exponent"], u["chebdiff_grid_extent"], f0, strength)
    k += 4
    ints[k:k + 2] = (int(light_count), u["chebdiff_units"])
    k += 4
    words[k] = angle
    words[k + 1:k + 4] = np.linalg.inv(np.asarray(matrix, dtype=np.float64))[1]
    return words
