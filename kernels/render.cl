/* The render kernel: a picture's pixels, each a few paths of shaded hits. */
#ifndef FORESTCL_RENDER_CL
#define FORESTCL_RENDER_CL

#include "shade.cl"
#include "sky.cl"
#include "packet.cl"

#ifndef TILE
#error "TILE comes from the host (forestcl/trace/layout.py)"
#endif

/* The render kernel's settings, each passed by value in one struct (layout.py's CAMERA,
 * WINDOW, SHADING, SKY_LIGHT and SAMPLING, laid out alike: float4 first, then 4-byte fields in
 * fours). */

/* The pinhole camera: forward points at the image centre from the eye; right and up span half
 * the image width and height; the whole image's size in pixels; the exposure, the factor the
 * light it sees is scaled by. */
typedef struct {
    float4 eye, forward, right, up;
    int width, height;
    float exposure;
    int pad0;
} Camera;

/* The part of the image a launch renders, in pixels of the whole image. */
typedef struct {
    int x, y, width, height;
} Window;

/* How surfaces are shaded: with vertex normals (smooth) or not, the lights, and how many
 * instances' first triangles `firsts` holds and whether a hit's instance is searched there. */
typedef struct {
    int smooth, n_lights, n_firsts, search_firsts;
} ShadingSettings;

/* The light that is not a lamp: the constant ambient light (linear; used where n_sky is 0),
 * the fog (layout.FOG), and the sky rays per hit. */
typedef struct {
    float4 ambient, fog;
    int n_sky, pad0, pad1, pad2;
} SkyLight;

/* Rays per pixel (at the offsets `samples`), bounces per path (0: the hit alone), the
 * samples this pass traces: first_sample .. end_sample - 1, whether the last pass keeps
 * its sums too (for the picture in linear light), and whether the pass's camera hits come
 * from camera_hits (packets) rather than from the render kernel's own walks. */
typedef struct {
    int n_samples, bounces, first_sample, end_sample, keep_sums, aovs, packets, pad0;
} Sampling;

/* The buffers that shading reads beside the accel's (shade.cl's Shading and Soil): each
 * triangle's normal codes, each instance's first triangle, the lights and the soil map. */
#define SHADING_PARAMS __global const uint *normals, __global const int *firsts, __global const Light *lights, \
    __global const float *soil_map
/* The sky's buffers: the sky, its irradiance's harmonics and the sky rays' pattern. */
#define SKY_PARAMS __global const Sky *sky, __global const float4 *irradiance, \
    __global const float2 *sky_pattern

/* Salts of the pixel's random choices: each keys one use of hash32, so that no two draw the
 * same numbers. */
#define SALT_PIXEL_ROW 0x5bd1e995u       /* the pixel's row, into its key */
#define SALT_BOUNCE 0x632be5abu          /* times the bounce's number, into the sample's key */
#define SALT_BOUNCE_RADIUS 0x1b873593u   /* the bounce direction's first coordinate */
#define SALT_BOUNCE_ANGLE 0xcc9e2d51u    /* and its second */

/* Work-item q's pixel (wx, wy) in the window: work-items go through the window in TILE x TILE
 * squares, row of squares after row, so that neighbouring work-items' rays meet the same nodes
 * and triangles. Past the window's edge where its size is no multiple of TILE. */
HOT int2 window_pixel(const Window *window, const int q)
{
    const int tile = q / (TILE * TILE), in_tile = q % (TILE * TILE);
    const int tiles_x = (window->width + TILE - 1) / TILE;
    return (int2)((tile % tiles_x) * TILE + in_tile % TILE, (tile / tiles_x) * TILE + in_tile / TILE);
}

/* The camera ray of sample s of pixel (x, y) of the whole image, through its offset in the
 * pixel. */
HOT Ray camera_ray(const Camera *camera, __global const float2 *samples, const int x, const int y,
                   const int s)
{
    const float sx = 2.0f * ((float)x + samples[s].x) / (float)camera->width - 1.0f;
    const float sy = 1.0f - 2.0f * ((float)y + samples[s].y) / (float)camera->height;
    return make_ray(camera->eye.xyz, unit3(camera->forward.xyz + sx * camera->right.xyz
                                           + sy * camera->up.xyz));
}

