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
#pragma OPENCL FP_CONTRACT OFF

#define MORTON_BITS 30          /* 10 per axis */
#define RADIX_BITS 8
#define RADIX (1 << RADIX_BITS)

/* ---- items: boxes, groups, Morton codes ---------------------------------------------- */

/* The box of each triangle (T, 3, 3 floats). */
__kernel void triangle_boxes(__global const float *triangles, int n,
                             __global float4 *item_lo, __global float4 *item_hi)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    __global const float *t = triangles + 9 * (size_t)i;
    float3 a = vload3(0, t), b = vload3(1, t), c = vload3(2, t);
    item_lo[i] = (float4)(fmin(fmin(a, b), c), 0.0f);
    item_hi[i] = (float4)(fmax(fmax(a, b), c), 0.0f);
}

/* Per group g (items ranges[g] .. ranges[g + 1] - 1): the box of its item centroids, and
 * each item's group number. A work-item per group. */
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
        lo = fmin(lo, c);
        hi = fmax(hi, c);
        item_group[i] = g;
    }
    group_lo[g] = lo;
    group_hi[g] = hi;
}

/* 10 bits of x spread to every third bit. */
uint spread_bits(uint x)
{
    x &= 0x3ffu;
    x = (x | (x << 16)) & 0x030000ffu;
    x = (x | (x << 8)) & 0x0300f00fu;
    x = (x | (x << 4)) & 0x030c30c3u;
    x = (x | (x << 2)) & 0x09249249u;
    return x;
}

/* The sort key of each item: its group above the Morton code of its centroid in the group's
 * centroid box, scaled as a cube (by the longest side) so that tall trees keep their shape. */
__kernel void morton_keys(__global const float4 *item_lo, __global const float4 *item_hi,
                          __global const int *item_group, __global const float4 *group_lo,
                          __global const float4 *group_hi, int n,
                          __global ulong *keys, __global int *values)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    int g = item_group[i];
    float4 extent = group_hi[g] - group_lo[g];
    float side = fmax(fmax(extent.x, extent.y), extent.z);
    float scale = side > 0.0f ? 1024.0f / side : 0.0f;
    float4 q = clamp((0.5f * (item_lo[i] + item_hi[i]) - group_lo[g]) * scale, 0.0f, 1023.0f);
    uint code = (spread_bits((uint)q.x) << 2) | (spread_bits((uint)q.y) << 1) | spread_bits((uint)q.z);
    keys[i] = ((ulong)g << MORTON_BITS) | code;
    values[i] = i;
}

/* ---- prefix sums and the radix sort ---------------------------------------------------- */

/* Exclusive prefix sums in three launches: each chunk's sum, the chunk sums scanned by one
 * work-item (there are few), then each chunk scanned from its offset. */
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

/* A round's clusters are arrays in Morton order: the node each stands for, its box, and its
 * tag (group, first item's place in the group), read in sequence by the neighbour search. */

/* Nodes 0 .. n - 1 are the items in sorted order; clusters start as those leaves. */
__kernel void ploc_leaves(__global const float4 *item_lo, __global const float4 *item_hi,
                          __global const ulong *keys, __global const int *order,
                          __global const int *ranges, int n, __global float4 *node_lo,
                          __global float4 *node_hi, __global int2 *node_children,
                          __global int *node_count, __global int *clusters,
                          __global float4 *cluster_lo, __global float4 *cluster_hi,
                          __global int2 *cluster_tag)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    float4 lo = item_lo[order[i]], hi = item_hi[order[i]];
    int g = (int)(keys[i] >> MORTON_BITS);
    node_lo[i] = cluster_lo[i] = lo;
    node_hi[i] = cluster_hi[i] = hi;
    node_children[i] = (int2)(-1);
    node_count[i] = 1;
    clusters[i] = i;
    cluster_tag[i] = (int2)(g, i - ranges[g]);
}

float half_area(float4 lo, float4 hi)
{
    float4 d = hi - lo;
    return d.x * d.y + d.y * d.z + d.z * d.x;
}

/* A hash of a pair of clusters, the same either way round, from numbers that do not depend
 * on what else is in the batch: each cluster's first item's place within its group. */
uint pair_hash(int i, int j)
{
    uint x = (uint)min(i, j) * 0x9e3779b9u ^ (uint)max(i, j);
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    return x ^ (x >> 16);
}

/* Each cluster's nearest neighbour among the `radius` on either side in the same group: the
 * one whose merged box has the smallest area. Pairs are ordered by (area, pair hash, index),
 * one order for every cluster, so the smallest pair is always mutual and every round merges
 * something; the hash rather than the index breaks ties so that equal boxes (degenerate
 * input) pair up evenly instead of in one long chain. -1: no neighbour. */
