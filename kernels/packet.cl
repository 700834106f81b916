/* Packets: the nearest hits of PACKET coherent rays (a block of a tile's camera rays, four
 * wide and PACKET / 4 high) in one walk, the rays across the lanes of a vector, as Embree's
 * packet kernels trace them. Where bvh.cl's walk tests one ray against a node's eight boxes at
 * once, this tests each box against all the packet's rays at once: the same arithmetic a ray,
 * but one walk's branches, pushes and pops serve them all, and a box or triangle is read once
 * for them. Rays that start together from one eye through neighbouring pixels meet mostly the
 * same nodes and leaves.
 *
 * Both levels, as bvh.cl walks them: the TLAS with the world's rays, an instance's BLAS with
 * each lane's ray in its object space (object_ray's arithmetic, all lanes at once), until the
 * INSTANCE_DONE entry pushed on the way in is popped. Each lane's hit is bvh.cl's for that
 * ray, bit for bit: the box tests differ only in what they let through (every box that holds
 * a ray's hit, as there), the triangle test is triangle.cl's arithmetic lane by lane, a leaf
 * card's hit counts only on its leaf, and equal distances go to the smaller (instance number,
 * triangle), so the nearest hit does not depend on the order the walk takes. */
#ifndef FORESTCL_PACKET_CL
#define FORESTCL_PACKET_CL

#include ACCEL_FILE   /* bvh.cl's walk for one ray; with spheres.cl there is no tree to walk */
#ifdef FORESTCL_BVH_CL

/* PACKET lanes: a float8's, or a float16's where the device's own vectors are sixteen
 * floats wide (AVX-512; device.packet_width chooses). pfloat and pint are the lanes' vectors. */
#if !defined(PACKET)
#error "PACKET comes from the host (forestcl/trace/device.py, packet_width)"
#elif PACKET == 8
typedef float8 pfloat;
typedef int8 pint;
#define as_pfloat as_float8
#define as_pint as_int8
#define convert_pfloat convert_float8
#define PACKET_BITS(mask) LANE_BITS8(mask)
#elif PACKET == 16
typedef float16 pfloat;
typedef int16 pint;
#define as_pfloat as_float16
#define as_pint as_int16
#define convert_pfloat convert_float16
#define PACKET_BITS(mask) LANE_BITS16(mask)
#else
#error "a packet is the lanes of a float8 or a float16 (PACKET 8 or 16)"
#endif
#define PACKET_ALL ((1 << PACKET) - 1)    /* PACKET_BITS of a mask true in every lane */
/* Whether any lane of a mask is set: on Intel's runtime an OR reduction, which its compiler
 * makes a mask test, where it cannot see through PACKET_BITS' multiply. */
#ifdef CLANG_BIT_BUILTINS
#define PACKET_ANY(mask) (__builtin_reduce_or(mask) != 0)
#else
#define PACKET_ANY(mask) (PACKET_BITS(mask) != 0)
#endif

/* As bvh.cl's max8 and min8. */
HOT pfloat max_p(const pfloat acc, const pfloat b) { return b > acc ? b : acc; }
HOT pfloat min_p(const pfloat acc, const pfloat b) { return b < acc ? b : acc; }

/* The smallest and the largest of the lanes, by halves. */
HOT float lanes_min(const pfloat d)
{
#if PACKET == 16
    const float8 d8 = d.lo < d.hi ? d.lo : d.hi;
#else
    const float8 d8 = d;
#endif
    const float4 d4 = d8.lo < d8.hi ? d8.lo : d8.hi;
    const float2 d2 = d4.lo < d4.hi ? d4.lo : d4.hi;
    return d2.x < d2.y ? d2.x : d2.y;
}

HOT float lanes_max(const pfloat d)
{
#if PACKET == 16
    const float8 d8 = d.lo > d.hi ? d.lo : d.hi;
#else
    const float8 d8 = d;
#endif
    const float4 d4 = d8.lo > d8.hi ? d8.lo : d8.hi;
    const float2 d2 = d4.lo > d4.hi ? d4.lo : d4.hi;
    return d2.x > d2.y ? d2.x : d2.y;
}

