/* Instances: a prototype's triangles placed in the world by an affine transform. A record
 * is INSTANCE_SIZE float4: the three rows of the object-from-world affine (x_object =
 * row . (x, 1)), then as int bits (bvh: where this TLAS leaf enters the prototype's BLAS, a
 * node or a leaf link, its root or below it; spheres: the prototype; the instance's
 * number; 1 if it moves its prototype, 0 for the identity; 0). */

#ifndef INSTANCE_SIZE
#error "the instance record comes from the host (forestcl/trace/layout.py)"
#endif

/* The world ray in the instance's object space. The direction is not renormalised, so a
 * hit's t is the same in both spaces and hits in different instances compare directly. */
HOT Ray object_ray(__global const float4 *m, const Ray *world)
{
    const float3 o = world->org, d = world->dir;
    const float3 org = (float3)(m[0].x * o.x + m[0].y * o.y + m[0].z * o.z + m[0].w,
                                m[1].x * o.x + m[1].y * o.y + m[1].z * o.z + m[1].w,
                                m[2].x * o.x + m[2].y * o.y + m[2].z * o.z + m[2].w);
    const float3 dir = (float3)(m[0].x * d.x + m[0].y * d.y + m[0].z * d.z,
                                m[1].x * d.x + m[1].y * d.y + m[1].z * d.z,
                                m[2].x * d.x + m[2].y * d.y + m[2].z * d.z);
    return make_ray(org, dir);
}

/* A normal of the prototype in world space: through the transpose of the object-from-world
 * linear part (the inverse transpose of the instance's transform); unnormalised. */
inline float3 world_normal(__global const float4 *m, const float3 n)
{
    return m[0].xyz * n.x + m[1].xyz * n.y + m[2].xyz * n.z;
}
