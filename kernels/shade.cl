/* Shading of a hit: the paper's ambient and diffuse terms plus a Blinn-Phong highlight,
 * for every light a shadow ray finds visible, in linear light (every colour below is linear;
 * forestcl/trace/render.py converts them from sRGB and turns a sun with a disc into one directional
 * light per sample direction). The ambient light Ia is the sky's, seen through the gaps
 * around the hit (sky light), or one constant; translucent surfaces (leaves) pass light from
 * their far side through to the viewer's.
 *
 * The host packs the materials and lights as layout.MATERIAL and layout.LIGHT records. */
#ifndef FORESTCL_SHADE_CL
#define FORESTCL_SHADE_CL

#include "ray.cl"
#include "material.cl"
#include "triangle.cl"
#include "instance.cl"
#include "sky.cl"
#include "noise.cl"
#include "bark.cl"
#include ACCEL_FILE   /* traverse(): bvh.cl or spheres.cl, the Renderer's accel */

#ifndef LIGHT_SIZE
#error "the light record comes from the host (forestcl/trace/layout.py)"
#endif

/* A light: where.xyz is a point light's position (where.w = 1) or the direction towards the
 * sun (where.w = 0); power.xyz its colour times its intensity. No distance falloff. */
typedef struct {
    float4 where, power;
} Light;
typedef char light_size_check[sizeof(Light) == 16 * LIGHT_SIZE ? 1 : -1];

/* A shadow ray toward a point light stops this fraction of the way, short of the light. */
#define SHADOW_REACH (1.0f - 1e-4f)

/* Push p off its surface along n by a few hundred ulps of each coordinate, so the offset
 * grows with the magnitude of p and the rounding error it covers (Waechter and Binder, "A Fast
 * and Robust Method for Avoiding Self-Intersection", Ray Tracing Gems, 2019). Near zero,
 * where ulps vanish, a small fixed step. */
inline float offset_coordinate(const float p, const float n)
{
    const int ulps = (int)(256.0f * n);
    const float moved = as_float(as_int(p) + (p < 0.0f ? -ulps : ulps));
    return fabs(p) < 1.0f / 32.0f ? p + n * (1.0f / 65536.0f) : moved;
}

inline float3 offset_ray_origin(const float3 p, const float3 n)
{
    return (float3)(offset_coordinate(p.x, n.x), offset_coordinate(p.y, n.y),
                    offset_coordinate(p.z, n.z));
}

/* Sky rays leave in every direction, grazing ones too, and a grazing ray meets the hit's own
 * large triangle (a ground cell) again wherever the hit point's rounding, which grows with
 * its largest coordinate rather than with each one, puts it below the surface: they start
 * further off, by that error's bound. */
inline float3 sky_ray_origin(const float3 p, const float3 n)
{
    const float3 a = fabs(p);
    return offset_ray_origin(p, n) + n * (0x1p-16f * fmax(fmax(a.x, a.y), fmax(a.z, 1.0f)));
}

/* Salts of the shading's random choices: each keys one use of hash32 or value_noise, so that
 * no two draw the same numbers. */
#define SALT_BRIGHTNESS 0x2545f491u      /* a material's brightness noise, coarse */
#define SALT_BRIGHTNESS_FINE 0x9e3779b9u /* and fine */
#define SALT_HUE 0x85ebca6bu             /* its hue noise */
#define SALT_TREE 0x27d4eb2fu            /* an object's (tree's) own variation */
#define SALT_SOIL_EDGE 0x68e31da4u       /* the noise that breaks a soil patch's edge */

/* Which object (tree) a hit belongs to: each instance's first triangle in the kernels'
 * numbering (`first`, n of them), and whether a hit's instance must be searched for among
 * them (in a flattened scene, where they ascend) rather than read from the hit. */
typedef struct {
    __global const int *first;
    int n, search;
} Objects;

/* The object (tree) the hit belongs to, and its triangle's index within its prototype: the
 * same numbers in every accel mode. In a flattened scene the instance is the last one whose
 * first triangle is at or below the hit's. */