typedef union { pfloat v; float s[PACKET]; } Lanes;
typedef union { pint v; int s[PACKET]; } IntLanes;

/* The packet's rays, lane by lane, as make_ray prepares one: origins, -1 / dir widened for
 * the near planes and for the far ones, and which plane of each axis is near; the watertight
 * test's axes (kx, ky, kz as masks of axis 0 and 1; axis 2 is neither), shear and origin
 * along them. */
typedef struct {
    pfloat org_x, org_y, org_z, near_inv_x, near_inv_y, near_inv_z, far_inv_x, far_inv_y, far_inv_z;
    pint hi_near_x, hi_near_y, hi_near_z;
    pint kx0, kx1, ky0, ky1, kz0, kz1;
    pfloat sx, sy, sz, ox, oy, oz;
    /* Where every lane shares its axes and its directions' signs (a camera's neighbouring
     * pixels nearly always do), those of lane 0: the planes and vertex rows to read are then
     * the same for all, chosen once instead of lane by lane. */
    bool uniform;
    int kx, ky, kz;
    bool hi_x, hi_y, hi_z;
} Packet;

/* The nearest hits so far, lane by lane, as Hit's fields. */
typedef struct {
    pfloat t;
    pint prim, block, lane, instance, id;
} PacketHits;

/* The packet's rays as lanes: origins and directions. */
typedef struct {
    pfloat ox, oy, oz, dx, dy, dz;
} PacketRays;

/* One of three lanes' vectors by each lane's axis k (0, 1 or 2). */
#define AXIS_P(k, x, y, z) ((k) == 0 ? (x) : ((k) == 1 ? (y) : (z)))

/* The packet of rays r: make_ray's arithmetic, the lanes at once, so that each lane is
 * the ray make_ray makes of it, bit for bit. Into *p, not returned: a Packet returned inside
 * the walk's loop came with scope marks (llvm.experimental.noalias.scope.decl) that Oclgrind
 * cannot run. */
HOT void packet_from(const PacketRays *r, Packet *p)
{
    const pfloat ux = r->dx, uy = r->dy, uz = r->dz;
    const pint bx = as_pint(ux), by = as_pint(uy), bz = as_pint(uz);
    const pfloat ax = as_pfloat(bx & 0x7fffffff), ay = as_pfloat(by & 0x7fffffff);
    const pfloat az = as_pfloat(bz & 0x7fffffff);
    /* The axes by masks (-1 where true), not by selects between constant vectors, which the
     * Oclgrind 19.10 of the devices extra gets wrong in the first lane. */
    const pint x_over_y = ax > ay;
    const pint kz = 2 + 2 * (x_over_y & (ax > az)) + (~x_over_y & (ay > az));
    pint kx = (kz + 1) & ~(kz == 2);
    pint ky = (kx + 1) & ~(kx == 2);
    const pfloat along = AXIS_P(kz, ux, uy, uz);
    const pint flip = along < 0.0f;
    const pint kx0 = kx;
    kx = flip ? ky : kx;
    ky = flip ? kx0 : ky;
    const pint hx = bx < 0, hy = by < 0, hz = bz < 0;    /* hi is near: the sign bit set */
    const pint same = (kx == kx.s0) & (ky == ky.s0) & (kz == kz.s0) & (hx == hx.s0)
                      & (hy == hy.s0) & (hz == hz.s0);
    const pfloat ox = r->ox, oy = r->oy, oz = r->oz;
    const pfloat nix = -1.0f / ux, niy = -1.0f / uy, niz = -1.0f / uz;
    const Packet made = { ox, oy, oz, nix * BOX_NEAR_SCALE, niy * BOX_NEAR_SCALE,
                          niz * BOX_NEAR_SCALE, nix * BOX_FAR_SCALE, niy * BOX_FAR_SCALE,
                          niz * BOX_FAR_SCALE, hx, hy, hz,
                          kx == 0, kx == 1, ky == 0, ky == 1, kz == 0, kz == 1,
                          AXIS_P(kx, ux, uy, uz) / along, AXIS_P(ky, ux, uy, uz) / along,
                          1.0f / along, AXIS_P(kx, ox, oy, oz), AXIS_P(ky, ox, oy, oz),
                          AXIS_P(kz, ox, oy, oz),
                          PACKET_BITS(same) == PACKET_ALL, kx.s0, ky.s0, kz.s0,
                          hx.s0 != 0, hy.s0 != 0, hz.s0 != 0 };
    *p = made;
}