/* One work-item per pixel of the range first .. end - 1 of the window of the image, in TILE x
 * TILE squares: the pass's pinhole camera rays through the pixel (samples first_sample ..
 * end_sample - 1 of n_samples, at the fixed offsets `samples`, in [0, 1) of the pixel), each
 * followed as a path of `bounces` bounces (0: the hit alone), shaded (and fogged) or given the
 * sky's colour, scaled by the camera's exposure, clamped and added in linear light to the
 * earlier passes' sum (`sums`, which a pass before the last keeps for the next, and the last
 * where asked to, with the number of samples whose camera ray met something), then the mean
 * so far encoded as 8-bit sRGB
 * (srgb_levels, srgb_buckets: see srgb_code); and the number of rays traced for the pixel
 * (primary, shadow, sky and bounce) for the statistics, all row by row in the window; where
 * sampling.aovs asks, the first sample's camera hit as four float4 a pixel in `aovs`: (t, the
 * triangle and instance as the kernels number them and its material, int bits), the shading
 * normal, the base colour and the point, the sky's t and point infinite and its ids -1. The sum
 * goes from sample to sample in the same order however the samples are cut into passes, so
 * the last pass's picture is the one a single pass gives, byte for byte. A pixel's colour
 * depends on its place in the whole image alone, so windows put together are the whole
 * image, byte for byte. The global size may be padded up to a multiple of the work-group
 * size; the extra work-items do nothing. Each sample's random choices are keyed by a hash of
 * the pixel's place in the whole image and the sample's number, for the same reason, and so
 * that no pass repeats another's.
 *
 * The arguments, in the order forestcl/trace/render.py's RENDER_ARGS names them: the accel,
 * the shading buffers and settings, the soil grid, the sky's buffers and light, the camera, the
 * samples and sampling, the sRGB tables, the window, the launch's range, the outputs and,
 * where sampling.packets, the pass's camera hits from camera_hits. */