int2 hit_object(const Hit *hit, const Objects *objects)
{
    __global const int *firsts = objects->first;
    int object = hit->id;
    if (objects->search) {
        int lo = 0, hi = objects->n - 1;
        while (lo < hi) {
            const int mid = (lo + hi + 1) / 2;
            if (firsts[mid] <= hit->prim)
                lo = mid;
            else
                hi = mid - 1;
        }
        object = lo;
    }
    return (int2)(object, hit->prim - firsts[object]);
}

/* Where the ground turns to bare soil under the trees, as the render kernel receives it
 * beside the map (layout.SOIL): the frame of the grid (x0, z0, 1 / cell, 0), the soil's
 * colour (linear, 0) and the grid's size. */
typedef struct {
    float4 frame, color;
    int width, height, pad0, pad1;
} SoilGrid;

/* The same with its grid of weights over the xz plane (forestcl/trace/scene.py, soil_map),
 * size (W, H). */
typedef struct {
    __global const float *map;
    float4 frame;
    int2 size;
    float3 color;
} Soil;

/* The soil map's weight at (x, z), bilinear between cell centres, 0 off the map. */
float soil_at(const Soil *soil, const float2 xz)
{
    const float2 g = (xz - soil->frame.xy) * soil->frame.z - 0.5f;
    const float2 cell = floor2(g), f = g - cell;
    const int i = (int)cell.x, j = (int)cell.y;
    if (i < 0 || j < 0 || i + 1 >= soil->size.x || j + 1 >= soil->size.y)
        return 0.0f;
    __global const float *row = soil->map + j * soil->size.x + i;
    const int w = soil->size.x;
    return lerp(lerp(row[0], row[1], f.x), lerp(row[w], row[w + 1], f.x), f.y);
}

/* The material's colour varied at the hit: in brightness and from yellow-green to blue-green,
 * by two numbers in [-1, 1]. Per object and per pair of triangles (a leaf card's two halves
 * alike: the hit's object and triangle, as hit_object finds them), or with a
 * noise scale by noise over the world at the point p. A material with soil
 * (the ground) then turns to the soil's colour under the trees, the edge of each patch broken
 * by noise. */
float3 varied_color(__global const Material *m, const float3 p, const Hit *hit,
                    const Objects *objects, const Soil *soil)
{
    const float variation = MATERIAL_VARIATION(m), scale = MATERIAL_NOISE_SCALE(m);
    const float soil_share = MATERIAL_SOIL(m);
    float3 c = MATERIAL_COLOR(m);
    float bright = 0.0f, hue = 0.0f;
    const uint seed = hash32(MATERIAL_NOISE_SEED(m));
    if (variation != 0.0f) {
        if (scale > 0.0f) {
            const float2 q = p.xz / scale;
            bright = 0.65f * value_noise(q, seed ^ SALT_BRIGHTNESS)
                   + 0.35f * value_noise(2.7f * q, seed ^ SALT_BRIGHTNESS_FINE);
            hue = value_noise(0.6f * q + 17.0f, seed ^ SALT_HUE);
        } else {
            const int2 object = hit_object(hit, objects);
            const uint tree = hash32((uint)object.x ^ SALT_TREE);
            const uint card = hash32((uint)(object.y >> 1) ^ tree);
            bright = 0.6f * (2.0f * unit_float(tree) - 1.0f) + 0.4f * (2.0f * unit_float(card) - 1.0f);
            hue = 0.7f * (2.0f * unit_float(hash32(tree)) - 1.0f)
                + 0.3f * (2.0f * unit_float(hash32(card)) - 1.0f);
        }
        const float3 warm = (float3)(0.35f, 0.1f, -0.45f);
        c = clamp(c * (1.0f + variation * bright) * (1.0f + variation * hue * warm), 0.0f, 1.0f);
    }
    if (soil_share > 0.0f) {
        const float w = soil_at(soil, p.xz);
        if (w > 0.0f) {
            const float edge = value_noise(1.3f * p.xz, seed ^ SALT_SOIL_EDGE);
            const float bare = soil_share * clamp(1.8f * w - 0.35f + 0.45f * edge, 0.0f, 1.0f);
            c = mix(c, soil->color * (1.0f + 0.5f * variation * bright), bare);
        }
    }
    return c;
}

