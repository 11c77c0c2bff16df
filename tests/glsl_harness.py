"""Run shaders/chebdiff_functions.glsl on real OpenGL (moderngl, headless EGL).

The harness adds only its own declarations (the uniforms and sampler the functions
file expects, two float32 input textures holding ωi and ωv per pixel, and main()) to
the unchanged functions file, renders a full-screen triangle into an RGBA32F
framebuffer and reads the pixels back. Used by tests/test_glsl.py and
benchmarks/glsl_speed.py. Table layers are packed by chebdiff_addon/viewport.py's
:func:`table_layers`, the same code the Blender viewport uses.
"""
from __future__ import annotations

import atexit
import importlib.util
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FUNCTIONS_PATH = ROOT / "shaders" / "chebdiff_functions.glsl"
VIEWPORT_PATH = ROOT / "chebdiff_addon" / "viewport.py"


def load_viewport_module():
    """chebdiff_addon/viewport.py loaded by path (without importing the add-on package)."""
    if "bpy" not in sys.modules and not os.environ.get("BLENDER_USER_RESOURCES"):
        # viewport.py imports bpy; never let that touch a real user's Blender configuration
        folder = tempfile.mkdtemp(prefix="chebdiff-glsl-blender-user-")
        os.environ["BLENDER_USER_RESOURCES"] = folder
        atexit.register(shutil.rmtree, folder, True)
    name = "_chebdiff_viewport_under_test"
    module = sys.modules.get(name)
    if module is None:
        spec = importlib.util.spec_from_file_location(name, VIEWPORT_PATH)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return module


def functions_source() -> str:
    return FUNCTIONS_PATH.read_text(encoding="utf-8")


def create_context():
    """A standalone OpenGL ≥ 3.3 context through EGL (llvmpipe here). Raises on failure."""
    import moderngl

    return moderngl.create_standalone_context(backend="egl", require=330)


VERTEX_SHADER = """
#version 330 core
void main()
{
  vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
  gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
"""

HARNESS_DECLARATIONS = """
#version 330 core
{defines}
uniform sampler2DArray chebdiff_tables;
uniform int chebdiff_count;
uniform int chebdiff_method;
uniform int chebdiff_domain;
uniform int chebdiff_grid_n;
uniform float chebdiff_grid_exponent;
uniform float chebdiff_grid_extent;
uniform float chebdiff_f0;
"""

HARNESS_MAIN = """
uniform sampler2D harness_wi;
uniform sampler2D harness_wv;
uniform mat3 harness_xyz_to_rgb;
uniform float harness_gain;
out vec4 harness_out;
void main()
{
  ivec2 p = ivec2(gl_FragCoord.xy);
  vec3 wi = texelFetch(harness_wi, p, 0).xyz;
  vec3 wv = texelFetch(harness_wv, p, 0).xyz;
  vec3 xyz = harness_gain * chebdiff_xyz(wi, wv);
  harness_out = vec4(chebdiff_to_working(harness_xyz_to_rgb, xyz), 1.0);
}
"""


def fragment_source(hardware_filter: bool = False) -> str:
    defines = "#define CHEBDIFF_HARDWARE_FILTER 1" if hardware_filter else ""
    return HARNESS_DECLARATIONS.format(defines=defines) + functions_source() + HARNESS_MAIN


