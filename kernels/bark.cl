/* Procedural bark: per species a colour and a relief from noise in the tube's own coordinates
 * (around in turns, along in scene units from the tube's first ring: forestcl/geometry/tube.py).
 * Along, the pattern has its real size in scene units (metres); around, a fixed number of
 * cells to a turn, about its real size on a trunk and finer up a narrowing tube, as a real
 * stem's bark is (a size round the tube would change from band to band, where the radius
 * does, and show each ring). The relief tilts the shading normal. Both fade to the plain
 * material as a pixel's footprint outgrows the pattern's cells, so a far tree reads as its
 * material's colour and never shimmers. */
#ifndef FORESTCL_BARK_CL
#define FORESTCL_BARK_CL

#include "noise.cl"

#if !defined(BARK_FLAT) || !defined(BARK_ORDINARY) || !defined(BARK_OAK) || \
    !defined(BARK_BIRCH) || !defined(BARK_SPRUCE) || !defined(BARK_JAPANESE) || \
    !defined(BARK_NORTHERN)
#error "the bark patterns' numbers come from the host (forestcl/trace/layout.py)"
#endif

/* Salts of the bark's noises: each keys one use, so that no two draw the same numbers. */
#define SALT_BARK_GROOVE 0x3c6ef372u     /* the furrows' and fissures' course */
#define SALT_BARK_GROOVE_FINE 0xa54ff53au /* and their wander */
#define SALT_BARK_TONE 0x510e527fu       /* the ridges' and plates' tone */
#define SALT_BARK_LENTICEL 0x9b05688cu   /* a birch's lenticels */
#define SALT_BARK_FOOT 0x1f83d9abu       /* the fissures at a birch's foot */
#define SALT_BARK_PLATE 0x5be0cd19u      /* scales and plates: their cells */

/* What a bark pattern gives at a point: its relief (scene units, 0 at the outer surface,
 * negative in a groove) and the factor on the material's colour. */
typedef struct {
    float height;
    float3 tint;
} BarkSample;

/* Value noise round the tube: `period` cells to a turn (a power of two, at least 1), cells
 * `tall` scene units along; `shift` moves the lattice, so two uses of one key differ. */
inline float bark_noise(const float around, const float along, const int period,
                        const float tall, const float shift, const uint key)
{
    return periodic_noise((float2)(around * (float)period, along / tall + shift), period - 1, key);
}

/* A furrow along the zero line of g: 1 on it, 0 from `width` away (in g's units). */
inline float furrow(const float g, const float width)
{
    return 1.0f - smoothstep(0.0f, width, fabs(g));
}

/* Cellular noise round the tube (Worley): the distances, in cells, to the nearest and second
 * nearest of one jittered point per cell, and a number in [0, 1) of the nearest's cell. Cells
 * are 1 / period turns wide and `tall` scene units along. */
float3 bark_cells(const float around, const float along, const int period, const float tall,
                  const uint key)
{
    const float2 q = (float2)(around * (float)period, along / tall);
    const float2 cell = floor2(q), f = q - cell;
    const int ci = (int)cell.x, cj = (int)cell.y;
    float d1 = 8.0f, d2 = 8.0f;
    uint nearest = 0;
    for (int j = -1; j <= 1; j++)
        for (int i = -1; i <= 1; i++) {
            const uint h = lattice_hash(ci + i, cj + j, period - 1, key);
            const float2 d = (float2)((float)i + 0.15f + 0.7f * unit_float(h) - f.x,
                                      (float)j + 0.15f + 0.7f * unit_float(hash32(h)) - f.y);
            const float dd = d.x * d.x + d.y * d.y;
            if (dd < d1) {
                d2 = d1;
                d1 = dd;
                nearest = h;
            } else if (dd < d2) {
                d2 = dd;
            }
        }
    return (float3)(sqrt(d1), sqrt(d2), unit_float(hash32(nearest ^ key)));
}

/* The girth (circumference, scene units) of the trunk on which a pattern has its real size. */
#define BARK_TRUNK_GIRTH 2.0f

/* A pattern's cells per turn of a tube: a power of two, so that its noise closes round the
 * tube, the same on every tube so that no band of a tube differs from the next: a cell is
 * about the pattern's size on a trunk of BARK_TRUNK_GIRTH, and narrows with the tube. */
inline int bark_period(const int pattern)
{
    switch (pattern) {
    case BARK_ORDINARY: return 64;
    case BARK_OAK: return 64;
    case BARK_BIRCH: return 32;
    case BARK_SPRUCE: return 32;
    case BARK_JAPANESE: return 16;
    case BARK_NORTHERN: return 16;
    default: return 1;
    }
}

/* The girth (circumference, scene units) below which the bark is young and smooth: the pattern
 * fades out from twice this round to it. */
#define BARK_YOUNG_GIRTH 0.4f

