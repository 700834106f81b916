/* Leaf outlines, cut out of leaf cards at a hit from the card coordinates: u across the card
 * in [0, 1], v from its stalk, 0, to its tip, 1 (forestcl/geometry/mesh.py, leaf_cards). A card
 * holds one leaf or a spray of several along a stalk, as a game engine's twig cards do; a hit
 * outside every leaf is no hit, for every kind of ray (triangle.cl tests the lanes whose
 * triangle index carries BLOCK_CUTOUT).
 *
 * Only +, -, *, / and sqrt, which every OpenCL implementation here rounds alike: an outline's
 * edge falls on the same pixels on PoCL, Intel's runtime and Oclgrind (sin and atan2 may
 * differ in their last bits). forestcl/geometry/leaves.py evaluates this file on a grid for
 * the exported alpha textures. */
#ifndef FORESTCL_LEAF_CL
#define FORESTCL_LEAF_CL

#include "ray.cl"
#include "material.cl"

/* The shapes, numbered as forestcl/params.py's LEAF_SHAPES lists them. */
#define OUTLINE_CARD 0
#define OUTLINE_OVATE 1
#define OUTLINE_LOBED 2
#define OUTLINE_SERRATE 3
#define OUTLINE_PALMATE 4
#define OUTLINE_NEEDLES 5
#define OUTLINE_FROND 6

/* A leaf in its own frame: x across from its midrib, -1 to 1 where the blade is widest, y
 * along it from the foot of its stalk, 0, to its tip, 1. The stalk (petiole) takes the first
 * PETIOLE of y. */
#define PETIOLE 0.14f
#define PETIOLE_WIDTH 0.07f
#define NEEDLES_PER_BUNDLE 5

/* Where a point lies on a leaf: `margin` > 0 inside the outline (how far in, in the leaf's
 * half-widths), `vein` in [0, 1] how far from the nearest main vein towards the edge. */
typedef struct {
    float margin, vein;
} LeafPoint;

/* A blade of half-width profile w at (x, t), t the blade's own 0 to 1 past the stalk. */
inline LeafPoint blade(const float x, const float w)
{
    const LeafPoint p = { w - fabs(x), fabs(x) / fmax(w, 1e-6f) };
    return p;
}

/* Rounded bumps along t, k of them, each a parabola from 0 at its ends to 1 at its middle:
 * an oak's lobes (sharp sinuses between round lobes) or, finely, teeth. */
inline float bumps(const float t, const float k)
{
    const float f = k * t - floor(k * t);
    return 4.0f * f * (1.0f - f);
}

/* A lanceolate lobe of a palmate leaf from the leaf's centre c along unit d, `reach` long and
 * `width` wide at most, at the point q (in the leaf's x, y). */
inline LeafPoint lobe(const float2 q, const float2 c, const float2 d, const float reach,
                      const float width)
{
    const float2 r = q - c;
    const float t = (r.x * d.x + r.y * d.y) / reach;
    LeafPoint p = { -1.0f, 1.0f };
    if (t > 0.0f && t < 1.0f) {
        /* Widest a third of the way out, then a long point; small teeth along the edge. */
        const float w = width * 2.6f * sqrt(t) * (1.0f - t) * (1.0f - 0.08f * bumps(t, 9.0f));
        p = blade((d.x * r.y - d.y * r.x) / reach, w);
    }
    return p;
}

inline LeafPoint better(const LeafPoint a, const LeafPoint b)
{
    return b.margin > a.margin ? b : a;
}

