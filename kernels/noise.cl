/* Hashes and lattice noise for shading: the ground's colour patches and the bark's patterns. */
#ifndef FORESTCL_NOISE_CL
#define FORESTCL_NOISE_CL

#include "ray.cl"

/* A 32-bit integer hash with good avalanche (Wellons' "lowbias32"). */
inline uint hash32(uint x)
{
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    return x ^ (x >> 16);
}

/* The lattice steps: odd constants (golden-ratio and murmur-style) that spread neighbouring
 * cells' hashes. */
#define NOISE_STEP_X 0x9e3779b1u         /* the lattice's x step */
#define NOISE_STEP_Z 0x85ebca77u         /* the lattice's z step */

/* The top 24 bits of h as a float in [0, 1). */
inline float unit_float(const uint h)
{
    return (float)(h >> 8) * (1.0f / 16777216.0f);
}

/* The hash of lattice point (i, j) under `key`: each coordinate times an odd constant; i is
 * wrapped by `mask` (all bits: no wrap). */
inline uint lattice_hash(const int i, const int j, const int mask, const uint key)
{
    return hash32(((uint)(i & mask) * NOISE_STEP_X) ^ ((uint)j * NOISE_STEP_Z) ^ key);
}

/* Smooth value noise in [-1, 1] over the plane, repeating every mask + 1 cells in x (mask + 1
 * a power of two, or mask -1 for none): hashed lattice values, smoothstep blend. A lattice
 * point's value is one hash of its two coordinates and the key: four hashes a noise instead
 * of six, for the ground's three noises. A tube's around coordinate closes on itself, so the
 * bark's noise repeats round it. */
float periodic_noise(const float2 q, const int mask, const uint key)
{
    const float2 cell = floor2(q), f = q - cell, s = f * f * (3.0f - 2.0f * f);
    const int i = (int)cell.x, j = (int)cell.y;
    const float v00 = unit_float(lattice_hash(i, j, mask, key));
    const float v10 = unit_float(lattice_hash(i + 1, j, mask, key));
    const float v01 = unit_float(lattice_hash(i, j + 1, mask, key));
    const float v11 = unit_float(lattice_hash(i + 1, j + 1, mask, key));
    return 2.0f * lerp(lerp(v00, v10, s.x), lerp(v01, v11, s.x), s.y) - 1.0f;
}

inline float value_noise(const float2 q, const uint key)
{
    return periodic_noise(q, -1, key);
}

#endif  /* FORESTCL_NOISE_CL */
