/* The device BVH builder: item boxes, Morton codes, a stable radix sort, and PLOC clustering
 * (Meister and Bittner, "Parallel Locally-Ordered Clustering for Bounding Volume Hierarchy
 * Construction", TVCG 2018) into a binary tree; forestcl/trace/build.py drives the kernels
 * and collapses the tree into the 8-wide nodes the traversal reads.
 *
 * Every result is the same whatever the device, the compute units or the work-group size:
 * no atomics, no local memory, no floating-point sum whose order depends on the launch. Work
 * that runs along an array (a histogram, a scatter, a prefix sum) is cut into fixed chunks
 * that one work-item each walks in order.
 *
 * Many trees build in one launch: items carry their group (a BLAS each), the sort keeps
 * groups apart (the group is the key's high bits) and clusters only merge within a group. */
#ifndef FORESTCL_BUILD_CL
#define FORESTCL_BUILD_CL

#pragma OPENCL FP_CONTRACT OFF

#if !defined(RADIX_BITS) || !defined(NEIGHBOURS) || !defined(NODE_WIDTH) || !defined(NODE_ROWS) \
    || !defined(NODE_CHILD_ROW) || !defined(BLOCK_WIDTH) || !defined(BLOCK_ROWS) \
    || !defined(BLOCK_PRIM_ROW) || !defined(LEAF_SIZE)
#error "the builder's constants and the BVH's layout come from the host (forestcl/trace/layout.py)"
#endif
#define RADIX (1 << RADIX_BITS)
#if 2 * NEIGHBOURS + 1 > 32
#error "ploc_nearest keeps a bit for each place of its window in a uint"
#endif

/* PoCL calls its built-ins (fmin, min, select, clamp) out of line: in these short kernels that
 * cost more than their arithmetic, so the hot ones use operators. The boxes are finite, so MIN
 * and MAX give what fmin and fmax would. */
#define MIN(a, b) ((a) < (b) ? (a) : (b))
#define MAX(a, b) ((a) > (b) ? (a) : (b))

/* Intel's CPU runtime runs neighbouring work-items in the lanes of one SIMD register unless a
 * kernel states a vector width of its own (vec_type_hint). That suits a kernel whose work-items
 * read neighbouring places (ploc_nearest); where each work-item walks data of its own (a chunk
 * of an array, a leaf's subtree, a cluster's partner, a triangle's nine floats) every load
 * becomes a gather and every loop runs as long as its longest lane: those kernels are marked
 * ON_ITS_OWN, which that runtime runs one work-item at a time. Other devices take the hint as
 * no more than that. */
#define ON_ITS_OWN __attribute__((vec_type_hint(float4)))

/* ---- items: boxes, groups, Morton codes ---------------------------------------------- */

/* The box of each triangle (T, 3, 3 floats). */
ON_ITS_OWN
__kernel void triangle_boxes(__global const float *triangles, int n,
                             __global float4 *item_lo, __global float4 *item_hi)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    __global const float *t = triangles + 9 * (size_t)i;
    float4 a = (float4)(t[0], t[1], t[2], 0.0f), b = (float4)(t[3], t[4], t[5], 0.0f);
    float4 c = (float4)(t[6], t[7], t[8], 0.0f);
    item_lo[i] = MIN(MIN(a, b), c);
    item_hi[i] = MAX(MAX(a, b), c);
}

/* Per group g (items ranges[g] .. ranges[g + 1] - 1): the box of its item centroids, and
 * each item's group number. A work-item per group. */
ON_ITS_OWN
__kernel void group_bounds(__global const float4 *item_lo, __global const float4 *item_hi,
                           __global const int *ranges, int n_groups, __global int *item_group,
                           __global float4 *group_lo, __global float4 *group_hi)
{
    int g = get_global_id(0);
    if (g >= n_groups)
        return;
    float4 lo = (float4)(INFINITY), hi = (float4)(-INFINITY);
    for (int i = ranges[g]; i < ranges[g + 1]; i++) {
        float4 c = 0.5f * (item_lo[i] + item_hi[i]);
        lo = MIN(lo, c);
        hi = MAX(hi, c);
        item_group[i] = g;
    }
    group_lo[g] = lo;
    group_hi[g] = hi;
}

