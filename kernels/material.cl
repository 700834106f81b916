/* Materials, as the host packs them (layout.MATERIAL, forestcl/trace/render.py's
 * _packed_materials), in linear light. */
#ifndef FORESTCL_MATERIAL_CL
#define FORESTCL_MATERIAL_CL

#include "ray.cl"

#if !defined(MATERIAL_SIZE) || !defined(OUTLINE_NONE)
#error "the material record comes from the host (forestcl/trace/layout.py)"
#endif

/* A material, as float4 rows read whole: (colour, ka), (specular colour, kd), (ks, shininess,
 * translucency, variation), (noise scale, noise seed as uint bits, soil, outline as int bits:
 * its outline image's number in the accel's outlines, leaf.cl, or OUTLINE_NONE), (bark
 * pattern: layout.BARK_PATTERN_IDS, 0, 0, 0). */
struct Material {
    float4 color_ka, specular_kd, surface, noise;
    int4 bark;
};
#define MATERIAL_COLOR(m) ((m)->color_ka.xyz)
#define MATERIAL_KA(m) ((m)->color_ka.w)
#define MATERIAL_SPECULAR_COLOR(m) ((m)->specular_kd.xyz)
#define MATERIAL_KD(m) ((m)->specular_kd.w)
#define MATERIAL_KS(m) ((m)->surface.x)
#define MATERIAL_SHININESS(m) ((m)->surface.y)
#define MATERIAL_TRANSLUCENCY(m) ((m)->surface.z)
#define MATERIAL_VARIATION(m) ((m)->surface.w)
#define MATERIAL_NOISE_SCALE(m) ((m)->noise.x)
#define MATERIAL_NOISE_SEED(m) as_uint((m)->noise.y)
#define MATERIAL_SOIL(m) ((m)->noise.z)
#define MATERIAL_OUTLINE(m) as_int((m)->noise.w)
#define MATERIAL_BARK_PATTERN(m) ((m)->bark.x)
typedef char material_size_check[sizeof(Material) == 16 * MATERIAL_SIZE ? 1 : -1];

#endif  /* FORESTCL_MATERIAL_CL */
