/* Traversal of the 4-wide BVH (forestcl/bvh.py). A node is eight float4: its four child boxes
 * as lo.x, hi.x, lo.y, hi.y, lo.z, hi.z, so one float4 slab test covers all four children;
 * then the children as int4 (>= 0 an inner node, < 0 the leaf block ~child); then a pad. */

/* STACK_SIZE comes from the host (forestcl/bvh.py), which checks every BVH's depth against it. */

/* The slab distances are widened by 2 gamma(3) (pbrt's bound on their rounding error), so a
 * box is never missed by a ray that the watertight test finds a hit for inside it. */
#define BOX_NEAR_SCALE (1.0f - 2.0f * 3.0f * 0x1p-24f / (1.0f - 3.0f * 0x1p-24f))
#define BOX_FAR_SCALE (1.0f + 2.0f * 3.0f * 0x1p-24f / (1.0f - 3.0f * 0x1p-24f))

/* Vector ?: compiles to a plain select (PoCL's fmax and select builtins are calls). The
 * accumulator comes first: a NaN in b is ignored. */
HOT float4 max4(const float4 acc, const float4 b) { return b > acc ? b : acc; }
HOT float4 min4(const float4 acc, const float4 b) { return b < acc ? b : acc; }

/* Order two (distance, child) pairs nearest first. */
HOT void order_pair(float *da, int *ca, float *db, int *cb)
{
    const bool swap = *db < *da;
    const float d = *da;
    const int c = *ca;
    *da = swap ? *db : *da;
    *ca = swap ? *cb : *ca;
    *db = swap ? d : *db;
    *cb = swap ? c : *cb;
}

/* The children of `node` whose boxes the ray enters before hit->t, nearest first in c[0..n-1]
 * (a five-exchange sorting network on registers: no branches on the distances). */
HOT int hit_children(const Accel *a, const Ray *r, const int node, const Hit *hit, int c[4])
{
    __global const float4 *b = a->bounds + 8 * node;
    const float4 t0x = (b[r->near_x] - r->org.x) * r->inv_dir.x;
    const float4 t1x = (b[1 - r->near_x] - r->org.x) * r->inv_dir.x;
    const float4 t0y = (b[2 + r->near_y] - r->org.y) * r->inv_dir.y;
    const float4 t1y = (b[3 - r->near_y] - r->org.y) * r->inv_dir.y;
    const float4 t0z = (b[4 + r->near_z] - r->org.z) * r->inv_dir.z;
    const float4 t1z = (b[5 - r->near_z] - r->org.z) * r->inv_dir.z;
    /* A ray parallel to a slab and starting on one of its planes makes 0 * inf = NaN there:
     * that slab does not bound the ray, and the min and max skip it. */
    const float4 t_near = max4(max4(max4((float4)(0.0f), t0x), t0y), t0z) * BOX_NEAR_SCALE;
    const float4 t_far = min4(min4(min4(min4((float4)(INFINITY), t1x), t1y), t1z) * BOX_FAR_SCALE,
                              (float4)(hit->t));
    const int4 entered = t_near <= t_far;
    const int n = -(entered.x + entered.y + entered.z + entered.w);
    if (n == 0)
        return 0;

    const float4 d = entered ? t_near : (float4)(INFINITY);
    const int4 child = as_int4(b[6]);
    float d0 = d.x, d1 = d.y, d2 = d.z, d3 = d.w;
    c[0] = child.x, c[1] = child.y, c[2] = child.z, c[3] = child.w;
    order_pair(&d0, &c[0], &d1, &c[1]);
    order_pair(&d2, &c[2], &d3, &c[3]);
    order_pair(&d0, &c[0], &d2, &c[2]);
    order_pair(&d1, &c[1], &d3, &c[3]);
    order_pair(&d1, &c[1], &d2, &c[2]);
    return n;
}

/* The nearest hit before hit->t, or with `any_hit` the first hit found before it. */
HOT void traverse(const Accel *a, const Ray *r, Hit *hit, const bool any_hit)
{
    int stack[STACK_SIZE];
    int sp = 0;
    int node = 0;
    for (;;) {
        if (node >= 0) {
            int child[4];
            const int n = hit_children(a, r, node, hit, child);
            if (n > 0) {
                for (int i = n - 1; i > 0; i--) {
                    /* Start fetching what the later visit reads (both cache lines of a node,
                     * the first two of a block): the loads overlap the work until then. */
                    const int c = child[i];
                    __global const float4 *p = c >= 0 ? a->bounds + 8 * c : a->blocks + BLOCK_SIZE * ~c;
                    __builtin_prefetch((__global const void *)p);
                    __builtin_prefetch((__global const void *)(p + 4));
                    stack[sp++] = c;
                }
                node = child[0];
                continue;
            }
        } else if (any_hit) {
            if (any_in_block(a, r, ~node, hit)) {
                hit->prim = 0;
                return;
            }
        } else {
            closest_in_block(a, r, ~node, hit);
        }
        if (sp == 0)
            return;
        node = stack[--sp];
    }
}
