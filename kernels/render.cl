/* One work-item per pixel of the range first .. end - 1 (row-major): a pinhole camera ray,
 * its nearest hit, shading or the background, the 8-bit colour, and the number of rays
 * traced for the pixel (primary plus shadow) for the statistics. The global size may be
 * padded up to a multiple of the work-group size; the extra work-items do nothing.
 *
 * forward points at the image centre; right and up span half the image width and height. */
__kernel void render(ACCEL_PARAMS, __global const int *material_ids,
                     __global const float4 *materials, __global const float4 *lights,
                     const int n_lights, const float4 eye, const float4 forward,
                     const float4 right, const float4 up, const int width, const int height,
                     const float4 ambient, const float4 background, const int first,
                     const int end, __global uchar4 *image, __global int *rays)
{
    const int p = first + (int)get_global_id(0);
    if (p >= end)
        return;
    const Accel a = ACCEL_INIT;
    const int x = p % width, y = p / width;
    const float sx = 2.0f * ((float)x + 0.5f) / (float)width - 1.0f;
    const float sy = 1.0f - 2.0f * ((float)y + 0.5f) / (float)height;
    const Ray ray = make_ray(eye.xyz, normalize(forward.xyz + sx * right.xyz + sy * up.xyz));

    Hit hit = no_hit(INFINITY);
    traverse(&a, &ray, &hit, false);
    int shadow_rays = 0;
    const float3 c = hit.prim >= 0
        ? shade(&a, &ray, &hit, material_ids, materials, lights, n_lights, ambient.xyz, &shadow_rays)
        : background.xyz;
    image[p] = (uchar4)(convert_uchar3_sat_rte(c * 255.0f), 255);
    rays[p] = 1 + shadow_rays;
}
