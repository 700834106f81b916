/* Skinning a forest's still triangles into a posed frame (forestcl/geometry/skin.py), the
 * arithmetic of model/wind.py's skinned() on the device: a bark corner takes its bone's affine
 * (skin_bark, which copies a triangle that is neither bark nor card as it is); a leaf card is
 * laid out again from its still stalk frame, flapped and twisted about its stalk by its
 * flutter, then carried by its twig's bone, and its corners' normal codes are made again
 * (skin_cards; geometry/mesh.py card_codes). The refit packs the frame's blocks from what they
 * write (refit.cl).
 *
 * Both run over a frame's parts a work-group at a time, each group within one part, so that
 * what a part says is the same for the whole group (a CPU device's compiler then runs its
 * work-items side by side in vector lanes, which a part looked up by each work-item, its
 * addresses differing from lane to lane, keeps it from doing): group g takes groups[g] = (x, y, z, w), its work-items k < w the skin's rows
 * (or cards) rows[x + k] at moment z, each written y triangles further on in the frame (the
 * part's place in the kernels' numbering less its place in the skin's). A moment's bone
 * affines (n_bones of them, rows of three float4: the turn's row and the offset) and cards'
 * flutter (n_cards float2: phase, amplitude) follow the last moment's.
 *
 * A work-item writes its own rows: the same bytes on every device run, whatever the compute
 * units or the work-group size. The bark's products and sums run in the host's order without
 * contraction, so they are the host's bits; a card's sines may differ from numpy's in the last
 * place. */
#ifndef FORESTCL_SKIN_CL
#define FORESTCL_SKIN_CL

#pragma OPENCL FP_CONTRACT OFF

#if !defined(CARD_FRAME) || !defined(CARD_LEAN)
#error "the skin's layout comes from the host (forestcl/trace/layout.py)"
#endif

/* A bone's affine (rows of three float4) times the point p, w 1, or the vector p, w 0, summed
 * as the host sums them (wind.move, wind.turn_columns). */
inline float3 carry(__global const float4 *affine, const float3 p, const float w)
{
    const float4 r0 = affine[0], r1 = affine[1], r2 = affine[2];
    return (float3)(p.x * r0.x + p.y * r0.y + p.z * r0.z + w * r0.w,
                    p.x * r1.x + p.y * r1.y + p.z * r1.z + w * r1.w,
                    p.x * r2.x + p.y * r2.y + p.z * r2.z + w * r2.w);
}

/* The octahedral code of the vector v (geometry/mesh.py octahedral_codes): two signed 16-bit
 * halves, x low. */
inline uint octahedral_code(const float3 v)
{
    const float l1 = fmax(fabs(v.x) + fabs(v.y) + fabs(v.z), 1e-30f);
    float x = v.x / l1 + 0.0f, y = v.y / l1 + 0.0f;
    if (v.z < 0.0f) {
        const float fx = copysign(1.0f - fabs(y), x), fy = copysign(1.0f - fabs(x), y);
        x = fx;
        y = fy;
    }
    const int qx = (int)rint(x * 32767.0f), qy = (int)rint(y * 32767.0f);
    return ((uint)qx & 0xffffu) | ((uint)qy << 16);
}

/* The triangles of the skin's rows `rows` that are not leaf cards', into `triangles` (float32
 * rows v0, v1, v2) and their still normal codes into `normals` where write_normals: `still`
 * (T, 3, 3) and `still_normals` (a bark corner keeps its own: its turns are a few degrees),
 * `bones` each bark corner's bone (-1: the corner stays). */
__kernel void skin_bark(__global float *triangles, __global uint *normals, int write_normals,
                        __global const float *still, __global const uint *still_normals,
                        __global const int *bones, __global const int *rows,
                        __global const float4 *affines, int n_bones, __global const int4 *groups)
{
    const int4 group = groups[get_group_id(0)];
    const int k = get_local_id(0);
    if (k >= group.w)
        return;
    const size_t s = rows[group.x + k], o = s + group.y;
    affines += 3 * (size_t)n_bones * group.z;
    __global float *out = triangles + 9 * o;
    for (int v = 0; v < 3; v++) {
        const int bone = bones[3 * s + v];
        const float3 p = vload3(3 * s + v, still);
        vstore3(bone >= 0 ? carry(affines + 3 * (size_t)bone, p, 1.0f) : p, v, out);
    }
    if (write_normals)
        vstore3(vload3(s, still_normals), o, normals);
}

