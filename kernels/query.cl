/* Ray queries on the scene's acceleration structure, one work-item per ray of the range
 * first .. end - 1; origins and directions are packed float32 triples. */
#ifndef FORESTCL_QUERY_CL
#define FORESTCL_QUERY_CL

#include "ray.cl"
#include ACCEL_FILE   /* traverse(): bvh.cl or spheres.cl, the Renderer's accel */
#include "packet.cl"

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

#ifdef FORESTCL_BVH_CL
/* intersect_rays for rays first .. end - 1 in packets of PACKET neighbours (packet.cl), one a
 * work-item; the last packet's missing lanes trace the last ray again, for nothing. */
KERNEL void intersect_packets(ACCEL_PARAMS, __global const float *origins,
                              __global const float *directions, const int first, const int end,
                              __global float *t_hit, __global int *prim_hit,
                              __global int *instance_hit)
{
    const int i0 = first + PACKET * (int)get_global_id(0);
    if (i0 >= end)
        return;
    const Accel a = ACCEL_INIT;
    Lanes ox, oy, oz, dx, dy, dz;
    for (int k = 0; k < PACKET; k++) {
        const int i = min(i0 + k, end - 1);
        ox.s[k] = origins[3 * i];
        oy.s[k] = origins[3 * i + 1];
        oz.s[k] = origins[3 * i + 2];
        dx.s[k] = directions[3 * i];
        dy.s[k] = directions[3 * i + 1];
        dz.s[k] = directions[3 * i + 2];
    }
    const PacketRays rays = { ox.v, oy.v, oz.v, dx.v, dy.v, dz.v };
    const PacketHits h = walk_packet(&a, &rays);
    const Lanes t = { h.t };
    const IntLanes prim = { h.prim }, id = { h.id };
    for (int k = 0; k < PACKET && i0 + k < end; k++) {
        t_hit[i0 + k] = t.s[k];
        prim_hit[i0 + k] = prim.s[k];
        instance_hit[i0 + k] = prim.s[k] >= 0 ? id.s[k] : -1;
    }
}
#endif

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
