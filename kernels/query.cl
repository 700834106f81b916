/* Ray queries on the scene's acceleration structure, one work-item per ray of the range
 * first .. end - 1; origins and directions are packed float32 triples. */
#ifndef FORESTCL_QUERY_CL
#define FORESTCL_QUERY_CL

#include "ray.cl"
#include ACCEL_FILE   /* traverse(): bvh.cl or spheres.cl, the Renderer's accel */

/* Each query kernel's start: its ray i (a work-item past `end` has none) and the accel. */
#define QUERY_RAY                                                                     \
    const int i = first + (int)get_global_id(0);                                      \
    if (i >= end)                                                                     \
        return;                                                                       \
    const Accel a = ACCEL_INIT;                                                       \
    const Ray ray = make_ray(load3(origins, i), load3(directions, i))

KERNEL void intersect_rays(ACCEL_PARAMS, __global const float *origins,
                             __global const float *directions, const int first, const int end,
                             __global float *t_hit, __global int *prim_hit,
                             __global int *instance_hit)
{
    QUERY_RAY;
    Hit hit = no_hit(INFINITY);
    traverse(&a, &ray, &hit, false);
    t_hit[i] = hit.t;
    prim_hit[i] = hit.prim;
    instance_hit[i] = hit.prim >= 0 ? hit.id : -1;
}

KERNEL void occluded_rays(ACCEL_PARAMS, __global const float *origins,
                            __global const float *directions, __global const float *t_max,
                            const int first, const int end, __global uchar *occluded)
{
    QUERY_RAY;
    Hit hit = no_hit(t_max[i]);
    traverse(&a, &ray, &hit, true);
    occluded[i] = hit.prim >= 0;
}

#ifdef COUNT_WALK
/* The walk of each ray, closest hit or (any_hit) occlusion before t_max: per ray its hit
 * (t; the triangle as intersect_rays numbers it, or 0 for an occluded ray, -1 for none) and
 * counts: nodes tested, leaves entered, their triangle blocks, instances entered. */
KERNEL void walk_counts(ACCEL_PARAMS, __global const float *origins,
                        __global const float *directions, __global const float *t_max,
                        const int any_hit, const int first, const int end, __global float *t_hit,
                        __global int *prim_hit, __global int4 *counts)
{
    QUERY_RAY;
    Hit hit = no_hit(t_max[i]);
    if (any_hit)    /* two calls, so that each inlined walk folds its flag away */
        traverse(&a, &ray, &hit, true);
    else
        traverse(&a, &ray, &hit, false);
    t_hit[i] = hit.t;
    prim_hit[i] = hit.prim;
    counts[i] = (int4)(hit.nodes, hit.leaves, hit.blocks, hit.entries);
}
#endif

#endif  /* FORESTCL_QUERY_CL */