/* Up to 21 bits of x spread to every third bit. */
ulong spread_bits(ulong x)
{
    x &= 0x1fffffUL;
    x = (x | (x << 32)) & 0x1f00000000ffffUL;
    x = (x | (x << 16)) & 0x1f0000ff0000ffUL;
    x = (x | (x << 8)) & 0x100f00f00f00f00fUL;
    x = (x | (x << 4)) & 0x10c30c30c30c30c3UL;
    x = (x | (x << 2)) & 0x1249249249249249UL;
    return x;
}

/* The sort key of each item: its group above the Morton code of its centroid in the group's
 * centroid box, `axis_bits` per axis (as many as the 64 bits leave beside the group: a far
 * field many times the forest's size must not squeeze the trees into a few cells), scaled as
 * a cube (by the longest side) so that tall trees keep their shape. */
ON_ITS_OWN
__kernel void morton_keys(__global const float4 *item_lo, __global const float4 *item_hi,
                          __global const int *item_group, __global const float4 *group_lo,
                          __global const float4 *group_hi, int n, int axis_bits,
                          __global ulong *keys, __global int *values)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    int g = item_group[i];
    float4 extent = group_hi[g] - group_lo[g];
    float side = MAX(MAX(extent.x, extent.y), extent.z);
    float cells = (float)(1 << axis_bits);
    float scale = side > 0.0f ? cells / side : 0.0f;
    float4 q = MIN(MAX((0.5f * (item_lo[i] + item_hi[i]) - group_lo[g]) * scale, (float4)(0.0f)),
                   (float4)(cells - 1.0f));
    /* Through int (q is below 2^21): one instruction, where float to ulong is several. */
    ulong code = (spread_bits((ulong)(int)q.x) << 2) | (spread_bits((ulong)(int)q.y) << 1)
                 | spread_bits((ulong)(int)q.z);
    keys[i] = ((ulong)g << (3 * axis_bits)) | code;
    values[i] = i;
}

/* ---- prefix sums and the radix sort ---------------------------------------------------- */

/* Exclusive prefix sums in three launches: each chunk's sum, the chunk sums scanned by one
 * work-item (there are few), then each chunk scanned from its offset. */
ON_ITS_OWN
__kernel void scan_chunk_sums(__global const int *x, int n, int chunk, int n_chunks,
                              __global int *sums)
{
    int w = get_global_id(0);
    if (w >= n_chunks)
        return;
    int end = min(n, (w + 1) * chunk), s = 0;
    for (int i = w * chunk; i < end; i++)
        s += x[i];
    sums[w] = s;
}

ON_ITS_OWN
__kernel void scan_sums(__global int *sums, int n_chunks, __global int *total)
{
    if (get_global_id(0) != 0)
        return;
    int s = 0;
    for (int w = 0; w < n_chunks; w++) {
        int v = sums[w];
        sums[w] = s;
        s += v;
    }
    total[0] = s;
}

ON_ITS_OWN
__kernel void scan_chunks(__global const int *x, int n, int chunk, int n_chunks,
                          __global const int *sums, __global int *out)
{
    int w = get_global_id(0);
    if (w >= n_chunks)
        return;
    int end = min(n, (w + 1) * chunk), s = sums[w];
    for (int i = w * chunk; i < end; i++) {
        int v = x[i];
        out[i] = s;
        s += v;
    }
}

/* One pass of a least-significant-digit radix sort over RADIX_BITS bits from `shift`: each
 * chunk's digit histogram, digit-major (counts[digit * n_chunks + chunk]), so that its
 * exclusive prefix sum is where each chunk writes each digit; then the stable scatter. */
