/* Traversal of the two-level BVH (forestcl/trace/accel.py): a TLAS over the instances' world boxes
 * whose leaves are instances, and a BLAS per prototype over its triangles, all 8-wide
 * (forestcl/trace/bvh.py) and in one node array, the BLASes' first; the walk starts at
 * a->root, the TLAS's root node or ENTER_INSTANCE_0. A node is eight float8:
 * its eight child boxes as lo.x, hi.x, lo.y, hi.y, lo.z, hi.z, so one float8 slab test
 * covers all eight children; then the children as int8 (>= 0 an inner node; < 0 the
 * instance ~child in the TLAS, in a BLAS the leaf ~child: see LEAF_FIRST in triangle.cl);
 * then a pad, 256 bytes. */
#ifndef FORESTCL_BVH_CL
#define FORESTCL_BVH_CL

#include "triangle.cl"
#include "instance.cl"

/* STACK_SIZE comes from the host (forestcl/trace/layout.py), which checks every BVH's depth
 * against it (forestcl/trace/bvh.py), as do the node's layout and ENTER_INSTANCE_0. */
#if !defined(STACK_SIZE) || !defined(NODE_WIDTH) || !defined(NODE_ROWS) \
    || !defined(NODE_CHILD_ROW) || !defined(ENTER_INSTANCE_0)
#error "the BVH's layout comes from the host (forestcl/trace/layout.py)"
#endif
#if NODE_WIDTH != 8
#error "the slab test is written for nodes of eight children (float8)"
#endif
#if ENTER_INSTANCE_0 != ~0
#error "ENTER_INSTANCE_0 is instance 0's code as a TLAS leaf, ~0"
#endif

/* Vector ?: compiles to a plain select (PoCL's fmax and select builtins are calls). The
 * accumulator comes first: a NaN in b is ignored. */
HOT float8 max8(const float8 acc, const float8 b) { return b > acc ? b : acc; }
HOT float8 min8(const float8 acc, const float8 b) { return b < acc ? b : acc; }

/* The traversal stack holds nodes (>= 0) and leaves (< 0). The distances at which the ray
 * enters the boxes of its newest RING entries ride beside it in a ring, so that an entry
 * farther than the nearest hit found since it was pushed is dropped unvisited; an older entry,
 * whose distance a later push has overwritten, is visited. The ring keeps the stack's size in
 * private memory, which PoCL holds once per work-item of a work-group. */
#define RING 32
#define SLOT(p) ((p) & (RING - 1))

typedef struct {
    int node[STACK_SIZE];
    float t[RING];     /* entry t of stack position p at SLOT(p), for p >= valid */
    int sp, valid;
} Stack;

/* The stack entry below an instance's own: the instance is done when it is popped. Never a
 * child (children are nodes >= 0, leaves and instances < 0 but above this); the host's stack
 * bound has room for it. */
#define INSTANCE_DONE INT_MIN

/* Push one entry that the ray enters at t. */
HOT void push(Stack *s, const int node, const float t)
{
    s->node[s->sp] = node;
    s->t[SLOT(s->sp)] = t;
    if (s->valid > s->sp)
        s->valid = s->sp;
    s->sp++;
    if (s->valid < s->sp - RING)
        s->valid = s->sp - RING;
}

/* Put child c, entered at d, at stack position *top (and one up): with `sorted`, below the
 * entries pushed since `base` that are nearer than it, so the nearest stays on top. */
HOT void push_child(Stack *s, const int base, int *top, const int c, const float d,
                    const bool sorted)
{
    int j = (*top)++;
    if (sorted) {
        for (; j > base && s->t[SLOT(j - 1)] < d; j--) {
            s->node[j] = s->node[j - 1];
            s->t[SLOT(j)] = s->t[SLOT(j - 1)];
        }
        s->t[SLOT(j)] = d;
    }
    s->node[j] = c;
}

/* Whether the ray enters a child of `node` before hit->t; if so the one to visit next goes to
 * *next_child: the nearest (with `nearest_first`; otherwise any), the others entered pushed,
 * nearer ones on top. The child visited next never touches the stack: most nodes a ray enters
 * it leaves by one child. (A bool, not a "none" child: the walk's branch on it then folds into
 * the return, where a compared child value costs a test at every node.) */
