/* Shading of a hit: the paper's ambient and diffuse terms plus a Blinn-Phong highlight,
 * for every light a shadow ray finds visible, in linear light (every colour below is linear;
 * forestcl/render.py converts them from sRGB and turns a sun with a disc into one directional
 * light per sample direction).
 *
 * materials: three float4 per material: (colour, ka), (specular colour, kd), (ks, shininess)
 * lights:    two float4 per light: (position, 1) for a point light or (direction towards
 *            the light, 0) for the sun, then (colour * intensity, 0). No distance falloff. */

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

/* The hit triangle's unit normal in world space, turned to face the world ray r
 * (triangles are two-sided). */
float3 facing_normal(const Accel *a, const Ray *r, const Hit *hit)
{
    __global const float4 *tri = a->blocks + BLOCK_SIZE * hit->block;
    const int i = hit->lane;
    const float3 v0 = (float3)(lane(tri[0], i), lane(tri[1], i), lane(tri[2], i));
    const float3 v1 = (float3)(lane(tri[3], i), lane(tri[4], i), lane(tri[5], i));
    const float3 v2 = (float3)(lane(tri[6], i), lane(tri[7], i), lane(tri[8], i));
    __global const float4 *m = a->instances + INSTANCE_SIZE * hit->instance;
    const float3 n_object = cross(v1 - v0, v2 - v0);
    const float3 n = normalize(as_int(m[3].z) ? world_normal(m, n_object) : n_object);
    return dot(n, r->dir) > 0.0f ? -n : n;
}

/* The colour of a hit; *shadow_rays counts the shadow rays cast. */
float3 shade(const Accel *a, const Ray *r, const Hit *hit, __global const int *material_ids,
             __global const float4 *materials, __global const float4 *lights, const int n_lights,
             const float3 ambient, int *shadow_rays)
{
    __global const float4 *m = materials + 3 * material_ids[hit->prim];
    const float3 color = m[0].xyz, specular = m[1].xyz;
    const float ka = m[0].w, kd = m[1].w, ks = m[2].x, shininess = m[2].y;

    const float3 n = facing_normal(a, r, hit);
    const float3 origin = offset_ray_origin(r->org + hit->t * r->dir, n);
    const float3 view = -normalize(r->dir);
    float3 c = ka * ambient * color;
    for (int k = 0; k < n_lights; k++) {
        const float4 where = lights[2 * k];
        float3 l = where.xyz;
        float reach = INFINITY;
        if (where.w != 0.0f) {
            l -= origin;
            reach = length(l);
            l /= reach;
            reach *= SHADOW_REACH;
        }
        const float n_l = dot(n, l);
        if (n_l <= 0.0f)
            continue;
        const Ray shadow = make_ray(origin, l);
        (*shadow_rays)++;
        Hit blocker = no_hit(reach);
        traverse(a, &shadow, &blocker, true);
        if (blocker.prim >= 0)
            continue;
        const float n_h = fmax(dot(n, normalize(l + view)), 0.0f);
        c += lights[2 * k + 1].xyz * (kd * n_l * color + ks * pow(n_h, shininess) * specular);
    }
    return c;
}
