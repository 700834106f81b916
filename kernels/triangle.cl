/* The watertight ray/triangle test of Woop, Benthin and Wald (JCGT 2013), four triangles
 * at a time: a block holds v0.xyz, v1.xyz, v2.xyz as nine float4, one triangle per lane,
 * then the four input triangle indices (int4 bits, -1 for padding) next to them.
 * Vertices are translated to the ray origin and sheared so the ray runs along +z; the 2D edge
 * functions U, V, W then decide the hit by their signs alone, so a ray through an edge or a
 * vertex shared by several triangles hits at least one of them, and no epsilon drops thin
 * or grazing triangles. A zero-area (padding) triangle has det = 0 and is never hit.
 *
 * A BVH leaf is one to LEAF_BLOCKS consecutive blocks, tested two at a time as one float8 of
 * eight triangles, the same arithmetic per triangle as one block.
 *
 * A triangle index with BLOCK_CUTOUT set is a leaf card's: a hit on it counts only inside its
 * leaf's outline (leaf.cl), tested for the lanes that hit, before the nearest is chosen or an
 * any-hit query answers; every other lane costs one mask. */
#ifndef FORESTCL_TRIANGLE_CL
#define FORESTCL_TRIANGLE_CL

#include "ray.cl"
#include "leaf.cl"

#if !defined(BLOCK_WIDTH) || !defined(BLOCK_ROWS) || !defined(BLOCK_PRIM_ROW) \
    || !defined(LEAF_BLOCKS) || !defined(LEAF_COUNT_BITS) || !defined(BLOCK_CUTOUT)
#error "the triangle blocks' layout comes from the host (forestcl/trace/layout.py)"
#endif
#if BLOCK_WIDTH != 4 || BLOCK_PRIM_ROW != 9
#error "the triangle test is written for float4 blocks of nine vertex rows"
#endif
#if (1 << LEAF_COUNT_BITS) < LEAF_BLOCKS
#error "a leaf link's count bits must hold LEAF_BLOCKS - 1"
#endif

/* The triangles' vertices a, b, c, each as its coordinates along the ray's sheared axes
 * (kx, ky, kz: see make_ray), one triangle per lane. */
#define TRIANGLES(V) struct { V ax, ay, az, bx, by, bz, cx, cy, cz; }
typedef TRIANGLES(float4) Triangles4;
typedef TRIANGLES(float8) Triangles8;

/* The test itself, watertight4 for four triangles and watertight8 for eight: per lane, the
 * hit distance or +inf for a miss. One body (this definition) for a block's four triangles
 * and a leaf's eight, so both do the same arithmetic per triangle; ANY_LANE(mask) tells
 * whether some lane's mask is set.
 *
 * The scaled barycentrics decide: the ray is inside when all three share a sign (zero counts
 * as either, so hits on edges and vertices are kept). Said as "all >= 0 or all <= 0", not as
 * the complement of "some < 0 and some > 0": Oclgrind mis-executes the complement of a
 * comparison mask and hits triangles it should miss. Most blocks a ray reaches it passes by:
 * those need no distance. */
#define WATERTIGHT_FUNCTION(NAME, V, IV, TRIS, ANY_LANE)                                       \
    HOT V NAME(const Ray *r, const TRIS *p)                                                   \
    {                                                                                         \
        const V az = p->az - r->oz, bz = p->bz - r->oz, cz = p->cz - r->oz;                   \
        const V ax = (p->ax - r->ox) - r->sx * az, ay = (p->ay - r->oy) - r->sy * az;         \
        const V bx = (p->bx - r->ox) - r->sx * bz, by = (p->by - r->oy) - r->sy * bz;         \
        const V cx = (p->cx - r->ox) - r->sx * cz, cy = (p->cy - r->oy) - r->sy * cz;         \
        const V u = cx * by - cy * bx;                                                        \
        const V v = ax * cy - ay * cx;                                                        \
        const V w = bx * ay - by * ax;                                                        \
        const V det = u + v + w;                                                              \
        const IV inside = ((u >= 0.0f & v >= 0.0f & w >= 0.0f) | (u <= 0.0f & v <= 0.0f & w <= 0.0f)) \
                        & (det != 0.0f);                                                      \
        if (!ANY_LANE(inside))                                                                \
            return (V)(INFINITY);                                                             \
        const V t = (u * (r->sz * az) + v * (r->sz * bz) + w * (r->sz * cz)) / det;          \
        return (inside & (t > 0.0f)) ? t : (V)(INFINITY);                                     \
    }

