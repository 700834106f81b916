/* Traversal of the 4-wide BVH (forestcl/bvh.py). A node holds its four child boxes as six
 * float4 (lo.x, hi.x, lo.y, hi.y, lo.z, hi.z), so one float4 slab test covers all four
 * children; the children are four ints: >= 0 an inner node, < 0 the leaf block ~child. */

#define STACK_SIZE 64

/* The slab distances are widened by 2 gamma(3) (pbrt's bound on their rounding error), so a
 * box is never missed by a ray that the watertight test finds a hit for inside it. */
#define BOX_NEAR_SCALE (1.0f - 2.0f * 3.0f * 0x1p-24f / (1.0f - 3.0f * 0x1p-24f))
#define BOX_FAR_SCALE (1.0f + 2.0f * 3.0f * 0x1p-24f / (1.0f - 3.0f * 0x1p-24f))

/* Children of `node` whose boxes the ray enters before hit->t, nearest first. */
inline int hit_children(const Accel *a, const Ray *r, const int node, const Hit *hit,
                        int child[4], float dist[4])
{
    __global const float4 *b = a->bounds + 6 * node;
    const float4 t0x = (b[r->near_x] - r->org.x) * r->inv_dir.x;
    const float4 t1x = (b[1 - r->near_x] - r->org.x) * r->inv_dir.x;
    const float4 t0y = (b[2 + r->near_y] - r->org.y) * r->inv_dir.y;
    const float4 t1y = (b[3 - r->near_y] - r->org.y) * r->inv_dir.y;
    const float4 t0z = (b[4 + r->near_z] - r->org.z) * r->inv_dir.z;
    const float4 t1z = (b[5 - r->near_z] - r->org.z) * r->inv_dir.z;
    /* fmax/fmin drop the NaN of 0 * inf (an origin on a slab plane of a flat axis). */
    const float4 t_near = fmax(fmax(fmax(t0x, t0y), t0z) * BOX_NEAR_SCALE, 0.0f);
    const float4 t_far = fmin(fmin(fmin(t1x, t1y), t1z) * BOX_FAR_SCALE, hit->t);
    const int4 entered = t_near <= t_far;
    if (!any(entered))
        return 0;

    float d[4];
    int c[4], e[4];
    vstore4(t_near, 0, d);
    vstore4(vload4(node, a->links), 0, c);
    vstore4(entered, 0, e);
    int n = 0;
    for (int i = 0; i < 4; i++) {
        if (!e[i])
            continue;
        int j = n++;
        for (; j > 0 && dist[j - 1] > d[i]; j--) {
            dist[j] = dist[j - 1];
            child[j] = child[j - 1];
        }
        dist[j] = d[i];
        child[j] = c[i];
    }
    return n;
}

/* The nearest hit before hit->t, or with `any_hit` the first hit found before it. */
void traverse(const Accel *a, const Ray *r, Hit *hit, const bool any_hit)
{
    int stack_node[STACK_SIZE];
    float stack_dist[STACK_SIZE];
    int sp = 0;
    int node = 0;
    for (;;) {
        if (node >= 0) {
            int child[4];
            float dist[4];
            const int n = hit_children(a, r, node, hit, child, dist);
            if (n > 0) {
                for (int i = n - 1; i > 0; i--) {
                    stack_node[sp] = child[i];
                    stack_dist[sp] = dist[i];
                    sp++;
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
        /* Pop the next entry the ray may still reach before the nearest hit. */
        bool found = false;
        while (sp > 0 && !found) {
            sp--;
            found = stack_dist[sp] <= hit->t;
        }
        if (!found)
            return;
        node = stack_node[sp];
    }
}
