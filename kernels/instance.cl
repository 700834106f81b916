/* Instances: a prototype's triangles placed in the world by an affine transform. */
#ifndef FORESTCL_INSTANCE_CL
#define FORESTCL_INSTANCE_CL

#include "ray.cl"

#ifndef INSTANCE_SIZE
#error "the instance record comes from the host (forestcl/trace/layout.py)"
#endif

/* An instance record, layout.INSTANCE: the three rows of the object-from-world affine
 * (x_object = row . (x, 1)), then in one int4, read at once, where this TLAS leaf enters the
 * prototype's BLAS (bvh: a node or a leaf link, its root or below it; spheres: the
 * prototype), the instance's number, whether it moves its prototype (1; 0 for the identity)
 * and a pad. */
struct Instance {
    float4 object_from_world[3];
    int4 info;
};
#define INSTANCE_ENTRY(info) ((info).x)
#define INSTANCE_ID(info) ((info).y)
#define INSTANCE_MOVES(info) ((info).z)
/* The host's record is INSTANCE_SIZE float4 (a negative array size stops the build if not). */
typedef char instance_size_check[sizeof(Instance) == 16 * INSTANCE_SIZE ? 1 : -1];

/* The world ray in the instance's object space. The direction is not renormalised, so a
 * hit's t is the same in both spaces and hits in different instances compare directly. */
HOT Ray object_ray(__global const Instance *instance, const Ray *world)
{
    __global const float4 *m = instance->object_from_world;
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
inline float3 world_normal(__global const Instance *instance, const float3 n)
{
    __global const float4 *m = instance->object_from_world;
    return m[0].xyz * n.x + m[1].xyz * n.y + m[2].xyz * n.z;
}

#endif  /* FORESTCL_INSTANCE_CL */
