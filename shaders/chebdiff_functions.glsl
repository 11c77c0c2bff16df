/* chebdiff_functions.glsl: the runtime function of docs/ARCHITECTURE.md in GLSL.
 *
 * One source file, used unchanged by Blender's `gpu` module (chebdiff_addon/viewport.py)
 * and by the OpenGL test harness (tests/glsl_harness.py). It has no #version line, no
 * declarations of uniforms or samplers and no main(): the host declares the resources
 * listed below (Blender through GPUShaderCreateInfo, the harness as plain uniforms) and
 * appends its own main(). Plain GLSL 3.30 core / 4.x; nothing driver-specific.
 *
 * Resources the host must declare (names are part of the contract):
 *
 *   sampler2DArray chebdiff_tables   the tables, one layer per table, RGBA32F, no mipmaps,
 *                                    CLAMP_TO_EDGE (filtering: see CHEBDIFF_HARDWARE_FILTER)
 *       layer m, m = 0…L−1:  RGBA = (X, Y, Z stored values in [−1, 1], scales[m])
 *                            (the per-table scale rides in alpha, constant over the layer,
 *                            so no uniform array is needed and it arrives with the same
 *                            fetches: the bilinear blend of a constant is that constant to
 *                            1 ulp; it is float32 like any uniform would be)
 *       last layer (only when chebdiff_domain == 1):  RG = (w_lo, w_hi) per texel
 *                            (the last one whatever L is used, so L can be lowered at run time)
 *       texel (i, j) of a layer = Tables.images[m, j, i]: row j = 0 is v = −E (bottom)
 *   int   chebdiff_count          L, the number of tables used (1…number of table layers)
 *   int   chebdiff_method         0 = Chebyshev (Method M), 1 = Taylor (Method B)
 *   int   chebdiff_domain         0 = paper [−2, 0]; 1 = per-texel (w_lo, w_hi) in the last layer
 *   int   chebdiff_grid_n         N: 2N+1 texels per axis
 *   float chebdiff_grid_exponent  p (5 for the paper's grid)
 *   float chebdiff_grid_extent    E (2 unless the grid is cropped)
 *   float chebdiff_f0             Schlick F0 (0.04)
 *   int   chebdiff_units          0 = relative units (the paper's), 1 = physical tables (docs/MODEL.md §7)
 *
 * Entry points:
 *   vec3 chebdiff_xyz(vec3 wi, vec3 wv)  XYZ = K · max(Σ, 0) for one light, ωi and ωv
 *                                        unit vectors in the local frame (+z the normal)
 *   vec3 chebdiff_to_working(mat3 xyz_to_rgb, vec3 xyz)  the working-space conversion
 *   vec3 chebdiff_into_gamut(vec3 rgb, vec3 luminance)  no negative light (working_space.into_gamut)
 *   vec3 chebdiff_local(vec3 d, vec3 T, vec3 B, vec3 N)  world direction → local frame
 *   void chebdiff_frame(...)             a safe orthonormal (T, B, N) from mesh attributes
 *   vec3 chebdiff_safe_normalize(vec3)   normalize that returns 0 for a zero/NaN vector
 * The host multiplies by light colour × strength and gain (RU) before or after converting.
 *
 * Filtering. By default the bilinear filter is done in the shader with four texelFetch
 * per table, in float32 arithmetic, exactly as texgrid.bilinear_lookup does; the sampler's
 * own filter mode does not matter then (the Blender viewport uses this path). Hardware
 * filtering (#define CHEBDIFF_HARDWARE_FILTER before this file, sampler GL_LINEAR) is one
 * fetch per table, but many GPUs compute the bilinear weights in fixed point (NVIDIA
 * documents 8 fractional bits). Emulating 8-bit weights in the evaluator on the test
 * tables gives up to 7e-3 relative error (p99 1.7e-3 on a 101² grid, 4e-4 on 501²) near
 * the sharp diffraction lobes, above the 1e-3 target. Mesa llvmpipe filters RGBA32F
 * with float weights (measured weight error 9e-8 by tests/test_glsl.py), so there both
 * paths agree with the evaluator to ~4e-5.
 *
 * Texel coordinates. The continuous coordinate x ∈ [0, 2N] is never formed in one float:
 * its integer part and fraction are split exactly (chebdiff_axis), near the grid's edge
 * from the distance to the edge, so the bilinear weights keep float32's relative
 * precision everywhere (ulp(2N) would otherwise be ~1e-5 texel).
 *
 * No NaN or Inf for any input: below the horizon (n·ω ≤ 0) and for non-finite inputs the
 * result is 0; denominators are floored at ε = 1e-4 (geometry.GRAZING_EPS) as in the
 * evaluator; pow() only sees non-negative bases with a positive exponent; the domain
 * width is floored at 1e-12; the result is clamped to [0, CHEBDIFF_MAX_VALUE].
 *
 * float32 limits. Everything runs in float32 (a GPU has no fast float64).
 *   - K ≤ 625 · 4 / (ε² · ε²) ≈ 2.5e19, so K · Σ stays finite (< 3.4e38) while
 *     |Σ| < 1e19; tables' scales (≤ 1e38) and gain × light strength are the caller's.
 *   - Method M: |T_m(x)| ≤ 1, so the recurrence is stable; the sum is accurate to about
 *     1e-7 · Σ_m scales[m] · |c_m|, i.e. ~1e-6 of the peak for L ≤ 8.
 *   - Method B: the basis (w/2)^p ≤ 1 keeps every term below scales[p]·|b_p|. Measured
 *     scales for L = 67: Sunbeam sample (0.44 µm high) 3e-36 … 1.3, finger field (0.3 µm)
 *     2e-31 … 11, the Sunbeam rescaled to 2 µm 0.3 … 1e10, all inside float32 (scales
 *     below 1.2e-38 flush to 0, harmless since their terms are that small; above 3.4e38
 *     viewport.table_layers refuses the tables). What float32 really limits is
 *     cancellation: the sum keeps about 7.2 − digits_lost decimal digits
 *     (Tables.meta["digits_lost"], at w = −2: 0.7 for the Sunbeam, 2.3 for the finger
 *     field, 2.2 at 2 µm), so tables with digits_lost above ~4 cannot reach 1e-3 in float32
 *     at large |w| whatever L is: Method B is for shallow fields (small k|w|h).
 */

