/* The sky seen by rays that miss, distance fog, and the sRGB encoding of the result; all
 * colours here are linear light (see forestcl/trace/sky.py, which packs the records).
 *
 * fog: (density, height falloff, height, 0), layout.FOG. */
#ifndef FORESTCL_SKY_CL
#define FORESTCL_SKY_CL

#if !defined(SKY_GRADIENT) || !defined(SKY_DAYLIGHT) || !defined(SKY_SIZE) \
    || !defined(IRRADIANCE_TERMS) || !defined(SRGB_FLOOR)
#error "the sky's record and the sRGB floor come from the host (forestcl/trace/layout.py)"
#endif
#if SKY_GRADIENT == SKY_DAYLIGHT
#error "the sky models need two numbers"
#endif
#if IRRADIANCE_TERMS != 9
#error "the sky's irradiance is nine spherical harmonics (order 2)"
#endif

/* The sky, layout.SKY: the direction towards the sun with the model (SKY_GRADIENT or
 * SKY_DAYLIGHT, as a float) in w, then for a gradient the zenith and horizon colours, for
 * daylight Perez's A, B, C, D, E and the zenith scale, each as (Y, x, y). */
typedef struct {
    float4 toward_sun;
    float4 row[SKY_SIZE - 1];
} Sky;
#define SKY_MODEL(s) ((int)(s)->toward_sun.w)
#define SKY_ZENITH(s) ((s)->row[0].xyz)
#define SKY_HORIZON(s) ((s)->row[1].xyz)
#define PEREZ_A(s) ((s)->row[0].xyz)
#define PEREZ_B(s) ((s)->row[1].xyz)
#define PEREZ_C(s) ((s)->row[2].xyz)
#define PEREZ_D(s) ((s)->row[3].xyz)
#define PEREZ_E(s) ((s)->row[4].xyz)
#define DAYLIGHT_ZENITH_SCALE(s) ((s)->row[5].xyz)
typedef char sky_size_check[sizeof(Sky) == 16 * SKY_SIZE ? 1 : -1];

/* Preetham's daylight: Perez's distribution for Y, x, y, then xyY to linear sRGB with the
 * equal-energy white (x = y = 1/3) as white; against D65 the model's sky is a little magenta. */
float3 daylight(__global const Sky *sky, const float3 d)
{
    const float cos_theta = max(d.y, 1e-3f);    /* below the horizon: the horizon's value */
    const float cos_gamma = clamp(dot(d, sky->toward_sun.xyz), -1.0f, 1.0f);
    const float gamma = acos(cos_gamma);
    const float3 f = (1.0f + PEREZ_A(sky) * exp(PEREZ_B(sky) / cos_theta))
                   * (1.0f + PEREZ_C(sky) * exp(PEREZ_D(sky) * gamma)
                      + PEREZ_E(sky) * cos_gamma * cos_gamma);
    const float3 yxy = DAYLIGHT_ZENITH_SCALE(sky) * f;
    const float Y = yxy.x, x = yxy.y, y = yxy.z;
    const float X = x / y * Y, Z = (1.0f - x - y) / y * Y;
    return (float3)(2.6897f * X - 1.2759f * Y - 0.4138f * Z,
                    -1.0216f * X + 1.9779f * Y + 0.0438f * Z,
                    0.0613f * X - 0.2245f * Y + 1.1632f * Z);
}

float3 sky_radiance(__global const Sky *sky, const float3 d)
{
    if (SKY_MODEL(sky) == SKY_DAYLIGHT)
        return max(daylight(sky, d), 0.0f);
    const float up = max(d.y, 0.0f);
    return mix(SKY_HORIZON(sky), SKY_ZENITH(sky), up * (2.0f - up));
}

/* The unoccluded sky's irradiance at a surface with unit normal n, over pi (so a sky of one
 * radiance L gives L): the sky's spherical harmonics to order 2, each already weighted by
 * the cosine lobe's factor (Ramamoorthi and Hanrahan, "An Efficient Representation for
 * Irradiance Environment Maps", 2001; forestcl/trace/sky.py computes them). */
float3 sky_irradiance(__global const float4 *c, const float3 n)
{
    const float3 e = c[0].xyz + c[1].xyz * n.y + c[2].xyz * n.z + c[3].xyz * n.x
                   + c[4].xyz * (n.x * n.y) + c[5].xyz * (n.y * n.z)
                   + c[6].xyz * (3.0f * n.z * n.z - 1.0f) + c[7].xyz * (n.x * n.z)
                   + c[8].xyz * (n.x * n.x - n.y * n.y);
    return max(e, 0.0f);
}

/* The hit's colour c seen through fog over distance t along the unit direction d from o:
 * Beer-Lambert through a density fog.x * exp(-fog.y * (y - fog.z)), whose optical depth
 * along the segment is, in closed form, t times the density at its lower end times
 * (1 - exp(-x)) / x, x = falloff * t * |d.y| (1 for level rays or no falloff). Taken from
 * the lower end, only the density itself can overflow, and that rightly makes the fog
 * opaque. The fog has the horizon's colour in the ray's azimuth, so far hits fade into the
 * sky behind them. */
float3 fogged(__global const Sky *sky, const float4 fog, const float3 o, const float3 d,
              const float t, const float3 c)
{
    const float x = fabs(fog.y * t * d.y);
    const float along = x < 1e-4f ? 1.0f - 0.5f * x : -expm1(-x) / x;
    const float low = min(o.y, o.y + t * d.y);
    const float depth = fog.x * t * exp(-fog.y * (low - fog.z)) * along;
    const float3 flat = (float3)(d.x, 0.0f, d.z);
    const float3 horizon = sky_radiance(sky, flat * rsqrt(dot(flat, flat) + 1e-30f));
    return mix(horizon, c, exp(-depth));
}

/* The 8-bit sRGB code of a linear value c in [0, 1]: how many of the code boundaries
 * levels[1..255] (the linear values of codes k - 1/2; levels[0] is below 0) lie at or below
 * c. That is the sRGB curve rounded to nearest, without a pow per channel, which PoCL makes a
 * slow call, and without depending on a driver's pow. It starts from the code at the bottom
 * of c's bucket of floats (bucket_codes, forestcl/trace/sky.py: from SRGB_FLOOR on, by the
 * float's top 16 bits) and steps up past the boundaries at or below c: one or two loads
 * instead of a binary search's eight, a noticeable share of a picture's time. */
inline uint srgb_code(__global const float *levels, __global const uchar *bucket_codes,
                      const float c)
{
    const float x = c > 0.0f ? (c < 1.0f ? c : 1.0f) : 0.0f;   /* (clamp is a call) */
    uint k = x < SRGB_FLOOR ? 0 : bucket_codes[(as_uint(x) - as_uint(SRGB_FLOOR)) >> 16];
    while (k < 255 && levels[k + 1] <= x)
        k++;
    return k;
}

#endif  /* FORESTCL_SKY_CL */
