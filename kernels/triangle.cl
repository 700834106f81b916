/* The watertight ray/triangle test of Woop, Benthin and Wald (JCGT 2013), four triangles
 * at a time: a block holds v0.xyz, v1.xyz, v2.xyz as nine float4, one triangle per lane.
 * Vertices are translated to the ray origin and sheared so the ray runs along +z; the 2D edge
 * functions U, V, W then decide the hit by their signs alone, so a ray through an edge or a
 * vertex shared by several triangles hits at least one of them, and no epsilon drops thin
 * or grazing triangles. A zero-area (padding) triangle has det = 0 and is never hit. */

/* Per lane: the hit distance, or +inf for a miss. */
float4 intersect_block(const Ray *r, __global const float4 *tri)
{
    /* Vertices a, b, c relative to the origin, sheared: the ray becomes the +z axis. */
    const float4 az = tri[r->kz] - r->oz, bz = tri[3 + r->kz] - r->oz, cz = tri[6 + r->kz] - r->oz;
    const float4 ax = (tri[r->kx] - r->ox) - r->sx * az, ay = (tri[r->ky] - r->oy) - r->sy * az;
    const float4 bx = (tri[3 + r->kx] - r->ox) - r->sx * bz, by = (tri[3 + r->ky] - r->oy) - r->sy * bz;
    const float4 cx = (tri[6 + r->kx] - r->ox) - r->sx * cz, cy = (tri[6 + r->ky] - r->oy) - r->sy * cz;

    /* Scaled barycentrics: the ray is inside when all three share a sign (zero counts as
     * either, so hits on edges and vertices are kept). */
    const float4 u = cx * by - cy * bx;
    const float4 v = ax * cy - ay * cx;
    const float4 w = bx * ay - by * ax;
    const int4 outside = (u < 0.0f | v < 0.0f | w < 0.0f) & (u > 0.0f | v > 0.0f | w > 0.0f);
    const float4 det = u + v + w;
    const float4 t = (u * (r->sz * az) + v * (r->sz * bz) + w * (r->sz * cz)) / det;
    const int4 hit = ~outside & (det != 0.0f) & (t > 0.0f);
    return select((float4)(INFINITY), t, hit);
}

/* Keep the nearest hit in the block; equal distances go to the smaller triangle index, so
 * the result does not depend on the order in which blocks are visited. */
void closest_in_block(const Accel *a, const Ray *r, const int block, Hit *hit)
{
    const float4 t4 = intersect_block(r, a->tris + 9 * block);
    if (!any(t4 <= hit->t))
        return;
    float t[4];
    int prim[4];
    vstore4(t4, 0, t);
    vstore4(vload4(block, a->prims), 0, prim);
    for (int i = 0; i < 4; i++) {
        const bool nearer = t[i] < hit->t || (t[i] == hit->t && hit->prim >= 0 && prim[i] < hit->prim);
        if (nearer) {
            hit->t = t[i];
            hit->prim = prim[i];
            hit->block = block;
            hit->lane = i;
        }
    }
}

/* Whether anything in the block is hit before hit->t. */
inline bool any_in_block(const Accel *a, const Ray *r, const int block, const Hit *hit)
{
    return any(intersect_block(r, a->tris + 9 * block) < hit->t);
}