/* A unit vector from its octahedral code (forestcl/geometry/mesh.py, encode_normals): two
 * signed 16-bit halves, x low; the outer triangles of the square fold back to the lower half. */
inline float3 decode_normal(const uint code)
{
    float3 n;
    n.x = (float)(short)(code & 0xffffu) * (1.0f / 32767.0f);
    n.y = (float)(short)(code >> 16) * (1.0f / 32767.0f);
    n.z = 1.0f - fabs(n.x) - fabs(n.y);
    const float t = fmax(-n.z, 0.0f);
    n.x += n.x >= 0.0f ? -t : t;
    n.y += n.y >= 0.0f ? -t : t;
    return unit3(n);
}

/* The object-to-world linear map of an instance record's object-from-world rows, applied to
 * the vector d: the inverse through the rows' cross products. */
inline float3 to_world(__global const Instance *instance, const float3 d)
{
    __global const float4 *m = instance->object_from_world;
    const float3 r0 = m[0].xyz, r1 = m[1].xyz, r2 = m[2].xyz;
    const float3 c0 = cross(r1, r2), c1 = cross(r2, r0), c2 = cross(r0, r1);
    return (c0 * d.x + c1 * d.y + c2 * d.z) / dot(r0, c0);
}

/* A hit as shading sees it: the point, the triangle's own normal and the shading normal, both
 * on the viewer's side (triangles are two-sided), where rays toward lights and the sky leave
 * from, the surface coordinates (the mesh's uvs, interpolated) and whether the triangle is seen
 * from behind (against its winding's normal); shade() adds the base colour it found there. */
typedef struct {
    float3 p, geometric, normal, origin, color;
    float2 uv;
    bool back;
} Surface;

/* The surface at a hit. Its uv interpolates the triangle's corners' by the hit's barycentrics.
 * With `smooth`, the shading normal interpolates the triangle's vertex
 * normals (three codes per triangle in `normals`, by the hit's barycentrics), and rays to
 * lights leave from the point lifted toward the smooth surface the normals describe
 * (Hanika, "Hacking the Shadow Terminator", Ray Tracing Gems II, 2021): from the flat
 * triangle itself they would be shadowed by the facets next to it, in steps along a
 * low-polygon trunk's terminator. Without, the shading normal is the geometric one. */
Surface surface_at(const Accel *a, const Ray *r, const Hit *hit, __global const uint *normals,
                   const int smooth)
{
    __global const float4 *tri = a->blocks + BLOCK_ROWS * hit->block;
    const int i = hit->lane;
    const float3 v0 = (float3)(lane(tri[0], i), lane(tri[1], i), lane(tri[2], i));
    const float3 v1 = (float3)(lane(tri[3], i), lane(tri[4], i), lane(tri[5], i));
    const float3 v2 = (float3)(lane(tri[6], i), lane(tri[7], i), lane(tri[8], i));
    __global const Instance *m = a->instances + hit->instance;
    const bool moved = INSTANCE_MOVES(m->info) != 0;
    const float3 e1 = v1 - v0, e2 = v2 - v0, n_object = cross(e1, e2);
    Surface s;
    s.p = r->org + hit->t * r->dir;
    s.geometric = unit3(moved ? world_normal(m, n_object) : n_object);
    const float side = dot(s.geometric, r->dir) > 0.0f ? -1.0f : 1.0f;
    s.geometric *= side;
    s.normal = s.geometric;
    s.back = side < 0.0f;
    /* The point in object space (t is the same there), its barycentrics b0, b1, b2. */
    const Ray o = moved ? object_ray(m, r) : *r;
    const float3 q = o.org + hit->t * o.dir - v0;
    const float d00 = dot(e1, e1), d01 = dot(e1, e2), d11 = dot(e2, e2);
    const float d20 = dot(q, e1), d21 = dot(q, e2), area2 = d00 * d11 - d01 * d01;
    float b1 = 0.0f, b2 = 0.0f;
    if (area2 > 0.0f) {
        b1 = clamp((d11 * d20 - d01 * d21) / area2, 0.0f, 1.0f);
        b2 = clamp((d00 * d21 - d01 * d20) / area2, 0.0f, 1.0f - b1);
    }
    const float b0 = 1.0f - b1 - b2;
    __global const float2 *uv = a->uvs + 3 * hit->prim;
    s.uv = b0 * uv[0] + b1 * uv[1] + b2 * uv[2];
    float3 lift = 0.0f;
    if (smooth) {
        __global const uint *code = normals + 3 * hit->prim;
        float3 n0 = decode_normal(code[0]), n1 = decode_normal(code[1]), n2 = decode_normal(code[2]);
        /* The vertex normals turned to the viewer's side of the triangle, as the geometric one. */
        if (dot(n0 + n1 + n2, side * n_object) < 0.0f) {
            n0 = -n0;
            n1 = -n1;
            n2 = -n2;
        }
        const float3 n = b0 * n0 + b1 * n1 + b2 * n2;
        /* Each vertex's tangent plane lifts the point where it lies below it. */
        const float3 p = q + v0;
        lift = b0 * fmax(-dot(p - v0, n0), 0.0f) * n0 + b1 * fmax(-dot(p - v1, n1), 0.0f) * n1
             + b2 * fmax(-dot(p - v2, n2), 0.0f) * n2;
        if (moved)
            lift = to_world(m, lift);
        /* Near a silhouette the interpolated normal may turn away from the viewer, or out of
         * the triangle's own hemisphere. */
        s.normal = facing_normal(unit3(moved ? world_normal(m, n) : n), -unit3(r->dir),
                                 s.geometric);
    }
    s.origin = offset_ray_origin(s.p + lift, s.geometric);
    return s;
}