#ifndef CHEBDIFF_FUNCTIONS_GLSL
#define CHEBDIFF_FUNCTIONS_GLSL

#define CHEBDIFF_EPS 1e-4
#define CHEBDIFF_MAX_VALUE 1e30

/* 1 for finite x, 0 for NaN and ±Inf (written without isnan/isinf, which some
 * drivers fold away under fast-math). */
bool chebdiff_finite(float x)
{
  return abs(x) <= 3.0e38;
}

bool chebdiff_finite3(vec3 v)
{
  return chebdiff_finite(v.x) && chebdiff_finite(v.y) && chebdiff_finite(v.z);
}

vec3 chebdiff_safe_normalize(vec3 v)
{
  float len2 = dot(v, v);
  if (!(len2 > 1e-30) || !chebdiff_finite(len2)) {
    return vec3(0.0);
  }
  return v * inversesqrt(len2);
}

/* A right-handed orthonormal frame from an interpolated normal and a tangent (xyz) with
 * its bitangent sign (w), as mesh.calc_tangents gives them, rotated by `angle` (radians,
 * counter-clockwise about N: T' = cos·T + sin·B). A missing or parallel tangent falls back
 * to any vector perpendicular to N. */
void chebdiff_frame(vec3 normal, vec4 tangent, float angle, out vec3 T, out vec3 B, out vec3 N)
{
  N = chebdiff_safe_normalize(normal);
  if (dot(N, N) == 0.0) {
    N = vec3(0.0, 0.0, 1.0);
  }
  vec3 t = tangent.xyz - N * dot(N, tangent.xyz);
  T = chebdiff_safe_normalize(t);
  if (dot(T, T) == 0.0) {
    vec3 a = abs(N.x) < 0.9 ? vec3(1.0, 0.0, 0.0) : vec3(0.0, 1.0, 0.0);
    T = normalize(a - N * dot(N, a));
  }
  float handed = tangent.w < 0.0 ? -1.0 : 1.0;
  B = handed * cross(N, T);
  float c = cos(angle);
  float s = sin(angle);
  vec3 t2 = c * T + s * B;
  B = -s * T + c * B;
  T = t2;
}

vec3 chebdiff_local(vec3 d, vec3 T, vec3 B, vec3 N)
{
  return vec3(dot(d, T), dot(d, B), dot(d, N));
}

/* (u, v, w) = −(ωi + ωv). */
vec3 chebdiff_uvw(vec3 wi, vec3 wv)
{
  return -(wi + wv);
}

/* K = ratio · ((u²+v²+w²)/2)² / (max(n·ωi, ε) max(n·ωv, ε) max(w², ε²)) · n·ωi, ratio = (F/F0)²
 * (relative units) or F (physical tables), 0 where n·ωi ≤ 0 or n·ωv ≤ 0 (geometry.shading_factor). */