KERNEL void render(ACCEL_PARAMS, SHADING_PARAMS, const ShadingSettings shading,
                   const SoilGrid soil_grid, SKY_PARAMS, const SkyLight sky_light,
                   const Camera camera, __global const float2 *samples, const Sampling sampling,
                   __global const float *srgb_levels, __global const uchar *srgb_buckets,
                   const Window window, const int first, const int end, __global uchar4 *image,
                   __global float4 *sums, __global int *rays, __global float4 *aovs,
                   __global const int4 *packet_hits)
{
    const int q = first + (int)get_global_id(0);
    if (q >= end)
        return;
    const int2 w = window_pixel(&window, q);
    const int wx = w.x, wy = w.y;
    if (wx >= window.width || wy >= window.height)
        return;
    const int x = window.x + wx, y = window.y + wy, p = wy * window.width + wx;
    const Accel a = ACCEL_INIT;
    const Shading scene = {
        normals, shading.smooth,
        { firsts, shading.n_firsts, shading.search_firsts },
        lights, shading.n_lights,
        { soil_map, soil_grid.frame, (int2)(soil_grid.width, soil_grid.height),
          soil_grid.color.xyz },
        { sky_light.ambient.xyz, sky, irradiance, sky_pattern, sky_light.n_sky } };
    const int n_samples = sampling.n_samples, bounces = sampling.bounces;
    const float4 up = camera.up;
    const float4 fog = sky_light.fog;
    /* The angle a pixel spans: up reaches the image's top edge at unit distance. */
    const float pixel_angle = 2.0f * length(up.xyz) / (float)camera.height;
    const uint pixel_key = hash32((uint)x ^ hash32((uint)y ^ SALT_PIXEL_ROW));
    const int first_sample = sampling.first_sample, end_sample = sampling.end_sample;
    float3 sum = 0.0f;
    float shown = 0.0f;    /* the samples whose camera ray met something */
    int pixel_rays = 0;    /* the earlier passes' rays of every kind */
    if (first_sample > 0) {
        sum = sums[p].xyz;
        shown = sums[p].w;
        pixel_rays = rays[p];
    }
    int extra_rays = 0;    /* this pass's shadow, sky and bounce rays */
    for (int s = first_sample; s < end_sample; s++) {
        const Ray primary = camera_ray(&camera, samples, x, y, s);
        const uint key = hash32(pixel_key + (uint)s);
        /* The path: at each hit the direct light (and at the last the ambient light), then a
         * cosine-weighted bounce off the surface, carrying its albedo; a bounce that escapes
         * sees the sky. */
        Ray ray = primary;
        float3 c = 0.0f, weight = 1.0f;
        float first_t = INFINITY;
        for (int bounce = 0;; bounce++) {
            Hit hit = no_hit(INFINITY);
            if (bounce == 0 && sampling.packets) {
                const int4 found = packet_hits[(q - first) * (end_sample - first_sample)
                                               + s - first_sample];
                if (found.y >= 0) {     /* the triangle's slot in its block, its instance */
                    hit.t = as_float(found.x);
                    hit.prim = found.y;
                    hit.block = found.z / BLOCK_WIDTH;
                    hit.lane = found.z % BLOCK_WIDTH;
                    hit.instance = found.w;
                    hit.id = INSTANCE_ID(a.instances[found.w].info);
                }
            } else {
                traverse(&a, &ray, &hit, false);
            }
            if (hit.prim < 0) {
                c += weight * sky_radiance(sky, ray.dir);
                if (bounce == 0 && s == 0 && sampling.aovs) {    /* the sky: nothing there */
                    aovs[4 * p] = (float4)(INFINITY, as_float(-1), as_float(-1), as_float(-1));
                    aovs[4 * p + 1] = aovs[4 * p + 2] = 0.0f;
                    aovs[4 * p + 3] = INFINITY;
                }
                break;
            }
            if (bounce == 0)
                first_t = hit.t;
            const bool record = bounce == 0 && s == 0 && sampling.aovs;
            const uint bounce_key = bounce == 0 ? key : hash32(key ^ (SALT_BOUNCE * (uint)bounce));
            Surface surface;
            float3 albedo;
            /* A bounce's hit is seen blurred through the whole path: no fine detail there. */
            const float footprint = bounce == 0 ? pixel_angle * hit.t : INFINITY;
            c += weight * shade(&a, &scene, &ray, &hit, bounce == bounces, bounce_key, footprint,
                                &extra_rays, &surface, &albedo);
            if (record) {
                aovs[4 * p] = (float4)(hit.t, as_float(hit.prim), as_float(hit.id),
                                       as_float(a.material_ids[hit.prim]));
                aovs[4 * p + 1] = (float4)(surface.normal, 0.0f);
                aovs[4 * p + 2] = (float4)(surface.color, 0.0f);
                aovs[4 * p + 3] = (float4)(surface.p, 0.0f);
            }
            if (bounce == bounces)
                break;
            const float3 d = cosine_direction(surface.normal,
                                              unit_float(hash32(bounce_key ^ SALT_BOUNCE_RADIUS)),
                                              unit_float(hash32(bounce_key ^ SALT_BOUNCE_ANGLE)));
            if (dot(d, surface.geometric) <= 0.0f)   /* into the surface itself: nothing comes back */
                break;
            weight *= albedo;
            ray = make_ray(surface.origin, d);
            extra_rays++;
        }
        if (first_t < INFINITY) {
            shown += 1.0f;
            if (fog.x > 0.0f)
                c = fogged(sky, fog, primary.org, primary.dir, first_t, c);
        }
        /* Clamp first: an edge against a bright sky blends evenly. */
        sum += min(c * camera.exposure, 1.0f);
    }
    const float3 c = sum / (float)end_sample;
    image[p] = (uchar4)(srgb_code(srgb_levels, srgb_buckets, c.x),
                        srgb_code(srgb_levels, srgb_buckets, c.y),
                        srgb_code(srgb_levels, srgb_buckets, c.z), 255);
    if (end_sample < n_samples || sampling.keep_sums)
        sums[p] = (float4)(sum, shown);
    rays[p] = pixel_rays + (end_sample - first_sample) + extra_rays;
}