class GlslEvaluator:
    """The GLSL runtime function for one table set, evaluated per pixel on the GPU."""

    def __init__(self, ctx, tables, hardware_filter: bool = False, f0: float = 0.04):
        import moderngl

        self.ctx = ctx
        self.tables = tables
        self.viewport = load_viewport_module()
        self.program = ctx.program(vertex_shader=VERTEX_SHADER, fragment_shader=fragment_source(hardware_filter))
        layers = self.viewport.table_layers(tables)
        count, height, width, _ = layers.shape
        self.texture = ctx.texture_array((width, height, count), 4, data=np.ascontiguousarray(layers).tobytes(),
                                         dtype="f4")
        flt = moderngl.LINEAR if hardware_filter else moderngl.NEAREST
        self.texture.filter = (flt, flt)
        self.texture.repeat_x = False
        self.texture.repeat_y = False
        self.layers = layers
        self.nbytes = layers.nbytes
        uniforms = self.viewport.table_uniforms(tables)
        uniforms.update(chebdiff_f0=float(f0), chebdiff_tables=0, harness_wi=1, harness_wv=2)
        for name, value in uniforms.items():
            self._set(name, value)
        self.vao = ctx.vertex_array(self.program, [])
        self._size = None

    def _set(self, name, value):
        if name in self.program:  # the compiler may drop unused uniforms
            self.program[name].value = value

    def _targets(self, width: int, height: int):
        if self._size != (width, height):
            self.release_targets()
            self.colour = self.ctx.texture((width, height), 4, dtype="f4")
            self.fbo = self.ctx.framebuffer(color_attachments=[self.colour])
            self.wi_tex = self.ctx.texture((width, height), 4, dtype="f4")
            self.wv_tex = self.ctx.texture((width, height), 4, dtype="f4")
            for tex in (self.wi_tex, self.wv_tex):
                import moderngl

                tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._size = (width, height)

    def release_targets(self):
        if self._size is not None:
            for obj in (self.fbo, self.colour, self.wi_tex, self.wv_tex):
                obj.release()
            self._size = None

    def set_inputs(self, wi: np.ndarray, wv: np.ndarray):
        """ωi, ωv of shape (H, W, 3): pixel (row, col) = (gl_FragCoord.y, gl_FragCoord.x)."""
        wi = np.asarray(wi, dtype=np.float32)
        wv = np.asarray(wv, dtype=np.float32)
        height, width = wi.shape[:2]
        self._targets(width, height)
        for tex, data in ((self.wi_tex, wi), (self.wv_tex, wv)):
            rgba = np.zeros((height, width, 4), dtype=np.float32)
            rgba[..., :3] = data
            tex.write(rgba.tobytes())

    def set_params(self, L: int | None = None, gain: float = 1.0, matrix: np.ndarray | None = None):
        L = self.tables.count if L is None else int(L)
        if not 1 <= L <= self.tables.count:
            raise ValueError(f"L must be within 1…{self.tables.count}")
        self._set("chebdiff_count", L)
        self._set("harness_gain", float(gain))
        m = np.eye(3) if matrix is None else np.asarray(matrix, dtype=np.float64)
        # GLSL mat3 is column-major: the columns of M, one after another.
        if "harness_xyz_to_rgb" in self.program:
            self.program["harness_xyz_to_rgb"].write(np.ascontiguousarray(m.T, dtype=np.float32).tobytes())

    def draw(self):
        self.fbo.use()
        self.ctx.viewport = (0, 0) + self._size
        self.texture.use(0)
        self.wi_tex.use(1)
        self.wv_tex.use(2)
        self.vao.render(mode=self.ctx.TRIANGLES if hasattr(self.ctx, "TRIANGLES") else 4, vertices=3)

    def read(self) -> np.ndarray:
        width, height = self._size
        data = self.fbo.read(components=4, dtype="f4")
        return np.frombuffer(data, dtype=np.float32).reshape(height, width, 4)[..., :3].copy()

    def evaluate(self, wi, wv, L=None, gain=1.0, matrix=None) -> np.ndarray:
        """RGB = matrix · gain · XYZ per pixel, float32 (H, W, 3)."""
        self.set_inputs(wi, wv)
        self.set_params(L, gain, matrix)
        self.draw()
        return self.read()

    def release(self):
        self.release_targets()
        self.vao.release()
        self.texture.release()
        self.program.release()


# ---------------------------------------------------------------------------
# The Blender viewport shader itself (chebdiff_addon/viewport.py), declared the way
# Blender's OpenGL backend declares a GPUShaderCreateInfo: defines, typedef source,
# the std140 uniform buffer, push constants as uniforms, sampler, stage interface.
# ---------------------------------------------------------------------------

GLSL_TYPES = {"MAT4": "mat4", "MAT3": "mat3", "VEC4": "vec4", "VEC3": "vec3", "VEC2": "vec2",
              "FLOAT": "float", "INT": "int", "IVEC4": "ivec4", "FLOAT_2D_ARRAY": "sampler2DArray"}