/* By movemask on PoCL: fewer instructions than folding the halves, at every pair. */
#define ANY8(m) (LANE_BITS8(m) != 0)

WATERTIGHT_FUNCTION(watertight4, float4, int4, Triangles4, any4)
WATERTIGHT_FUNCTION(watertight8, float8, int8, Triangles8, ANY8)

/* The vertex rows of a block (v0.xyz, v1.xyz, v2.xyz) along the sheared axes: ROW(axis, k)
 * reads row k of one axis's pointer, so no load needs index arithmetic. */
#define SHEARED_ROWS(ROW, tx, ty, tz) { ROW(tx, 0), ROW(ty, 0), ROW(tz, 0), ROW(tx, 3), \
    ROW(ty, 3), ROW(tz, 3), ROW(tx, 6), ROW(ty, 6), ROW(tz, 6) }
#define BLOCK_ROW(p, k) (p)[k]

/* Per lane of the block: the hit distance, or +inf for a miss. */
HOT float4 intersect_block(const Ray *r, __global const float4 *tri)
{
    __global const float4 *tx = tri + r->kx, *ty = tri + r->ky, *tz = tri + r->kz;
    const Triangles4 p = SHEARED_ROWS(BLOCK_ROW, tx, ty, tz);
    return watertight4(r, &p);
}

/* The barycentrics (the weights of v0, v1, v2) of the ray's hit on one lane's triangle of
 * the block at tri, by the watertight test's own edge functions. */
HOT float3 lane_barycentrics(const Ray *r, __global const float4 *tri, const int lane)
{
#define AT(row) (((__global const float *)(tri + (row)))[lane])
    const float az = AT(r->kz) - r->oz, bz = AT(3 + r->kz) - r->oz, cz = AT(6 + r->kz) - r->oz;
    const float ax = (AT(r->kx) - r->ox) - r->sx * az, ay = (AT(r->ky) - r->oy) - r->sy * az;
    const float bx = (AT(3 + r->kx) - r->ox) - r->sx * bz, by = (AT(3 + r->ky) - r->oy) - r->sy * bz;
    const float cx = (AT(6 + r->kx) - r->ox) - r->sx * cz, cy = (AT(6 + r->ky) - r->oy) - r->sy * cz;
#undef AT
    const float u = cx * by - cy * bx, v = ax * cy - ay * cx, w = bx * ay - by * ax;
    return (float3)(u, v, w) / (u + v + w);
}

/* Of the lanes in `lanes` (bits: 0 to 3 the block at tri, 4 to 7 the one `second` float4s
 * on), those whose triangle is a leaf card's and whose hit falls outside its leaf. */
HOT int outside_leaves(const Accel *a, const Ray *r, __global const float4 *tri, const int second,
                       int lanes)
{
    __global const int *prims = (__global const int *)(tri + BLOCK_PRIM_ROW);
    int outside = 0;
    while (lanes) {
        const int i = LOWEST_BIT(lanes);
        lanes &= lanes - 1;
        const int offset = (i >> 2) ? second : 0, lane = i & 3;
        const int prim = prims[BLOCK_WIDTH * offset + lane];
        if (!(prim & BLOCK_CUTOUT))
            continue;
        const int index = prim & ~BLOCK_CUTOUT;
        const float2 uv = card_uv(a, index, lane_barycentrics(r, tri + offset, lane));
        if (!on_leaf(a, a->materials + a->material_ids[index], uv))
            outside |= 1 << i;
    }
    return outside;
}

/* The lanes of a comparison mask as the bits of an int, lane 0 lowest (LANE_BITS8's for four). */
HOT int lane_bits4(const int4 m)
{
#ifdef CLANG_BIT_BUILTINS
    return __builtin_reduce_or(m & (int4)(1, 2, 4, 8));
#else
    return (m.x & 1) | (m.y & 2) | (m.z & 4) | (m.w & 8);
#endif
}