/* The rays r in instance m's object space, as object_ray takes one (the same arithmetic, the
 * lanes at once), made a packet. */
HOT void object_packet(__global const Instance *m, const PacketRays *r, Packet *p)
{
    __global const float4 *rows = m->object_from_world;
    const float4 r0 = rows[0], r1 = rows[1], r2 = rows[2];
    const pfloat wx = r->ox, wy = r->oy, wz = r->oz, dx = r->dx, dy = r->dy, dz = r->dz;
    const PacketRays o = { r0.x * wx + r0.y * wy + r0.z * wz + r0.w,
                           r1.x * wx + r1.y * wy + r1.z * wz + r1.w,
                           r2.x * wx + r2.y * wy + r2.z * wz + r2.w,
                           r0.x * dx + r0.y * dy + r0.z * dz,
                           r1.x * dx + r1.y * dy + r1.z * dz,
                           r2.x * dx + r2.y * dy + r2.z * dz };
    packet_from(&o, p);
}

/* A vertex's coordinate along each lane's axis k (masks k0, k1 of axis 0 and 1). */
#define ALONG(k0, k1, x, y, z) ((k0) ? (pfloat)(x) : ((k1) ? (pfloat)(y) : (pfloat)(z)))

/* The distances at which each lane enters the box lo .. hi, and whether it does before its
 * nearest hit, as bvh.cl's enter_children for one ray (the same widening). */
HOT pint packet_enters(const Packet *p, const PacketHits *h, const float lx, const float hx,
                       const float ly, const float hy, const float lz, const float hz,
                       pfloat *t_near)
{
    pfloat nx, fx, ny, fy, nz, fz;
    if (p->uniform) {
        nx = p->hi_x ? hx : lx;
        fx = p->hi_x ? lx : hx;
        ny = p->hi_y ? hy : ly;
        fy = p->hi_y ? ly : hy;
        nz = p->hi_z ? hz : lz;
        fz = p->hi_z ? lz : hz;
    } else {
        nx = p->hi_near_x ? (pfloat)(hx) : (pfloat)(lx);
        fx = p->hi_near_x ? (pfloat)(lx) : (pfloat)(hx);
        ny = p->hi_near_y ? (pfloat)(hy) : (pfloat)(ly);
        fy = p->hi_near_y ? (pfloat)(ly) : (pfloat)(hy);
        nz = p->hi_near_z ? (pfloat)(hz) : (pfloat)(lz);
        fz = p->hi_near_z ? (pfloat)(lz) : (pfloat)(hz);
    }
    const pfloat t0x = (p->org_x - nx) * p->near_inv_x, t1x = (p->org_x - fx) * p->far_inv_x;
    const pfloat t0y = (p->org_y - ny) * p->near_inv_y, t1y = (p->org_y - fy) * p->far_inv_y;
    const pfloat t0z = (p->org_z - nz) * p->near_inv_z, t1z = (p->org_z - fz) * p->far_inv_z;
    *t_near = max_p(max_p((pfloat)(0.0f), t0x), max_p(t0y, t0z));
    const pfloat t_far = min_p(min_p((pfloat)(INFINITY), t1x), min_p(t1y, t1z));
    return (*t_near <= t_far) & (*t_near <= h->t);
}

/* Triangle `lane` of block `block` (its vertex rows at tri) of instance record `instance`
 * (numbered id) against every lane's ray: triangle.cl's watertight test per lane, a leaf
 * card's hit kept only on its leaf, then each lane's nearer hit taken (as consider() takes
 * it: equal distances to the smaller instance number, then the smaller triangle). */