def viewport_sources(fragment_main: str | None = None) -> tuple[str, str]:
    """(vertex, fragment) GLSL of the viewport shader from viewport.py's resource lists."""
    vp = load_viewport_module()
    head = ["#version 330 core"]
    head += [f"#define {name} {value}" for name, value in vp.DEFINES]
    head.append(vp.TYPEDEF)
    head += [f"layout(std140) uniform _{name} {{ {type_name} {name}; }};" for _, type_name, name in vp.UNIFORM_BUFS]
    for kind, name, size in vp.PUSH_CONSTANTS:
        head.append(f"uniform {GLSL_TYPES[kind]} {name}{f'[{size}]' if size else ''};")
    head += [f"uniform {GLSL_TYPES[kind]} {name};" for _, kind, name in vp.SAMPLERS]
    head = "\n".join(head) + "\n"
    iface = vp.INTERFACE[1]
    vert = head + "".join(f"layout(location = {slot}) in {GLSL_TYPES[kind]} {name};\n"
                          for slot, kind, name in vp.VERTEX_INPUTS)
    vert += "".join(f"{q} out {GLSL_TYPES[kind]} {name};\n" for q, kind, name in iface) + vp.VERTEX_MAIN
    frag = head + "".join(f"{q} in {GLSL_TYPES[kind]} {name};\n" for q, kind, name in iface)
    frag += "".join(f"layout(location = {slot}) out {GLSL_TYPES[kind]} {name};\n"
                    for slot, kind, name in vp.FRAGMENT_OUTPUTS)
    if fragment_main is None:
        frag += vp.fragment_source()
    else:
        frag += vp.functions_source() + fragment_main
    return vert, frag


POSITION_MAIN = """
void main() { chebdiff_colour = vec4(chebdiff_P, 1.0); }
"""


class ViewportRenderer:
    """Draws triangles with the viewport shader into an RGBA32F target (no depth test)."""

    def __init__(self, ctx, tables, width: int, height: int):
        import moderngl

        self.ctx = ctx
        self.vp = load_viewport_module()
        self.tables = tables
        self.programs = {}
        for key, main in (("shade", None), ("position", POSITION_MAIN)):
            vert, frag = viewport_sources(main)
            self.programs[key] = ctx.program(vertex_shader=vert, fragment_shader=frag)
        layers = self.vp.table_layers(tables)
        count, h, w, _ = layers.shape
        self.texture = ctx.texture_array((w, h, count), 4, data=layers.tobytes(), dtype="f4")
        self.texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.colour = ctx.texture((width, height), 4, dtype="f4")
        self.fbo = ctx.framebuffer(color_attachments=[self.colour])
        self.size = (width, height)
        self._objects = []

    def render(self, arrays: dict, view_projection: np.ndarray, view: tuple, params: np.ndarray, which="shade"):
        prog = self.programs[which]
        tris = np.concatenate([t for t in arrays["tris"].values()]).astype(np.uint32)
        vbo = self.ctx.buffer(np.hstack([arrays["pos"], arrays["nor"], arrays["tan"]]).astype(np.float32).tobytes())
        ibo = self.ctx.buffer(tris.tobytes())
        names = [n for n in ("pos", "nor", "tan") if n in prog]
        fmt = " ".join({"pos": "3f", "nor": "3f", "tan": "4f"}[n] if n in names else
                       {"pos": "3x4", "nor": "3x4", "tan": "4x4"}[n] for n in ("pos", "nor", "tan"))
        vao = self.ctx.vertex_array(prog, [(vbo, fmt, *names)], index_buffer=ibo)
        ubo = self.ctx.buffer(np.asarray(params, np.float32).tobytes())
        if "_chebdiff_params" in prog:
            prog["_chebdiff_params"].binding = 0
        ubo.bind_to_uniform_block(0)
        prog["chebdiff_view_projection"].write(np.asarray(view_projection, np.float32).T.tobytes())
        if "chebdiff_view" in prog:
            prog["chebdiff_view"].value = tuple(float(x) for x in view)
        if "chebdiff_tables" in prog:
            prog["chebdiff_tables"].value = 0
        self.texture.use(0)
        self.fbo.use()
        self.ctx.viewport = (0, 0) + self.size
        self.fbo.clear(0.0, 0.0, 0.0, 0.0)
        vao.render(self.ctx.TRIANGLES if hasattr(self.ctx, "TRIANGLES") else 4)
        self.ctx.finish()
        out = np.frombuffer(self.fbo.read(components=4, dtype="f4"), np.float32)
        for obj in (vao, ubo, ibo, vbo):
            obj.release()
        return out.reshape(self.size[1], self.size[0], 4).copy()

    def release(self):
        for obj in (*self.programs.values(), self.texture, self.fbo, self.colour):
            obj.release()
