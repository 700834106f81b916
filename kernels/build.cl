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

/* Nodes 0 .. n - 1 are the items in sorted order; clusters start as those leaves. */
__kernel void ploc_leaves(__global const float4 *item_lo, __global const float4 *item_hi,
                          __global const ulong *keys, __global const int *order, int n,
                          __global float4 *node_lo, __global float4 *node_hi,
                          __global int2 *node_children, __global int *node_count,
                          __global int *node_first, __global int *clusters, __global int *groups)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    node_lo[i] = item_lo[order[i]];
    node_hi[i] = item_hi[order[i]];
    node_children[i] = (int2)(-1);
    node_count[i] = 1;
    node_first[i] = i;
    clusters[i] = i;
    groups[i] = (int)(keys[i] >> MORTON_BITS);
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
__kernel void ploc_nearest(__global const int *clusters, __global const int *groups, int n,
                           int radius, __global const int *ranges,
                           __global const float4 *node_lo, __global const float4 *node_hi,
                           __global const int *node_first, __global int *nearest)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    int g = groups[i];
    float4 lo = node_lo[clusters[i]], hi = node_hi[clusters[i]];
    int first = node_first[clusters[i]] - ranges[g];
    float best = INFINITY;
    uint best_hash = 0;
    int best_j = -1;
    int last = min(n - 1, i + radius);
    for (int j = max(0, i - radius); j <= last; j++) {
        if (j == i || groups[j] != g)
            continue;
        int c = clusters[j];
        float area = half_area(fmin(lo, node_lo[c]), fmax(hi, node_hi[c]));
        uint hash = pair_hash(first, node_first[c] - ranges[g]);
        if (area < best || (area == best && hash < best_hash)) {
            best = area;
            best_hash = hash;
            best_j = j;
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

__kernel void ploc_merge(__global const int *clusters, __global const int *groups, int n,
                         __global const int *nearest, __global const int *placed, int next_node,
                         __global float4 *node_lo, __global float4 *node_hi,
                         __global int2 *node_children, __global int *node_count,
                         __global int *node_first, __global int *clusters_out,
                         __global int *groups_out)
{
    int i = get_global_id(0);
    if (i >= n)
        return;
    int j = nearest[i];
    int mutual = j >= 0 && nearest[j] == i;
    if (mutual && i > j)
        return;
    int c = clusters[i];
    if (mutual) {
        int other = clusters[j];
        int id = next_node + placed[i];
        node_lo[id] = fmin(node_lo[c], node_lo[other]);
        node_hi[id] = fmax(node_hi[c], node_hi[other]);
        node_children[id] = (int2)(c, other);
        node_count[id] = node_count[c] + node_count[other];
        node_first[id] = min(node_first[c], node_first[other]);
        c = id;
    }
    int at = placed[n + i] - placed[n];
    clusters_out[at] = c;
    groups_out[at] = groups[i];
}
