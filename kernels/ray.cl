/* Rays, prepared once for the watertight triangle test and for the slab tests.
 *
 * Contraction into fused multiply-adds is off for the whole program: the watertight test
 * relies on an edge shared by two triangles giving exactly opposite edge functions, which
 * fma(a, b, -c * d) does not. */
#ifndef FORESTCL_RAY_CL
#define FORESTCL_RAY_CL

#pragma OPENCL FP_CONTRACT OFF

#ifndef NODE_WIDTH
#error "NODE_WIDTH comes from the host (forestcl/trace/layout.py)"
#endif
/* The bytes of a BVH node's row of NODE_WIDTH floats (a power of two: the far row of an axis
 * is its near row's offset XOR this). */
#define NODE_ROW_BYTES (NODE_WIDTH * 4)

/* The slab distances are widened by 2 gamma(3) (pbrt's bound on their rounding error: a
 * product of four roundings, whether the widening comes last or is folded into -1 / dir), so
 * a box is never missed by a ray that the watertight test finds a hit for inside it. */
#define BOX_NEAR_SCALE (1.0f - 2.0f * 3.0f * 0x1p-24f / (1.0f - 3.0f * 0x1p-24f))
#define BOX_FAR_SCALE (1.0f + 2.0f * 3.0f * 0x1p-24f / (1.0f - 3.0f * 0x1p-24f))

typedef struct {
    float3 org, dir;
    /* For the slab tests of a BVH node's eight boxes (bvh.cl), ready to use, so that a node
     * costs no broadcasts: the origin and -1 / dir (an infinity where a component is +-0) in every
     * lane, the latter already widened for the near planes and for the far ones (BOX_NEAR_SCALE,
     * BOX_FAR_SCALE), and the byte offsets of the node's near and far rows on each axis. */
    float8 org_x, org_y, org_z, near_inv_x, near_inv_y, near_inv_z, far_inv_x, far_inv_y, far_inv_z;
    long near_x, near_y, near_z, far_x, far_y, far_z;
    int kx, ky, kz;        /* kz: dominant axis of dir; kx, ky ordered to keep the winding */
    float sx, sy, sz;      /* the shear taking dir to (0, 0, 1) in (kx, ky, kz) order */
    float ox, oy, oz;      /* org along kx, ky, kz */
} Ray;

/* The nearest hit so far: t and the triangle's index (in its prototype's part of the
 * triangle array); block and lane locate its vertices in the triangle4 blocks; instance is
 * the record of the instance it was hit in, id that instance's number. prim is -1 until
 * something is hit. */
typedef struct {
    float t;
    int prim, block, lane, instance, id;
#ifdef COUNT_WALK
    /* What the walk did (query.cl's walk_counts; the host's Accel.walk_counts): nodes whose
     * boxes it tested, leaves it entered and their blocks, instances it entered. */
    int nodes, leaves, blocks, entries;
#endif
} Hit;

typedef struct Instance Instance;    /* an instance record (instance.cl) */
typedef struct Material Material;    /* a material record (material.cl) */

/* The scene's acceleration structure, as the kernels receive it (see forestcl/trace/accel.py
 * and forestcl/trace/render.py's Accel). */
typedef struct {
    __global const float4 *bounds;     /* bvh: a 256-byte record per node; spheres: one sphere
                                          per instance */
    __global const int *links;         /* spheres: each prototype's block range (bvh: unused) */
    __global const float4 *blocks;     /* triangle4 blocks of BLOCK_ROWS float4 (triangle.cl) */
    __global const Instance *instances;   /* instance.cl */
    __global const float2 *uvs;        /* each triangle's three corners' (u, v), in the prims'
                                          numbering */
    __global const int *material_ids;  /* each triangle's material, in the same numbering */
    __global const Material *materials;   /* material.cl */
    __global const uchar2 *outlines;   /* the leaf materials' outline images (leaf.cl) */
    int root;                          /* bvh: where the walk starts, the TLAS's root node, or
                                          ENTER_INSTANCE_0 where the scene is one tree entered
                                          through its one instance (bvh.cl); spheres: unused */
    int n_instances;                   /* the instance records (spheres tests each one) */
    int moves;                         /* whether some instance moves its prototype */
} Accel;

