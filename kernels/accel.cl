/* traverse(), the acceleration structure's walk: the two-level BVH's (bvh.cl), or with
 * ACCEL_SPHERES defined the paper's bounding spheres' (spheres.cl). forestcl/trace/device.py,
 * which inlines every #include itself, puts the Renderer's accel file here instead. */
#ifndef FORESTCL_ACCEL_CL
#define FORESTCL_ACCEL_CL

#ifdef ACCEL_SPHERES
#include "spheres.cl"
#else
#include "bvh.cl"
#endif

#endif  /* FORESTCL_ACCEL_CL */