/* Which lanes of a prim row (int4 or int8) are leaf cards', as a comparison mask (padding,
 * -1, is not). */
#define CUTOUT_LANES(prim) ((((prim) & BLOCK_CUTOUT) != 0) & ((prim) >= 0))

/* t with the lanes of `outside` (bits, as outside_leaves') made misses. */
HOT float4 without4(const float4 t, const int outside)
{
    return ((int4)(outside) & (int4)(1, 2, 4, 8)) != 0 ? (float4)(INFINITY) : t;
}

HOT float8 without8(const float8 t, const int outside)
{
    return ((int8)(outside) & (int8)(1, 2, 4, 8, 16, 32, 64, 128)) != 0 ? (float8)(INFINITY) : t;
}

/* Take the candidate if it is nearer, or as near and first in (instance number, triangle)
 * order; prim as the block holds it, BLOCK_CUTOUT and all. */
HOT void consider(Hit *hit, const float t, int prim, const int block, const int lane,
                  const int instance, const int id)
{
    prim &= ~BLOCK_CUTOUT;
    if (t < hit->t || (t == hit->t && hit->prim >= 0
                       && (id < hit->id || (id == hit->id && prim < hit->prim)))) {
        hit->t = t;
        hit->prim = prim;
        hit->block = block;
        hit->lane = lane;
        hit->instance = instance;
        hit->id = id;
    }
}

/* Keep the nearest hit in the block; equal distances go first to the smaller instance
 * number, then to the smaller triangle index, so the result does not depend on the order
 * in which blocks are visited. */
HOT void closest_in_block(const Accel *a, const Ray *r, const int block, Hit *hit,
                          const int instance, const int id)
{
    __global const float4 *tri = a->blocks + BLOCK_ROWS * block;
    float4 t = intersect_block(r, tri);
    /* A miss is +inf, which is never taken: before the first hit, hit->t is +inf too. */
    const int4 candidate = (t <= hit->t) & (t < INFINITY);
    if (!any4(candidate))
        return;
    const int4 prim = as_int4(tri[BLOCK_PRIM_ROW]);
    const int cut = lane_bits4(candidate & CUTOUT_LANES(prim));
    if (cut)
        t = without4(t, outside_leaves(a, r, tri, 0, cut));
    consider(hit, t.x, prim.x, block, 0, instance, id);
    consider(hit, t.y, prim.y, block, 1, instance, id);
    consider(hit, t.z, prim.z, block, 2, instance, id);
    consider(hit, t.w, prim.w, block, 3, instance, id);
}

/* Whether anything in the block is hit before hit->t: a lane that is no leaf card's answers
 * without an outline test. */
HOT bool any_in_block(const Accel *a, const Ray *r, const int block, const Hit *hit)
{
    __global const float4 *tri = a->blocks + BLOCK_ROWS * block;
    const int4 hits = intersect_block(r, tri) < hit->t;
    if (!any4(hits))
        return false;
    const int all = lane_bits4(hits), cut = lane_bits4(hits & CUTOUT_LANES(as_int4(tri[BLOCK_PRIM_ROW])));
    return all != cut || outside_leaves(a, r, tri, 0, cut) != cut;
}

/* A leaf's link is ~(its first block << LEAF_COUNT_BITS | its blocks - 1) (forestcl/trace/bvh.py's
 * leaf_links; both come from the host). */
#define LEAF_FIRST(leaf) ((leaf) >> LEAF_COUNT_BITS)
#define LEAF_BLOCK_COUNT(leaf) (((leaf) & ((1 << LEAF_COUNT_BITS) - 1)) + 1)


/* The eight triangles of two blocks, as intersect_block does four; `second` is the offset of
 * the second block, 0 for a lone last block, whose four lanes then come twice from the same
 * bytes. */
HOT float8 intersect_pair(const Ray *r, __global const float4 *tri, const int second)
{
    __global const float4 *tx = tri + r->kx, *ty = tri + r->ky, *tz = tri + r->kz;
#define PAIR_ROW(p, k) (float8)((p)[k], (p)[second + (k)])
    const Triangles8 p = SHEARED_ROWS(PAIR_ROW, tx, ty, tz);
#undef PAIR_ROW
    return watertight8(r, &p);
}

