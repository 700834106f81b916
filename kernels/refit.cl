/* Refitting a BVH to moved triangles (forestcl/trace/refit.py): the nodes' links and the
 * blocks' triangle indices stay as the build made them; every block is packed again from the
 * new triangles and each BLAS leaf's box made from its blocks, a work-item per leaf
 * (refit_leaves), then every other child box from what it holds, one height of nodes per
 * launch, the lowest first, so that a node reads boxes its children's launches wrote
 * (refit_nodes): each node's own box, the union of its children's, two float4 in `boxes`, a
 * parent's read of a child 2 loads rather than the child's 48 rows. A TLAS leaf (an
 * instance) gets the world box of the BLAS node or leaf it enters.
 *
 * Every result is the same whatever the device, the compute units or the work-group size:
 * each work-item writes its own node's rows, and a box is a min and max, exact in float. */
#ifndef FORESTCL_REFIT_CL
#define FORESTCL_REFIT_CL

#pragma OPENCL FP_CONTRACT OFF

#if !defined(NODE_WIDTH) || !defined(NODE_ROWS) || !defined(NODE_CHILD_ROW) \
    || !defined(BLOCK_WIDTH) || !defined(BLOCK_ROWS) || !defined(BLOCK_PRIM_ROW) \
    || !defined(BLOCK_CUTOUT) || !defined(LEAF_COUNT_BITS) || !defined(INSTANCE_SIZE) \
    || !defined(BOX_PAD)
#error "the BVH's layout comes from the host (forestcl/trace/layout.py)"
#endif

#define MIN(a, b) ((a) < (b) ? (a) : (b))
#define MAX(a, b) ((a) > (b) ? (a) : (b))

/* Child slot k's box in the node whose rows start at r (w 0). */
inline void child_box(__global const float *r, int k, float4 *lo, float4 *hi)
{
    *lo = (float4)(r[k], r[2 * NODE_WIDTH + k], r[4 * NODE_WIDTH + k], 0.0f);
    *hi = (float4)(r[NODE_WIDTH + k], r[3 * NODE_WIDTH + k], r[5 * NODE_WIDTH + k], 0.0f);
}

/* Child slot k's box set in the node whose rows start at r. */
inline void set_child_box(__global float *r, int k, float4 lo, float4 hi)
{
    r[k] = lo.x;
    r[NODE_WIDTH + k] = hi.x;
    r[2 * NODE_WIDTH + k] = lo.y;
    r[3 * NODE_WIDTH + k] = hi.y;
    r[4 * NODE_WIDTH + k] = lo.z;
    r[5 * NODE_WIDTH + k] = hi.z;
}

/* Block b packed again from the triangles its lanes name (rows v0.xyz, v1.xyz, v2.xyz, a lane
 * per triangle; padding lanes, index -1, stay zeros), and its box into block_box[2b] and
 * [2b + 1], its lanes' lo and hi, grown into lo and hi. */
void pack_block(__global float *blocks, __global const float *triangles, int b,
                __global float4 *block_box, float4 *leaf_lo, float4 *leaf_hi)
{
    __global float *block = blocks + (size_t)b * BLOCK_ROWS * BLOCK_WIDTH;
    int4 prims = vload4(0, (__global const int *)block + BLOCK_PRIM_ROW * BLOCK_WIDTH);
    int lanes[BLOCK_WIDTH] = {prims.x, prims.y, prims.z, prims.w};
    float4 lo = (float4)(INFINITY), hi = (float4)(-INFINITY);
    float rows[BLOCK_PRIM_ROW][BLOCK_WIDTH];
    for (int k = 0; k < BLOCK_WIDTH; k++) {
        int prim = lanes[k];
        __global const float *t = triangles + 9 * (size_t)(prim & ~BLOCK_CUTOUT);
        for (int v = 0; v < 3; v++) {
            float4 p = prim >= 0 ? (float4)(t[3 * v], t[3 * v + 1], t[3 * v + 2], 0.0f)
                                 : (float4)(0.0f);
            rows[3 * v][k] = p.x;
            rows[3 * v + 1][k] = p.y;
            rows[3 * v + 2][k] = p.z;
            if (prim >= 0) {
                lo = MIN(lo, p);
                hi = MAX(hi, p);
            }
        }
    }
    for (int row = 0; row < BLOCK_PRIM_ROW; row++)
        vstore4((float4)(rows[row][0], rows[row][1], rows[row][2], rows[row][3]), 0,
                block + row * BLOCK_WIDTH);
    block_box[2 * (size_t)b] = lo;
    block_box[2 * (size_t)b + 1] = hi;
    *leaf_lo = MIN(*leaf_lo, lo);
    *leaf_hi = MAX(*leaf_hi, hi);
}