ON_ITS_OWN
__kernel void radix_count(__global const ulong *keys, int n, int chunk, int n_chunks, int shift,
                          __global int *counts)
{
    int w = get_global_id(0);
    if (w >= n_chunks)
        return;
    int histogram[RADIX];
    for (int d = 0; d < RADIX; d++)
        histogram[d] = 0;
    int end = min(n, (w + 1) * chunk);
    for (int i = w * chunk; i < end; i++)
        histogram[(keys[i] >> shift) & (RADIX - 1)]++;
    for (int d = 0; d < RADIX; d++)
        counts[d * n_chunks + w] = histogram[d];
}

ON_ITS_OWN
__kernel void radix_scatter(__global const ulong *keys, __global const int *values, int n,
                            int chunk, int n_chunks, int shift, __global const int *offsets,
                            __global ulong *keys_out, __global int *values_out)
{
    int w = get_global_id(0);
    if (w >= n_chunks)
        return;
    int at[RADIX];
    for (int d = 0; d < RADIX; d++)
        at[d] = offsets[d * n_chunks + w];
    int end = min(n, (w + 1) * chunk);
    for (int i = w * chunk; i < end; i++) {
        ulong k = keys[i];
        int p = at[(k >> shift) & (RADIX - 1)]++;
        keys_out[p] = k;
        values_out[p] = values[i];
    }
}

/* ---- PLOC ------------------------------------------------------------------------------ */

/* A round's clusters are arrays in Morton order: the node each stands for, its box as six
 * rows of floats (lo.x, lo.y, lo.z, hi.x, hi.y, hi.z; `stride` apart), its group and its first
 * item's place in the group. Boxes and groups sit NEIGHBOURS places in from each end of their
 * arrays, so that every place of a cluster's window lies in them and loads without a test. */

ON_ITS_OWN
__kernel void ploc_leaves(__global const float4 *item_lo, __global const float4 *item_hi,
                          __global const ulong *keys, int group_shift,
                          __global const int *order, __global const int *ranges, int n,
                          int stride,
                          __global float4 *node_lo, __global float4 *node_hi,
                          __global int2 *node_children, __global int *node_count,
                          __global int *cluster_node, __global float *cluster_box,
                          __global int *cluster_group, __global int *cluster_first)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    float4 lo = item_lo[order[i]], hi = item_hi[order[i]];
    int g = (int)(keys[i] >> group_shift);
    int p = i + NEIGHBOURS;
    node_lo[i] = lo;
    node_hi[i] = hi;
    node_children[i] = (int2)(-1);
    node_count[i] = 1;
    cluster_node[i] = i;
    cluster_box[p] = lo.x;
    cluster_box[stride + p] = lo.y;
    cluster_box[2 * stride + p] = lo.z;
    cluster_box[3 * stride + p] = hi.x;
    cluster_box[4 * stride + p] = hi.y;
    cluster_box[5 * stride + p] = hi.z;
    cluster_group[p] = g;
    cluster_first[i] = i - ranges[g];
}

/* The golden-ratio step that spreads the smaller place of a pair before the larger joins it. */
#define PAIR_STEP 0x9e3779b9u

/* A hash of a pair of clusters, the same either way round, from numbers that do not depend
 * on what else is in the batch: each cluster's first item's place within its group (then
 * Wellons' "lowbias32", as shade.cl's hash32). */
uint pair_hash(int i, int j)
{
    uint x = (uint)min(i, j) * PAIR_STEP ^ (uint)max(i, j);
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    return x ^ (x >> 16);
}

/* Half the area of the box of the cluster at place q merged with the box lo, hi: the same
 * operations, in the same order, as half_area(MIN(..), MAX(..)). */
float merged_area(__global const float *box, int stride, int q, float4 lo, float4 hi)
{
    float dx = MAX(box[3 * stride + q], hi.x) - MIN(box[q], lo.x);
    float dy = MAX(box[4 * stride + q], hi.y) - MIN(box[stride + q], lo.y);
    float dz = MAX(box[5 * stride + q], hi.z) - MIN(box[2 * stride + q], lo.z);
    return dx * dy + dy * dz + dz * dx;
}

