/* chebdiff.h: what the diffraction term's OSL shaders share.
 *
 * The shaders in this folder compute, in Cycles with Open Shading Language, the function
 * the node path builds from Math nodes (chebdiff_addon/shading/diffraction_group.py,
 * light_groups.py, table_lookup.py): docs/MODEL.md §6, with precompute.tables.Tables.evaluate
 * and precompute.light_sampling as its specification. The table images stay Image Texture
 * nodes between the shaders (OSL cannot read an image packed in a .blend), so each shader
 * ends where a lookup must happen and the next begins with its result.
 *
 * The add-on inlines this file where a shader includes it, so the internal text stored in
 * a .blend compiles on a Blender without chebdiff.
 */

#ifndef CHEBDIFF_H
#define CHEBDIFF_H

/* The clamp of n·ωi, n·ωv and w² (geometry.GRAZING_EPS). */
#define CHEBDIFF_EPS 1e-4
/* Scale of the shading position hashed into a light sample's random numbers. */
#define CHEBDIFF_JITTER_SCALE 1.0e4
/* Distance of a sun's and the world's shadow-ray target. */
#define CHEBDIFF_FAR 1.0e6
/* The largest luminance throughput of one BRDF draw (diffraction_group.MAX_THROUGHPUT). */
#define CHEBDIFF_MAX_THROUGHPUT 4.0

/* A uniform number in [0, 1): a hash of the shading position (new at every render sample,
 * as the position moves inside the pixel) and of a seed that tells draws apart. */
float chebdiff_random(float seed)
{
    return noise("hash", P * CHEBDIFF_JITTER_SCALE, seed);
}

vector chebdiff_local(vector d, vector T, vector B, vector Nn)
{
    return vector(dot(d, T), dot(d, B), dot(d, Nn));
}

vector chebdiff_world(vector d, vector T, vector B, vector Nn)
{
    return d[0] * T + d[1] * B + d[2] * Nn;
}

/* Blender's XYZ Euler rotation (the Vector Rotate node's EULER_XYZ): X, then Y, then Z. */
vector chebdiff_rotate(vector v, vector euler)
{
    float cx = cos(euler[0]), sx = sin(euler[0]);
    float cy = cos(euler[1]), sy = sin(euler[1]);
    float cz = cos(euler[2]), sz = sin(euler[2]);
    vector a = vector(v[0], cx * v[1] - sx * v[2], sx * v[1] + cx * v[2]);
    vector b = vector(cy * a[0] + sy * a[2], a[1], -sy * a[0] + cy * a[2]);
    return vector(cz * b[0] - sz * b[1], sz * b[0] + cz * b[1], b[2]);
}

/* The inverse rotation: Z, then Y, then X backwards. */
vector chebdiff_unrotate(vector v, vector euler)
{
    float cx = cos(euler[0]), sx = sin(euler[0]);
    float cy = cos(euler[1]), sy = sin(euler[1]);
    float cz = cos(euler[2]), sz = sin(euler[2]);
    vector a = vector(cz * v[0] + sz * v[1], -sz * v[0] + cz * v[1], v[2]);
    vector b = vector(cy * a[0] - sy * a[2], a[1], sy * a[0] + cy * a[2]);
    return vector(b[0], cx * b[1] + sx * b[2], -sx * b[1] + cx * b[2]);
}

/* (x, y) on the unit disk from (a, b) on [−1, 1]² by the concentric map. */
void chebdiff_concentric(float a, float b, output float x, output float y)
{
    float radius, angle;
    if (abs(a) > abs(b)) {
        radius = a;
        angle = (b / (a == 0.0 ? 1.0 : a)) * M_PI / 4.0;
    }
    else {
        radius = b;
        angle = M_PI / 2.0 - (a / (b == 0.0 ? 1.0 : b)) * M_PI / 4.0;
    }
    x = radius * cos(angle);
    y = radius * sin(angle);
}

/* The texel grid (texgrid.TexelGrid): N, the exponent p and the extent E. */
float chebdiff_grid_offset(float x, int n, float exponent, float extent)
{
    return n * sign(x) * pow(min(abs(x), extent) / extent, 1.0 / exponent);
}

/* s = (N + N·sign(x)·(min(|x|, E)/E)^(1/p) + 0.5) / (2N + 1): a table's texture coordinate. */
float chebdiff_texture_coordinate(float x, int n, float exponent, float extent)
{
    return (n + chebdiff_grid_offset(x, n, exponent, extent) + 0.5) / (2 * n + 1);
}

/* The cell a with u_a ≤ x < u_{a+1}, as the centre of texel a of the 2N-texel sampling images. */
float chebdiff_cell_coordinate(float x, int n, float exponent, float extent)
{
    float cell = clamp(floor(n + chebdiff_grid_offset(x, n, exponent, extent)), 0.0, 2.0 * n - 1.0);
    return (cell + 0.5) / (2 * n);
}

/* Where direction ωi is read, (u, v) = −(ωi + ωv): the tables' texture coordinate and the
 * centre of the BRDF density's texel. */