/* The BLAS leaves leaf_slots[0 .. n - 1] (each node * NODE_WIDTH + its child slot; every
 * block lies in one, a tree's root being a node): their blocks packed again (pack_block) and
 * their boxes written into their nodes' rows, a work-item per leaf. */
__kernel void refit_leaves(__global float *nodes, __global float *blocks,
                           __global const float *triangles, __global float4 *block_box,
                           __global const int *leaf_slots, int n)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    int slot = leaf_slots[i], k = slot % NODE_WIDTH;
    __global float *r = nodes + (size_t)(slot / NODE_WIDTH) * NODE_ROWS * NODE_WIDTH;
    int leaf = ~as_int(r[NODE_CHILD_ROW * NODE_WIDTH + k]);
    int first = leaf >> LEAF_COUNT_BITS, count = (leaf & ((1 << LEAF_COUNT_BITS) - 1)) + 1;
    float4 lo = (float4)(INFINITY), hi = (float4)(-INFINITY);
    for (int b = first; b < first + count; b++)
        pack_block(blocks, triangles, b, block_box, &lo, &hi);
    set_child_box(r, k, lo, hi);
}

/* The box of the leaf whose link's complement is `leaf` (its first block << LEAF_COUNT_BITS
 * | its blocks - 1): its blocks' boxes' union. */
void leaf_box(__global const float4 *block_box, int leaf, float4 *lo, float4 *hi)
{
    int first = leaf >> LEAF_COUNT_BITS, count = (leaf & ((1 << LEAF_COUNT_BITS) - 1)) + 1;
    *lo = (float4)(INFINITY);
    *hi = (float4)(-INFINITY);
    for (int b = first; b < first + count; b++) {
        *lo = MIN(*lo, block_box[2 * (size_t)b]);
        *hi = MAX(*hi, block_box[2 * (size_t)b + 1]);
    }
}

/* The world box of instance record `k`'s entry (a BLAS node, or a leaf link), through its
 * object-to-world rows, grown as accel.world_boxes grows it (BOX_PAD of its extent from the
 * origin) and by BOX_PAD of the largest term of its sums besides, which covers their rounding
 * in float. */
void instance_box(__global const float4 *boxes, __global const float4 *block_box,
                  __global const float4 *instances, __global const float4 *to_world, int k,
                  float4 *lo, float4 *hi)
{
    int entry = as_int(instances[(size_t)k * INSTANCE_SIZE + 3].x);
    float4 a, b;
    if (entry >= 0) {
        a = boxes[2 * (size_t)entry];
        b = boxes[2 * (size_t)entry + 1];
    } else {
        leaf_box(block_box, ~entry, &a, &b);
    }
    float out_lo[3], out_hi[3];
    float reach = 0.0f, extent = 0.0f;
    for (int i = 0; i < 3; i++) {
        float4 m = to_world[3 * (size_t)k + i];
        float4 p = m * a, q = m * b;      /* each axis' term at the box's two ends */
        float4 small = MIN(p, q), large = MAX(p, q);
        out_lo[i] = m.w + small.x + small.y + small.z;
        out_hi[i] = m.w + large.x + large.y + large.z;
        float4 big = MAX(fabs(p), fabs(q));
        reach = MAX(reach, fabs(m.w) + big.x + big.y + big.z);
        extent = MAX(extent, MAX(fabs(out_lo[i]), fabs(out_hi[i])));
    }
    float pad = BOX_PAD * (2.0f * extent + reach);
    *lo = (float4)(out_lo[0] - pad, out_lo[1] - pad, out_lo[2] - pad, 0.0f);
    *hi = (float4)(out_hi[0] + pad, out_hi[1] + pad, out_hi[2] + pad, 0.0f);
}