/* Each pattern's mean tint over a trunk, above a birch's foot (tests/test_bark.py measures
 * it): bark_shading divides the tint by it, so that bark averages to its material's colour,
 * the colour a far tree, whose detail has faded, shows. */
inline float3 bark_mean(const int pattern)
{
    switch (pattern) {
    case BARK_ORDINARY: return (float3)(0.9485f);
    case BARK_OAK: return (float3)(0.6589f);
    case BARK_BIRCH: return (float3)(0.9149f);
    case BARK_SPRUCE: return (float3)(0.9069f, 0.8875f, 0.9262f);
    case BARK_JAPANESE: return (float3)(1.0035f);
    case BARK_NORTHERN: return (float3)(0.9784f, 0.8237f, 0.7481f);
    default: return (float3)(1.0f);
    }
}

/* One pattern at (around turns, along scene units) with `period` cells to a turn; `girth`,
 * the circumference, marks a trunk's foot (birch). */
BarkSample bark_pattern_at(const int pattern, const float around, const float along,
                           const int period, const float girth)
{
    BarkSample b = { 0.0f, (float3)(1.0f) };
    if (pattern == BARK_ORDINARY) {
        /* Fine furrows: the zero lines of noise stretched along the stem, wandering. */
        const float g = bark_noise(around, along, period, 0.2f, 0.0f, SALT_BARK_GROOVE)
            + 0.5f * bark_noise(around, along, 2 * period, 0.06f, 7.0f,
                                SALT_BARK_GROOVE_FINE);
        const float groove = furrow(g, 0.3f);
        const float tone = bark_noise(around, along, 2 * period, 0.02f, 3.0f,
                                      SALT_BARK_TONE);
        b.height = -0.006f * groove;
        b.tint = (float3)((1.0f - 0.55f * groove) * (1.08f + 0.12f * tone));
    } else if (pattern == BARK_OAK) {
        /* Blocky ridges between deep, wide vertical fissures, dark in the grooves; the ridges
         * cracked across every hand's breadth or so. */
        const float g = bark_noise(around, along, period, 0.35f, 0.0f, SALT_BARK_GROOVE)
            + 0.25f * bark_noise(around, along, 2 * period, 0.12f, 5.0f, SALT_BARK_GROOVE_FINE);
        const float ridge = smoothstep(0.15f, 0.6f, fabs(g));
        /* Cracks across: the zero lines of noise whose cells are far wider than tall. */
        const float crack = furrow(bark_noise(around, along, max(period / 16, 1), 0.12f, 2.0f,
                                              SALT_BARK_FOOT), 0.05f) * ridge;
        const float tone = bark_noise(around, along, 2 * period, 0.05f, 3.0f, SALT_BARK_TONE);
        b.height = -0.025f * (1.0f - ridge) - 0.008f * crack;
        b.tint = (float3)(mix(0.28f, 1.15f + 0.15f * tone, ridge) * (1.0f - 0.6f * crack));
    } else if (pattern == BARK_BIRCH) {
        /* White bark with dark horizontal lenticels, grey blotches, and black fissures that
         * close over the lowest metres of a trunk. */
        const float l = bark_noise(around, along, period, 0.008f, 0.0f,
                                   SALT_BARK_LENTICEL);
        const float lenticel = smoothstep(0.45f, 0.7f, l);
        const float blotch = bark_noise(around, along, max(period / 4, 1), 0.25f, 4.0f,
                                        SALT_BARK_TONE);
        const float foot = (1.0f - smoothstep(0.5f, 2.5f, along)) * smoothstep(0.2f, 0.6f, girth);
        const float g = bark_noise(around, along, max(period / 2, 1), 0.6f, 1.0f, SALT_BARK_FOOT)
            + 0.15f * bark_noise(around, along, 2 * period, 0.06f, 9.0f,
                                SALT_BARK_GROOVE_FINE);
        const float black = smoothstep(0.0f, 0.1f, 0.75f * foot - fabs(g));
        /* The black bark is rough: furrows of its own. */
        const float rough = furrow(bark_noise(around, along, 2 * period, 0.08f, 3.0f,
                                              SALT_BARK_GROOVE), 0.4f);
        b.height = -0.002f * lenticel - black * (0.01f + 0.01f * rough);
        b.tint = (float3)(mix((1.0f - 0.8f * lenticel) * (1.0f + 0.06f * blotch),
                              0.1f - 0.06f * rough, black));
    } else if (pattern == BARK_SPRUCE) {
        /* Small rounded scales, grey-brown, each its own shade, with dark gaps between; their
         * outlines wander as a pine's plates do. */
        const float warp = bark_noise(around, along, 2 * period, 0.03f, 4.0f, SALT_BARK_GROOVE);
        const float3 c = bark_cells(around + 0.3f * warp / (float)period, along + 0.015f * warp,
                                    period, 0.045f, SALT_BARK_PLATE);
        const float edge = smoothstep(0.02f, 0.2f, c.y - c.x);
        b.height = -0.004f * (1.0f - edge) - 0.002f * c.x;
        b.tint = mix((float3)(0.35f), (float3)(0.95f + 0.25f * c.z, 0.95f + 0.2f * c.z,
                                               0.95f + 0.3f * c.z), edge);
    } else if (pattern == BARK_JAPANESE) {
        /* Smooth grey bark with faint horizontal stripes: bands of lenticels, darker. */
        const float stripe = smoothstep(0.2f, 0.7f, bark_noise(around, along, max(period / 2, 1),
                                                               0.012f, 0.0f, SALT_BARK_LENTICEL));
        const float tone = bark_noise(around, along, period, 0.2f, 2.0f, SALT_BARK_TONE);
        b.height = -0.0006f * stripe;
        b.tint = (float3)((1.04f - 0.2f * stripe) * (1.0f + 0.06f * tone));
    } else if (pattern == BARK_NORTHERN) {
        /* A pine's reddish-brown plates, each its own shade, parted by dark fissures. */
        /* The plates' outlines wander: the cells are looked up off the point by noise. */
        const float warp = bark_noise(around, along, 2 * period, 0.1f, 4.0f, SALT_BARK_GROOVE);
        const float3 c = bark_cells(around + 0.25f * warp / (float)period, along + 0.05f * warp,
                                    period, 0.25f, SALT_BARK_PLATE);
        const float plate = smoothstep(0.04f, 0.25f, c.y - c.x);
        const float flake = bark_noise(around, along, 4 * period, 0.03f, 6.0f,
                                       SALT_BARK_TONE);
        b.height = -0.02f * (1.0f - plate) + 0.001f * flake;
        b.tint = mix((float3)(0.35f, 0.3f, 0.28f),
                     (float3)(1.25f, 1.05f, 0.95f) * (0.85f + 0.3f * c.z + 0.08f * flake), plate);
    }
    return b;
}