HOT void packet_triangle(const Accel *a, const Packet *p, __global const float *tri,
                         const int block, const int lane, const int prim, const int instance,
                         const int id, PacketHits *h)
{
#define V(row) tri[4 * (row) + lane]
    /* Each vertex along each lane's sheared axes (kx, ky, kz). */
    pfloat vax, vay, vaz, vbx, vby, vbz, vcx, vcy, vcz;
    if (p->uniform) {
        vax = V(p->kx);
        vay = V(p->ky);
        vaz = V(p->kz);
        vbx = V(3 + p->kx);
        vby = V(3 + p->ky);
        vbz = V(3 + p->kz);
        vcx = V(6 + p->kx);
        vcy = V(6 + p->ky);
        vcz = V(6 + p->kz);
    } else {
        const float v0x = V(0), v0y = V(1), v0z = V(2), v1x = V(3), v1y = V(4), v1z = V(5);
        const float v2x = V(6), v2y = V(7), v2z = V(8);
        vax = ALONG(p->kx0, p->kx1, v0x, v0y, v0z);
        vay = ALONG(p->ky0, p->ky1, v0x, v0y, v0z);
        vaz = ALONG(p->kz0, p->kz1, v0x, v0y, v0z);
        vbx = ALONG(p->kx0, p->kx1, v1x, v1y, v1z);
        vby = ALONG(p->ky0, p->ky1, v1x, v1y, v1z);
        vbz = ALONG(p->kz0, p->kz1, v1x, v1y, v1z);
        vcx = ALONG(p->kx0, p->kx1, v2x, v2y, v2z);
        vcy = ALONG(p->ky0, p->ky1, v2x, v2y, v2z);
        vcz = ALONG(p->kz0, p->kz1, v2x, v2y, v2z);
    }
#undef V
    const pfloat az = vaz - p->oz, bz = vbz - p->oz, cz = vcz - p->oz;
    const pfloat ax = (vax - p->ox) - p->sx * az, ay = (vay - p->oy) - p->sy * az;
    const pfloat bx = (vbx - p->ox) - p->sx * bz, by = (vby - p->oy) - p->sy * bz;
    const pfloat cx = (vcx - p->ox) - p->sx * cz, cy = (vcy - p->oy) - p->sy * cz;
    const pfloat u = cx * by - cy * bx;
    const pfloat v = ax * cy - ay * cx;
    const pfloat w = bx * ay - by * ax;
    const pfloat det = u + v + w;
    const pint inside = ((u >= 0.0f & v >= 0.0f & w >= 0.0f) | (u <= 0.0f & v <= 0.0f & w <= 0.0f))
                        & (det != 0.0f);
    if (!PACKET_ANY(inside))
        return;
    const pfloat t = (u * (p->sz * az) + v * (p->sz * bz) + w * (p->sz * cz)) / det;
    const int index = prim & ~BLOCK_CUTOUT;
    const pint index8 = (pint)(index), id8 = (pint)(id);
    pint take = inside & (t > 0.0f)
                & ((t < h->t) | ((t == h->t) & (h->prim >= 0)
                                 & ((id8 < h->id) | ((id8 == h->id) & (index8 < h->prim)))));
    int lanes = PACKET_BITS(take);
    if (!lanes)
        return;
    if (prim & BLOCK_CUTOUT) {
        /* lane_barycentrics' weights, from this test's own edge functions */
        const Lanes us = { u }, vs = { v }, ws = { w }, dets = { det };
        IntLanes keep = { take };
        __global const Material *m = a->materials + a->material_ids[index];
        while (lanes) {
            const int k = LOWEST_BIT(lanes);
            lanes &= lanes - 1;
            const float3 b = (float3)(us.s[k], vs.s[k], ws.s[k]) / dets.s[k];
            if (!on_leaf(a, m, card_uv(a, index, b)))
                keep.s[k] = 0;
        }
        take = keep.v;
    }
    h->t = take ? t : h->t;
    h->prim = take ? index8 : h->prim;
    h->block = take ? (pint)(block) : h->block;
    h->lane = take ? (pint)(lane) : h->lane;
    h->instance = take ? (pint)(instance) : h->instance;
    h->id = take ? id8 : h->id;
}

/* The packet's nearest hits: a walk from a->root, each node's entered children pushed
 * farthest first (by the nearest distance any lane enters them at), so that the nearest is
 * visited next; a node is tested against the hits found since it was pushed, which culls what
 * no lane can still reach. `rays` are the packet's world rays, which an instance that moves
 * its prototype takes into its object space. */