/* Whether nothing lies between origin and `reach` along the unit direction l; counts the ray. */
bool unblocked(const Accel *a, const float3 origin, const float3 l, const float reach,
               int *rays)
{
    const Ray ray = make_ray(origin, l);
    (*rays)++;
    Hit blocker = no_hit(reach);
    traverse(a, &ray, &blocker, true);
    return blocker.prim < 0;
}

/* The direction for (s1, s2) in [0, 1)^2 of a cosine-weighted distribution about the unit
 * vector n: a point of the unit disc lifted onto the hemisphere (Malley's method), in a frame
 * around n (Duff et al., "Building an Orthonormal Basis, Revisited"). */
float3 cosine_direction(const float3 n, const float s1, const float s2)
{
    const float sign = n.z >= 0.0f ? 1.0f : -1.0f;
    const float f = -1.0f / (sign + n.z), g = n.x * n.y * f;
    const float3 u = (float3)(1.0f + sign * n.x * n.x * f, sign * g, -sign * n.x);
    const float3 v = (float3)(g, sign + n.y * n.y * f, -n.y);
    const float r = sqrt(s1), phi = 2.0f * M_PI_F * s2;
    return normalize(r * cos(phi) * u + r * sin(phi) * v + sqrt(fmax(1.0f - s1, 0.0f)) * n);
}

/* What shade() needs to know about the sky light: n_sky rays per hit (0: the constant
 * ambient instead), the sky, its irradiance and the pattern of ray directions. */
typedef struct {
    float3 ambient;
    __global const Sky *sky;
    __global const float4 *irradiance;
    __global const float2 *pattern;
    int n_sky;
} Ambient;

/* The share of the sky's light along the unit direction d that reaches origin: all of it
 * where nothing is in the way; where the nearest thing in the way is translucent (a leaf),
 * what it passes through (translucency times kd times its colour) of the sky on its far
 * side, as if that were open: under a wood's crowns the light comes through the leaves.
 * The nearest blocker, not the first found, so every accel gives the same light. */
float3 sky_through(const Accel *a, const float3 origin, const float3 d, int *rays)
{
    const Ray ray = make_ray(origin, d);
    (*rays)++;
    Hit blocker = no_hit(INFINITY);
    traverse(a, &ray, &blocker, false);
    if (blocker.prim < 0)
        return 1.0f;
    __global const Material *m = a->materials + a->material_ids[blocker.prim];
    return (MATERIAL_TRANSLUCENCY(m) * MATERIAL_KD(m)) * MATERIAL_COLOR(m);
}