/* The child boxes of nodes level_nodes[first .. first + n - 1], all of one height, and each
 * node's own box into boxes[2 node] and [2 node + 1]: an inner child's box is its own
 * (written by a lower launch), a BLAS leaf's as refit_leaves (launched first) wrote it, and
 * below a node from `tlas_first` on, a leaf is an instance record (instance_box). An empty
 * slot (its lo.x +inf) stays empty. */
__kernel void refit_nodes(__global float *nodes, __global float4 *boxes,
                          __global const float4 *block_box, __global const int *level_nodes,
                          int first, int n, int tlas_first, __global const float4 *instances,
                          __global const float4 *to_world)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    int node = level_nodes[first + i];
    __global float *r = nodes + (size_t)node * NODE_ROWS * NODE_WIDTH;
    float4 own_lo = (float4)(INFINITY), own_hi = (float4)(-INFINITY);
    for (int k = 0; k < NODE_WIDTH; k++) {
        if (!(r[k] < INFINITY))
            continue;
        int link = as_int(r[NODE_CHILD_ROW * NODE_WIDTH + k]);
        float4 lo, hi;
        if (link >= 0) {
            lo = boxes[2 * (size_t)link];
            hi = boxes[2 * (size_t)link + 1];
            set_child_box(r, k, lo, hi);
        } else if (node >= tlas_first) {
            instance_box(boxes, block_box, instances, to_world, ~link, &lo, &hi);
            set_child_box(r, k, lo, hi);
        } else {    /* refit_leaves wrote it */
            child_box(r, k, &lo, &hi);
        }
        own_lo = MIN(own_lo, lo);
        own_hi = MAX(own_hi, hi);
    }
    own_lo.w = own_hi.w = 0.0f;
    boxes[2 * (size_t)node] = own_lo;
    boxes[2 * (size_t)node + 1] = own_hi;
}

/* Each node's part of its tree's SAH cost (trace/refit.py Refit.cost): the half areas of its
 * children's boxes, a BLAS leaf's times its float8 tests (two blocks a test), summed, and the
 * half area of its own box (its children's union; 0 where it has none). Nodes from n_blas on
 * are the TLAS's, whose leaves (instances) count once. A work-item per node. */
__kernel void refit_costs(__global const float *nodes, int n_nodes, int n_blas,
                          __global float2 *costs)
{
    int node = get_global_id(0);
    if (node >= n_nodes)
        return;
    __global const float *r = nodes + (size_t)node * NODE_ROWS * NODE_WIDTH;
    float sum = 0.0f;
    float4 lo = (float4)(INFINITY), hi = (float4)(-INFINITY);
    for (int k = 0; k < NODE_WIDTH; k++) {
        if (!(r[k] < INFINITY))
            continue;
        float4 a, b;
        child_box(r, k, &a, &b);
        float4 d = b - a;
        int link = as_int(r[NODE_CHILD_ROW * NODE_WIDTH + k]);
        int tests = link >= 0 || node >= n_blas ? 1 : ((~link & ((1 << LEAF_COUNT_BITS) - 1)) + 2) / 2;
        sum += (d.x * d.y + d.y * d.z + d.z * d.x) * (float)tests;
        lo = MIN(lo, a);
        hi = MAX(hi, b);
    }
    float4 d = hi - lo;
    costs[node] = (float2)(sum, lo.x < INFINITY ? d.x * d.y + d.y * d.z + d.z * d.x : 0.0f);
}

#endif  /* FORESTCL_REFIT_CL */