#define ACCEL_PARAMS __global const float4 *accel_bounds, __global const int *accel_links, \
    __global const float4 *accel_blocks, __global const Instance *accel_instances, \
    __global const float2 *accel_uvs, __global const int *accel_material_ids, \
    __global const Material *accel_materials, __global const uchar2 *accel_outlines, \
    const int accel_root, const int accel_n_instances, const int accel_moves
#define ACCEL_INIT { accel_bounds, accel_links, accel_blocks, accel_instances, accel_uvs, \
    accel_material_ids, accel_materials, accel_outlines, accel_root, accel_n_instances, accel_moves }

/* The kernels already compute in float8 and float4, and rays diverge as they traverse: the
 * hint tells a runtime that would pack work-items into SIMD lanes (Intel's CPU runtime, as a
 * GPU packs warps) to run each one on its own, which traces far more rays a second there;
 * PoCL, which does not pack these loops, is unchanged. */
#define KERNEL __kernel __attribute__((vec_type_hint(float8)))

/* Hot helpers are forced inline: PoCL otherwise keeps some as calls, and traverse() must be
 * inlined for its any_hit flag to fold away. */
#define HOT inline __attribute__((always_inline))

/* PoCL's any() and vload builtins are calls too; these are plain code. */
HOT bool any4(const int4 m)
{
    return (m.x | m.y | m.z | m.w) != 0;
}

/* The lanes of a comparison mask (-1 or 0 each) as the bits of an int, lane 0 lowest, and
 * the index of the lowest set bit of a non-zero x below 2^24: the next node's address waits
 * on both. Three forms:
 * - clang for an AVX target (PoCL's CPU device): x86's movemask and tzcnt, one instruction
 *   each.
 * - Intel's runtime, a clang that names no AVX target (it picks the instructions when it
 *   compiles), where the host says that it links clang's target-free builtins
 *   (CLANG_BIT_BUILTINS): the lanes narrowed to bytes, one bit kept in each and gathered into
 *   the top byte by one multiply (the bits are distinct, so nothing carries). On AVX-512
 *   that is a mask-to-bytes move, a move to a general register, an and, a multiply and a
 *   shift, where __builtin_reduce_or of the masked bits made a masked load and a tree of
 *   shuffles and ORs that the next node waited on.
 * - Elsewhere (Oclgrind, which cannot link a compiler's builtin; OpenCL 1.2 has no ctz): the
 *   lanes' bits ORed together, and the lowest bit by the exponent of x & -x as a float. */
#if defined(__AVX__) && defined(__clang__)
#define LANE_BITS8(mask) __builtin_ia32_movmskps256(as_float8(mask))
#define LOWEST_BIT(x) __builtin_ctz(x)
#elif defined(CLANG_BIT_BUILTINS)
#define LANE_BYTE_BITS 0x8040201008040201UL     /* bit k of byte k */
#define TO_TOP_BYTE 0x0101010101010101UL        /* the sum of the eight bytes, into the top one */
HOT int lane_bits8(const int8 mask)
{
    const ulong bits = as_ulong(convert_char8(mask)) & LANE_BYTE_BITS;
    return (int)((bits * TO_TOP_BYTE) >> 56);
}
#define LANE_BITS8(mask) lane_bits8(mask)
#define LOWEST_BIT(x) __builtin_ctz(x)
#else
HOT int lane_bits8(const int8 mask)
{
    const int8 bit = mask & (int8)(1, 2, 4, 8, 16, 32, 64, 128);
    const int4 bits4 = bit.lo | bit.hi;
    const int2 bits2 = bits4.lo | bits4.hi;
    return bits2.x | bits2.y;
}
#define LANE_BITS8(mask) lane_bits8(mask)
#define LOWEST_BIT(x) ((as_int((float)((x) & -(x))) >> 23) - 127)
#endif
/* Sixteen lanes are two halves of eight. */
#define LANE_BITS16(mask) (LANE_BITS8((mask).lo) | (LANE_BITS8((mask).hi) << 8))