/* Each cluster's nearest neighbour among the NEIGHBOURS on either side in the same group: the
 * one whose merged box has the smallest area. Pairs are ordered by (area, pair hash, index),
 * one order for every cluster, so the smallest pair is always mutual and every round merges
 * something; the hash rather than the index breaks ties so that equal boxes (degenerate
 * input) pair up evenly instead of in one long chain. -1: no neighbour.
 *
 * Plain scalar code, one load per box row and place: neighbouring work-items read
 * neighbouring places, so a compiler that packs work-items into SIMD lanes (as Intel's CPU
 * runtime does) makes each a vector load. The hashes are taken only where neighbours tie
 * for the smallest area, for those alone. */
__kernel void ploc_nearest(__global const float *cluster_box, __global const int *cluster_group,
                           __global const int *cluster_first, int n, int stride,
                           __global int *nearest)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    int p = i + NEIGHBOURS;
    float4 lo = (float4)(cluster_box[p], cluster_box[stride + p], cluster_box[2 * stride + p], 0.0f);
    float4 hi = (float4)(cluster_box[3 * stride + p], cluster_box[4 * stride + p],
                         cluster_box[5 * stride + p], 0.0f);
    int g = cluster_group[p];
    float best = INFINITY;
    int best_j = -1;
    uint tied = 0;          /* a bit for each place at the smallest area so far */
    #pragma unroll
    for (int k = -NEIGHBOURS; k <= NEIGHBOURS; k++) {
        int j = i + k;
        /* Loaded whether or not the place is a neighbour (the padding keeps it in the
         * arrays): a branch round the loads would cost more than they do. */
        float area = merged_area(cluster_box, stride, p + k, lo, hi);
        area = k != 0 && j >= 0 && j < n && cluster_group[p + k] == g ? area : INFINITY;
        uint bit = 1u << (k + NEIGHBOURS);
        tied = area == best ? tied | bit : area < best ? bit : tied;
        best_j = area < best ? j : best_j;      /* the first, the lowest index, of equals */
        best = MIN(area, best);
    }
    /* Among several at the smallest area (a cluster whose box holds its neighbours' meets
     * its own area again and again), the pair hash; the first of them is best_j. */
    tied &= tied - 1;
    if (tied && best < INFINITY) {
        int first = cluster_first[i];
        uint best_hash = pair_hash(first, cluster_first[best_j]);
        do {
            int j = i - NEIGHBOURS + (31 - clz(tied & -tied));
            tied &= tied - 1;
            uint hash = pair_hash(first, cluster_first[j]);
            best_j = hash < best_hash ? j : best_j;
            best_hash = hash < best_hash ? hash : best_hash;
        } while (tied);
    }
    nearest[i] = best_j;
}

/* flags[i]: cluster i makes a new node (it and its nearest are each other's, and i is the
 * lower); flags[n + i]: a cluster stays at i's place (merged there, or not merged). Their
 * prefix sum numbers the new nodes and places the next round's clusters. */
ON_ITS_OWN
__kernel void ploc_flags(__global const int *nearest, int n, __global int *flags)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    int j = nearest[i];
    int mutual = j >= 0 && nearest[j] == i;
    flags[i] = mutual && i < j;
    flags[n + i] = !mutual || i < j;
}

