/* Traversal of the two-level BVH (forestcl/accel.py): a TLAS over the instances' world boxes
 * whose leaves are instances, and a BLAS per prototype over its triangles, all 8-wide
 * (forestcl/bvh.py) and in one node array, the BLASes' first; the TLAS's root is node
 * a->count. A node is eight float8:
 * its eight child boxes as lo.x, hi.x, lo.y, hi.y, lo.z, hi.z, so one float8 slab test
 * covers all eight children; then the children as int8 (>= 0 an inner node; < 0 the
 * instance ~child in the TLAS, the leaf block ~child in a BLAS); then a pad, 256 bytes. */

/* STACK_SIZE comes from the host (forestcl/bvh.py), which checks every BVH's depth against it. */

/* The slab distances are widened by 2 gamma(3) (pbrt's bound on their rounding error), so a
 * box is never missed by a ray that the watertight test finds a hit for inside it. */
#define BOX_NEAR_SCALE (1.0f - 2.0f * 3.0f * 0x1p-24f / (1.0f - 3.0f * 0x1p-24f))
#define BOX_FAR_SCALE (1.0f + 2.0f * 3.0f * 0x1p-24f / (1.0f - 3.0f * 0x1p-24f))
#define NODE_SIZE 8

/* The index of the lowest set bit: OpenCL C 2.0's ctz where the language has it, else the
 * bits below it counted by OpenCL 1.2's popcount. No compiler's own builtin: Oclgrind, for
 * one, cannot link clang's (measured on PoCL: the portable form costs nothing visible). */
#if defined(__OPENCL_C_VERSION__) && __OPENCL_C_VERSION__ >= 200
#define LOWEST_BIT(x) ctz(x)
#else
#define LOWEST_BIT(x) popcount(((x) & -(x)) - 1)
#endif

/* Vector ?: compiles to a plain select (PoCL's fmax and select builtins are calls). The
 * accumulator comes first: a NaN in b is ignored. */
HOT float8 max8(const float8 acc, const float8 b) { return b > acc ? b : acc; }
HOT float8 min8(const float8 acc, const float8 b) { return b < acc ? b : acc; }

/* The children of `node` whose boxes the ray enters before hit->t, in c[0..n-1], nearest
 * first if `nearest_first`; returns n. */
HOT int hit_children(const Accel *a, const Ray *r, const int node, const Hit *hit, int c[8],
                     const bool nearest_first)
{
    __global const float8 *b = (__global const float8 *)a->bounds + NODE_SIZE * node;
    const float8 t0x = (b[r->near_x] - r->org.x) * r->inv_dir.x;
    const float8 t1x = (b[1 - r->near_x] - r->org.x) * r->inv_dir.x;
    const float8 t0y = (b[2 + r->near_y] - r->org.y) * r->inv_dir.y;
    const float8 t1y = (b[3 - r->near_y] - r->org.y) * r->inv_dir.y;
    const float8 t0z = (b[4 + r->near_z] - r->org.z) * r->inv_dir.z;
    const float8 t1z = (b[5 - r->near_z] - r->org.z) * r->inv_dir.z;
    /* A ray parallel to a slab and starting on one of its planes makes 0 * inf = NaN there:
     * that slab does not bound the ray, and the min and max skip it. */
    const float8 t_near = max8(max8(max8((float8)(0.0f), t0x), t0y), t0z) * BOX_NEAR_SCALE;
    const float8 t_far = min8(min8(min8(min8((float8)(INFINITY), t1x), t1y), t1z) * BOX_FAR_SCALE,
                              (float8)(hit->t));
    const int8 lane_bit = (t_near <= t_far) & (int8)(1, 2, 4, 8, 16, 32, 64, 128);
    int entered = lane_bit.s0 | lane_bit.s1 | lane_bit.s2 | lane_bit.s3 | lane_bit.s4
                | lane_bit.s5 | lane_bit.s6 | lane_bit.s7;

    /* Few children are entered at a time: insert them one by one, by distance when the
     * order matters. */
    union { float8 v; float s[8]; } t = { t_near };
    union { int8 v; int s[8]; } child = { as_int8(b[6]) };
    float dist[8];
    int n = 0;
    while (entered) {
        const int i = LOWEST_BIT(entered);
        entered &= entered - 1;
        int j = n++;
        for (; nearest_first && j > 0 && dist[j - 1] > t.s[i]; j--) {
            dist[j] = dist[j - 1];
            c[j] = c[j - 1];
        }
        dist[j] = t.s[i];
        c[j] = child.s[i];
    }
    return n;
}

/* The nearest hit before hit->t, or with `any_hit` the first hit found before it. One
 * stack serves both levels: an instance's BLAS is walked with the ray in its object space
 * until the stack is back where it was when the instance was entered. */
HOT void traverse(const Accel *a, const Ray *world, Hit *hit, const bool any_hit)
{
    int stack[STACK_SIZE];
    int sp = 0;
    int node = a->count;
    int instance = -1, id = 0;   /* the instance being walked; -1 in the TLAS */
    int entered_at = 0;          /* the stack depth when it was entered */
    bool moved = false;          /* whether r is in its object space */
    Ray r = *world;
    for (;;) {
        if (node >= 0) {
            int child[8];
            /* Any hit will do for a shadow ray, so it skips the ordering. */
            const int n = hit_children(a, &r, node, hit, child, !any_hit);
            if (n > 0) {
                for (int i = n - 1; i > 0; i--)
                    stack[sp++] = child[i];
                node = child[0];
                continue;
            }
        } else if (instance < 0) {
            instance = ~node;
            __global const float4 *m = a->instances + INSTANCE_SIZE * instance;
            const int4 info = as_int4(m[3]);
            id = info.y;
            moved = info.z != 0;
            if (moved)
                r = object_ray(m, world);
            entered_at = sp;
            node = info.x;
            continue;
        } else if (any_hit) {
            if (any_in_block(a, &r, ~node, hit)) {
                hit->prim = 0;
                return;
            }
        } else {
            closest_in_block(a, &r, ~node, hit, instance, id);
        }
        if (instance >= 0 && sp == entered_at) {   /* the instance is done: back to the TLAS */
            instance = -1;
            if (moved)
                r = *world;
        }
        if (sp == 0)
            return;
        node = stack[--sp];
    }
}