/* The i-th of packed float triples (vload3 is a call). */
HOT float3 load3(__global const float *p, const int i)
{
    return (float3)(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
}

/* PoCL's normalize, mix and floor are calls too (its normalize also rescales against overflow,
 * which the vectors shading makes never need): plain code for the hot ones. */
HOT float3 unit3(const float3 v)
{
    return v / sqrt(v.x * v.x + v.y * v.y + v.z * v.z);
}

/* The unit shading normal ns bent back, where it must be, until it just faces both the viewer
 * (view, unit, toward the eye) and the geometric normal's side, so that no point is shaded
 * from behind its surface. */
HOT float3 facing_normal(float3 ns, const float3 view, const float3 geometric)
{
    const float facing = dot(ns, view);
    if (facing < 0.01f)
        ns = unit3(ns + (0.01f - facing) * view);
    const float above = dot(ns, geometric);
    if (above < 0.01f)
        ns = unit3(ns + (0.01f - above) * geometric);
    return ns;
}

HOT float lerp(const float a, const float b, const float t)
{
    return a + (b - a) * t;
}

HOT float2 floor2(const float2 x)
{
    const float2 truncated = (float2)((float)(int)x.x, (float)(int)x.y);
    return truncated > x ? truncated - 1.0f : truncated;
}

inline float component(const float3 v, const int k)
{
    return k == 0 ? v.x : (k == 1 ? v.y : v.z);
}

inline float lane(const float4 v, const int i)
{
    return i == 0 ? v.x : (i == 1 ? v.y : (i == 2 ? v.z : v.w));
}

Ray make_ray(const float3 org, const float3 dir)
{
    Ray r;
    r.org = org;
    r.dir = dir;
    const float3 neg_inv = -1.0f / dir;
    const float3 near_inv = neg_inv * BOX_NEAR_SCALE, far_inv = neg_inv * BOX_FAR_SCALE;
    r.org_x = org.x;
    r.org_y = org.y;
    r.org_z = org.z;
    r.near_inv_x = near_inv.x;
    r.near_inv_y = near_inv.y;
    r.near_inv_z = near_inv.z;
    r.far_inv_x = far_inv.x;
    r.far_inv_y = far_inv.y;
    r.far_inv_z = far_inv.z;
    /* A node's rows are lo.x, hi.x, lo.y, hi.y, lo.z, hi.z; the near one is hi where the
     * direction's sign bit is set (-0 counts as negative, as its inverse is -inf; PoCL's
     * signbit and fabs are calls). */
    const int3 bits = as_int3(dir);
    r.near_x = bits.x < 0 ? 1 * NODE_ROW_BYTES : 0;
    r.near_y = bits.y < 0 ? 3 * NODE_ROW_BYTES : 2 * NODE_ROW_BYTES;
    r.near_z = bits.z < 0 ? 5 * NODE_ROW_BYTES : 4 * NODE_ROW_BYTES;
    r.far_x = r.near_x ^ NODE_ROW_BYTES;
    r.far_y = r.near_y ^ NODE_ROW_BYTES;
    r.far_z = r.near_z ^ NODE_ROW_BYTES;

    const float3 a = as_float3(bits & 0x7fffffff);
    r.kz = a.x > a.y ? (a.x > a.z ? 0 : 2) : (a.y > a.z ? 1 : 2);
    r.kx = r.kz == 2 ? 0 : r.kz + 1;
    r.ky = r.kx == 2 ? 0 : r.kx + 1;
    if (component(dir, r.kz) < 0.0f) {
        const int k = r.kx;
        r.kx = r.ky;
        r.ky = k;
    }
    const float dz = component(dir, r.kz);
    r.sx = component(dir, r.kx) / dz;
    r.sy = component(dir, r.ky) / dz;
    r.sz = 1.0f / dz;
    r.ox = component(org, r.kx);
    r.oy = component(org, r.ky);
    r.oz = component(org, r.kz);
    return r;
}

inline Hit no_hit(const float t_max)
{
#ifdef COUNT_WALK
    Hit h = { t_max, -1, -1, -1, 0, 0, 0, 0, 0, 0 };
#else
    Hit h = { t_max, -1, -1, -1, 0, 0 };
#endif
    return h;
}

/* Adds to one of a Hit's walk counts, in a program built to count them (COUNT_WALK). */
#ifdef COUNT_WALK
#define WALK_COUNT(hit, what, n) ((hit)->what += (n))
#else
#define WALK_COUNT(hit, what, n) ((void)0)
#endif

#endif  /* FORESTCL_RAY_CL */