ON_ITS_OWN
__kernel void ploc_merge(__global const int *cluster_node, __global const float *cluster_box,
                         __global const int *cluster_group, __global const int *cluster_first,
                         int n, int stride, __global const int *nearest,
                         __global const int *placed, int next_node, __global float4 *node_lo,
                         __global float4 *node_hi, __global int2 *node_children,
                         __global int *node_count, __global int *node_out,
                         __global float *box_out, __global int *group_out,
                         __global int *first_out)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    int j = nearest[i];
    int mutual = j >= 0 && nearest[j] == i;
    if (mutual && i > j)
        return;
    int p = i + NEIGHBOURS;
    int c = cluster_node[i], first = cluster_first[i];
    float box[6];
    for (int r = 0; r < 6; r++)
        box[r] = cluster_box[r * stride + p];
    if (mutual) {
        int q = j + NEIGHBOURS, other = cluster_node[j];
        for (int r = 0; r < 3; r++) {
            box[r] = MIN(box[r], cluster_box[r * stride + q]);
            box[r + 3] = MAX(box[r + 3], cluster_box[(r + 3) * stride + q]);
        }
        int id = next_node + placed[i];
        node_lo[id] = (float4)(box[0], box[1], box[2], 0.0f);
        node_hi[id] = (float4)(box[3], box[4], box[5], 0.0f);
        node_children[id] = (int2)(c, other);
        node_count[id] = node_count[c] + node_count[other];
        first = MIN(first, cluster_first[j]);
        c = id;
    }
    int at = placed[n + i] - placed[n];
    node_out[at] = c;
    for (int r = 0; r < 6; r++)
        box_out[r * stride + at + NEIGHBOURS] = box[r];
    group_out[at + NEIGHBOURS] = cluster_group[p];
    first_out[at] = first;
}

/* ---- the collapse into 8-wide nodes ---------------------------------------------------- */

float half_area(float4 lo, float4 hi)
{
    float4 d = hi - lo;
    return d.x * d.y + d.y * d.z + d.z * d.x;
}


/* One level of wide nodes: each starts from a binary node of the frontier and keeps opening
 * its largest-area child of more than max_leaf items (the first on a tie) until it has
 * NODE_WIDTH children (Embree's collapse). flags[k]: slot k is an inner child (a wide node of
 * the next level); flags[8n + k]: it is a leaf (its subtree's items in one leaf). */
ON_ITS_OWN
__kernel void collapse_open(__global const int *frontier, int n, __global const float4 *node_lo,
                            __global const float4 *node_hi, __global const int2 *node_children,
                            __global const int *node_count, int max_leaf, __global int *slots,
                            __global int *flags)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    int s[NODE_WIDTH];
    int used = 1;
    s[0] = frontier[i];
    while (used < NODE_WIDTH) {
        int pick = -1;
        float best = -1.0f;
        for (int k = 0; k < used; k++) {
            if (node_count[s[k]] > max_leaf) {
                float area = half_area(node_lo[s[k]], node_hi[s[k]]);
                if (area > best) {
                    best = area;
                    pick = k;
                }
            }
        }
        if (pick < 0)
            break;
        int2 c = node_children[s[pick]];
        s[pick] = c.x;
        s[used++] = c.y;
    }
    for (int k = 0; k < NODE_WIDTH; k++) {
        int slot = k < used ? s[k] : -1;
        int count = slot >= 0 ? node_count[slot] : 0;
        slots[NODE_WIDTH * i + k] = slot;
        flags[NODE_WIDTH * i + k] = count > max_leaf;
        flags[NODE_WIDTH * (n + i) + k] = count > 0 && count <= max_leaf;
    }
}

/* The level's node records in the traversal's layout (kernels/bvh.cl): rows lo.x, hi.x, lo.y,
 * hi.y, lo.z, hi.z of the eight children, then their links (a node >= 0, a leaf ~b, which the
 * host makes a link to the leaf's first block; an empty slot has -1 and an empty box), then a
 * pad row. Inner children go to the next frontier, leaves to block_nodes, both in slot order. */