HOT bool enter_children(const Accel *a, const Ray *r, const int node, const Hit *hit, Stack *s,
                        const bool nearest_first, int *next_child)
{
    __global const float8 *b = (__global const float8 *)a->bounds + NODE_ROWS * node;
    /* The ray's near and far rows, by byte offsets made once per ray (ray.cl). */
    __global const char *row = (__global const char *)b;
#define ROW(offset) (*(__global const float8 *)(row + (offset)))
    /* (origin - plane) * (-1 / dir), the same bits as (plane - origin) * (1 / dir), lets x86
     * read each row straight into the subtraction. */
    const float8 t0x = (r->org_x - ROW(r->near_x)) * r->near_inv_x;
    const float8 t1x = (r->org_x - ROW(r->far_x)) * r->far_inv_x;
    const float8 t0y = (r->org_y - ROW(r->near_y)) * r->near_inv_y;
    const float8 t1y = (r->org_y - ROW(r->far_y)) * r->far_inv_y;
    const float8 t0z = (r->org_z - ROW(r->near_z)) * r->near_inv_z;
    const float8 t1z = (r->org_z - ROW(r->far_z)) * r->far_inv_z;
#undef ROW
    /* In pairs, so that the next node waits on two rounds of max and min, not three. A ray
     * parallel to a slab and starting on one of its planes makes 0 * inf = NaN there: that
     * slab does not bound the ray, and the pair that holds it is skipped (the box only grows). */
    const float8 t_near = max8(max8((float8)(0.0f), t0x), max8(t0y, t0z));
    const float8 t_far = min8(min8((float8)(INFINITY), t1x), min8(t1y, t1z));
    int entered = LANE_BITS8((t_near <= t_far) & (t_near <= (float8)(hit->t)));
    if (!entered)
        return false;

    union { float8 v; float s[8]; } t = { t_near };
    __global const int *child = (__global const int *)(b + NODE_CHILD_ROW);
    int i = LOWEST_BIT(entered);
    entered &= entered - 1;
    int next = child[i];
    float next_t = t.s[i];
    if (!entered) {
        *next_child = next;
        return true;
    }
    /* Few children are entered at a time: the rest go one by one, by distance when the order
     * matters, straight into the stack, each nearer one taking the place of `next`. */
    const int base = s->sp;
    int top = base;
    do {
        i = LOWEST_BIT(entered);
        entered &= entered - 1;
        int c = child[i];
        float d = t.s[i];
        if (nearest_first && d < next_t) {
            const int nc = next;
            const float nd = next_t;
            next = c;
            next_t = d;
            c = nc;
            d = nd;
        }
        push_child(s, base, &top, c, d, nearest_first);
    } while (entered);
    /* Positions from base up hold their own distances now; those RING or more below the
     * top do not. (Any hit never reads them.) */
    if (nearest_first) {
        const int fresh = s->valid < base ? s->valid : base;
        s->valid = fresh > top - RING ? fresh : top - RING;
    }
    s->sp = top;
    *next_child = next;
    return true;
}

/* The next entry that the ray may still enter before its nearest hit (a box entered at
 * hit->t itself may hold a hit that wins the tie) into *node; false when the stack is empty.
 * A shadow ray's hit->t does not change, so it takes every entry. */
HOT bool pop(Stack *s, const Hit *hit, const bool any_hit, int *node)
{
    for (;;) {
        if (s->sp == 0)
            return false;
        s->sp--;
        if (any_hit || s->sp < s->valid || s->t[SLOT(s->sp)] <= hit->t)
            break;
    }
    *node = s->node[s->sp];
    return true;
}

/* The nearest hit before hit->t, or with `any_hit` the first hit found before it. One
 * stack serves both levels: an instance's BLAS is walked with the ray in its object space
 * (where `moves`: some instance moves its prototype) until the INSTANCE_DONE entry pushed
 * when the instance was entered is popped. */
HOT void walk(const Accel *a, const Ray *world, Hit *hit, const bool any_hit, const bool moves,
              Stack *s)
{
    /* The TLAS's root, or ENTER_INSTANCE_0: as a TLAS leaf (< 0), the instance to enter. */
    int node = a->root;
    int instance = -1, id = 0;   /* the instance being walked; -1 in the TLAS */
    bool moved = false;          /* whether r is in its object space */
    /* The ray in use, the world's or the instance's. A copy: a pointer that switches between
     * the two saves PoCL instructions, but Intel's CPU runtime compiles it to a traversal
     * far slower than the copy's. Without `moves` it is never replaced,
     * and the walk keeps its vectors in registers. */
    Ray r = *world;
    for (;;) {
        if (node >= 0) {
            WALK_COUNT(hit, nodes, 1);
            /* Any hit will do for a shadow ray, so it skips the ordering. */
            if (enter_children(a, &r, node, hit, s, !any_hit, &node))
                continue;
        } else if (node == INSTANCE_DONE) {   /* back to the TLAS */
            instance = -1;
            if (moves && moved)
                r = *world;
        } else if (instance < 0) {
            instance = ~node;
            WALK_COUNT(hit, entries, 1);
            __global const Instance *m = a->instances + instance;
            const int4 info = m->info;
            id = INSTANCE_ID(info);
            moved = INSTANCE_MOVES(info) != 0;
            if (moves && moved)
                r = object_ray(m, world);
            /* At t = -inf, it is never dropped. */
            push(s, INSTANCE_DONE, -INFINITY);
            node = INSTANCE_ENTRY(info);
            continue;
        } else if (any_hit) {
            WALK_COUNT(hit, leaves, 1);
            WALK_COUNT(hit, blocks, LEAF_BLOCK_COUNT(~node));
            if (any_in_leaf(a, &r, ~node, hit)) {
                hit->prim = 0;
                return;
            }
        } else {
            WALK_COUNT(hit, leaves, 1);
            WALK_COUNT(hit, blocks, LEAF_BLOCK_COUNT(~node));
            closest_in_leaf(a, &r, ~node, hit, instance, id);
        }
        if (!pop(s, hit, any_hit, &node))
            return;
    }
}

/* The walk, compiled twice: a scene where no instance moves (a Mesh or a soup, traced as one
 * tree) never replaces its ray, which spares PoCL rebuilding the ray's vectors after every
 * pop, a good share of a primary ray's instructions. */
HOT void traverse(const Accel *a, const Ray *world, Hit *hit, const bool any_hit)
{
    /* One stack for both: PoCL keeps a private array for every work-item of a work-group,
     * and two would overflow its threads' stacks at 4,096 work-items. */
    Stack s;
    s.sp = 0;
    s.valid = 0;
    if (a->moves)
        walk(a, world, hit, any_hit, true, &s);
    else
        walk(a, world, hit, any_hit, false, &s);
}

#endif  /* FORESTCL_BVH_CL */