/* The smallest of eight distances. */
HOT float nearest8(const float8 t)
{
    const float4 t4 = t.lo < t.hi ? t.lo : t.hi;
    const float2 t2 = t4.lo < t4.hi ? t4.lo : t4.hi;
    return t2.x < t2.y ? t2.x : t2.y;
}

/* The prim rows of blocks tri and tri + second as one int8. */
HOT int8 pair_prims(__global const float4 *tri, const int second)
{
    return (int8)(as_int4(tri[BLOCK_PRIM_ROW]), as_int4(tri[second + BLOCK_PRIM_ROW]));
}

/* Of the leaf-card lanes `cut` of a pair (second = 0: one block, whose lanes 4 to 7 repeat
 * 0 to 3), those whose hits fall outside their leaves. */
HOT int outside_pair(const Accel *a, const Ray *r, __global const float4 *tri, const int second,
                     const int cut)
{
    if (second)
        return outside_leaves(a, r, tri, second, cut);
    const int outside = outside_leaves(a, r, tri, 0, cut & 15);
    return outside | outside << 4;
}

/* Keep the nearest hit in blocks `block` and, with `two`, the next (as closest_in_block), by
 * their nearest distance first: only its lanes, usually one, are considered. */
HOT void closest_in_pair(const Accel *a, const Ray *r, const int block, const int two, Hit *hit,
                         const int instance, const int id)
{
    __global const float4 *tri = a->blocks + BLOCK_ROWS * block;
    const int second = BLOCK_ROWS * two;
    float8 t = intersect_pair(r, tri, second);
    float nearest = nearest8(t);
    /* A miss is +inf, which is never taken: before the first hit, hit->t is +inf too. */
    if (!(nearest <= hit->t && nearest < INFINITY))
        return;
    const int cut = LANE_BITS8((t <= hit->t) & (t < INFINITY) & CUTOUT_LANES(pair_prims(tri, second)));
    if (cut) {
        t = without8(t, outside_pair(a, r, tri, second, cut));
        nearest = nearest8(t);
        if (!(nearest <= hit->t && nearest < INFINITY))
            return;
    }
    int lanes = LANE_BITS8(t == (float8)(nearest));
    __global const int *prims = (__global const int *)(tri + BLOCK_PRIM_ROW);
    do {
        const int i = LOWEST_BIT(lanes);
        lanes &= lanes - 1;
        /* A lone block's lanes 4 to 7 are its lanes 0 to 3 again, which change nothing. */
        const int part = (i >> 2) & two, lane = i & 3;
        consider(hit, nearest, prims[BLOCK_WIDTH * BLOCK_ROWS * part + lane], block + part, lane,
                 instance, id);
    } while (lanes);
}

/* Keep the nearest hit in the leaf, a pair of blocks at a time. */
HOT void closest_in_leaf(const Accel *a, const Ray *r, const int leaf, Hit *hit,
                         const int instance, const int id)
{
    const int block = LEAF_FIRST(leaf), count = LEAF_BLOCK_COUNT(leaf);
    for (int k = 0; k < count; k += 2)
        closest_in_pair(a, r, block + k, k + 1 < count, hit, instance, id);
}

/* Whether anything in the leaf is hit before hit->t: a lane that is no leaf card's answers
 * without an outline test. */
HOT bool any_in_leaf(const Accel *a, const Ray *r, const int leaf, const Hit *hit)
{
    const int block = LEAF_FIRST(leaf), count = LEAF_BLOCK_COUNT(leaf);
    for (int k = 0; k < count; k += 2) {
        __global const float4 *tri = a->blocks + BLOCK_ROWS * (block + k);
        const int second = k + 1 < count ? BLOCK_ROWS : 0;
        const int8 hits = intersect_pair(r, tri, second) < hit->t;
        if (!ANY8(hits))
            continue;
        const int all = LANE_BITS8(hits);
        const int cut = LANE_BITS8(hits & CUTOUT_LANES(pair_prims(tri, second)));
        if (all != cut || outside_pair(a, r, tri, second, cut) != cut)
            return true;
    }
    return false;
}

#endif  /* FORESTCL_TRIANGLE_CL */