__kernel void ploc_nearest(__global const float4 *cluster_lo, __global const float4 *cluster_hi,
                           __global const int2 *cluster_tag, int n, int radius,
                           __global int *nearest)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    float4 lo = cluster_lo[i], hi = cluster_hi[i];
    int2 tag = cluster_tag[i];
    float best = INFINITY;
    int best_j = -1, best_first = 0;
    /* The same trip count for every work-item; the pair hash only on a tie. */
    for (int d = -radius; d <= radius; d++) {
        int j = clamp(i + d, 0, n - 1);
        int2 other = cluster_tag[j];
        if (d == 0 || j != i + d || other.x != tag.x)
            continue;
        float area = half_area(fmin(lo, cluster_lo[j]), fmax(hi, cluster_hi[j]));
        if (area < best || (area == best
                            && pair_hash(tag.y, other.y) < pair_hash(tag.y, best_first))) {
            best = area;
            best_j = j;
            best_first = other.y;
        }
    }
    nearest[i] = best_j;
}

/* flags[i]: cluster i makes a new node (it and its nearest are each other's, and i is the
 * lower); flags[n + i]: a cluster stays at i's place (merged there, or not merged). Their
 * prefix sum numbers the new nodes and places the next round's clusters. */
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

__kernel void ploc_merge(__global const int *clusters, __global const float4 *cluster_lo,
                         __global const float4 *cluster_hi, __global const int2 *cluster_tag,
                         int n, __global const int *nearest, __global const int *placed,
                         int next_node, __global float4 *node_lo, __global float4 *node_hi,
                         __global int2 *node_children, __global int *node_count,
                         __global int *clusters_out, __global float4 *lo_out,
                         __global float4 *hi_out, __global int2 *tag_out)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    int j = nearest[i];
    int mutual = j >= 0 && nearest[j] == i;
    if (mutual && i > j)
        return;
    int c = clusters[i];
    float4 lo = cluster_lo[i], hi = cluster_hi[i];
    int2 tag = cluster_tag[i];
    if (mutual) {
        int other = clusters[j];
        int id = next_node + placed[i];
        lo = fmin(lo, cluster_lo[j]);
        hi = fmax(hi, cluster_hi[j]);
        node_lo[id] = lo;
        node_hi[id] = hi;
        node_children[id] = (int2)(c, other);
        node_count[id] = node_count[c] + node_count[other];
        tag.y = min(tag.y, cluster_tag[j].y);
        c = id;
    }
    int at = placed[n + i] - placed[n];
    clusters_out[at] = c;
    lo_out[at] = lo;
    hi_out[at] = hi;
    tag_out[at] = tag;
}

/* ---- the collapse into 8-wide nodes ---------------------------------------------------- */

#define NODE_WIDTH 8
#define BLOCK_WIDTH 4

/* One level of wide nodes: each starts from a binary node of the frontier and keeps opening
 * its largest-area child of more than max_leaf items (the first on a tie) until it has
 * NODE_WIDTH children (Embree's collapse). flags[k]: slot k is an inner child (a wide node of
 * the next level); flags[8n + k]: it is a leaf (one block of its subtree's items). */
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
 * hi.y, lo.z, hi.z of the eight children, then their links (a node >= 0, a leaf block ~b; an
 * empty slot has -1 and an empty box), then a pad row. Inner children go to the next
 * frontier, leaves to block_nodes, both in slot order. */
__kernel void collapse_write(__global const int *slots, int n, __global const int *flags,
                             __global const int *placed, __global const float4 *node_lo,
                             __global const float4 *node_hi, int next_first, int block_first,
                             __global float *records, __global int *next_frontier,
                             __global int *block_nodes)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    __global float *r = records + (size_t)i * 8 * NODE_WIDTH;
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
        r[6 * NODE_WIDTH + k] = as_float(link);
        r[7 * NODE_WIDTH + k] = 0.0f;
    }
}

/* Each leaf block's triangles, in its subtree's left-to-right order, as triangle4 blocks
 * (rows v0.xyz, v1.xyz, v2.xyz, then the triangle's index as int bits; padding lanes are all
 * zeros with index -1). */
__kernel void pack_blocks(__global const int *block_nodes, int n_blocks,
                          __global const int2 *node_children, __global const int *order,
                          __global const float *triangles, __global float *packed)
{
    int b = get_global_id(0);
    if (b >= n_blocks)
        return;
    __global float *out = packed + (size_t)b * 10 * BLOCK_WIDTH;
    int stack[BLOCK_WIDTH];
    int top = 0, lane = 0;
    stack[top++] = block_nodes[b];
    while (top > 0) {
        int node = stack[--top];
        int2 c = node_children[node];
        if (c.x >= 0) {
            stack[top++] = c.y;
            stack[top++] = c.x;
            continue;
        }
        int prim = order[node];
        for (int row = 0; row < 9; row++)
            out[row * BLOCK_WIDTH + lane] = triangles[9 * (size_t)prim + row];
        out[9 * BLOCK_WIDTH + lane] = as_float(prim);
        lane++;
    }
    for (; lane < BLOCK_WIDTH; lane++) {
        for (int row = 0; row < 9; row++)
            out[row * BLOCK_WIDTH + lane] = 0.0f;
        out[9 * BLOCK_WIDTH + lane] = as_float(-1);
    }
}