/* The leaf cards `cards` (by number; card c's first triangle is card_row[c], its second the
 * next), into `triangles` and their corners' codes into `normals` where write_normals:
 * `frames` each card's CARD_FRAME floats (stalk, along, across, length, half width, the
 * flap's uniform), `card_bone` its bone. */
__kernel void skin_cards(__global float *triangles, __global uint *normals, int write_normals,
                         __global const int *cards, __global const int *card_row,
                         __global const float *frames, __global const int *card_bone,
                         __global const float4 *affines, int n_bones,
                         __global const float2 *flutter, int n_cards, __global const int4 *groups)
{
    const int4 group = groups[get_group_id(0)];
    const int k = get_local_id(0);
    if (k >= group.w)
        return;
    const int card = cards[group.x + k];
    const size_t o = (size_t)card_row[card] + group.y;
    __global const float *f = frames + (size_t)card * CARD_FRAME;
    const float3 stalk = vload3(0, f), along = vload3(1, f), across = vload3(2, f);
    const float length = f[9], width = f[10], draw = f[11];
    const float2 wave = flutter[(size_t)n_cards * group.z + card];      /* phase, amplitude */
    /* The flap about the axis across, then the twist about the blade (wind.flutter). */
    const float3 face = cross(across, along);
    float cos_twist, cos_flap;
    const float twist = sincos(wave.x, &cos_twist) * wave.y;
    const float flap_angle = 0.5f * wave.y * sin(2.0f * wave.x + 2.0f * M_PI_F * draw);
    const float sin_flap = sincos(flap_angle, &cos_flap);
    const float3 along_f = cos_flap * along + sin_flap * face;
    const float3 face_f = cos_flap * face - sin_flap * along;
    float cos_t;
    const float sin_t = sincos(twist, &cos_t);
    const float3 across_f = cos_t * across + sin_t * face_f;
    /* Carried by the twig's bone (wind.turn_columns), laid out as wind.lay_cards lays it. */
    __global const float4 *affine = affines + 3 * ((size_t)n_bones * group.z + card_bone[card]);
    const float3 a = carry(affine, along_f, 0.0f), c = carry(affine, across_f, 0.0f);
    const float3 base = carry(affine, stalk, 1.0f);
    const float3 tip = base + length * a, wide = width * c;
    /* The corners (mesh.CARD_CORNERS): stalk left, stalk right, tip right; stalk left, tip
     * right, tip left. */
    const float3 sl = base - wide, sr = base + wide, tr = tip + wide, tl = tip - wide;
    __global float *out = triangles + 9 * o;
    vstore3(sl, 0, out);
    vstore3(sr, 1, out);
    vstore3(tr, 2, out);
    vstore3(sl, 3, out);
    vstore3(tr, 4, out);
    vstore3(tl, 5, out);
    if (!write_normals)
        return;
    /* Each corner's normal leans out from the face towards it (card_codes): towards a tip
     * corner along + its side across, a stalk corner the opposite of the tip corner across
     * from it. */
    const float3 posed_face = cross(c, a);
    const float3 lean_r = CARD_LEAN * (a + c), lean_l = CARD_LEAN * (a - c);
    const uint code_tr = octahedral_code(posed_face + lean_r), code_tl = octahedral_code(posed_face + lean_l);
    const uint code_sl = octahedral_code(posed_face - lean_r), code_sr = octahedral_code(posed_face - lean_l);
    __global uint *code = normals + 3 * o;
    code[0] = code_sl;
    code[1] = code_sr;
    code[2] = code_tr;
    code[3] = code_sl;
    code[4] = code_tr;
    code[5] = code_tl;
}

#endif  /* FORESTCL_SKIN_CL */