/* The sky's light at a point of a surface with unit normal n and shading normal `shading`:
 * the unoccluded sky's irradiance over pi at the shading normal (sky_irradiance, smooth)
 * times the share of it that n_sky cosine-weighted rays about n find open or through leaves
 * (sky_through).
 * The rays follow the fixed pattern (points in [0, 1)^2) shifted by the pixel's key
 * (Cranley-Patterson rotation), so neighbouring pixels sample different gaps and no
 * pixel's result depends on another's. The share is a ratio of sums of the sky's radiance
 * along the rays, so an open sky gives the smooth irradiance exactly. */
float3 sky_light_at(const Accel *a, const Ambient *ambient, const float3 p, const float3 n,
                    const float3 shading, const uint key, int *rays)
{
    __global const Sky *sky = ambient->sky;
    __global const float2 *pattern = ambient->pattern;
    const int n_sky = ambient->n_sky;
    const float2 shift = (float2)(unit_float(key), unit_float(hash32(key)));
    const float3 origin = sky_ray_origin(p, n);
    float3 open = 0.0f, all = 0.0f;
    for (int k = 0; k < n_sky; k++) {
        float2 s = pattern[k] + shift;
        s -= floor(s);
        const float3 d = cosine_direction(n, s.x, s.y);
        const float3 radiance = sky_radiance(sky, d) + 1e-6f;
        all += radiance;
        open += radiance * sky_through(a, origin, d, rays);
    }
    return sky_irradiance(ambient->irradiance, shading) * (open / all);
}

/* A leaf's colour across it: a pale midrib and main veins, the blade a little darker
 * towards its edge, and a paler, greyer underside seen from behind. */
float3 leaf_color(const Accel *a, __global const Material *m, const float3 color, const Surface *s)
{
    const float vein = leaf_vein(a, m, s->uv);
    const float3 pale = clamp(1.5f * color + (float3)(0.05f, 0.05f, 0.01f), 0.0f, 1.0f);
    float3 c = color * (1.08f - 0.16f * vein);
    c = mix(c, pale, 0.7f * (1.0f - smoothstep(0.0f, 0.14f, vein)));
    if (s->back) {
        const float grey = dot(c, (float3)(0.3f, 0.55f, 0.15f));
        c = mix(c, (float3)(grey), 0.35f) * 1.45f + 0.03f;
    }
    return clamp(c, 0.0f, 1.0f);
}

/* What shading reads beside the accel (which holds the materials and each triangle's material
 * and uvs): each triangle's vertex normal codes (used with `smooth`), which object a hit is in, the lights, the soil and the sky
 * light. The render kernel makes it from its arguments. */
typedef struct {
    __global const uint *normals;
    int smooth;
    Objects objects;
    __global const Light *lights;
    int n_lights;
    Soil soil;
    Ambient ambient;
} Shading;

/* The world-space change of the hit triangle's surface per unit of u and of v (its uvs): the
 * tangents a texture's relief tilts the normal along. Returns the scale from the object's
 * units to the world's (instances scale uniformly). */
float uv_tangents(const Accel *a, const Hit *hit, float3 *dp_du, float3 *dp_dv)
{
    __global const float4 *tri = a->blocks + BLOCK_ROWS * hit->block;
    const int i = hit->lane;
    const float3 v0 = (float3)(lane(tri[0], i), lane(tri[1], i), lane(tri[2], i));
    const float3 e1 = (float3)(lane(tri[3], i), lane(tri[4], i), lane(tri[5], i)) - v0;
    const float3 e2 = (float3)(lane(tri[6], i), lane(tri[7], i), lane(tri[8], i)) - v0;
    __global const float2 *uv = a->uvs + 3 * hit->prim;
    const float2 d1 = uv[1] - uv[0], d2 = uv[2] - uv[0];
    const float det = d1.x * d2.y - d2.x * d1.y;
    const float inv = det != 0.0f ? 1.0f / det : 0.0f;
    float3 du = (e1 * d2.y - e2 * d1.y) * inv, dv = (e2 * d1.x - e1 * d2.x) * inv;
    __global const Instance *m = a->instances + hit->instance;
    float scale = 1.0f;
    if (INSTANCE_MOVES(m->info) != 0) {
        du = to_world(m, du);
        dv = to_world(m, dv);
        scale = length(to_world(m, (float3)(1.0f, 0.0f, 0.0f)));
    }
    *dp_du = du;
    *dp_dv = dv;
    return scale;
}