float chebdiff_factor(vec3 wi, vec3 wv, float f0, int units)
{
  float n_wi = wi.z;
  float n_wv = wv.z;
  if (!(n_wi > 0.0 && n_wv > 0.0)) {
    return 0.0;
  }
  vec3 h = chebdiff_uvw(wi, wv);
  float len2 = dot(h, h);
  float cos_d = clamp(sqrt(max(len2, 0.0)) * 0.5, 0.0, 1.0);
  float a = 1.0 - cos_d;
  float a2 = a * a;
  float f0c = max(f0, 1e-6);
  float fresnel = f0c + (1.0 - f0c) * (a2 * a2 * a);
  float ratio = units == 1 ? fresnel : (fresnel / f0c) * (fresnel / f0c);
  float half_len2 = 0.5 * len2;
  float denom = max(n_wi, CHEBDIFF_EPS) * max(n_wv, CHEBDIFF_EPS) *
                max(h.z * h.z, CHEBDIFF_EPS * CHEBDIFF_EPS);
  return ratio * (half_len2 * half_len2) / denom * n_wi;
}

/* Texel position of lookup coordinate u along one axis: the continuous coordinate
 * x = s·(2N+1) − 0.5 of texgrid.TexelGrid.texture_coordinate, i.e.
 * N + N sign(u) (min(|u|, E)/E)^(1/p) ∈ [0, 2N], returned as the lower texel index
 * i0 ∈ [0, 2N] and the bilinear weight f ∈ [0, 1) of texel i0 + 1.
 * float32 care: x itself would carry an absolute error of ulp(2N) ≈ 1e-5 texel; the
 * integer part and the fraction are therefore formed from the offset a = N·r^(1/p)
 * (exact split), and near the edge (1 − r < 0.05) from the distance to the edge,
 * N·(1 − r^(1/p)) = −N·expm1(log1p(−d)/p) with d = (E − |u|)/E by short series, so
 * that the last texels keep full relative precision (the reachable domain's
 * interval changes by three orders of magnitude between the edge texel and the next). */
void chebdiff_axis(float u, out int i0, out float f)
{
  int n = max(chebdiff_grid_n, 1);
  float nf = float(n);
  float extent = max(chebdiff_grid_extent, 1e-6);
  float p = max(chebdiff_grid_exponent, 1e-3);
  float au = min(abs(u), extent);
  float d = (extent - au) / extent; /* 1 − r */
  float a_int;
  float a_frac;
  if (d < 0.05) {
    float y = -(d + d * d * (0.5 + d * (1.0 / 3.0 + d * (0.25 + d * (0.2 + d / 6.0))))) / p;
    float g = -y * (1.0 + y * (0.5 + y * (1.0 / 6.0 + y * (1.0 / 24.0 + y / 120.0))));
    float e = nf * g; /* texels from the edge */
    float ce = ceil(e);
    a_int = nf - ce;
    a_frac = ce - e;
  }
  else {
    float r = au / extent;
    float a = r > 0.0 ? nf * pow(r, 1.0 / p) : 0.0;
    a_int = floor(a);
    a_frac = a - a_int;
  }
  if (u >= 0.0) {
    i0 = n + int(a_int);
    f = a_frac;
  }
  else if (a_frac > 0.0) {
    i0 = n - int(a_int) - 1;
    f = 1.0 - a_frac;
  }
  else {
    i0 = n - int(a_int);
    f = 0.0;
  }
  i0 = clamp(i0, 0, 2 * n);
  f = clamp(f, 0.0, 1.0);
}

#ifdef CHEBDIFF_HARDWARE_FILTER
/* One hardware-filtered lookup (GL_LINEAR sampler). */
vec4 chebdiff_lookup(ivec2 i0, vec2 f, int layer)
{
  float size = float(2 * chebdiff_grid_n + 1);
  vec2 xy = vec2(i0) + f;
  return texture(chebdiff_tables, vec3((xy + 0.5) / size, float(layer)));
}
#else
/* Bilinear filter in float32 from four texelFetch, clamp to edge (texgrid.bilinear_lookup). */
vec4 chebdiff_lookup(ivec2 i0, vec2 f, int layer)
{
  int last = 2 * chebdiff_grid_n;
  ivec2 i1 = min(i0 + ivec2(1), ivec2(last));
  vec4 a = texelFetch(chebdiff_tables, ivec3(i0.x, i0.y, layer), 0);
  vec4 b = texelFetch(chebdiff_tables, ivec3(i1.x, i0.y, layer), 0);
  vec4 c = texelFetch(chebdiff_tables, ivec3(i0.x, i1.y, layer), 0);
  vec4 d = texelFetch(chebdiff_tables, ivec3(i1.x, i1.y, layer), 0);
  vec4 bottom = a * (1.0 - f.x) + b * f.x;
  vec4 top = c * (1.0 - f.x) + d * f.x;
  return bottom * (1.0 - f.y) + top * f.y;
}
#endif

