/* The paper's acceleration: each object's bounding sphere, then all of that object's
 * triangles. bounds holds (centre, radius) per object and links the range of its triangle4
 * blocks: object o owns blocks links[o] .. links[o + 1] - 1. */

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

HOT void traverse(const Accel *a, const Ray *r, Hit *hit, const bool any_hit)
{
    for (int o = 0; o < a->count; o++) {
        if (!hits_sphere(r, a->bounds[o]))
            continue;
        for (int b = a->links[o]; b < a->links[o + 1]; b++) {
            if (!any_hit) {
                closest_in_block(a, r, b, hit);
            } else if (any_in_block(a, r, b, hit)) {
                hit->prim = 0;
                return;
            }
        }
    }
}
