/* The paper's acceleration: each instance's bounding sphere, then all of its prototype's
 * triangles. bounds holds (centre, radius) per instance in world space and links the range
 * of each prototype's triangle4 blocks: prototype p owns blocks links[p] .. links[p + 1] - 1. */
#ifndef FORESTCL_SPHERES_CL
#define FORESTCL_SPHERES_CL

#include "triangle.cl"
#include "instance.cl"

/* The paper's geometric test, for any direction length: the ray meets the sphere ahead of
 * its origin, or starts inside it. The host pads radii against rounding. */
HOT bool hits_sphere(const Ray *r, const float4 sphere)
{
    const float3 so = sphere.xyz - r->org;
    const float so2 = dot(so, so);
    const float r2 = sphere.w * sphere.w;
    if (so2 <= r2)
        return true;
    const float t_ca = dot(so, r->dir);
    if (t_ca < 0.0f)
        return false;
    const float d2 = so2 - t_ca * t_ca / dot(r->dir, r->dir);
    return r2 - d2 >= 0.0f;
}

HOT void traverse(const Accel *a, const Ray *world, Hit *hit, const bool any_hit)
{
    for (int i = 0; i < a->n_instances; i++) {
        if (!hits_sphere(world, a->bounds[i]))
            continue;
        __global const Instance *m = a->instances + i;
        const int4 info = m->info;
        const int prototype = INSTANCE_ENTRY(info);
        const Ray r = INSTANCE_MOVES(info) ? object_ray(m, world) : *world;
        for (int b = a->links[prototype]; b < a->links[prototype + 1]; b++) {
            if (!any_hit) {
                closest_in_block(a, &r, b, hit, i, INSTANCE_ID(info));
            } else if (any_in_block(a, &r, b, hit)) {
                hit->prim = 0;
                return;
            }
        }
    }
}

#endif  /* FORESTCL_SPHERES_CL */