/* The unclamped table sum Σ_m scales[m] · table_m(u, v) · basis_m(w): Tables.series. */
vec3 chebdiff_series(vec3 uvw)
{
  ivec2 i0;
  vec2 f;
  chebdiff_axis(uvw.x, i0.x, f.x);
  chebdiff_axis(uvw.y, i0.y, f.y);
  int layers = textureSize(chebdiff_tables, 0).z;
  int count = clamp(chebdiff_count, 0, layers - (chebdiff_domain != 0 ? 1 : 0));
  vec3 total = vec3(0.0);
  if (chebdiff_method == 0) {
    float w_lo = -2.0;
    float w_hi = 0.0;
    if (chebdiff_domain != 0) {
      vec2 bounds = chebdiff_lookup(i0, f, layers - 1).xy; /* the last layer */
      w_lo = bounds.x;
      w_hi = bounds.y;
    }
    float x = clamp(2.0 * (uvw.z - w_lo) / max(w_hi - w_lo, 1e-12) - 1.0, -1.0, 1.0);
    float t_prev = 1.0; /* T_{m−1} */
    float t_cur = x;    /* T_m, after the first step */
    for (int m = 0; m < count; ++m) {
      float basis;
      if (m == 0) {
        basis = 1.0;
      }
      else if (m == 1) {
        basis = x;
      }
      else {
        float t_next = 2.0 * x * t_cur - t_prev;
        t_prev = t_cur;
        t_cur = t_next;
        basis = t_next;
      }
      vec4 c = chebdiff_lookup(i0, f, m); /* rgb = stored (X, Y, Z), a = scales[m] */
      total += (c.a * basis) * c.rgb;
    }
  }
  else {
    float z = clamp(0.5 * uvw.z, -1.0, 1.0);
    float power = 1.0; /* (w/2)^p */
    for (int p = 0; p < count; ++p) {
      vec4 b = chebdiff_lookup(i0, f, p); /* rgb = stored (X, Y, Z), a = scales[p] */
      total += (b.a * power) * b.rgb;
      power *= z;
    }
  }
  return total;
}

/* XYZ for one light: K · max(Σ, 0), finite and non-negative for every input. */
vec3 chebdiff_xyz(vec3 wi, vec3 wv)
{
  if (!chebdiff_finite3(wi) || !chebdiff_finite3(wv)) {
    return vec3(0.0);
  }
  float k = chebdiff_factor(wi, wv, chebdiff_f0, chebdiff_units);
  if (!(k > 0.0)) {
    return vec3(0.0);
  }
  vec3 xyz = k * max(chebdiff_series(chebdiff_uvw(wi, wv)), vec3(0.0));
  return clamp(xyz, vec3(0.0), vec3(CHEBDIFF_MAX_VALUE));
}

/* XYZ → working-space RGB (Linear Rec.709: colour-science XYZ_to_RGB(…, 'sRGB',
 * illuminant E, Bradford)); column-major like every GLSL mat3: rgb = M * xyz. Not clamped:
 * saturated colours give negative channels, the host decides. */
vec3 chebdiff_to_working(mat3 xyz_to_rgb, vec3 xyz)
{
  vec3 rgb = xyz_to_rgb * xyz;
  return clamp(rgb, vec3(-CHEBDIFF_MAX_VALUE), vec3(CHEBDIFF_MAX_VALUE));
}

/* Into the working space's gamut, luminance kept: Y + s (rgb − Y), s = Y / (Y − min(rgb, 0)) ≤ 1,
 * Y = max(luminance · rgb, 0); then ≥ 0 (precompute.working_space.into_gamut). */
vec3 chebdiff_into_gamut(vec3 rgb, vec3 luminance)
{
  float y = max(dot(luminance, rgb), 0.0);
  float lowest = min(min(min(rgb.r, rgb.g), rgb.b), 0.0);
  float s = clamp(y / max(y - lowest, 1e-30), 0.0, 1.0);
  return max(vec3(y) + s * (rgb - vec3(y)), vec3(0.0));
}

#endif /* CHEBDIFF_FUNCTIONS_GLSL */
