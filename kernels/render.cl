#ifndef TILE
#error "TILE comes from the host (forestcl/trace/layout.py)"
#endif

/* One work-item per pixel of the range first .. end - 1 of the window (x, y, width, height) of
 * the image, in TILE x TILE squares: n_samples pinhole camera rays through the pixel at the
 * fixed offsets `samples` (in [0, 1) of the pixel), each followed as a path of `bounces`
 * bounces (0: the hit alone), shaded (and fogged) or given the sky's colour, clamped and
 * averaged in linear light, then encoded as 8-bit sRGB (srgb_levels, srgb_buckets: see
 * srgb_code); and the number of rays traced for the pixel (primary, shadow, sky and bounce)
 * for the statistics, both row by row in the window. A pixel's colour depends on its place
 * in the whole image alone, so windows put together are the whole image, byte for
 * byte. The global size may be padded up to a multiple of the work-group size; the extra
 * work-items do nothing. Each sample's sky rays are keyed by a hash of the pixel's place in
 * the whole image and the sample's number, for the same reason.
 *
 * forward points at the image centre; right and up span half the image width and height. */
KERNEL void render(ACCEL_PARAMS, __global const int *material_ids,
                     __global const uint *normals, const int smooth,
                     __global const float *soil_map, const float4 soil_frame, const int4 soil_size,
                     const float4 soil_color, __global const Material *materials, __global const int *firsts,
                     const int n_firsts, const int search_firsts,
                     __global const Light *lights, const int n_lights, const float4 eye,
                     const float4 forward, const float4 right, const float4 up, const int width,
                     const int height, const float4 ambient, __global const Sky *sky,
                     __global const float4 *irradiance, __global const float2 *sky_pattern,
                     const int n_sky, const int bounces, const float4 fog,
                     __global const float2 *samples, const int n_samples,
                     __global const float *srgb_levels, __global const uchar *srgb_buckets,
                     const int4 window, const int first,
                     const int end, __global uchar4 *image, __global int *rays)
{
    const int q = first + (int)get_global_id(0);
    if (q >= end)
        return;
    /* Work-items go through the window in TILE x TILE squares, row of squares after row:
     * neighbouring work-items' rays then meet the same nodes and triangles. */
    const int tile = q / (TILE * TILE), in_tile = q % (TILE * TILE);
    const int tiles_x = (window.z + TILE - 1) / TILE;
    const int wx = (tile % tiles_x) * TILE + in_tile % TILE;
    const int wy = (tile / tiles_x) * TILE + in_tile / TILE;
    if (wx >= window.z || wy >= window.w)
        return;
    const int x = window.x + wx, y = window.y + wy, p = wy * window.z + wx;
    const Accel a = ACCEL_INIT;
    const Ambient light = { ambient.xyz, sky, irradiance, sky_pattern, n_sky };
    const Soil soil = { soil_map, soil_frame, soil_size.xy, soil_color.xyz };
    const uint pixel_key = hash32((uint)x ^ hash32((uint)y ^ 0x5bd1e995u));
    float3 sum = 0.0f;
    int extra_rays = 0;    /* shadow, sky and bounce rays */
    for (int s = 0; s < n_samples; s++) {
        const float sx = 2.0f * ((float)x + samples[s].x) / (float)width - 1.0f;
        const float sy = 1.0f - 2.0f * ((float)y + samples[s].y) / (float)height;
        const Ray primary = make_ray(eye.xyz, unit3(forward.xyz + sx * right.xyz + sy * up.xyz));
        const uint key = hash32(pixel_key + (uint)s);
        /* The path: at each hit the direct light (and at the last the ambient light), then a
         * cosine-weighted bounce off the surface, carrying its albedo; a bounce that escapes
         * sees the sky. */
        Ray ray = primary;
        float3 c = 0.0f, weight = 1.0f;
        float first_t = INFINITY;
        for (int bounce = 0;; bounce++) {
            Hit hit = no_hit(INFINITY);
            traverse(&a, &ray, &hit, false);
            if (hit.prim < 0) {
                c += weight * sky_radiance(sky, ray.dir);
                break;
            }
            if (bounce == 0)
                first_t = hit.t;
            const uint bounce_key = bounce == 0 ? key : hash32(key ^ (0x632be5abu * (uint)bounce));
            Surface surface;
            float3 albedo;
            c += weight * shade(&a, &ray, &hit, material_ids, normals, smooth, &soil, materials,
                                firsts, n_firsts, search_firsts, lights, n_lights, &light,
                                bounce == bounces, bounce_key, &extra_rays, &surface, &albedo);
            if (bounce == bounces)
                break;
            const float3 d = cosine_direction(surface.normal, unit_float(hash32(bounce_key ^ 0x1b873593u)),
                                              unit_float(hash32(bounce_key ^ 0xcc9e2d51u)));
            if (dot(d, surface.geometric) <= 0.0f)   /* into the surface itself: nothing comes back */
                break;
            weight *= albedo;
            ray = make_ray(surface.origin, d);
            extra_rays++;
        }
        if (first_t < INFINITY && fog.x > 0.0f)
            c = fogged(sky, fog, primary.org, primary.dir, first_t, c);
        sum += min(c, 1.0f);   /* clamp first: an edge against a bright sky blends evenly */
    }
    const float3 c = sum / (float)n_samples;
    image[p] = (uchar4)(srgb_code(srgb_levels, srgb_buckets, c.x),
                        srgb_code(srgb_levels, srgb_buckets, c.y),
                        srgb_code(srgb_levels, srgb_buckets, c.z), 255);
    rays[p] = n_samples + extra_rays;
}