HOT PacketHits walk_packet_in(const Accel *a, const PacketRays *rays, const bool moves)
{
    PacketHits h = { (pfloat)(INFINITY), (pint)(-1), (pint)(-1), (pint)(-1), (pint)(-1),
                     (pint)(0) };
    int stack[STACK_SIZE];
    float stack_t[STACK_SIZE];     /* the nearest distance any lane enters each entry at */
    int sp = 0;
    int node = a->root;
    int instance = -1, id = 0;     /* the instance being walked; -1 in the TLAS */
    bool moved = false;            /* whether p is in its object space */
    /* The world's packet, and the one in use: without `moves` never replaced. */
    Packet world, p;
    packet_from(rays, &world);
    p = world;
    for (;;) {
        if (node >= 0) {
            __global const float *b = (__global const float *)((__global const float8 *)a->bounds
                                                              + NODE_ROWS * node);
            __global const int *child = (__global const int *)(b + NODE_CHILD_ROW * NODE_WIDTH);
            int entered[NODE_WIDTH];
            float at[NODE_WIDTH];
            int n = 0;
            for (int k = 0; k < NODE_WIDTH; k++) {
#define ROW(r) b[(r) * NODE_WIDTH + k]
                const float lx = ROW(0), hx = ROW(1);
                if (!(lx <= hx))            /* an empty slot */
                    continue;
                pfloat t_near;
                const pint in = packet_enters(&p, &h, lx, hx, ROW(2), ROW(3), ROW(4), ROW(5), &t_near);
#undef ROW
                if (!PACKET_ANY(in))
                    continue;
                const pfloat d = in ? t_near : (pfloat)(INFINITY);
                const float nearest = lanes_min(d);
                int j = n++;
                for (; j > 0 && at[j - 1] < nearest; j--) {
                    at[j] = at[j - 1];
                    entered[j] = entered[j - 1];
                }
                at[j] = nearest;
                entered[j] = child[k];
            }
            if (n) {
                for (int j = 0; j < n - 1; j++) {
                    stack_t[sp] = at[j];
                    stack[sp++] = entered[j];
                }
                node = entered[n - 1];
                continue;
            }
        } else if (node == INSTANCE_DONE) {     /* back to the TLAS */
            instance = -1;
            if (moves && moved)
                p = world;
        } else if (instance < 0) {
            instance = ~node;
            __global const Instance *m = a->instances + instance;
            const int4 info = m->info;
            id = INSTANCE_ID(info);
            moved = INSTANCE_MOVES(info) != 0;
            if (moves && moved)
                object_packet(m, rays, &p);
            /* At t = -inf, it is never dropped. */
            stack_t[sp] = -INFINITY;
            stack[sp++] = INSTANCE_DONE;
            node = INSTANCE_ENTRY(info);
            continue;
        } else {
            const int first = LEAF_FIRST(~node), end = first + LEAF_BLOCK_COUNT(~node);
            for (int block = first; block < end; block++) {
                __global const float *tri = (__global const float *)(a->blocks + BLOCK_ROWS * block);
                __global const int *prims = (__global const int *)(tri + 4 * BLOCK_PRIM_ROW);
                for (int lane = 0; lane < BLOCK_WIDTH; lane++) {
                    const int prim = prims[lane];
                    if (prim >= 0)          /* -1: padding */
                        packet_triangle(a, &p, tri, block, lane, prim, instance, id, &h);
                }
            }
        }
        /* An entry that every lane enters beyond its nearest hit is dropped unvisited. */
        const float farthest = lanes_max(h.t);
        do {
            if (sp == 0)
                return h;
            sp--;
        } while (stack_t[sp] > farthest);
        node = stack[sp];
    }
}

/* The walk, compiled twice, as bvh.cl's traverse: where nothing moves, the packet is never
 * replaced. */
HOT PacketHits walk_packet(const Accel *a, const PacketRays *rays)
{
    return a->moves ? walk_packet_in(a, rays, true) : walk_packet_in(a, rays, false);
}

#endif  /* FORESTCL_BVH_CL */
#endif  /* FORESTCL_PACKET_CL */