ON_ITS_OWN
__kernel void collapse_write(__global const int *slots, int n, __global const int *flags,
                             __global const int *placed, __global const float4 *node_lo,
                             __global const float4 *node_hi, int next_first, int block_first,
                             __global float *records, __global int *next_frontier,
                             __global int *block_nodes)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    __global float *r = records + (size_t)i * NODE_ROWS * NODE_WIDTH;
    int leaf_base = placed[NODE_WIDTH * n];
    for (int k = 0; k < NODE_WIDTH; k++) {
        int j = NODE_WIDTH * i + k;
        int slot = slots[j];
        int link = -1;          /* block 0's link is ~0 = -1 too: its box tells them apart */
        float4 lo = (float4)(INFINITY), hi = (float4)(-INFINITY);
        if (flags[j]) {
            link = next_first + placed[j];
            next_frontier[placed[j]] = slot;
        } else if (flags[NODE_WIDTH * n + j]) {
            int block = block_first + placed[NODE_WIDTH * n + j] - leaf_base;
            link = ~block;
            block_nodes[block] = slot;
        }
        if (flags[j] || flags[NODE_WIDTH * n + j]) {
            lo = node_lo[slot];
            hi = node_hi[slot];
        }
        r[0 * NODE_WIDTH + k] = lo.x;
        r[1 * NODE_WIDTH + k] = hi.x;
        r[2 * NODE_WIDTH + k] = lo.y;
        r[3 * NODE_WIDTH + k] = hi.y;
        r[4 * NODE_WIDTH + k] = lo.z;
        r[5 * NODE_WIDTH + k] = hi.z;
        r[NODE_CHILD_ROW * NODE_WIDTH + k] = as_float(link);
        r[(NODE_CHILD_ROW + 1) * NODE_WIDTH + k] = 0.0f;
    }
}

/* Each leaf's triangle count, for the host to lay its blocks out (bvh.leaf_layout). */
ON_ITS_OWN
__kernel void leaf_sizes(__global const int *leaf_nodes, int n_leaves,
                         __global const int *node_count, __global int *sizes)
{
    int b = get_global_id(0);
    if (b < n_leaves)
        sizes[b] = node_count[leaf_nodes[b]];
}

/* Each leaf's triangles, in its subtree's left-to-right order, into triangle4 blocks from
 * block leaf_first[b] on, as many as they fill (rows v0.xyz, v1.xyz, v2.xyz, then the
 * triangle's index as int bits; the last block's padding lanes are all zeros with index -1):
 * the leaf's lane k is lane k % BLOCK_WIDTH of its block k / BLOCK_WIDTH. */
ON_ITS_OWN
__kernel void pack_blocks(__global const int *leaf_nodes, __global const int *leaf_first,
                          int n_leaves, __global const int2 *node_children,
                          __global const int *order, __global const float *triangles,
                          __global float *packed)
{
    int b = get_global_id(0);
    if (b >= n_leaves)
        return;
    __global float *out = packed + (size_t)leaf_first[b] * BLOCK_ROWS * BLOCK_WIDTH;
    int stack[LEAF_SIZE];
    int top = 0, lane = 0;
    stack[top++] = leaf_nodes[b];
    while (top > 0) {
        int node = stack[--top];
        int2 c = node_children[node];
        if (c.x >= 0) {
            stack[top++] = c.y;
            stack[top++] = c.x;
            continue;
        }
        int prim = order[node];
        __global float *block = out + BLOCK_ROWS * BLOCK_WIDTH * (lane / BLOCK_WIDTH);
        for (int row = 0; row < BLOCK_PRIM_ROW; row++)
            block[row * BLOCK_WIDTH + lane % BLOCK_WIDTH] = triangles[9 * (size_t)prim + row];
        block[BLOCK_PRIM_ROW * BLOCK_WIDTH + lane % BLOCK_WIDTH] = as_float(prim);
        lane++;
    }
    for (; lane < BLOCK_WIDTH || lane % BLOCK_WIDTH; lane++) {
        __global float *block = out + BLOCK_ROWS * BLOCK_WIDTH * (lane / BLOCK_WIDTH);
        for (int row = 0; row < BLOCK_PRIM_ROW; row++)
            block[row * BLOCK_WIDTH + lane % BLOCK_WIDTH] = 0.0f;
        block[BLOCK_PRIM_ROW * BLOCK_WIDTH + lane % BLOCK_WIDTH] = as_float(-1);
    }
}

#endif  /* FORESTCL_BUILD_CL */