void chebdiff_lookup_coordinates(vector light, vector view, int n, float exponent, float extent,
                                 output vector coordinate, output vector pdf_coordinate)
{
    vector h = -(light + view);
    coordinate = vector(chebdiff_texture_coordinate(h[0], n, exponent, extent),
                        chebdiff_texture_coordinate(h[1], n, exponent, extent), 0.0);
    pdf_coordinate = vector(chebdiff_cell_coordinate(h[0], n, exponent, extent),
                            chebdiff_cell_coordinate(h[1], n, exponent, extent), 0.0);
}

/* u_i = E·sign(i − N)·(|i − N|/N)^p, the grid's sample i (a cell's lower edge). */
float chebdiff_grid_sample(float index, int n, float exponent, float extent)
{
    float offset = index - n;
    return extent * sign(offset) * pow(abs(offset) / n, exponent);
}

/* 1 when the segment from P along `ray` (its length the distance) is free of surfaces. */
float chebdiff_visible(vector ray)
{
    float dist = length(ray);
    if (!(dist > 1e-4))
        return 1.0;
    return trace(P, ray / dist, "mindist", 1e-4, "maxdist", dist * (1.0 - 1e-5)) ? 0.0 : 1.0;
}

/* 1 − cos a as 2 sin²(a/2): exact in float down to the smallest cones. */
float chebdiff_one_minus_cos(float half_angle)
{
    float s = sin(0.5 * half_angle);
    return max(2.0 * s * s, 1e-30);
}

/* A sun's (Type 0) or a point or spot light's (Type 1) cone seen from P: its axis, half-angle a,
 * sin a and the length (m) of its shadow rays. A sun's angle is 2a; a sphere of radius r at
 * distance d subtends asin(r/d), a radius of 0 standing for 1e-6 d. */
void chebdiff_cone(int type, vector location, vector rotation, float angle, float radius,
                   output vector axis, output float half_angle, output float sin_half, output float distance)
{
    if (type == 0) {
        axis = normalize(chebdiff_rotate(vector(0.0, 0.0, 1.0), rotation));
        half_angle = max(0.5 * min(angle, 3.0), 1e-6);
        sin_half = sin(half_angle);
        distance = CHEBDIFF_FAR;
        return;
    }
    vector to_light = location - P;
    distance = sqrt(max(dot(to_light, to_light), 1e-12));
    axis = to_light / distance;
    /* sin a itself, not sin(asin(r/d)): OSL's asin loses digits for the smallest cones. */
    sin_half = min(max(radius, 1e-6 * distance) / distance, 0.999);
    half_angle = asin(sin_half);
}

/* An area light's (Type 2) axes, the direction it emits toward (its −Z), its width and height (m)
 * and its area (m²; a disk or ellipse π/4 of its rectangle). */
void chebdiff_area(vector rotation, vector scale, float size_x, float size_y, float is_ellipse,
                   output vector axis_u, output vector axis_v, output vector emit,
                   output float width, output float height, output float area)
{
    width = abs(scale[0]) * size_x;
    height = abs(scale[1]) * size_y;
    axis_u = normalize(chebdiff_rotate(vector(1.0, 0.0, 0.0), rotation));
    axis_v = normalize(chebdiff_rotate(vector(0.0, 1.0, 0.0), rotation));
    emit = -normalize(cross(axis_u, axis_v));
    area = max(width * height * (is_ellipse > 0.5 ? M_PI / 4.0 : 1.0), 1e-12);
}

/* Where direction `ray` (world) from P meets the front of the area light at `location`: the
 * light's solid-angle density there (0 where it misses), `hit_ray` the segment to that point. */
float chebdiff_area_hit(vector ray, point location, vector axis_u, vector axis_v, vector emit, float width,
                        float height, float area, float is_ellipse, output vector hit_ray)
{
    float facing = dot(ray, emit);
    float front = facing < 0.0 ? 1.0 : 0.0;
    float distance = dot(location - P, emit) / (front > 0.0 ? facing : -1.0);
    point hit_point = P + ray * distance;
    vector rel = hit_point - location;
    float hs = dot(rel, axis_u) / max(0.5 * width, 1e-12);
    float ht = dot(rel, axis_v) / max(0.5 * height, 1e-12);
    float inside = is_ellipse > 0.5 ? (hs * hs + ht * ht < 1.0) : (abs(hs) < 1.0 && abs(ht) < 1.0);
    float hit = front * (distance > 0.0 ? 1.0 : 0.0) * inside;
    hit_ray = hit_point - P;
    return hit * distance * distance / (area * max(-facing, 1e-12));
}

/* XYZ (illuminant E) → the working space: three rows. */
color chebdiff_to_working(vector xyz, vector row0, vector row1, vector row2)
{
    return color(dot(row0, xyz), dot(row1, xyz), dot(row2, xyz));
}

/* Into the working space's gamut, luminance kept: Y + s (rgb − Y), s = Y / (Y − min(rgb, 0)) ≤ 1,
 * then ≥ 0 (precompute.working_space.into_gamut). */
color chebdiff_into_gamut(color rgb, vector luminance)
{
    float y = max(dot(luminance, vector(rgb)), 0.0);
    float lowest = min(min(min(rgb[0], rgb[1]), rgb[2]), 0.0);
    float s = clamp(y / max(y - lowest, 1e-30), 0.0, 1.0);
    return max(color(y) + s * (rgb - color(y)), color(0.0));
}

#endif /* CHEBDIFF_H */
