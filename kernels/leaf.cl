/* Leaf outlines, cut out of leaf cards at a hit from the card coordinates: u across the card
 * in [0, 1], v from its stalk, 0, to its tip, 1 (forestcl/geometry/mesh.py, leaf_cards). A card
 * holds one leaf, a spray of several along a stalk, or a branchlet of sprays, as a game
 * engine's twig cards do; a hit outside every leaf is no hit, for every kind of ray
 * (triangle.cl tests the lanes whose triangle index carries BLOCK_CUTOUT).
 *
 * The outline is an image the host draws (forestcl/geometry/leaves.py, outline_image), one
 * per leaf material, OUTLINE_SIZE texels a side of (coverage, vein) bytes, rows from v = 0.
 * A hit is on a leaf where the coverage, interpolated between the four nearest texels' centres,
 * is over half: in integers, so every device cuts the same pixels, and at one cost whatever
 * the card holds. */
#ifndef FORESTCL_LEAF_CL
#define FORESTCL_LEAF_CL

#include "ray.cl"
#include "material.cl"

#if !defined(OUTLINE_SIZE) || !defined(OUTLINE_NONE)
#error "build with forestcl.trace.layout.build_defines()"
#endif

/* The texel row and column at or left of card coordinate c, the next one, and the weight of
 * the next in 256ths (exact: c * OUTLINE_SIZE scales by a power of two). */
inline int3 outline_span(const float c)
{
    const float x = clamp(c, 0.0f, 1.0f) * (float)OUTLINE_SIZE - 0.5f;
    const float below = floor(x);
    const int i = (int)below;
    return (int3)(max(i, 0), min(i + 1, OUTLINE_SIZE - 1), (int)((x - below) * 256.0f));
}

/* The outline image of leaf material m. */
inline __global const uchar2 *outline_of(const Accel *a, __global const Material *m)
{
    return a->outlines + (size_t)MATERIAL_OUTLINE(m) * OUTLINE_SIZE * OUTLINE_SIZE;
}

/* Whether card coordinates uv of a card of material m lie on a leaf. */
inline bool on_leaf(const Accel *a, __global const Material *m, const float2 uv)
{
    __global const uchar2 *image = outline_of(a, m);
    const int3 i = outline_span(uv.x), j = outline_span(uv.y);
    const int c00 = image[j.x * OUTLINE_SIZE + i.x].x, c10 = image[j.x * OUTLINE_SIZE + i.y].x;
    const int c01 = image[j.y * OUTLINE_SIZE + i.x].x, c11 = image[j.y * OUTLINE_SIZE + i.y].x;
    const int low = c00 * (256 - i.z) + c10 * i.z, high = c01 * (256 - i.z) + c11 * i.z;
    /* Over half of 255 * 256 * 256. */
    return 2 * (low * (256 - j.z) + high * j.z) > 255 * 256 * 256;
}

/* How far a point on a leaf lies from its nearest main vein towards the edge, 0 to 1 (the
 * nearest texel's). */
inline float leaf_vein(const Accel *a, __global const Material *m, const float2 uv)
{
    __global const uchar2 *image = outline_of(a, m);
    const int i = min((int)(clamp(uv.x, 0.0f, 1.0f) * (float)OUTLINE_SIZE), OUTLINE_SIZE - 1);
    const int j = min((int)(clamp(uv.y, 0.0f, 1.0f) * (float)OUTLINE_SIZE), OUTLINE_SIZE - 1);
    return (float)image[j * OUTLINE_SIZE + i].y * (1.0f / 255.0f);
}

/* The card coordinates of triangle `prim` (in a->uvs) at barycentrics b, weights of its
 * vertices 0, 1 and 2. */
inline float2 card_uv(const Accel *a, const int prim, const float3 b)
{
    __global const float2 *uv = a->uvs + 3 * prim;
    return b.x * uv[0] + b.y * uv[1] + b.z * uv[2];
}

#endif  /* FORESTCL_LEAF_CL */