/* The colour of a hit; key is the pixel sample's hash for the sky rays; *rays counts the
 * shadow and sky rays cast. The shading normal decides which side a light is on and gives
 * the cosines; shadow rays then leave from the lifted point (surface_at), which is what keeps
 * a smooth trunk's terminator smooth where the facet itself turns away from the light.
 * Without `ambient_light` the ambient term is left out, for a path that bounces on from here
 * to find it; *surface and *albedo (ka times the colour, what the ambient term reflects)
 * receive what the bounce needs. `footprint` is the width of the pixel at the hit, in scene
 * units: detail finer than that (the bark's) fades to its mean. */
float3 shade(const Accel *a, const Shading *scene, const Ray *r, const Hit *hit,
             const bool ambient_light, const uint key, const float footprint, int *rays,
             Surface *surface, float3 *albedo)
{
    const Ambient *ambient = &scene->ambient;
    __global const Light *lights = scene->lights;
    __global const Material *m = a->materials + a->material_ids[hit->prim];
    const float3 specular = MATERIAL_SPECULAR_COLOR(m);
    const float ka = MATERIAL_KA(m), kd = MATERIAL_KD(m), ks = MATERIAL_KS(m);
    const float shininess = MATERIAL_SHININESS(m), translucency = MATERIAL_TRANSLUCENCY(m);

    Surface s = surface_at(a, r, hit, scene->normals, scene->smooth);
    float3 color = varied_color(m, s.p, hit, &scene->objects, &scene->soil);
    if (MATERIAL_OUTLINE(m) != OUTLINE_NONE)
        color = leaf_color(a, m, color, &s);
    const float3 view = -unit3(r->dir);
    const int bark = MATERIAL_BARK_PATTERN(m);
    if (bark != BARK_FLAT) {
        float3 dp_around, dp_along;
        const float scale = uv_tangents(a, hit, &dp_around, &dp_along);
        color *= bark_shading(bark, s.uv, dp_around, dp_along, scale, footprint, s.geometric,
                              view, &s.normal);
    }
    const float3 n = s.normal;
    /* The sky's share through the gaps is found over the triangle's own hemisphere (rays
     * below it would meet the triangle itself); its brightness follows the shading normal. */
    float3 c = 0.0f;
    if (ambient_light)
        c = ka * color * (ambient->n_sky > 0
                          ? sky_light_at(a, ambient, s.p, s.geometric, n, key, rays)
                          : ambient->ambient);
    s.color = color;
    *surface = s;
    *albedo = ka * color;
    for (int k = 0; k < scene->n_lights; k++) {
        const float4 where = lights[k].where;
        float3 l = where.xyz;
        float reach = INFINITY;
        if (where.w != 0.0f) {
            l -= s.origin;
            reach = length(l);
            l /= reach;
            reach *= SHADOW_REACH;
        }
        const float n_l = dot(n, l);
        if (n_l > 0.0f) {
            if (!unblocked(a, s.origin, l, reach, rays))
                continue;
            float3 reflected = kd * n_l * color;
            if (ks > 0.0f) {   /* PoCL's pow is a slow call; most of the ground has no highlight */
                const float n_h = fmax(dot(n, normalize(l + view)), 0.0f);
                reflected += ks * pow(n_h, shininess) * specular;
            }
            c += lights[k].power.xyz * reflected;
        } else if (n_l < 0.0f && translucency > 0.0f) {
            /* Lit from behind: the light that reaches the far side passes through, tinted. */
            if (unblocked(a, offset_ray_origin(s.p, -s.geometric), l, reach, rays))
                c += lights[k].power.xyz * (translucency * kd * -n_l) * color;
        }
    }
    return c;
}

#endif  /* FORESTCL_SHADE_CL */