/* The bark at a hit with tube coordinates uv (around turns, along the object's units) and
 * world tangents dp_around (the surface's change per turn: its length is the circumference)
 * and dp_along (per unit along), on an object `scale` times the world's units, seen with a
 * pixel `footprint` scene units wide: the factor on the material's colour, returned, and the
 * shading normal *n tilted by the relief, turned back to face `view` and the geometric
 * normal's side. Detail finer than a few pixels fades out. */
float3 bark_shading(const int pattern, const float2 uv, const float3 dp_around,
                    const float3 dp_along, const float scale, const float footprint,
                    const float3 geometric, const float3 view, float3 *n)
{
    if (pattern == BARK_FLAT)
        return (float3)(1.0f);
    const int period = bark_period(pattern);
    const float girth = sqrt(dot(dp_around, dp_around)), width = girth / (float)period;
    /* Full detail where a cell is six pixels wide or more, none below one and a half; none on
     * young twigs. */
    const float detail = smoothstep(1.5f, 6.0f, width / fmax(footprint, 1e-30f))
                       * smoothstep(BARK_YOUNG_GIRTH, 2.0f * BARK_YOUNG_GIRTH, girth);
    if (detail == 0.0f)
        return (float3)(1.0f);
    /* The pattern's sizes are in the world's units; the tube's along is in its object's (the
     * length of dp_along varies from triangle to triangle with the slope, this does not). */
    const float along = uv.y * scale;
    const BarkSample b = bark_pattern_at(pattern, uv.x, along, period, girth);
    /* The relief's slope by differences a tenth of a cell's width apart. */
    const float step = 0.1f * width;
    const float h_around = bark_pattern_at(pattern, uv.x + 0.1f / (float)period, along, period,
                                           girth).height;
    const float h_along = bark_pattern_at(pattern, uv.x, along + step, period, girth).height;
    const float3 t_around = unit3(dp_around - dot(dp_around, *n) * *n);
    const float3 t_along = unit3(cross(*n, t_around));
    const float3 side = dp_along - dot(dp_along, *n) * *n;
    const float sign = dot(t_along, side) < 0.0f ? -1.0f : 1.0f;
    /* A thinner stem's bark is shallower, as its cells are narrower: the relief shrinks with
     * the girth below a trunk's, and its slopes stay those of a trunk's. */
    const float depth = detail * fmin(girth / BARK_TRUNK_GIRTH, 1.0f);
    const float3 slope = ((h_around - b.height) * t_around + sign * (h_along - b.height) * t_along)
                       * (depth / step);
    *n = facing_normal(unit3(*n - slope), view, geometric);
    return mix((float3)(1.0f), b.tint / bark_mean(pattern), detail);
}

#endif  /* FORESTCL_BARK_CL */