#ifdef FORESTCL_BVH_CL
/* camera_ray for the pixels (x, y) of the packet's lanes at once: the same arithmetic, so the
 * same rays. */
HOT void camera_packet(const Camera *camera, __global const float2 *samples, const pint x,
                       const pint y, const int s, PacketRays *r)
{
    const pfloat sx = 2.0f * (convert_pfloat(x) + samples[s].x) / (float)camera->width - 1.0f;
    const pfloat sy = 1.0f - 2.0f * (convert_pfloat(y) + samples[s].y) / (float)camera->height;
    const float4 f = camera->forward, right = camera->right, up = camera->up;
    const pfloat dx = f.x + sx * right.x + sy * up.x;
    const pfloat dy = f.y + sx * right.y + sy * up.y;
    const pfloat dz = f.z + sx * right.z + sy * up.z;
    const pfloat n = sqrt(dx * dx + dy * dy + dz * dz);
    r->ox = (pfloat)(camera->eye.x);
    r->oy = (pfloat)(camera->eye.y);
    r->oz = (pfloat)(camera->eye.z);
    r->dx = dx / n;
    r->dy = dy / n;
    r->dz = dz / n;
}

/* The render kernel's work-item (TILE x TILE squares, row by row in each) whose pixel lane k of
 * the packet of work-items q0 .. q0 + PACKET - 1 traces: the packets of a square are its
 * blocks four pixels wide and PACKET / 4 high, two blocks a row. */
#if TILE != 8
#error "lane_item lays a square's packets out two blocks of four pixels a row"
#endif
HOT int lane_item(const int q0, const int k)
{
    const int base = q0 - q0 % (TILE * TILE), j = (q0 % (TILE * TILE)) / PACKET;
    return base + ((j / 2) * (PACKET / 4) + k / 4) * TILE + (j % 2) * 4 + k % 4;
}

/* The camera hits of the render kernel's work-items first .. end - 1 (first a multiple of
 * PACKET) for samples first_sample .. end_sample - 1, PACKET work-items' rays a packet
 * (packet.cl; a block of a TILE x TILE square, lane_item): for work-item q and sample s, (t
 * as int bits, the triangle, its slot BLOCK_WIDTH * block + lane, its instance record; the
 * triangle -1 and t inf for a miss) at packet_hits[(q - first) * (end_sample - first_sample)
 * + s - first_sample]. A work-item past the window's edge traces its nearest pixel inside it,
 * for nothing. */
KERNEL void camera_hits(ACCEL_PARAMS, const Camera camera, __global const float2 *samples,
                        const Sampling sampling, const Window window, const int first,
                        const int end, __global int4 *packet_hits)
{
    const int q0 = first + PACKET * (int)get_global_id(0);
    if (q0 >= end)
        return;
    const Accel a = ACCEL_INIT;
    const int first_sample = sampling.first_sample, n = sampling.end_sample - first_sample;
    IntLanes item, x, y;   /* the lanes' work-items and pixels (past the window's edge its
                            * nearest inside it) */
    for (int k = 0; k < PACKET; k++) {
        item.s[k] = lane_item(q0, k);
        const int2 w = window_pixel(&window, item.s[k]);
        x.s[k] = window.x + min(w.x, window.width - 1);
        y.s[k] = window.y + min(w.y, window.height - 1);
    }
    for (int s = first_sample; s < sampling.end_sample; s++) {
        PacketRays rays;
        camera_packet(&camera, samples, x.v, y.v, s, &rays);
        const PacketHits h = walk_packet(&a, &rays);
        const Lanes t = { h.t };
        const IntLanes prim = { h.prim }, block = { h.block }, lane = { h.lane };
        const IntLanes instance = { h.instance };
        for (int k = 0; k < PACKET; k++)
            packet_hits[(item.s[k] - first) * n + s - first_sample] =
                (int4)(as_int(t.s[k]), prim.s[k], BLOCK_WIDTH * block.s[k] + lane.s[k],
                       instance.s[k]);
    }
}
#endif

#endif  /* FORESTCL_RENDER_CL */