/* The outline of one leaf of `shape` at (x, y) in its frame. */
LeafPoint leaf_shape(const int shape, const float x, const float y)
{
    LeafPoint p = { -1.0f, 1.0f };
    if (y < 0.0f || y > 1.0f)
        return p;
    if (shape == OUTLINE_PALMATE) {
        /* Seven pointed lobes spread from a centre near the foot (a Japanese maple): their
         * directions, the central one along y, in the frame where x is half as long as y. */
        const float2 q = (float2)(0.5f * x, y), c = (float2)(0.0f, 0.42f);
        const float2 d1 = (float2)(0.7071068f, 0.7071068f), d2 = (float2)(0.9659258f, -0.258819f);
        const float2 d3 = (float2)(0.6427876f, -0.7660444f);
        p = lobe(q, c, (float2)(0.0f, 1.0f), 0.58f, 0.3f);
        p = better(p, lobe(q, c, d1, 0.52f, 0.3f));
        p = better(p, lobe(q, c, (float2)(-d1.x, d1.y), 0.52f, 0.3f));
        p = better(p, lobe(q, c, d2, 0.42f, 0.28f));
        p = better(p, lobe(q, c, (float2)(-d2.x, d2.y), 0.42f, 0.28f));
        p = better(p, lobe(q, c, d3, 0.3f, 0.24f));
        p = better(p, lobe(q, c, (float2)(-d3.x, d3.y), 0.3f, 0.24f));
        /* The palm where the lobes meet, and the stalk. */
        const float2 r = q - c;
        const float palm = 0.13f - sqrt(r.x * r.x + r.y * r.y);
        if (palm > p.margin) {
            p.margin = palm;
            p.vein = 1.0f;
        }
        if (y < c.y)
            p = better(p, blade(x, PETIOLE_WIDTH * 0.5f));
        return p;
    }
    if (shape == OUTLINE_NEEDLES) {
        /* A bundle of needles fanning from the foot to the card's far corners, each tapering
         * to a point, in the frame where x is half as long as y. */
        const float2 q = (float2)(0.5f * x, y - 0.02f);
        for (int i = 0; i < NEEDLES_PER_BUNDLE; i++) {
            const float2 tip = (float2)(0.46f * (2.0f * (float)i / (NEEDLES_PER_BUNDLE - 1) - 1.0f), 0.97f);
            const float len = sqrt(tip.x * tip.x + tip.y * tip.y);
            const float t = (q.x * tip.x + q.y * tip.y) / (len * len);
            if (t > 0.0f && t < 1.0f) {
                const float across = (tip.x * q.y - tip.y * q.x) / len;
                p = better(p, blade(across, 0.045f * (1.0f - 0.8f * t)));
            }
        }
        return p;
    }
    if (y < PETIOLE)
        return blade(x, PETIOLE_WIDTH);
    const float t = (y - PETIOLE) / (1.0f - PETIOLE);
    /* Ovate: widest a third of the way up (sqrt(t) (1 - t), scaled to 1 there), a pointed tip. */
    float w = 2.6f * sqrt(t) * (1.0f - t);
    if (shape == OUTLINE_LOBED) {
        /* Obovate, widest two thirds up, with four and a half round lobes a side. */
        w = 2.6f * t * sqrt(1.0f - t) * (0.45f + 0.55f * bumps(t, 4.5f));
    } else if (shape == OUTLINE_SERRATE) {
        /* A birch's: rhombic, widest under a third of the way up, a long point, doubly
         * serrate (teeth on teeth, pointing to the tip). */
        const float saw = (13.0f * t - floor(13.0f * t)) * (0.7f + 0.3f * bumps(t, 6.5f));
        w = fmin(2.6f * t + 0.18f, 1.47f * (1.0f - t)) * (1.0f - 0.13f * saw);
    } else if (shape == OUTLINE_FROND) {
        /* A fern's frond: lanceolate as the ovate, cut nearly to the rachis into sixteen round
         * pinnae a side. */
        w = 2.6f * sqrt(t) * (1.0f - t) * (0.12f + 0.88f * bumps(t, 16.0f));
    }
    return blade(x, w);
}

/* The leaves of a card with `leaves` of them, at card coordinates uv. One leaf fills the
 * card. A spray, on a card about as wide as it is long, has a terminal leaf on the upper half
 * and the others alternately left and right along the stalk, leaning out, each about half as
 * long as the card and SPRAY_LEAF_WIDTH times as wide as long; the stalk itself, a twig, is
 * part of the outline. */
#define SPRAY_LEAF_WIDTH 0.6f
LeafPoint leaf_point(const int shape, const int leaves, const float2 uv)
{
    if (leaves <= 1)
        return leaf_shape(shape, 2.0f * uv.x - 1.0f, uv.y);
    const float x = uv.x - 0.5f;
    LeafPoint p = { -1.0f, 1.0f };
    if (uv.y > 0.0f && uv.y < 0.55f)
        p = blade(x, 0.012f);
    /* The terminal leaf: the upper 0.55 of the card. */
    p = better(p, leaf_shape(shape, x / (0.5f * SPRAY_LEAF_WIDTH * 0.55f),
                             (uv.y - 0.45f) * (1.0f / 0.55f)));
    /* Laterals at 55 degrees from the stalk, 0.5 long. */
    const float s = 0.8191520f, c = 0.5735764f, len = 0.5f;
    for (int k = 0; k < leaves - 1; k++) {
        const float side = (k & 1) ? 1.0f : -1.0f;
        const float at = 0.05f + 0.45f * ((float)k + 0.5f) / (float)(leaves - 1);
        const float2 q = (float2)(x, uv.y - at);
        const float along = (side * s * q.x + c * q.y) / len;
        const float across = (c * q.x - side * s * q.y) / (0.5f * SPRAY_LEAF_WIDTH * len);
        p = better(p, leaf_shape(shape, across, along));
    }
    return p;
}

/* Whether a hit with card coordinates uv on a card of material m lies on a leaf. */
inline bool on_leaf(__global const Material *m, const float2 uv)
{
    return leaf_point(MATERIAL_OUTLINE(m), MATERIAL_LEAVES_PER_CARD(m), uv).margin > 0.0f;
}

/* The card coordinates of triangle `prim` (in a->uvs) at barycentrics b, weights of its
 * vertices 0, 1 and 2. */
inline float2 card_uv(const Accel *a, const int prim, const float3 b)
{
    __global const float2 *uv = a->uvs + 3 * prim;
    return b.x * uv[0] + b.y * uv[1] + b.z * uv[2];
}

#endif  /* FORESTCL_LEAF_CL */
