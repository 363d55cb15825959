/* Native fast paths of the Advanced Graphics Toolkit's refinement kernels.
 *
 * Plain C99, no Python API: loaded with ctypes by addon/geometry/native.py, so one build serves
 * every CPython. Values are row-major (n, k) float64 (k value columns per vertex); indices
 * int64. Each function is a single pass over its index arrays, where the numpy stencils they
 * replace make one pass per operation and per value column.
 *
 * Build: scripts/build_native.sh (gcc -O2, packed as the advgfx_native wheel in wheels/).
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

#if defined(__GLIBC__) && defined(__x86_64__)
/* glibc 2.29 gave exp a second symbol version; bind the first (the same function behind an
 * errno wrapper), so the library needs no glibc newer than the manylinux2014 tag's 2.17:
 * scripts/build_native.py checks every symbol version the library asks for. */
__asm__(".symver exp,exp@GLIBC_2.2.5");
#endif

#define ADVGFX_NATIVE_VERSION 10

int advgfx_native_version(void) { return ADVGFX_NATIVE_VERSION; }

/* One Catmull-Clark level, smooth rules (the exact rows of every other rule are written
 * afterwards by advgfx_csr_rows). With Q[c] = x[corner c] + fp[face of c]:
 *   face point   fp[f]        = mean of x over f's corners
 *   edge point   out[n + e]   = (Q of e's two sides) / 4   (a side: the corner it leaves)
 *   vertex point out[v]       = a[v] x[v] + b[v] S[v],  S[v] = sum over v's corners c of Q[prev c]
 * out has n + E + F rows: vertex points, edge points (corner_edge numbering), face points. */
void advgfx_cc_level(int64_t n, int64_t E, int64_t F, int64_t k,
                     const int64_t *offsets, const int64_t *corners, const int64_t *corner_edge,
                     const double *a, const double *b, const double *X, double *out)
{
    double *vp = out, *ep = out + n * k, *fp = out + (n + E) * k;
    memset(out, 0, (size_t)((n + E) * k) * sizeof(double));
    for (int64_t f = 0; f < F; ++f) {
        const int64_t s = offsets[f], m = offsets[f + 1] - s;
        double *p = fp + f * k;
        for (int64_t j = 0; j < k; ++j) p[j] = 0.0;
        for (int64_t i = 0; i < m; ++i) {
            const double *x = X + corners[s + i] * k;
            for (int64_t j = 0; j < k; ++j) p[j] += x[j];
        }
        const double inv = 1.0 / (double)m;
        for (int64_t j = 0; j < k; ++j) p[j] *= inv;
        for (int64_t i = 0; i < m; ++i) {
            const double *x = X + corners[s + i] * k;
            double *e = ep + corner_edge[s + i] * k;
            double *v = vp + corners[s + (i + 1 == m ? 0 : i + 1)] * k;
            for (int64_t j = 0; j < k; ++j) {
                const double q = x[j] + p[j];
                e[j] += 0.25 * q;
                v[j] += q;
            }
        }
    }
    for (int64_t i = 0; i < n; ++i) {
        const double *x = X + i * k;
        double *v = vp + i * k;
        for (int64_t j = 0; j < k; ++j) v[j] = a[i] * x[j] + b[i] * v[j];
    }
}

/* Rows of a CSR operator: out[rows[r]] = sum_i data[i] X[indices[i]] for i in row r. */
void advgfx_csr_rows(int64_t nrows, int64_t k, const int64_t *indptr, const int64_t *indices,
                     const double *data, const int64_t *rows, const double *X, double *out)
{
    for (int64_t r = 0; r < nrows; ++r) {
        double *o = out + rows[r] * k;
        for (int64_t j = 0; j < k; ++j) o[j] = 0.0;
        for (int64_t i = indptr[r]; i < indptr[r + 1]; ++i) {
            const double w = data[i];
            const double *x = X + indices[i] * k;
            for (int64_t j = 0; j < k; ++j) o[j] += w * x[j];
        }
    }
}

/* Vertex normals and spacing of a polygon mesh in one pass over the corners (occlusion.py's
 * vertex_normals and corner_spacing, same formulas in the same order): per corner the angle
 * atan2(|e1 x e0|, e1 . e0) between its edges (for polygons of more than 3 sides, measured in the
 * face's plane: atan2((e1 x e0) . n, e1 . e0 - (e1 . n)(e0 . n)) in [0, 2 pi), unless an edge has
 * zero length), times the face's unit Newell normal n = sum (p_i - p_0) x (p_i+1 - p_0), summed
 * per vertex and normalized (0 where the sum is below 1e-300). spacing[v]: the mean length of
 * the edges of v's corners (each corner's two edges). V (n, 3) float64 row-major. normals NULL:
 * the spacing only. */
void advgfx_normals_spacing(int64_t n, int64_t F, const int64_t *offsets, const int64_t *corners,
                            const double *V, double *normals, double *spacing)
{
    static const double two_pi = 6.283185307179586476925286766559;
    if (normals) memset(normals, 0, (size_t)(3 * n) * sizeof(double));
    memset(spacing, 0, (size_t)n * sizeof(double));    /* sums of edge lengths, divided later */
    for (int64_t f = 0; f < F; ++f) {
        const int64_t s0 = offsets[f], m = offsets[f + 1] - s0;
        if (m < 1) continue;
        if (!normals) {                                   /* the spacing only */
            for (int64_t i = 0; i < m; ++i) {
                const int64_t v = corners[s0 + i], w = corners[s0 + (i + 1 == m ? 0 : i + 1)];
                const double *p = V + 3 * v, *q = V + 3 * w;
                const double l = sqrt((q[0] - p[0]) * (q[0] - p[0]) + (q[1] - p[1]) * (q[1] - p[1])
                                      + (q[2] - p[2]) * (q[2] - p[2]));
                spacing[v] += l;
                spacing[w] += l;
            }
            continue;
        }
        const double *p0 = V + 3 * corners[s0];
        double fn[3] = {0.0, 0.0, 0.0};
        for (int64_t i = 0; i < m; ++i) {
            const double *p = V + 3 * corners[s0 + i];
            const double *q = V + 3 * corners[s0 + (i + 1 == m ? 0 : i + 1)];
            double a[3], e1[3], b[3];
            for (int j = 0; j < 3; ++j) { a[j] = p[j] - p0[j]; e1[j] = q[j] - p[j]; b[j] = a[j] + e1[j]; }
            fn[0] += a[1] * b[2] - a[2] * b[1];
            fn[1] += a[2] * b[0] - a[0] * b[2];
            fn[2] += a[0] * b[1] - a[1] * b[0];
        }
        const double flen = sqrt(fn[0] * fn[0] + fn[1] * fn[1] + fn[2] * fn[2]);
        double u[3] = {0.0, 0.0, 0.0};
        if (flen > 0.0) for (int j = 0; j < 3; ++j) u[j] = fn[j] / flen;
        const int poly = m > 3 && flen > 0.0;
        for (int64_t i = 0; i < m; ++i) {
            const int64_t v = corners[s0 + i];
            const double *p = V + 3 * v;
            const double *q = V + 3 * corners[s0 + (i + 1 == m ? 0 : i + 1)];
            const double *r = V + 3 * corners[s0 + (i == 0 ? m - 1 : i - 1)];
            double e1[3], e0[3];
            for (int j = 0; j < 3; ++j) { e1[j] = q[j] - p[j]; e0[j] = r[j] - p[j]; }
            const double cx = e1[1] * e0[2] - e1[2] * e0[1];
            const double cy = e1[2] * e0[0] - e1[0] * e0[2];
            const double cz = e1[0] * e0[1] - e1[1] * e0[0];
            const double dot = e1[0] * e0[0] + e1[1] * e0[1] + e1[2] * e0[2] + 0.0;
            double theta = atan2(sqrt(cx * cx + cy * cy + cz * cz), dot);
            const int degenerate = (e1[0] == 0.0 && e1[1] == 0.0 && e1[2] == 0.0)
                                || (e0[0] == 0.0 && e0[1] == 0.0 && e0[2] == 0.0);
            if (poly && !degenerate) {
                const double h1 = e1[0] * u[0] + e1[1] * u[1] + e1[2] * u[2];
                const double h0 = e0[0] * u[0] + e0[1] * u[1] + e0[2] * u[2];
                theta = atan2(cx * u[0] + cy * u[1] + cz * u[2], dot - h1 * h0);
                if (theta < 0.0) theta += two_pi;
            }
            for (int j = 0; j < 3; ++j) normals[3 * v + j] += theta * u[j];
            spacing[v] += sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2])
                        + sqrt(e0[0] * e0[0] + e0[1] * e0[1] + e0[2] * e0[2]);
        }
    }
}

/* Per-vertex divisions after advgfx_normals_spacing: normals (unless NULL) to unit length,
 * spacing sums to means (corner_count[v] corners, two edges each). */
void advgfx_finish_normals_spacing(int64_t n, const int64_t *corner_count, double *normals, double *spacing)
{
    for (int64_t v = 0; v < n; ++v) {
        if (normals) {
            double *q = normals + 3 * v;
            const double len = sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
            if (len > 1e-300) { q[0] /= len; q[1] /= len; q[2] /= len; }
            else { q[0] = q[1] = q[2] = 0.0; }
        }
        spacing[v] = corner_count[v] > 0 ? spacing[v] / (2.0 * (double)corner_count[v]) : 0.0;
    }
}

/* Embree occlusion queries, 8 rays a packet (Embree 4's RTCRay8 / rtcOccluded8 layout; the
 * function and the scene come from the library embreex loaded, see addon/geometry/occlusion/raycast.py). Ray i starts at
 * (ox, oy, oz)[i * stride] and runs along (dx, dy, dz)[i * stride], 0 < t <= tfar[i] (or tfar0
 * when tfar is NULL); out[i] = 1 where it hits. Consecutive rays should share their origin
 * (the rays of one point): a packet then traverses the BVH together. */
#define ADVGFX_PACKET 8   /* rtcOccluded8: ~11% less per ray than 16-wide packets here, 22% than single rays */
typedef struct __attribute__((aligned(32))) {
    float org_x[ADVGFX_PACKET], org_y[ADVGFX_PACKET], org_z[ADVGFX_PACKET], tnear[ADVGFX_PACKET];
    float dir_x[ADVGFX_PACKET], dir_y[ADVGFX_PACKET], dir_z[ADVGFX_PACKET], time[ADVGFX_PACKET];
    float tfar[ADVGFX_PACKET];
    unsigned int mask[ADVGFX_PACKET], id[ADVGFX_PACKET], flags[ADVGFX_PACKET];
} advgfx_ray8;
typedef void (*advgfx_occluded8_fn)(const int *valid, void *scene, advgfx_ray8 *ray, void *args);

void advgfx_occluded8(void *fn, void *scene, int64_t k, int64_t stride,
                       const float *ox, const float *oy, const float *oz,
                       const float *dx, const float *dy, const float *dz,
                       const float *tfar, float tfar0, int8_t *out)
{
    advgfx_occluded8_fn occluded = (advgfx_occluded8_fn)fn;
    advgfx_ray8 r;
    int valid[ADVGFX_PACKET];
    for (int64_t s = 0; s < k; s += ADVGFX_PACKET) {
        const int m = k - s < ADVGFX_PACKET ? (int)(k - s) : ADVGFX_PACKET;
        for (int i = 0; i < ADVGFX_PACKET; ++i) {
            const int64_t at = (s + (i < m ? i : 0)) * stride;
            valid[i] = i < m ? -1 : 0;
            r.org_x[i] = ox[at]; r.org_y[i] = oy[at]; r.org_z[i] = oz[at]; r.tnear[i] = 0.0f;
            r.dir_x[i] = dx[at]; r.dir_y[i] = dy[at]; r.dir_z[i] = dz[at]; r.time[i] = 0.0f;
            r.tfar[i] = tfar ? tfar[(s + (i < m ? i : 0))] : tfar0;
            r.mask[i] = 0xFFFFFFFFu; r.id[i] = 0; r.flags[i] = 0;
        }
        occluded(valid, scene, &r, 0);
        for (int i = 0; i < m; ++i) out[s + i] = r.tfar[i] < 0.0f;   /* -inf where it hit */
    }
}

/* Ambient-occlusion rays of n points, m a point, made and traced in one call (occlusion.py's
 * _square_points, _concentric_disk, Malley's lift and the turned frame, then rtcOccluded8):
 * the random words come from the caller's numpy stream, so both paths draw the same samples.
 *   sobol: net (2, m) the hashed base points, words (2, 2, n): [seed|shift][axis][point]
 *   jitter: jit (2, n, m) uniforms in [0, 1), strata = a0 (m), b0 (m), sa, sb
 *   turn (n) the frame's angle about the normal, N (n, 3) unit normals, O (n, 3) origins
 * f (n, m) receives 1 where a ray is unoccluded. */
static uint32_t advgfx_reverse_bits(uint32_t x)
{
    x = ((x >> 1) & 0x55555555u) | ((x & 0x55555555u) << 1);
    x = ((x >> 2) & 0x33333333u) | ((x & 0x33333333u) << 2);
    x = ((x >> 4) & 0x0F0F0F0Fu) | ((x & 0x0F0F0F0Fu) << 4);
    x = ((x >> 8) & 0x00FF00FFu) | ((x & 0x00FF00FFu) << 8);
    return (x >> 16) | (x << 16);
}

static float advgfx_owen(uint32_t base, uint32_t seed, uint32_t shift)
{
    uint32_t x = base + seed;
    x *= (seed >> 16) | 1u;
    x ^= x * 0x05526C56u;
    x ^= x * 0x53A22864u;
    x ^= shift;
    x = advgfx_reverse_bits(x) >> 8;                    /* 24 bits: exact in float */
    return (float)x * 1.1920928955078125e-07f - 0.99999994039535522f;   /* 2^-23, 1 - 2^-24 */
}

/* sin and cos on [-pi/4, pi/4] by their Taylor polynomials to t^9 and t^8: the remainders are
 * below 2e-9 and 2.5e-8, under float's rounding, at a fraction of sinf/cosf's cost. */
static void advgfx_sincos_quarter(float t, float *s, float *c)
{
    const float t2 = t * t;
    *s = t * (1.0f + t2 * (-1.0f / 6.0f + t2 * (1.0f / 120.0f + t2 * (-1.0f / 5040.0f + t2 * (1.0f / 362880.0f)))));
    *c = 1.0f + t2 * (-0.5f + t2 * (1.0f / 24.0f + t2 * (-1.0f / 720.0f + t2 * (1.0f / 40320.0f))));
}

void advgfx_ao_trace_footprint(void *fn, void *scene, int64_t n, int64_t m, int sobol,
                               const uint32_t *net, const uint32_t *words, const float *jit,
                               const float *strata, const double *turn, const double *N,
                               const double *O, const double *foot, const double *bary,
                               const uint32_t *fwords, float tfar, int8_t *f);

void advgfx_ao_trace(void *fn, void *scene, int64_t n, int64_t m, int sobol,
                     const uint32_t *net, const uint32_t *words, const float *jit, const float *strata,
                     const double *turn, const double *N, const double *O, float tfar, int8_t *f)
{
    advgfx_ao_trace_footprint(fn, scene, n, m, sobol, net, words, jit, strata, turn, N, O,
                              NULL, NULL, NULL, tfar, f);
}

/* Per point of an AO round, from f (n, m) in {0, 1} (sample s in stratum (s / k2, s % k2) of
 * the k1 x k2 grid, both even): the unoccluded count and the variance of the mean from the
 * 2 x 2-block contrasts c = f00 - f01 - f10 + f11, sum c^2 / m^2 (occlusion._round_variance). */
void advgfx_round_stats(int64_t n, int64_t k1, int64_t k2, const int8_t *f, int64_t *hits, double *var)
{
    const int64_t m = k1 * k2;
    const double inv = 1.0 / ((double)m * (double)m);
    for (int64_t i = 0; i < n; ++i) {
        const int8_t *g = f + i * m;
        int64_t h = 0, c2 = 0;
        for (int64_t s = 0; s < m; ++s) h += g[s];
        for (int64_t r = 0; r < k1; r += 2)
            for (int64_t c = 0; c < k2; c += 2) {
                const int d = g[r * k2 + c] - g[r * k2 + c + 1] - g[(r + 1) * k2 + c] + g[(r + 1) * k2 + c + 1];
                c2 += d * d;
            }
        hits[i] = h;
        var[i] = (double)c2 * inv;
    }
}

/* ==== ABI 7 (added for the image target): AO rays jittered over each texel's footprint ====
 *
 * Cycles bakes a texel as the mean over its footprint (integrator_init_from_bake jitters the
 * barycentric coordinates by up to half a texel along the UV differentials, retrying up to 10
 * times while the point falls outside the texel's triangle, else keeping the centre), not at its
 * centre. Ray j of point i starts at O + ox dP/dx + oy dP/dy, about the normal N + ox dN/dx +
 * oy dN/dy (normalised), with (ox, oy) in [-1/2, 1/2)^2 the low and high 16 bits of
 * advgfx_foot_hash(fwords[i] + j + m t) at try t, until the barycentric coordinates
 * b + ox db/dx + oy db/dy are all > 0 (occlusion/sampler.py _footprint_offsets draws the same).
 *   foot (n, 4, 3): dP/dx, dP/dy, dN/dx, dN/dy per texel (x, y in texels); N (n, 3) unit at the
 *   centre, and dN in its units; bary (n, 3, 3): b, db/dx, db/dy; fwords (n) the hash seeds.
 * foot == NULL: every ray from O about N (advgfx_ao_trace). */
static uint32_t advgfx_foot_hash(uint32_t x)      /* "lowbias32" (C. Wellons, hash-prospector) */
{
    x ^= x >> 16; x *= 0x7FEB352Du; x ^= x >> 15; x *= 0x846CA68Bu; x ^= x >> 16;
    return x;
}

static void advgfx_foot_offset(const double *b, uint32_t word, int64_t j, int64_t m, double *ox, double *oy)
{
    for (int64_t t = 0; t < 10; ++t) {
        const uint32_t h = advgfx_foot_hash(word + (uint32_t)(j + m * t));   /* 16 bits an axis */
        const double x = (double)(h & 0xFFFFu) * (1.0 / 65536.0) - 0.5;
        const double y = (double)(h >> 16) * (1.0 / 65536.0) - 0.5;
        if (b[0] + x * b[3] + y * b[6] > 0.0 && b[1] + x * b[4] + y * b[7] > 0.0 && b[2] + x * b[5] + y * b[8] > 0.0) {
            *ox = x; *oy = y;
            return;
        }
    }
    *ox = 0.0; *oy = 0.0;                              /* a sliver of a triangle: its centre */
}

static void advgfx_turned_frame(const double *n, double c, double s, float *e0, float *e1, float *e2)
{
    const double x = n[0], y = n[1], z = n[2];
    const double sign = z >= 0.0 ? 1.0 : -1.0;
    const double a = -1.0 / (sign + z), b = x * y * a;
    const double T[3] = {1.0 + sign * x * x * a, sign * b, -sign * x};
    const double B[3] = {b, sign + y * y * a, -y};
    for (int k = 0; k < 3; ++k) {
        e0[k] = (float)(c * T[k] + s * B[k]);
        e1[k] = (float)(c * B[k] - s * T[k]);
        e2[k] = (float)n[k];
    }
}

void advgfx_ao_trace_footprint(void *fn, void *scene, int64_t n, int64_t m, int sobol,
                               const uint32_t *net, const uint32_t *words, const float *jit,
                               const float *strata, const double *turn, const double *N,
                               const double *O, const double *foot, const double *bary,
                               const uint32_t *fwords, float tfar, int8_t *f)
{
    advgfx_occluded8_fn occluded = (advgfx_occluded8_fn)fn;
    advgfx_ray8 r;
    int valid[ADVGFX_PACKET];
    int fill = 0;
    int64_t first = 0;                                  /* flat index of the packet's first ray */
    const float quarter_pi = 0.78539816339744831f;
    for (int64_t i = 0; i < n; ++i) {
        const double c = cos(turn[i]), s = sin(turn[i]);
        float e0[3], e1[3], e2[3];
        advgfx_turned_frame(N + 3 * i, c, s, e0, e1, e2);
        float ox = (float)O[3 * i], oy = (float)O[3 * i + 1], oz = (float)O[3 * i + 2];
        const double *D = foot ? foot + 12 * i : NULL;
        int bend = 0;                                   /* the normal varies over the texel */
        for (int k = 6; D && k < 12; ++k) bend |= D[k] != 0.0;
        for (int64_t j = 0; j < m; ++j) {
            if (D) {
                double fx, fy, q[3];
                advgfx_foot_offset(bary + 9 * i, fwords[i], j, m, &fx, &fy);
                ox = (float)(O[3 * i] + fx * D[0] + fy * D[3]);
                oy = (float)(O[3 * i + 1] + fx * D[1] + fy * D[4]);
                oz = (float)(O[3 * i + 2] + fx * D[2] + fy * D[5]);
                for (int k = 0; k < 3; ++k) q[k] = N[3 * i + k] + fx * D[6 + k] + fy * D[9 + k];
                const double len = bend ? sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]) : 0.0;
                if (len > 1e-300) {   /* (a flat texel, dN = 0: the centre's frame) */
                    const double inv = 1.0 / len;
                    q[0] *= inv; q[1] *= inv; q[2] *= inv;
                    advgfx_turned_frame(q, c, s, e0, e1, e2);
                }
            }
            float u, v;
            if (sobol) {
                u = advgfx_owen(net[j], words[0 * n + i], words[2 * n + i]);
                v = advgfx_owen(net[m + j], words[1 * n + i], words[3 * n + i]);
            } else {
                u = strata[j] + strata[2 * m] * jit[i * m + j];
                v = strata[m + j] + strata[2 * m + 1] * jit[(n + i) * m + j];
            }
            /* concentric disk (Shirley & Chiu) */
            float rad, t, dx, dy;
            const int wide = fabsf(u) > fabsf(v);
            rad = wide ? u : v;
            t = rad != 0.0f ? (wide ? v : u) / rad : 0.0f;
            t *= quarter_pi;
            float ct, st;
            advgfx_sincos_quarter(t, &st, &ct);
            if (wide) { dx = rad * ct; dy = rad * st; } else { dx = rad * st; dy = rad * ct; }
            float h = 1.0f - (dx * dx + dy * dy);
            const float dz = sqrtf(h > 0.0f ? h : 0.0f);
            r.org_x[fill] = ox; r.org_y[fill] = oy; r.org_z[fill] = oz; r.tnear[fill] = 0.0f;
            r.dir_x[fill] = e0[0] * dx + e1[0] * dy + e2[0] * dz;
            r.dir_y[fill] = e0[1] * dx + e1[1] * dy + e2[1] * dz;
            r.dir_z[fill] = e0[2] * dx + e1[2] * dy + e2[2] * dz;
            r.time[fill] = 0.0f; r.tfar[fill] = tfar;
            r.mask[fill] = 0xFFFFFFFFu; r.id[fill] = 0; r.flags[fill] = 0;
            valid[fill] = -1;
            if (++fill == ADVGFX_PACKET) {
                occluded(valid, scene, &r, 0);
                for (int q = 0; q < ADVGFX_PACKET; ++q) f[first + q] = r.tfar[q] >= 0.0f;
                first += ADVGFX_PACKET;
                fill = 0;
            }
        }
    }
    if (fill) {
        for (int q = fill; q < ADVGFX_PACKET; ++q) valid[q] = 0;
        occluded(valid, scene, &r, 0);
        for (int q = 0; q < fill; ++q) f[first + q] = r.tfar[q] >= 0.0f;
    }
}

/* ======================================================================================
 * Radiosity (issue #18): closest hits, 8 rays a packet (ABI 6). Only this section is the
 * radiosity's; it uses advgfx_ray8 above and nothing else of the file.
 * ====================================================================================== */

/* Embree 4's RTCRayHit8: the ray, then the hit. The hit's fields up to geomID are fixed; the
 * instance stacks after them depend on Embree's build (RTC_MAX_INSTANCE_LEVEL_COUNT, instance
 * arrays), so room for 16 levels of both is reserved: Embree writes only what it has. */
typedef struct __attribute__((aligned(32))) {
    advgfx_ray8 ray;
    float Ng_x[ADVGFX_PACKET], Ng_y[ADVGFX_PACKET], Ng_z[ADVGFX_PACKET];
    float u[ADVGFX_PACKET], v[ADVGFX_PACKET];
    unsigned int primID[ADVGFX_PACKET], geomID[ADVGFX_PACKET];
    unsigned int inst[32][ADVGFX_PACKET];
} advgfx_rayhit8;
typedef void (*advgfx_intersect8_fn)(const int *valid, void *scene, advgfx_rayhit8 *rayhit, void *args);
#define ADVGFX_INVALID_ID 0xFFFFFFFFu

/* The first triangle each ray meets, through rtcIntersect8 (``fn``, ``scene`` as for
 * advgfx_occluded8; the same ray layout and strides): prim[i] its primID (-1: nothing met
 * with 0 < t <= tfar), t[i] its distance (tfar where nothing). */
void advgfx_intersect8(void *fn, void *scene, int64_t k, int64_t stride,
                       const float *ox, const float *oy, const float *oz,
                       const float *dx, const float *dy, const float *dz,
                       const float *tfar, float tfar0, int64_t *prim, float *t)
{
    advgfx_intersect8_fn intersect = (advgfx_intersect8_fn)fn;
    advgfx_rayhit8 r;
    int valid[ADVGFX_PACKET];
    memset(&r, 0, sizeof r);
    for (int64_t s = 0; s < k; s += ADVGFX_PACKET) {
        const int m = k - s < ADVGFX_PACKET ? (int)(k - s) : ADVGFX_PACKET;
        for (int i = 0; i < ADVGFX_PACKET; ++i) {
            const int64_t row = s + (i < m ? i : 0), at = row * stride;
            valid[i] = i < m ? -1 : 0;
            r.ray.org_x[i] = ox[at]; r.ray.org_y[i] = oy[at]; r.ray.org_z[i] = oz[at]; r.ray.tnear[i] = 0.0f;
            r.ray.dir_x[i] = dx[at]; r.ray.dir_y[i] = dy[at]; r.ray.dir_z[i] = dz[at]; r.ray.time[i] = 0.0f;
            r.ray.tfar[i] = tfar ? tfar[row] : tfar0;
            r.ray.mask[i] = 0xFFFFFFFFu; r.ray.id[i] = 0; r.ray.flags[i] = 0;
            r.geomID[i] = ADVGFX_INVALID_ID; r.primID[i] = ADVGFX_INVALID_ID; r.inst[0][i] = ADVGFX_INVALID_ID;
        }
        intersect(valid, scene, &r, 0);
        for (int i = 0; i < m; ++i) {
            const int met = r.geomID[i] != ADVGFX_INVALID_ID;
            prim[s + i] = met ? (int64_t)r.primID[i] : -1;
            t[s + i] = r.ray.tfar[i];
        }
    }
}

/* Radiosity (issue #18): light samples of the emissive patches, made and traced in one call
 * (emitters.py's EmitterSampler._block from the emitter picked on). Sample i of point p = i / k:
 * e[i] its emitter (a column of the table), u1[i] the rescaled uniform (radial), u2[i] the
 * other; table (16, ne) row-major: corner A (3 rows), edges AB and AC (3 + 3), unit normal (3),
 * area / (pi P_e), emission (3). O (n, 3) origins (already lifted off the surface), N (n, 3)
 * unit normals. x (n * k, 3) receives f * emission where the shadow ray to the sample point is
 * free, f = cos cos' area / (pi P_e r^2) (0 facing away). Shadow rays: float32, direction
 * D / r, 0 < t <= r (1 - 1e-4), 8 a packet (rtcOccluded8: fn, scene as advgfx_occluded8). */
void advgfx_rad_light8(void *fn, void *scene, int64_t n, int64_t k, const int64_t *e,
                       const double *u1, const double *u2, const double *table, int64_t ne,
                       const double *O, const double *N, double *x)
{
    advgfx_occluded8_fn occluded = (advgfx_occluded8_fn)fn;
    advgfx_ray8 r;
    int valid[ADVGFX_PACKET];
    int64_t slot[ADVGFX_PACKET];
    double fval[ADVGFX_PACKET];
    int m = 0;
    const double *T[16];
    for (int c = 0; c < 16; ++c) T[c] = table + c * ne;
    for (int64_t i = 0; i < n * k; ++i) {
        const int64_t p = i / k, j = e[i];
        const double *o = O + 3 * p, *nn = N + 3 * p;
        const double q = u1[i] < 0.0 ? 0.0 : (u1[i] > 1.0 ? 1.0 : u1[i]);
        const double s = sqrt(q), b2 = s * u2[i], b1 = s - b2;
        double D[3];
        for (int c = 0; c < 3; ++c) D[c] = T[c][j] + b1 * T[3 + c][j] + b2 * T[6 + c][j] - o[c];
        double r2 = D[0] * D[0] + D[1] * D[1] + D[2] * D[2];
        if (r2 < 1e-300) r2 = 1e-300;
        const double cs = nn[0] * D[0] + nn[1] * D[1] + nn[2] * D[2];
        const double ce = fabs(T[9][j] * D[0] + T[10][j] * D[1] + T[11][j] * D[2]);
        const double f = cs > 0.0 ? cs * ce / (r2 * r2) * T[12][j] : 0.0;
        x[3 * i] = x[3 * i + 1] = x[3 * i + 2] = 0.0;
        if (f > 0.0) {
            const double len = sqrt(r2);
            r.org_x[m] = (float)o[0]; r.org_y[m] = (float)o[1]; r.org_z[m] = (float)o[2]; r.tnear[m] = 0.0f;
            r.dir_x[m] = (float)(D[0] / len); r.dir_y[m] = (float)(D[1] / len); r.dir_z[m] = (float)(D[2] / len);
            r.time[m] = 0.0f; r.tfar[m] = (float)(len * (1 - 1e-4));
            r.mask[m] = 0xFFFFFFFFu; r.id[m] = 0; r.flags[m] = 0;
            slot[m] = i; fval[m] = f;
            ++m;
        }
        if (m == ADVGFX_PACKET || (i == n * k - 1 && m > 0)) {
            for (int a = 0; a < ADVGFX_PACKET; ++a) valid[a] = a < m ? -1 : 0;
            for (int a = m; a < ADVGFX_PACKET; ++a) {   /* unused lanes: copies of lane 0, masked off */
                r.org_x[a] = r.org_x[0]; r.org_y[a] = r.org_y[0]; r.org_z[a] = r.org_z[0]; r.tnear[a] = 0.0f;
                r.dir_x[a] = r.dir_x[0]; r.dir_y[a] = r.dir_y[0]; r.dir_z[a] = r.dir_z[0]; r.time[a] = 0.0f;
                r.tfar[a] = r.tfar[0]; r.mask[a] = 0xFFFFFFFFu; r.id[a] = 0; r.flags[a] = 0;
            }
            occluded(valid, scene, &r, 0);
            for (int a = 0; a < m; ++a) {
                if (r.tfar[a] < 0.0f) continue;   /* -inf where it hit */
                const int64_t at = slot[a], jj = e[at];
                for (int c = 0; c < 3; ++c) x[3 * at + c] = fval[a] * T[13 + c][jj];
            }
            m = 0;
        }
    }
}

/* ======================================================================================== *
 * Implicit surfaces (#16): metaball field, marching cubes polygonizer, gradient-line distance.
 * Added in ABI 7; everything of this section is prefixed advgfx_mb_. numpy forms:
 * implicit/metaballs.py (field), implicit/polygonize.py + cubes.py (marching), distance.py.
 * ======================================================================================== */
#include <stdlib.h>

/* one element, MB_STRIDE doubles: M (element space from scene, 3x3 row-major) [0..8], centre
 * [9..11], core half-extents [12..14], 1 / R^2 [15], signed stiffness [16], ||M||_2 [17],
 * support box lo [18..20] and hi [21..23] (scene space), 1 for a ball under a similarity [24]
 * (then q = |x - c|^2 / R'^2, 1 / R'^2 [25], no matrix product) */
#define MB_STRIDE 26

typedef struct {
    int64_t k, force, dims[3];
    double qsup, org[3], bucket, inv_bucket;
    const double *el;
    const int64_t *start, *items;  /* bucket b lists items[start[b] .. start[b + 1]) */
} mb_field;

/* ipar = {k, force (0 blender, 1 blinn, 2 metaball, 3 soft), dims x, y, z};
 * fpar = {q support, bucket origin x, y, z, bucket edge} */
static mb_field mb_make(const int64_t *ipar, const double *fpar, const double *el,
                        const int64_t *start, const int64_t *items)
{
    mb_field f;
    f.k = ipar[0]; f.force = ipar[1];
    f.dims[0] = ipar[2]; f.dims[1] = ipar[3]; f.dims[2] = ipar[4];
    f.qsup = fpar[0]; f.org[0] = fpar[1]; f.org[1] = fpar[2]; f.org[2] = fpar[3];
    f.bucket = fpar[4]; f.inv_bucket = 1.0 / fpar[4];
    f.el = el; f.start = start; f.items = items;
    return f;
}

/* forces.falloff: kernel value and d/dq, for q < support */
static inline void mb_force(int64_t force, double q, double *f, double *d)
{
    if (force == 0) {
        const double u = 1.0 - q;
        *f = u * u * u; *d = -3.0 * u * u;
    } else if (force == 1) {
        const double e = exp(-3.0 * q), sc = 1.0 / (1.0 - 1e-6);
        *f = (e - 1e-6) * sc; *d = -3.0 * e * sc;
    } else if (force == 2) {
        const double rho = sqrt(q);
        if (rho <= 1.0 / 3.0) { *f = 1.0 - 3.0 * q; *d = -3.0; }
        else { *f = 1.5 * (1.0 - rho) * (1.0 - rho); *d = -1.5 * (1.0 - rho) / rho; }
    } else {
        *f = 1.0 + q * (-22.0 / 9.0 + q * (17.0 / 9.0 - 4.0 / 9.0 * q));
        *d = -22.0 / 9.0 + q * (34.0 / 9.0 - 4.0 / 3.0 * q);
    }
}

static inline int64_t mb_cell(double x, double o, double inv_b, int64_t n)
{
    const double u = floor((x - o) * inv_b);
    return (u >= 0.0 && u < (double)n) ? (int64_t)u : -1;
}

/* element e's term s f(q) at x, added into *F, G (when G) and *sum (|s f|) */
#if defined(__GNUC__)
__attribute__((always_inline))
#endif
static inline void mb_add(const mb_field *fd, const double *e, const double *x, double *F,
                          double *G, double *sum)
{
    const double dx = x[0] - e[9], dy = x[1] - e[10], dz = x[2] - e[11];
    double f, df;
    if (e[24] != 0.0) {  /* q itself is the exact cut, no box test first */
        const double q = (dx * dx + dy * dy + dz * dz) * e[25];
        if (!(q < fd->qsup)) return;
        mb_force(fd->force, q, &f, &df);
        *F += e[16] * f;
        *sum += fabs(e[16] * f);
        if (G) {
            const double w = 2.0 * e[16] * df * e[25];
            G[0] += w * dx; G[1] += w * dy; G[2] += w * dz;
        }
        return;
    }
    if (x[0] < e[18] || x[0] > e[21] || x[1] < e[19] || x[1] > e[22] ||
        x[2] < e[20] || x[2] > e[23]) return;
    double d[3];
    for (int a = 0; a < 3; ++a) {
        const double p = e[3 * a] * dx + e[3 * a + 1] * dy + e[3 * a + 2] * dz;
        const double ex = e[12 + a];
        d[a] = p - (p < -ex ? -ex : (p > ex ? ex : p));
    }
    const double q = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) * e[15];
    if (!(q < fd->qsup)) return;
    mb_force(fd->force, q, &f, &df);
    *F += e[16] * f;
    *sum += fabs(e[16] * f);
    if (G) {
        const double w = 2.0 * e[16] * df * e[15];
        for (int a = 0; a < 3; ++a)
            G[a] += w * (e[a] * d[0] + e[3 + a] * d[1] + e[6 + a] * d[2]);
    }
}

/* F at x, its gradient into G (when G) and sum |s f| (the size of F's rounding) into S */
static double mb_eval(const mb_field *fd, const double *x, double *G, double *S)
{
    double F = 0.0, sum = 0.0;
    if (G) G[0] = G[1] = G[2] = 0.0;
    const int64_t ix = mb_cell(x[0], fd->org[0], fd->inv_bucket, fd->dims[0]);
    const int64_t iy = mb_cell(x[1], fd->org[1], fd->inv_bucket, fd->dims[1]);
    const int64_t iz = mb_cell(x[2], fd->org[2], fd->inv_bucket, fd->dims[2]);
    if (ix >= 0 && iy >= 0 && iz >= 0) {
        const int64_t b = ix + fd->dims[0] * (iy + fd->dims[1] * iz);
        for (int64_t j = fd->start[b]; j < fd->start[b + 1]; ++j)
            mb_add(fd, fd->el + fd->items[j] * MB_STRIDE, x, &F, G, &sum);
    }
    if (S) *S = sum;
    return F;
}

/* The elements that can reach a box: a short list for the many evaluations of one edge root
 * (a ball under a similarity kept when its support sphere meets the box, any other element when
 * its support box does), so each evaluation visits the few live elements instead of a whole
 * bucket; and the elements an interval bound sums. e: room for every element (k); n = -1: no
 * list (mb_eval_local is mb_eval). Each element is taken once (stamp[element] = tag). */
typedef struct {
    int64_t n;
    const double **e;
    const double *pk;  /* or, when not NULL, n balls under a similarity packed as (centre, 1 / R'^2,
                          signed stiffness): mb_add's arithmetic on 5 contiguous doubles each */
} mb_local;

static void mb_gather(const mb_field *fd, const double *lo, const double *hi, int64_t *stamp,
                      int64_t tag, mb_local *L)
{
    int64_t i0[3], i1[3];
    L->n = 0;
    for (int a = 0; a < 3; ++a) {
        double u0 = floor((lo[a] - fd->org[a]) * fd->inv_bucket);
        double u1 = floor((hi[a] - fd->org[a]) * fd->inv_bucket);
        if (u0 < 0.0) u0 = 0.0;
        if (u1 > (double)(fd->dims[a] - 1)) u1 = (double)(fd->dims[a] - 1);
        if (u1 < u0) return;  /* outside the grid: no element reaches */
        i0[a] = (int64_t)u0; i1[a] = (int64_t)u1;
    }
    for (int64_t z = i0[2]; z <= i1[2]; ++z)
        for (int64_t y = i0[1]; y <= i1[1]; ++y)
            for (int64_t x = i0[0]; x <= i1[0]; ++x) {
                const int64_t b = x + fd->dims[0] * (y + fd->dims[1] * z);
                for (int64_t j = fd->start[b]; j < fd->start[b + 1]; ++j) {
                    const int64_t it = fd->items[j];
                    if (stamp[it] == tag) continue;
                    stamp[it] = tag;
                    const double *e = fd->el + it * MB_STRIDE;
                    if (e[24] != 0.0) {
                        double r2 = 0.0;
                        for (int a = 0; a < 3; ++a) {
                            const double c = e[9 + a], u = c < lo[a] ? lo[a] - c : (c > hi[a] ? c - hi[a] : 0.0);
                            r2 += u * u;
                        }
                        if (!(r2 * e[25] < fd->qsup)) continue;
                    } else if (hi[0] < e[18] || lo[0] > e[21] || hi[1] < e[19] || lo[1] > e[22] ||
                               hi[2] < e[20] || lo[2] > e[23]) continue;
                    L->e[L->n++] = e;
                }
            }
}

/* mb_eval at a point of the box L was gathered for */
static double mb_eval_local(const mb_field *fd, const mb_local *L, const double *x, double *G, double *S)
{
    if (L->n < 0) return mb_eval(fd, x, G, S);
    if (L->pk) {  /* mb_add's ball-under-a-similarity branch, step by step */
        double F = 0.0, sum = 0.0;
        if (G) G[0] = G[1] = G[2] = 0.0;
        for (int64_t j = 0; j < L->n; ++j) {
            const double *e = L->pk + 5 * j;
            const double dx = x[0] - e[0], dy = x[1] - e[1], dz = x[2] - e[2];
            const double q = (dx * dx + dy * dy + dz * dz) * e[3];
            if (!(q < fd->qsup)) continue;
            double f, df;
            mb_force(fd->force, q, &f, &df);
            F += e[4] * f;
            sum += fabs(e[4] * f);
            if (G) {
                const double w = 2.0 * e[4] * df * e[3];
                G[0] += w * dx; G[1] += w * dy; G[2] += w * dz;
            }
        }
        if (S) *S = sum;
        return F;
    }
    double F = 0.0, sum = 0.0;
    if (G) G[0] = G[1] = G[2] = 0.0;
    for (int64_t j = 0; j < L->n; ++j) mb_add(fd, L->e[j], x, &F, G, &sum);
    if (S) *S = sum;
    return F;
}

/* MetaballField.interval for one cube (centre C, half-width half): the elements gathered over
 * the cube (L's room), each bounded over the sphere of radius half sqrt 3 around C */
static void mb_interval(const mb_field *fd, const double *C, double half, int64_t *stamp,
                        int64_t tag, mb_local *L, double *lo, double *hi)
{
    const double rho = half * sqrt(3.0);
    const double blo[3] = {C[0] - rho, C[1] - rho, C[2] - rho}, bhi[3] = {C[0] + rho, C[1] + rho, C[2] + rho};
    *lo = *hi = 0.0;
    mb_gather(fd, blo, bhi, stamp, tag, L);
    for (int64_t j = 0; j < L->n; ++j) {
        const double *e = L->e[j];
        const double dx = C[0] - e[9], dy = C[1] - e[10], dz = C[2] - e[11];
        double r2 = 0.0;
        for (int a = 0; a < 3; ++a) {
            const double p = e[3 * a] * dx + e[3 * a + 1] * dy + e[3 * a + 2] * dz;
            const double ex = e[12 + a];
            const double d = p - (p < -ex ? -ex : (p > ex ? ex : p));
            r2 += d * d;
        }
        const double r = sqrt(r2), spread = e[17] * rho;
        const double near = r - spread > 0.0 ? r - spread : 0.0;
        const double qn = near * near * e[15], qf = (r + spread) * (r + spread) * e[15];
        double fmax = 0.0, fmin = 0.0, dd;
        if (qn < fd->qsup) mb_force(fd->force, qn, &fmax, &dd);
        if (qf < fd->qsup) mb_force(fd->force, qf, &fmin, &dd);
        const double s = e[16];
        if (s > 0) { *lo += s * fmin; *hi += s * fmax; }
        else { *lo += s * fmax; *hi += s * fmin; }
    }
}

/* F and gradient at n points (G may be NULL) */
void advgfx_mb_eval(const int64_t *ipar, const double *fpar, const double *el, const int64_t *start,
                    const int64_t *items, int64_t n, const double *P, double *F, double *G)
{
    const mb_field fd = mb_make(ipar, fpar, el, start, items);
    for (int64_t i = 0; i < n; ++i)
        F[i] = mb_eval(&fd, P + 3 * i, G ? G + 3 * i : NULL, NULL);
}

/* polygonize._edge_roots for one edge: the root of F - T on pa + t e, t in [0, 1], from the
 * linear interpolation t (safeguarded Newton, NR's rtsafe); its point into V, F and G there */
static int64_t mb_edge_root(const mb_field *fd, const mb_local *L, const double *pa,
                            const double *e, int a_inside, double T, double t, int64_t steps,
                            double *V, double *G, double *Fv)
{
    const double eps = 2.220446049250313e-16, sign = a_inside ? 1.0 : -1.0;
    double lo = 0.0, hi = 1.0, dx_old = 1.0, x[3], S, F = 0.0, u = 0.0;
    int64_t spent = 0;
    int settled = 0;  /* 1: x is the vertex (hit); 2: a Newton step of at most 1e-8 from x */
    for (int64_t it = 0; it < steps; ++it) {
        for (int a = 0; a < 3; ++a) x[a] = pa[a] + t * e[a];
        F = mb_eval_local(fd, L, x, G, &S);
        ++spent;
        u = sign * (F - T);
        const double du = sign * (G[0] * e[0] + G[1] * e[1] + G[2] * e[2]);
        if (u > 0) lo = t;
        if (u < 0) hi = t;
        double tn = t - u / du;
        const int newton = tn > lo && tn < hi && !(fabs(2.0 * u) > fabs(dx_old * du));
        if (!newton) tn = 0.5 * (lo + hi);
        const int hit = fabs(u) <= 4.0 * eps * (fabs(T) + S);
        const double step = fabs(tn - t);
        if (hit) { settled = 1; break; }
        t = tn;
        dx_old = step;
        /* a Newton step below 1e-8 of the edge leaves an error of its square: taken, not checked */
        if (newton && step <= 1e-8) { settled = 2; break; }
        if (hi - lo <= 4.0 * eps || step <= 4.0 * eps) break;
    }
    t = t < lo ? lo : (t > hi ? hi : t);
    for (int a = 0; a < 3; ++a) V[a] = pa[a] + t * e[a];
    if (settled) {
        /* F and the normal at the vertex from the last evaluation, at most 1e-8 of the edge
         * away: F there is T to within that step squared (Newton's remainder), the gradient
         * to within 1e-8 of its change along the edge; no evaluation more */
        *Fv = settled == 1 ? F : T;
        return spent;
    }
    *Fv = mb_eval_local(fd, L, V, G, NULL);  /* F and the normal at the vertex itself */
    return spent + 1;
}

/* The marcher's lattice: planes origin + i h along each axis, or (ax != NULL, #16's alignment
 * with the field's critical points) the plane coordinates ax[a] (increasing, n[a] + 1 each) */
typedef struct {
    const double *o, *ax[3];
    double h;
} mb_lattice;

static inline double mb_coord(const mb_lattice *L, int a, int64_t i)
{
    return L->ax[a] ? L->ax[a][i] : L->o[a] + (double)i * L->h;
}

/* the lattice indices [*i0, *i1] of axis a (points 0 .. np - 1) whose coordinate is in [lo, hi] */
static void mb_index_range(const mb_lattice *L, int a, double lo, double hi, int64_t np,
                           int64_t *i0, int64_t *i1)
{
    if (!L->ax[a]) {
        const double f0 = ceil((lo - L->o[a]) / L->h), f1 = floor((hi - L->o[a]) / L->h);
        *i0 = f0 < 0.0 ? 0 : (int64_t)f0;
        *i1 = f1 > (double)(np - 1) ? np - 1 : (int64_t)f1;
        return;
    }
    const double *X = L->ax[a];
    int64_t a0 = 0, b0 = np;  /* first index with X >= lo */
    while (a0 < b0) { const int64_t m = (a0 + b0) / 2; if (X[m] < lo) a0 = m + 1; else b0 = m; }
    int64_t a1 = 0, b1 = np;  /* first index with X > hi */
    while (a1 < b1) { const int64_t m = (a1 + b1) / 2; if (X[m] <= hi) a1 = m + 1; else b1 = m; }
    *i0 = a0;
    *i1 = a1 - 1;
}

/* F on lattice layer l where need[i + px j]: each element added over its support box (a ball
 * under a similarity: over the chord of each row), into v */
static void mb_splat_layer(const mb_field *fd, const mb_lattice *L, int64_t l, int64_t px,
                           int64_t py, const uint8_t *need, double *v)
{
    const double z = mb_coord(L, 2, l);
    for (int64_t it = 0; it < fd->k; ++it) {
        const double *e = fd->el + it * MB_STRIDE;
        if (z < e[20] || z > e[23]) continue;
        int64_t j0, j1;
        mb_index_range(L, 1, e[19], e[22], py, &j0, &j1);
        const double dz = z - e[11];
        for (int64_t j = j0; j <= j1; ++j) {
            const double y = mb_coord(L, 1, j), dy = y - e[10];
            double xlo = e[18], xhi = e[21];
            if (e[24] != 0.0) {  /* the chord where q < support */
                const double r2 = fd->qsup / e[25] - dy * dy - dz * dz;
                if (r2 <= 0.0) continue;
                const double r = sqrt(r2);
                if (e[9] - r > xlo) xlo = e[9] - r;
                if (e[9] + r < xhi) xhi = e[9] + r;
            }
            int64_t i0, i1;
            mb_index_range(L, 0, xlo, xhi, px, &i0, &i1);
            double *row = v + px * j;
            const uint8_t *nr = need + px * j;
            const double s = e[16];
            double f, df;
            if (e[24] != 0.0) {
                const double dyz = dy * dy + dz * dz, inv = e[25];
                for (int64_t i = i0; i <= i1; ++i) {
                    if (!nr[i]) continue;
                    const double dx = mb_coord(L, 0, i) - e[9];
                    const double q = (dx * dx + dyz) * inv;
                    if (!(q < fd->qsup)) continue;
                    mb_force(fd->force, q, &f, &df);
                    row[i] += s * f;
                }
            } else {
                for (int64_t i = i0; i <= i1; ++i) {
                    if (!nr[i]) continue;
                    const double dx = mb_coord(L, 0, i) - e[9], dd[3] = {dx, dy, dz};
                    double q = 0.0;
                    for (int a = 0; a < 3; ++a) {
                        const double p = e[3 * a] * dd[0] + e[3 * a + 1] * dd[1] + e[3 * a + 2] * dd[2];
                        const double ex = e[12 + a];
                        const double d = p - (p < -ex ? -ex : (p > ex ? ex : p));
                        q += d * d;
                    }
                    q *= e[15];
                    if (!(q < fd->qsup)) continue;
                    mb_force(fd->force, q, &f, &df);
                    row[i] += s * f;
                }
            }
        }
    }
}

typedef struct {
    double *V, *N;
    int64_t *tri, nv, capv, capn, nt, capt;
} mb_mesh;

static int mb_grow(void **p, int64_t *cap, int64_t need, size_t item)
{
    if (need <= *cap) return 1;
    int64_t c = *cap ? *cap : 4096;
    while (c < need) c *= 2;
    void *q = realloc(*p, (size_t)c * item);
    if (!q) return 0;
    *p = q; *cap = c;
    return 1;
}

/* the 12 cube edges as (low corner, axis), in cubes._EDGES order */
static const int mb_edge_a[12] = {0, 2, 4, 6, 0, 1, 4, 5, 0, 1, 2, 3};
static const int mb_edge_k[12] = {0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2};

/* One part of a marching (advgfx_mb_march_*): a run of block rows for the interval tests and
 * a run of slabs for the cells, with its own buffers, elements pool and mesh. */
typedef struct {
    mb_mesh m;
    const double **pool;            /* the elements of the kept blocks of its rows, one run each */
    double *packed;                 /* the same packed for mb_local.pk (every element a ball
                                       under a similarity) */
    int64_t pool_n, pool_cap, packed_cap, stats[8];
    int64_t *stamp, *ids, *bnd, nbnd, capbnd, l0, l1;
    double *val;
    uint8_t *need, *ins;
    mb_local local;
} mb_part;

/* A marching cut into up to two parts along z (advgfx_mb_march_new; the parts may run at the
 * same time, each on its own rows and slabs): the interval tests of block rows [z0, z1) of
 * each part (advgfx_mb_march_blocks), then the cells of slabs [l0, l1) (advgfx_mb_march_slabs;
 * the second part starts at a block row's first slab). The vertices on the plane between the
 * parts' slabs belong to the first part's; the second recomputes them (its own edge roots,
 * the same arithmetic as the one-part marching) and drops its copies where the first has the
 * vertex (advgfx_mb_march_finish), so the mesh, its vertex order and the counts are those of
 * one part over the whole lattice. */
typedef struct {
    mb_field fd;
    double o[3], h, T;
    mb_lattice lat;
    int64_t nx, ny, nz, B, steps, bx, by, bz, nparts, nv, nt;
    const int64_t *amb, *count;
    const int8_t *table;
    uint8_t *flag, *row_part;
    int64_t *blk_start, *blk_n, *remap;
    int pooled, balls;  /* balls: every element a ball under a similarity (packed pools) */
    mb_part part[2];
} mb_march;

static void mb_part_free(mb_part *p)
{
    free(p->m.V); free(p->m.N); free(p->m.tri); free(p->pool); free(p->packed); free(p->stamp); free(p->ids);
    free(p->bnd); free(p->val); free(p->need); free(p->ins); free(p->local.e);
    memset(p, 0, sizeof(*p));
}

/* free a marching (or a mesh handle of advgfx_mb_polygonize) */
static void mb_march_free(mb_march *M)
{
    if (!M) return;
    for (int i = 0; i < 2; ++i) mb_part_free(&M->part[i]);
    free(M->flag); free(M->row_part); free(M->blk_start); free(M->blk_n); free(M->remap);
    free(M);
}

/* Marching cubes (cubes.extract_cubes + polygonize._edge_roots) on the lattice
 * origin + (i, j, l) h, cells 0 <= i < n[0] (likewise j, l), slab by slab in z. The field is
 * evaluated only at lattice points of blocks of `block` cells a side whose interval bound holds
 * T (the cells of the other blocks have all corners on one side). Ambiguous faces (amb[config]
 * bit f) are decided by F at their centre; triangles of (config * 64 + joined) from table
 * ((256 * 64, 12, 3) int8 cube edge ids) and count. gpar = {origin x, y, z, h, T};
 * gi = {n x, y, z, block, edge steps}. axes: NULL (the uniform lattice), or the plane
 * coordinates of the three axes one after the other (n x + 1, n y + 1, n z + 1 values, each
 * increasing: the lattice through the field's critical points, polygonize._lattice_axes); the
 * cells are then the boxes between neighbouring planes, the interval test of a block is over
 * the cube around its box and the face samples at the centres of the faces. Every array is
 * read until advgfx_mb_take. Returns the marching, or NULL when out of memory. */
void *advgfx_mb_march_new(const int64_t *ipar, const double *fpar, const double *el,
                          const int64_t *start, const int64_t *items, const double *gpar,
                          const int64_t *gi, const int64_t *amb, const int8_t *table,
                          const int64_t *count, const double *axes)
{
    mb_march *M = calloc(1, sizeof(mb_march));
    if (!M) return NULL;
    M->fd = mb_make(ipar, fpar, el, start, items);
    for (int a = 0; a < 3; ++a) M->o[a] = gpar[a];
    M->h = gpar[3]; M->T = gpar[4];
    M->nx = gi[0]; M->ny = gi[1]; M->nz = gi[2]; M->B = gi[3]; M->steps = gi[4];
    M->lat.o = M->o; M->lat.h = M->h;
    M->lat.ax[0] = M->lat.ax[1] = M->lat.ax[2] = NULL;
    if (axes) {
        M->lat.ax[0] = axes;
        M->lat.ax[1] = axes + M->nx + 1;
        M->lat.ax[2] = axes + M->nx + 1 + M->ny + 1;
    }
    M->amb = amb; M->table = table; M->count = count;
    M->bx = (M->nx + M->B - 1) / M->B; M->by = (M->ny + M->B - 1) / M->B; M->bz = (M->nz + M->B - 1) / M->B;
    /* the elements each kept block's interval test gathered (over the box around its bounding
     * sphere, so every element that reaches a point of the block): the edge roots of its cells
     * evaluate these, gathered once per block instead of once per vertex. One block for the
     * whole grid (no culling) would list every element: there each vertex gathers its own. */
    M->pooled = M->B <= 8;
    M->balls = 1;
    for (int64_t i = 0; i < M->fd.k; ++i) M->balls &= M->fd.el[i * MB_STRIDE + 24] != 0.0;
    const int64_t nb = M->bx * M->by * M->bz;
    M->flag = calloc((size_t)nb, 1);
    M->row_part = calloc((size_t)M->bz, 1);
    M->blk_start = calloc((size_t)nb, sizeof(int64_t));
    M->blk_n = calloc((size_t)nb, sizeof(int64_t));
    if (!M->flag || !M->row_part || !M->blk_start || !M->blk_n) { mb_march_free(M); return NULL; }
    return M;
}

/* a part's buffers (once) */
static int mb_part_init(const mb_march *M, mb_part *p)
{
    if (p->stamp) return 1;
    const int64_t k = M->fd.k > 0 ? M->fd.k : 1, P = (M->nx + 1) * (M->ny + 1);
    p->stamp = malloc((size_t)k * sizeof(int64_t));
    p->local.e = malloc((size_t)k * sizeof(double *));
    p->val = malloc((size_t)(2 * P) * sizeof(double));
    p->ids = malloc((size_t)(5 * P) * sizeof(int64_t));
    p->need = malloc((size_t)P);
    p->ins = malloc((size_t)(2 * P));
    if (!p->stamp || !p->local.e || !p->val || !p->ids || !p->need || !p->ins) return 0;
    for (int64_t i = 0; i < M->fd.k; ++i) p->stamp[i] = -1;
    return 1;
}

/* the interval tests of the blocks of rows [z0, z1) into part `which`: their flags, and the
 * elements of the kept ones into its pool. Returns 0, or -1 when out of memory. */
int64_t advgfx_mb_march_blocks(void *handle, int64_t which, int64_t z0, int64_t z1)
{
    mb_march *M = handle;
    mb_part *p = &M->part[which];
    if (!mb_part_init(M, p)) return -1;
    if (which + 1 > M->nparts) M->nparts = which + 1;
    const mb_lattice *LT = &M->lat;
    const int64_t B = M->B, bx = M->bx, by = M->by, nn[3] = {M->nx, M->ny, M->nz};
    const double h = M->h, *o = M->o;
    for (int64_t z = z0; z < z1; ++z) {
        M->row_part[z] = (uint8_t)which;
        for (int64_t y = 0; y < by; ++y)
            for (int64_t x = 0; x < bx; ++x) {
                double C[3] = {o[0] + ((double)(x * B) + 0.5 * (double)B) * h,
                               o[1] + ((double)(y * B) + 0.5 * (double)B) * h,
                               o[2] + ((double)(z * B) + 0.5 * (double)B) * h};
                double lo, hi, half = 0.5 * (double)B * h;
                if (LT->ax[0]) {  /* the cube around the block's box */
                    const int64_t ib[3] = {x, y, z};
                    half = 0.0;
                    for (int a = 0; a < 3; ++a) {
                        const int64_t k1 = (ib[a] + 1) * B < nn[a] ? (ib[a] + 1) * B : nn[a];
                        const double c0 = LT->ax[a][ib[a] * B], c1 = LT->ax[a][k1];
                        C[a] = 0.5 * (c0 + c1);
                        if (0.5 * (c1 - c0) > half) half = 0.5 * (c1 - c0);
                    }
                    half *= 1.0 + 1e-12;
                }
                const int64_t b = x + bx * (y + by * z);
                mb_interval(&M->fd, C, half, p->stamp, b, &p->local, &lo, &hi);
                M->flag[b] = lo <= M->T && hi >= M->T;
                p->stats[6] += M->flag[b];
                ++p->stats[5];
                M->blk_start[b] = p->pool_n;
                M->blk_n[b] = 0;
                if (M->pooled && M->flag[b]) {
                    if (!mb_grow((void **)&p->pool, &p->pool_cap, p->pool_n + p->local.n, sizeof(double *)))
                        return -1;
                    memcpy(p->pool + p->pool_n, p->local.e, (size_t)p->local.n * sizeof(double *));
                    if (M->balls) {
                        if (!mb_grow((void **)&p->packed, &p->packed_cap, 5 * (p->pool_n + p->local.n),
                                     sizeof(double)))
                            return -1;
                        for (int64_t j = 0; j < p->local.n; ++j) {
                            const double *e = p->local.e[j];
                            double *d = p->packed + 5 * (p->pool_n + j);
                            d[0] = e[9]; d[1] = e[10]; d[2] = e[11]; d[3] = e[25]; d[4] = e[16];
                        }
                    }
                    p->pool_n += p->local.n;
                    M->blk_n[b] = p->local.n;
                }
            }
    }
    return 0;
}

/* the block row at which to cut the slabs in two parts of about as many kept blocks (after
 * every row's interval test); 0 when there are fewer than two rows */
int64_t advgfx_mb_march_split(void *handle)
{
    const mb_march *M = handle;
    const int64_t row = M->bx * M->by;
    int64_t total = 0, run = 0;
    for (int64_t b = 0; b < row * M->bz; ++b) total += M->flag[b];
    for (int64_t z = 0; z + 1 < M->bz; ++z) {
        for (int64_t b = z * row; b < (z + 1) * row; ++b) run += M->flag[b];
        if (2 * run >= total) return z + 1;
    }
    return M->bz > 1 ? M->bz - 1 : 0;
}

/* The cells of slabs [l0, l1) (layers l0 .. l1) into part `which`'s mesh; l0 a multiple of the
 * block edge. Returns 0, or -1 when out of memory. */
int64_t advgfx_mb_march_slabs(void *handle, int64_t which, int64_t l0, int64_t l1)
{
    mb_march *M = handle;
    mb_part *p = &M->part[which];
    if (!mb_part_init(M, p)) return -1;
    if (which + 1 > M->nparts) M->nparts = which + 1;
    p->l0 = l0; p->l1 = l1;
    const mb_field fd = M->fd;
    const mb_lattice *LT = &M->lat;
    const double *o = M->o, h = M->h, T = M->T;
    const int64_t nx = M->nx, ny = M->ny, nz = M->nz, B = M->B, steps = M->steps, bx = M->bx, by = M->by;
    const int64_t px = nx + 1, py = ny + 1, P = px * py, nb = bx * by * M->bz;
    const int64_t *amb = M->amb, *count = M->count;
    const int8_t *table = M->table;
    const int pooled = M->pooled;
    mb_mesh *m = &p->m;
    int64_t *stats = p->stats, *stamp = p->stamp, *ids = p->ids;
    uint8_t *need = p->need, *ins = p->ins;
    mb_local local = p->local;
    double *val = p->val;
    double *lay[2] = {val, val + P};
    int64_t *vx[2] = {ids, ids + P}, *vy[2] = {ids + 2 * P, ids + 3 * P}, *vz = ids + 4 * P;
    for (int64_t i = 0; i < 5 * P; ++i) ids[i] = -1;
    for (int64_t l = l0; l <= l1 && l <= nz; ++l) {
        double *v = lay[l & 1];
        int64_t *cx = vx[l & 1], *cy = vy[l & 1];
        for (int64_t i = 0; i < P; ++i) cx[i] = cy[i] = -1;
        /* layer l: the points of the kept blocks only, each element added where it reaches */
        int64_t need_count = 0;
        for (int64_t i = 0; i < P; ++i) need[i] = 0;
        for (int64_t cz = l - 1; cz <= l; ++cz) {
            if (cz < 0 || cz >= nz || (cz == l && l >= 1 && cz / B == (l - 1) / B)) continue;
            const uint8_t *fl = M->flag + bx * by * (cz / B);
            for (int64_t y = 0; y < by; ++y)
                for (int64_t x = 0; x < bx; ++x) {
                    if (!fl[x + bx * y]) continue;
                    const int64_t i1 = (x + 1) * B < nx ? (x + 1) * B : nx;
                    const int64_t j1 = (y + 1) * B < ny ? (y + 1) * B : ny;
                    for (int64_t j = y * B; j <= j1; ++j)
                        for (int64_t i = x * B; i <= i1; ++i) need[px * j + i] = 1;
                }
        }
        for (int64_t i = 0; i < P; ++i) {
            need_count += need[i];
            v[i] = 0.0;
        }
        uint8_t *in = ins + (l & 1) * P;
        /* the first layer of a second part is the first's last too: counted once */
        if (!(l == l0 && which > 0)) stats[2] += need_count;
        if (need_count) mb_splat_layer(&fd, LT, l, px, py, need, v);
        for (int64_t i = 0; i < P; ++i) in[i] = v[i] > T;
        if (l == l0) continue;
        /* slab of cells between layers l - 1 (corners 0-3) and l (corners 4-7) */
        const int64_t cz = l - 1;
        const int lower = (l - 1) & 1, upper = l & 1;
        const double *v0 = lay[lower], *v1 = lay[upper];
        const uint8_t *in0 = ins + lower * P, *in1 = ins + upper * P;
        for (int64_t i = 0; i < P; ++i) vz[i] = -1;
        const uint8_t *fl = M->flag + bx * by * (cz / B);
        for (int64_t cj = 0; cj < ny; ++cj)
            for (int64_t ci = 0; ci < nx; ++ci) {
                if (!fl[bx * (cj / B) + ci / B]) { ci += B - 1 - ci % B; continue; }
                const int64_t p0 = ci + px * cj;
                const int config = in0[p0] | in0[p0 + 1] << 1 | in0[p0 + px] << 2 |
                                   in0[p0 + px + 1] << 3 | in1[p0] << 4 | in1[p0 + 1] << 5 |
                                   in1[p0 + px] << 6 | in1[p0 + px + 1] << 7;
                if (config == 0 || config == 255) continue;
                double f[8];
                for (int c = 0; c < 8; ++c)
                    f[c] = ((c >> 2) ? v1 : v0)[p0 + (c & 1) + px * ((c >> 1) & 1)];
                ++stats[7];
                int64_t joined = 0;
                const int64_t am = amb[config];
                for (int fi = 0; fi < 6; ++fi) {
                    if (!(am >> fi & 1)) continue;
                    const int k = fi / 2, s = fi % 2;
                    double off[3] = {0.5, 0.5, 0.5};
                    off[k] = (double)s;
                    double x[3] = {o[0] + ((double)ci + off[0]) * h,
                                   o[1] + ((double)cj + off[1]) * h,
                                   o[2] + ((double)cz + off[2]) * h};
                    if (LT->ax[0]) {
                        const int64_t c3[3] = {ci, cj, cz};
                        for (int a = 0; a < 3; ++a)
                            x[a] = a == k ? LT->ax[a][c3[a] + s]
                                          : 0.5 * (LT->ax[a][c3[a]] + LT->ax[a][c3[a] + 1]);
                    }
                    ++stats[3];
                    if (mb_eval(&fd, x, NULL, NULL) > T) joined |= 1 << fi;
                }
                const int64_t index = (int64_t)config * 64 + joined, nt = count[index];
                if (!mb_grow((void **)&m->tri, &m->capt, 3 * (m->nt + nt), sizeof(int64_t))) return -1;
                for (int64_t t = 0; t < nt; ++t)
                    for (int c = 0; c < 3; ++c) {
                        const int ed = table[(index * 12 + t) * 3 + c];
                        const int a = mb_edge_a[ed], k = mb_edge_k[ed], b = a | 1 << k;
                        const int64_t pi = (ci + (a & 1)) + px * (cj + ((a >> 1) & 1));
                        int64_t *slot = k == 2 ? vz + pi : (k == 0 ? vx : vy)[(a >> 2) ? upper : lower] + pi;
                        if (*slot < 0) {
                            if (!mb_grow((void **)&m->V, &m->capv, 3 * (m->nv + 1), sizeof(double)) ||
                                !mb_grow((void **)&m->N, &m->capn, 4 * (m->nv + 1), sizeof(double)))
                                return -1;
                            const int64_t lat[3] = {ci + (a & 1), cj + ((a >> 1) & 1), cz + ((a >> 2) & 1)};
                            double pa[3], e[3], G[3];
                            for (int q = 0; q < 3; ++q) {
                                pa[q] = mb_coord(LT, q, lat[q]);
                                e[q] = (q == k) ? mb_coord(LT, q, lat[q] + 1) - pa[q] : 0.0;
                            }
                            const double t0 = (T - f[a]) / (f[b] - f[a]);
                            double *V = m->V + 3 * m->nv, *N = m->N + 4 * m->nv, Fv;
                            int64_t spent;
                            if (steps > 0) {
                                double elo[3], ehi[3];
                                for (int q = 0; q < 3; ++q) {
                                    elo[q] = pa[q] + (e[q] < 0.0 ? e[q] : 0.0);
                                    ehi[q] = pa[q] + (e[q] > 0.0 ? e[q] : 0.0);
                                }
                                mb_local edge_local = local;
                                if (pooled) {
                                    const int64_t bb = ci / B + bx * (cj / B + by * (cz / B));
                                    const mb_part *owner = &M->part[M->row_part[cz / B]];
                                    edge_local.n = M->blk_n[bb];
                                    edge_local.e = owner->pool + M->blk_start[bb];
                                    edge_local.pk = M->balls ? owner->packed + 5 * M->blk_start[bb] : NULL;
                                } else {
                                    mb_gather(&fd, elo, ehi, stamp, nb + m->nv, &local);
                                    edge_local = local;
                                }
                                spent = mb_edge_root(&fd, &edge_local, pa, e, f[a] > T, T,
                                                     t0 < 0.0 ? 0.0 : (t0 > 1.0 ? 1.0 : t0),
                                                     steps, V, G, &Fv);
                            } else {
                                const double tt = t0 < 0.0 ? 0.0 : (t0 > 1.0 ? 1.0 : t0);
                                for (int q = 0; q < 3; ++q) V[q] = pa[q] + tt * e[q];
                                Fv = mb_eval(&fd, V, G, NULL);
                                spent = 1;
                            }
                            stats[4] += spent;
                            N[0] = Fv;
                            for (int q = 0; q < 3; ++q) N[q + 1] = G[q];
                            if (which > 0 && cz == l0 && k != 2 && !(a >> 2)) {
                                /* on the plane between the parts: maybe the first part's */
                                if (!mb_grow((void **)&p->bnd, &p->capbnd, 4 * (p->nbnd + 1), sizeof(int64_t)))
                                    return -1;
                                int64_t *r = p->bnd + 4 * p->nbnd++;
                                r[0] = m->nv; r[1] = k; r[2] = pi; r[3] = spent;
                            }
                            *slot = m->nv++;
                        }
                        m->tri[3 * m->nt + 3 * t + c] = *slot;
                    }
                m->nt += nt;
            }
    }
    p->local = local;
    return 0;
}

/* After every part: the second part's vertices on the plane between the parts that the first
 * part has too become the first's (their evaluations uncounted), the rest numbered after the
 * first's in their own order; stats = {V, F, lattice evaluations, face samples, root
 * evaluations, blocks tested, blocks kept, mixed cells} of the whole. Returns 0, or -1 when
 * out of memory. */
int64_t advgfx_mb_march_finish(void *handle, int64_t *stats)
{
    mb_march *M = handle;
    for (int a = 0; a < 8; ++a) {
        stats[a] = 0;
        for (int i = 0; i < M->nparts; ++i) stats[a] += M->part[i].stats[a];
    }
    M->nv = M->part[0].m.nv; M->nt = M->part[0].m.nt;
    if (M->nparts > 1) {
        mb_part *p0 = &M->part[0], *p1 = &M->part[1];
        const int64_t n1 = p1->m.nv, P = (M->nx + 1) * (M->ny + 1), top = p0->l1 & 1;
        M->remap = malloc((size_t)(n1 > 0 ? n1 : 1) * sizeof(int64_t));
        if (!M->remap) return -1;
        for (int64_t j = 0; j < n1; ++j) M->remap[j] = 0;
        /* the first part's vertices on its last layer's x and y edges */
        const int64_t *first[2] = {p0->ids + top * P, p0->ids + (2 + top) * P};
        for (int64_t r = 0; r < p1->nbnd; ++r) {
            const int64_t *b = p1->bnd + 4 * r, id0 = first[b[1]][b[2]];
            if (id0 >= 0) { M->remap[b[0]] = -1 - id0; stats[4] -= b[3]; }
        }
        int64_t next = M->nv;
        for (int64_t j = 0; j < n1; ++j)
            M->remap[j] = M->remap[j] < 0 ? -1 - M->remap[j] : next++;
        M->nv = next;
        M->nt += p1->m.nt;
    }
    stats[0] = M->nv; stats[1] = M->nt;
    return 0;
}

/* One-part marching (advgfx_mb_march_* over every row and slab): the mesh handle, or NULL when
 * out of memory; stats as advgfx_mb_march_finish's. (ABI 9) */
void *advgfx_mb_polygonize(const int64_t *ipar, const double *fpar, const double *el,
                           const int64_t *start, const int64_t *items, const double *gpar,
                           const int64_t *gi, const int64_t *amb, const int8_t *table,
                           const int64_t *count, const double *axes, int64_t *stats)
{
    for (int a = 0; a < 8; ++a) stats[a] = 0;
    mb_march *M = advgfx_mb_march_new(ipar, fpar, el, start, items, gpar, gi, amb, table, count, axes);
    if (!M || advgfx_mb_march_blocks(M, 0, 0, M->bz) || advgfx_mb_march_slabs(M, 0, 0, M->nz) ||
        advgfx_mb_march_finish(M, stats)) {
        mb_march_free(M);
        return NULL;
    }
    return M;
}

/* copy the mesh of a marching (advgfx_mb_polygonize, advgfx_mb_march_finish) into V (nv, 3),
 * FG (nv, 4: F and its gradient at each vertex), tri (nt, 3) and free it; any NULL output:
 * only free */
void advgfx_mb_take(void *handle, double *V, double *N, int64_t *tri)
{
    mb_march *M = handle;
    if (!M) return;
    const mb_mesh *m0 = &M->part[0].m, *m1 = &M->part[1].m;
    if (V && N && tri) {
        memcpy(V, m0->V, (size_t)(3 * m0->nv) * sizeof(double));
        memcpy(N, m0->N, (size_t)(4 * m0->nv) * sizeof(double));
        memcpy(tri, m0->tri, (size_t)(3 * m0->nt) * sizeof(int64_t));
        if (M->nparts > 1) {
            for (int64_t j = 0; j < m1->nv; ++j) {
                const int64_t d = M->remap[j];
                if (d < m0->nv) continue;  /* the first part's */
                memcpy(V + 3 * d, m1->V + 3 * j, 3 * sizeof(double));
                memcpy(N + 4 * d, m1->N + 4 * j, 4 * sizeof(double));
            }
            int64_t *t1 = tri + 3 * m0->nt;
            for (int64_t c = 0; c < 3 * m1->nt; ++c) t1[c] = M->remap[m1->tri[c]];
        }
    }
    mb_march_free(M);
}

/* ---- #16: critical points of the field near the threshold (ABI 9) -------------------------- */

/* d^2 f / dq^2 of forces.falloff, beside mb_force's f and df */
static inline double mb_force2(int64_t force, double q)
{
    if (force == 0) return 6.0 * (1.0 - q);
    if (force == 1) return 9.0 * exp(-3.0 * q) / (1.0 - 1e-6);
    if (force == 2) {
        const double rho = sqrt(q);
        return rho <= 1.0 / 3.0 ? 0.0 : 0.75 / (rho * rho * rho);
    }
    return 34.0 / 9.0 - 8.0 / 3.0 * q;
}

/* F at x, its gradient G and Hessian H (3 x 3, row-major): each element's s f(q) with
 * grad q = 2 b M^T d and Hess q = 2 b M^T D M (D: the axes outside the element's core) */
static double mb_eval_h(const mb_field *fd, const double *x, double *G, double *H)
{
    double F = 0.0;
    for (int a = 0; a < 3; ++a) G[a] = 0.0;
    for (int a = 0; a < 9; ++a) H[a] = 0.0;
    const int64_t ix = mb_cell(x[0], fd->org[0], fd->inv_bucket, fd->dims[0]);
    const int64_t iy = mb_cell(x[1], fd->org[1], fd->inv_bucket, fd->dims[1]);
    const int64_t iz = mb_cell(x[2], fd->org[2], fd->inv_bucket, fd->dims[2]);
    if (ix < 0 || iy < 0 || iz < 0) return F;
    const int64_t b = ix + fd->dims[0] * (iy + fd->dims[1] * iz);
    for (int64_t j = fd->start[b]; j < fd->start[b + 1]; ++j) {
        const double *e = fd->el + fd->items[j] * MB_STRIDE;
        const double dx[3] = {x[0] - e[9], x[1] - e[10], x[2] - e[11]};
        double f, df, gq[3], Hq[9], q;
        if (e[24] != 0.0) {
            q = (dx[0] * dx[0] + dx[1] * dx[1] + dx[2] * dx[2]) * e[25];
            if (!(q < fd->qsup)) continue;
            for (int a = 0; a < 3; ++a) gq[a] = 2.0 * e[25] * dx[a];
            for (int a = 0; a < 9; ++a) Hq[a] = (a % 4 == 0) ? 2.0 * e[25] : 0.0;
        } else {
            if (x[0] < e[18] || x[0] > e[21] || x[1] < e[19] || x[1] > e[22] ||
                x[2] < e[20] || x[2] > e[23]) continue;
            double d[3], m[3];
            for (int a = 0; a < 3; ++a) {
                const double pp = e[3 * a] * dx[0] + e[3 * a + 1] * dx[1] + e[3 * a + 2] * dx[2];
                const double ex = e[12 + a];
                d[a] = pp - (pp < -ex ? -ex : (pp > ex ? ex : pp));
                m[a] = (pp < -ex || pp > ex) ? 1.0 : 0.0;
            }
            q = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) * e[15];
            if (!(q < fd->qsup)) continue;
            for (int a = 0; a < 3; ++a)
                gq[a] = 2.0 * e[15] * (e[a] * d[0] + e[3 + a] * d[1] + e[6 + a] * d[2]);
            for (int r = 0; r < 3; ++r)
                for (int c = 0; c < 3; ++c) {
                    double acc = 0.0;
                    for (int k = 0; k < 3; ++k) acc += m[k] * e[3 * k + r] * e[3 * k + c];
                    Hq[3 * r + c] = 2.0 * e[15] * acc;
                }
        }
        mb_force(fd->force, q, &f, &df);
        const double d2 = mb_force2(fd->force, q), sg = e[16];
        F += sg * f;
        for (int a = 0; a < 3; ++a) G[a] += sg * df * gq[a];
        for (int r = 0; r < 3; ++r)
            for (int c = 0; c < 3; ++c)
                H[3 * r + c] += sg * (d2 * gq[r] * gq[c] + df * Hq[3 * r + c]);
    }
    return F;
}

/* the largest |eigenvalue| of a symmetric 3 x 3 matrix (closed form, Smith 1961) */
static double mb_sym3_maxabs(const double *H)
{
    const double p1 = H[1] * H[1] + H[2] * H[2] + H[5] * H[5];
    if (p1 == 0.0) {
        double m = fabs(H[0]);
        if (fabs(H[4]) > m) m = fabs(H[4]);
        if (fabs(H[8]) > m) m = fabs(H[8]);
        return m;
    }
    const double q = (H[0] + H[4] + H[8]) / 3.0;
    const double a = H[0] - q, b = H[4] - q, c = H[8] - q;
    const double p = sqrt((a * a + b * b + c * c + 2.0 * p1) / 6.0);
    const double B[9] = {a / p, H[1] / p, H[2] / p, H[3] / p, b / p, H[5] / p, H[6] / p, H[7] / p, c / p};
    double r = 0.5 * (B[0] * (B[4] * B[8] - B[5] * B[7]) - B[1] * (B[3] * B[8] - B[5] * B[6]) +
                      B[2] * (B[3] * B[7] - B[4] * B[6]));
    r = r < -1.0 ? -1.0 : (r > 1.0 ? 1.0 : r);
    const double phi = acos(r) / 3.0;
    const double l1 = q + 2.0 * p * cos(phi), l3 = q + 2.0 * p * cos(phi + 2.0943951023931957);
    return fabs(l1) > fabs(l3) ? fabs(l1) : fabs(l3);
}

/* Newton's method on grad F = 0 from each seed (critical.critical_points in C, with the
 * analytic Hessian): a step -H^-1 grad F capped at par[3], the seed given up where H is
 * singular or where sqrt(2 |F - T| / max |H_ij|) leaves band[it] cells (par[4..6]: after the
 * first, second and later steps), done after a step below 1e-9 par[2]; par = {T, h, scale,
 * cap, band0, band1, band2}, iterations. out (n, 5): the point, F - T there and the largest
 * |eigenvalue| of its Hessian, or NaN rows for seeds that found none; stats = {found,
 * evaluations}. */
void advgfx_mb_critical(const int64_t *ipar, const double *fpar, const double *el,
                        const int64_t *start, const int64_t *items, int64_t n, const double *seeds,
                        const double *par, int64_t iterations, double *out, int64_t *stats)
{
    const mb_field fd = mb_make(ipar, fpar, el, start, items);
    const double T = par[0], h = par[1], scale = par[2], cap = par[3];
    stats[0] = stats[1] = 0;
    for (int64_t i = 0; i < n; ++i) {
        double x[3] = {seeds[3 * i], seeds[3 * i + 1], seeds[3 * i + 2]}, G[3], H[9];
        double *o = out + 5 * i;
        for (int a = 0; a < 5; ++a) o[a] = NAN;
        for (int64_t it = 0; it < iterations; ++it) {
            const double F = mb_eval_h(&fd, x, G, H);
            ++stats[1];
            if (F == 0.0) break;  /* outside every support */
            const double A[9] = {H[4] * H[8] - H[5] * H[7], H[2] * H[7] - H[1] * H[8], H[1] * H[5] - H[2] * H[4],
                                 H[5] * H[6] - H[3] * H[8], H[0] * H[8] - H[2] * H[6], H[2] * H[3] - H[0] * H[5],
                                 H[3] * H[7] - H[4] * H[6], H[1] * H[6] - H[0] * H[7], H[0] * H[4] - H[1] * H[3]};
            const double det = H[0] * A[0] + H[1] * A[3] + H[2] * A[6];
            double curv = 0.0;
            for (int a = 0; a < 9; ++a) if (fabs(H[a]) > curv) curv = fabs(H[a]);
            if (!(fabs(det) > 1e-12 * curv * curv * curv)) break;
            const double width = sqrt(2.0 * fabs(F - T) / curv);
            if (!(width < par[4 + (it < 2 ? it : 2)] * h)) break;
            double step[3], len = 0.0;
            for (int a = 0; a < 3; ++a) {
                step[a] = -(A[3 * a] * G[0] + A[3 * a + 1] * G[1] + A[3 * a + 2] * G[2]) / det;
                len += step[a] * step[a];
            }
            len = sqrt(len);
            if (len <= 1e-9 * scale) {  /* the last step taken: Newton's error is its square */
                o[0] = x[0] + step[0]; o[1] = x[1] + step[1]; o[2] = x[2] + step[2];
                o[3] = F - T;
                o[4] = mb_sym3_maxabs(H);
                ++stats[0];
                break;
            }
            const double sc = len > cap ? cap / len : 1.0;
            for (int a = 0; a < 3; ++a) x[a] += sc * step[a];
        }
    }
}

/* The root of F - T along the gradient line from x (r = F(x) - T != 0 and G its gradient, not
 * 0): a bracket at 2 |r| / |G| (capped at reach), then at reach, and inside it safeguarded
 * Newton (NR's rtsafe) to a step below rtol t. Returns t (the distance along the line, its unit
 * direction into d), or -1 without a bracket within reach. */
static double mb_line_root(const mb_field *fd, const mb_local *L, const double *x, double r,
                           const double *G0, double T, double reach, double rtol, int64_t iters,
                           double *d, int64_t *spent)
{
    double G[3], q[3];
    const double g = sqrt(G0[0] * G0[0] + G0[1] * G0[1] + G0[2] * G0[2]), s = r > 0 ? 1.0 : -1.0;
    for (int a = 0; a < 3; ++a) d[a] = -(s / g) * G0[a];
    const double t1 = fabs(r) / g;
    double lo = 0.0, hi = -1.0;
    const double trials[2] = {2.0 * t1 < reach ? 2.0 * t1 : reach, reach};
    for (int tr = 0; tr < 2 && hi < 0.0; ++tr) {
        for (int a = 0; a < 3; ++a) q[a] = x[a] + trials[tr] * d[a];
        const double uq = s * (mb_eval_local(fd, L, q, NULL, NULL) - T);
        ++*spent;
        if (uq <= 0) hi = trials[tr];
        else lo = trials[tr];
        if (trials[tr] == reach) break;  /* the second trial would be the same point */
    }
    if (hi < 0.0) return -1.0;
    double a0 = lo, b0 = hi, t = t1;
    if (!(t > a0 && t < b0)) t = 0.5 * (a0 + b0);
    for (int64_t it = 0; it < iters; ++it) {
        for (int a = 0; a < 3; ++a) q[a] = x[a] + t * d[a];
        const double u = s * (mb_eval_local(fd, L, q, G, NULL) - T);
        ++*spent;
        const double du = s * (G[0] * d[0] + G[1] * d[1] + G[2] * d[2]);
        if (u > 0) a0 = t;
        if (u <= 0) b0 = t;
        double tn = t - u / du;
        if (u == 0) tn = t;
        else if (!(tn >= a0 && tn <= b0)) tn = 0.5 * (a0 + b0);
        const double step = fabs(tn - t);
        t = tn;
        const double scale = t > reach * 1e-6 ? t : reach * 1e-6;
        if (step <= rtol * scale || u == 0) break;
    }
    return t < 0.0 ? 0.0 : (t > reach ? reach : t);
}

/* distance._project for one point p: its distance from F = T, *est (the figure the mean takes)
 * and *up (an upper bound: the maximum takes it), at most reach; returns 1 when no root was
 * found within reach (both are reach then); rG: {F - T, gradient} at p when already known. In order:
 * - delta > 0: the first-order estimate t1 = |F - T| / |grad F|, accepted when F has crossed T
 *   at (1 + delta) t1 <= reach / 10 along the gradient line (one evaluation: *up =
 *   (1 + delta) t1); a point farther off may have the surface nearer in another direction;
 * - mb_line_root along the gradient line;
 * - no root on that line within reach (the field flattens along it, near a saddle): a polyline
 *   along the gradient curve, steps of t1 clamped to [reach / 32, reach / 8], until F crosses T;
 *   the root bisected on the last step (6 halvings, the upper end kept);
 * - after either of those two (the surface point y found is not the nearest one when the
 *   gradient turns): up to 4 foot-point steps (p projected onto the tangent plane at y, that
 *   point's line root the next y) while they bring y nearer; the distance to y, a point of the
 *   surface, bounds the distance. */
static int mb_sample(const mb_field *fd, const mb_local *L, const double *p, double T, double reach,
                     double delta, double rtol, int64_t iters, const double *rG, double *est,
                     double *up, int64_t *spent)
{
    double G[3], d[3], q[3], y[3], r;
    if (rG) {  /* F - T and the gradient at p, already evaluated */
        r = rG[0]; G[0] = rG[1]; G[1] = rG[2]; G[2] = rG[3];
    } else {
        r = mb_eval_local(fd, L, p, G, NULL) - T;
        ++*spent;
    }
    *est = *up = reach;
    if (r == 0.0) { *est = *up = 0.0; return 0; }
    double g = sqrt(G[0] * G[0] + G[1] * G[1] + G[2] * G[2]);
    if (g == 0.0) return 1;
    const double s = r > 0 ? 1.0 : -1.0;
    const double t1 = fabs(r) / g;
    if (delta > 0.0 && (1.0 + delta) * t1 <= 0.1 * reach) {  /* far points: the full search */
        for (int a = 0; a < 3; ++a) q[a] = p[a] - (s / g) * (1.0 + delta) * t1 * G[a];
        ++*spent;
        if (s * (mb_eval_local(fd, L, q, NULL, NULL) - T) <= 0) {
            *est = t1; *up = (1.0 + delta) * t1;
            return 0;
        }
    }
    double best = mb_line_root(fd, L, p, r, G, T, reach, rtol, iters, d, spent);
    if (best >= 0.0) {
        for (int a = 0; a < 3; ++a) y[a] = p[a] + best * d[a];
    } else {  /* the polyline along the gradient curve */
        double x[3] = {p[0], p[1], p[2]}, path = 0.0, tk = t1;
        for (int a = 0; a < 3; ++a) d[a] = -(s / g) * G[a];
        while (best < 0.0 && path < reach * (1.0 - 1e-12)) {
            double step = tk < reach / 32.0 ? reach / 32.0 : (tk > reach / 8.0 ? reach / 8.0 : tk);
            if (step > reach - path) step = reach - path;
            for (int a = 0; a < 3; ++a) q[a] = x[a] + step * d[a];
            const double rn = mb_eval_local(fd, L, q, G, NULL) - T;
            ++*spent;
            if (s * rn <= 0) {
                double a0 = 0.0, b0 = step;
                for (int k = 0; k < 6; ++k) {
                    const double m = 0.5 * (a0 + b0);
                    double z[3];
                    for (int a = 0; a < 3; ++a) z[a] = x[a] + m * d[a];
                    ++*spent;
                    if (s * (mb_eval_local(fd, L, z, NULL, NULL) - T) <= 0) b0 = m;
                    else a0 = m;
                }
                for (int a = 0; a < 3; ++a) y[a] = x[a] + b0 * d[a];
                best = path + b0;
                break;
            }
            for (int a = 0; a < 3; ++a) x[a] = q[a];
            path += step;
            g = sqrt(G[0] * G[0] + G[1] * G[1] + G[2] * G[2]);
            if (g == 0.0) break;
            for (int a = 0; a < 3; ++a) d[a] = -(s / g) * G[a];
            tk = fabs(rn) / g;
        }
        if (best < 0.0) return 1;
        double e2 = 0.0;  /* the straight distance to the surface point is shorter than the path */
        for (int a = 0; a < 3; ++a) e2 += (y[a] - p[a]) * (y[a] - p[a]);
        best = sqrt(e2);
    }
    for (int it = 0; it < 4; ++it) {  /* foot-point steps */
        double Gy[3], w = 0.0, off = 0.0;
        const double ry = mb_eval_local(fd, L, y, Gy, NULL) - T;
        ++*spent;
        const double gy = sqrt(Gy[0] * Gy[0] + Gy[1] * Gy[1] + Gy[2] * Gy[2]);
        if (gy == 0.0) break;
        for (int a = 0; a < 3; ++a) w += (p[a] - y[a]) * Gy[a] / gy;
        for (int a = 0; a < 3; ++a) {
            q[a] = p[a] - w * Gy[a] / gy;
            off += (q[a] - y[a]) * (q[a] - y[a]);
        }
        if (sqrt(off) <= 1e-3 * best) break;  /* p is (nearly) on y's normal: y is the foot */
        double Gq[3], dq[3];
        const double rq = mb_eval_local(fd, L, q, Gq, NULL) - T;
        ++*spent;
        double z[3];
        if (rq == 0.0) {
            for (int a = 0; a < 3; ++a) z[a] = q[a];
        } else {
            if (Gq[0] == 0.0 && Gq[1] == 0.0 && Gq[2] == 0.0) break;
            const double tq = mb_line_root(fd, L, q, rq, Gq, T, reach, rtol, iters, dq, spent);
            if (tq < 0.0) break;
            for (int a = 0; a < 3; ++a) z[a] = q[a] + tq * dq[a];
        }
        double dz = 0.0;
        for (int a = 0; a < 3; ++a) dz += (z[a] - p[a]) * (z[a] - p[a]);
        dz = sqrt(dz);
        (void)ry;
        if (!(dz < best * (1.0 - 1e-3))) break;
        best = dz;
        for (int a = 0; a < 3; ++a) y[a] = z[a];
    }
    *est = *up = best;
    return 0;
}

/* distance._project per point (no first-order shortcut): dist[i] (mb_sample's *up);
 * stats = {unbracketed, evaluations} */
void advgfx_mb_project(const int64_t *ipar, const double *fpar, const double *el, const int64_t *start,
                       const int64_t *items, int64_t n, const double *P, double T, double reach,
                       double rtol, int64_t iters, double *dist, int64_t *stats)
{
    const mb_field fd = mb_make(ipar, fpar, el, start, items);
    mb_local all = {-1, NULL};
    stats[0] = 0; stats[1] = 0;
    for (int64_t i = 0; i < n; ++i) {
        double est;
        stats[0] += mb_sample(&fd, &all, P + 3 * i, T, reach, 0.0, rtol, iters, NULL, &est,
                              dist + i, stats + 1);
    }
}

/* sample j of advgfx_mb_mesh_distance_n's enumeration (triangle i's centroid, k = 0, and its
 * a < b edges' midpoints, k = 1..3; or edge i - nt's midpoint) into p and the distance to the
 * face's nearest vertex into *bound; 0 when it is no sample (an edge with a > b) */
static int mb_face_sample(const double *V, int64_t nt, const int64_t *tri, const int64_t *edges,
                          int64_t i, int k, double *p, double *bound)
{
    const int is_edge = i >= nt;
    const int64_t *ids = is_edge ? edges + 2 * (i - nt) : tri + 3 * i;
    *bound = INFINITY;
    if (k == 0) {
        for (int a = 0; a < 3; ++a)
            p[a] = (V[3 * ids[0] + a] + V[3 * ids[1] + a] + V[3 * ids[2] + a]) / 3.0;
        double near = INFINITY;  /* the nearest corner's: one root (sqrt is monotone) */
        for (int c = 0; c < 3; ++c) {
            double r2 = 0.0;
            for (int a = 0; a < 3; ++a) r2 += (p[a] - V[3 * ids[c] + a]) * (p[a] - V[3 * ids[c] + a]);
            if (r2 < near) near = r2;
        }
        *bound = sqrt(near);
        return 1;
    }
    const int64_t u = is_edge ? ids[0] : ids[k - 1], w = is_edge ? ids[1] : ids[k % 3];
    if (!is_edge && u > w) return 0;
    double r2 = 0.0;
    for (int a = 0; a < 3; ++a) {
        p[a] = 0.5 * (V[3 * u + a] + V[3 * w + a]);
        r2 += (V[3 * u + a] - V[3 * w + a]) * (V[3 * u + a] - V[3 * w + a]);
    }
    *bound = 0.5 * sqrt(r2);
    return 1;
}

/* The second-order estimates of the samples' distances from the surface, from the unit normals
 * N at the vertices (on the surface), into e2[4 i + k] (triangle i's centroid, k = 0, and its
 * a < b edges' midpoints, k = 1..3) and e2[4 nt + j] (edge j's midpoint). Along a chord u-w,
 * (w - u).(Nw - Nu) ~ e'He for the surface's second fundamental form H (a circle of radius R:
 * L^2 / R), and a quadratic patch interpolated linearly is off by sum_{i<j} l_i l_j e_ij'H e_ij
 * / 2 at barycentric l: a midpoint by e'He / 8, a centroid by |sum over its edges| / 18. -1
 * where the normals of two of the sample's vertices are more than ~26 degrees apart (cos < 0.9):
 * there the quadratic model is not trusted. Returns the largest estimate. */
static double mb_normal_estimates(const double *V, const double *N, int64_t nt, const int64_t *tri,
                                  int64_t ne, const int64_t *edges, double *e2)
{
    double top = 0.0;
    for (int64_t i = 0; i < nt + ne; ++i) {
        const int is_edge = i >= nt;
        const int64_t *ids = is_edge ? edges + 2 * (i - nt) : tri + 3 * i;
        const int m = is_edge ? 1 : 3;
        double bulge[3], sum = 0.0;
        int agree = 1;
        for (int k = 0; k < m; ++k) {
            const int64_t u = ids[k], w = ids[is_edge ? 1 : (k + 1) % 3];
            double b = 0.0, c = 0.0;
            for (int a = 0; a < 3; ++a) {
                b += (V[3 * w + a] - V[3 * u + a]) * (N[3 * w + a] - N[3 * u + a]);
                c += N[3 * u + a] * N[3 * w + a];
            }
            bulge[k] = c >= 0.9 ? fabs(b) / 8.0 : -1.0;
            agree &= c >= 0.9;
            sum += b;
        }
        double *out = is_edge ? e2 + 4 * nt + (i - nt) : e2 + 4 * i;
        if (is_edge) { out[0] = bulge[0]; if (bulge[0] > top) top = bulge[0]; continue; }
        out[0] = agree ? fabs(sum) / 18.0 : -1.0;
        for (int k = 0; k < 3; ++k) out[k + 1] = bulge[k];
        for (int k = 0; k < 4; ++k) if (out[k] > top) top = out[k];
    }
    return top;
}

#define MB_E2_MARGIN 2.0  /* a normal estimate this far below the maximum leaves it unmeasured */

/* distance.mesh_distance's default samples in one pass: each triangle's centroid, and each
 * edge's midpoint (edges (ne, 2), or NULL: the a < b half-edges of the triangles, a closed
 * consistently oriented mesh's edges), measured by mb_sample. on_surface: the vertices lie on F = T (to
 * rounding), so the distance to the nearest vertex of the face also bounds a sample's (a
 * centroid's: to its nearest corner, a midpoint's: half its edge). out = {max of the upper
 * bounds, sum of the estimates}; stats = {samples, unbracketed, evaluations, first-order,
 * second-order}; out[0] = -1: out of memory.
 *
 * With on_surface and delta > 0, a sample whose vertex bound is at most the running maximum M
 * of the upper bounds cannot raise the maximum (its own upper bound is at most that bound): it
 * takes its first-order distance t1 for the mean when t1 is within the first-order range
 * (reach / 10), capped by the bound, without mb_sample's check (1 evaluation). With the
 * vertices' unit normals N (nv, 3; NULL: none), a sample whose normals agree
 * (mb_normal_estimates) and whose second-order estimate e2 is at most M / MB_E2_MARGIN, or
 * whose vertex bound is at most M, adds e2 (capped by the bound) to the mean without evaluating
 * the field. Those samples are the ones the quadratic model holds for, where e2 is within a few
 * per cent of the measured distance (the largest errors: where the normals turn, which are
 * always measured); to make M its final value early, the samples whose normals disagree or
 * whose e2 is at least half the largest are measured first. Every other sample gets the full
 * bracketed search, which starts from the evaluation already made. */
void advgfx_mb_mesh_distance_n(const int64_t *ipar, const double *fpar, const double *el,
                               const int64_t *start, const int64_t *items, const double *V,
                               const double *N, int64_t nt, const int64_t *tri, int64_t ne,
                               const int64_t *edges, const double *par, int64_t iters,
                               int64_t on_surface, double *out, int64_t *stats)
{
    const mb_field fd = mb_make(ipar, fpar, el, start, items);
    const double T = par[0], reach = par[1], delta = par[2], rtol = par[3];
    mb_local all = {-1, NULL};  /* each point's own bucket: a list per face measured no faster */
    double mx = 0.0, sum = 0.0, top = 0.0, *e2 = NULL;
    const int skip = on_surface && delta > 0.0;
    if (!edges) ne = 0;
    for (int a = 0; a < 5; ++a) stats[a] = 0;
    if (skip && N) {
        e2 = malloc((size_t)(4 * nt + ne) * sizeof(double));
        if (!e2) { out[0] = -1.0; return; }
        top = mb_normal_estimates(V, N, nt, tri, ne, edges, e2);
    }
    for (int pass = e2 ? 0 : 1; pass < 2; ++pass)
    for (int64_t i = 0; i < nt + ne; ++i)
        for (int k = i >= nt ? 1 : 0; k < (i >= nt ? 2 : (edges ? 1 : 4)); ++k) {
            const double e = e2 ? e2[i < nt ? 4 * i + k : 4 * nt + (i - nt)] : -1.0;
            const int first = e2 && (e < 0.0 || e >= 0.5 * top);
            if (pass == 0 ? !first : first) continue;  /* each sample in one pass */
            double p[3], bound, est, up, rG[4];
            if (!mb_face_sample(V, nt, tri, edges, i, k, p, &bound)) continue;
            ++stats[0];
            if (skip && e >= 0.0 && (MB_E2_MARGIN * e <= mx || bound <= mx)) {
                sum += e < bound ? e : bound;  /* the quadratic model: no evaluation */
                ++stats[4];
                continue;
            }
            if (skip && bound <= mx) {
                rG[0] = mb_eval(&fd, p, rG + 1, NULL) - T;
                ++stats[2];
                const double g = sqrt(rG[1] * rG[1] + rG[2] * rG[2] + rG[3] * rG[3]);
                const double t1 = rG[0] == 0.0 ? 0.0 : (g > 0.0 ? fabs(rG[0]) / g : INFINITY);
                if ((1.0 + delta) * t1 <= 0.1 * reach) {  /* cannot raise the maximum */
                    sum += t1 < bound ? t1 : bound;
                    ++stats[3];
                    continue;
                }
            }
            const int64_t before = stats[2] - (skip && bound <= mx);  /* rG's evaluation */
            const int miss = mb_sample(&fd, &all, p, T, reach, delta, rtol, iters,
                                       skip && bound <= mx ? rG : NULL, &est, &up, stats + 2);
            stats[3] += !miss && stats[2] - before == 2 && delta > 0.0;
            stats[1] += miss;
            if (on_surface) {
                if (up > bound) up = bound;
                if (est > bound) est = bound;
            }
            if (up > mx) mx = up;
            sum += est;
        }
    free(e2);
    out[0] = mx; out[1] = sum;
}

/* ---- implicit/flips.flip_creased_edges in C, step by step the same rounds ---- */

/* open-addressing map of int64 keys (>= 0) to int64 values; cap a power of two */
typedef struct { int64_t cap, *key, *val; } mb_map;

static int mb_map_init(mb_map *m, int64_t count)
{
    m->cap = 16;
    while (m->cap < 2 * count) m->cap <<= 1;
    m->key = malloc((size_t)m->cap * sizeof(int64_t));
    m->val = malloc((size_t)m->cap * sizeof(int64_t));
    if (!m->key || !m->val) return 0;
    for (int64_t i = 0; i < m->cap; ++i) m->key[i] = -1;
    return 1;
}

static void mb_map_free(mb_map *m) { free(m->key); free(m->val); m->key = m->val = NULL; }

static int64_t mb_map_slot(const mb_map *m, int64_t key)
{
    int64_t i = (int64_t)(((uint64_t)key * 0x9E3779B97F4A7C15ull) >> 11) & (m->cap - 1);
    while (m->key[i] >= 0 && m->key[i] != key) i = (i + 1) & (m->cap - 1);
    return i;
}

/* insert key -> val unless present (the first value stays); returns 0 when it was present */
static int mb_map_put(mb_map *m, int64_t key, int64_t val)
{
    const int64_t i = mb_map_slot(m, key);
    if (m->key[i] >= 0) return 0;
    m->key[i] = key; m->val[i] = val;
    return 1;
}

static int64_t mb_map_get(const mb_map *m, int64_t key)
{
    const int64_t i = mb_map_slot(m, key);
    return m->key[i] >= 0 ? m->val[i] : -1;
}

static double mb_ndot(const double *N, int64_t i, int64_t j)
{
    return N[3 * i] * N[3 * j] + N[3 * i + 1] * N[3 * j + 1] + N[3 * i + 2] * N[3 * j + 2];
}

/* flips._cross_dot for one triangle: dot(cross(B - A, C - A), Nsum) into *d, |cross| into *s */
static void mb_cross_dot(const double *A, const double *B, const double *C, const double *Ns,
                         double *d, double *s)
{
    const double u[3] = {B[0] - A[0], B[1] - A[1], B[2] - A[2]};
    const double v[3] = {C[0] - A[0], C[1] - A[1], C[2] - A[2]};
    const double c[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
    *d = c[0] * Ns[0] + c[1] * Ns[1] + c[2] * Ns[2];
    *s = sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
}

static double mb_first_order(const mb_field *fd, const double *p, double T)
{
    double G[3];
    const double r = fabs(mb_eval(fd, p, G, NULL) - T);
    const double g = sqrt(G[0] * G[0] + G[1] * G[1] + G[2] * G[2]);
    return r == 0.0 ? 0.0 : r / g;
}

typedef struct { double gain; int64_t index; } mb_rank_item;

static int mb_rank_cmp(const void *pa, const void *pb)
{
    const mb_rank_item *a = pa, *b = pb;
    if (a->gain != b->gain) return a->gain > b->gain ? -1 : 1;  /* larger improvement first */
    return (a->index > b->index) - (a->index < b->index);
}

/* flips.flip_creased_edges on the triangles tri (nt, 3) in place, vertices V and unit normals
 * N (nv, 3); par = {T, min_dot, gain}; stats = {flips, evaluations, -1: out of memory}. */
void advgfx_mb_flip_creases(const int64_t *ipar, const double *fpar, const double *el,
                            const int64_t *start, const int64_t *items, const double *V,
                            const double *N, int64_t nv, int64_t nt, int64_t *tri,
                            const double *par, int64_t rounds, int64_t *stats)
{
    const mb_field fd = mb_make(ipar, fpar, el, start, items);
    const double T = par[0], min_dot = par[1], gain = par[2];
    stats[0] = stats[1] = stats[2] = 0;
    /* the candidate triangles (an edge whose end normals are more than acos(min_dot) apart):
     * the normals stay, so only a flipped triangle can change, and a flip only changes
     * candidates: each round's candidates are the last round's that still are, in order */
    int64_t *ct = malloc((size_t)(nt > 0 ? nt : 1) * sizeof(int64_t)), nct = 0;
    if (!ct) { stats[2] = -1; return; }
    for (int64_t round = 0; round < rounds; ++round) {
        int64_t *cj = NULL, *ctw = NULL, *best = NULL, *q = NULL;
        double *imp = NULL;
        mb_rank_item *order = NULL;
        unsigned char *mark = NULL;
        mb_map he = {0, NULL, NULL}, ex = {0, NULL, NULL}, nw = {0, NULL, NULL};
        int64_t nc = 0, done = 0, last = nct;
        nct = 0;
        for (int64_t r = 0; r < (round ? last : nt); ++r) {
            const int64_t t = round ? ct[r] : r, *f = tri + 3 * t;
            if (mb_ndot(N, f[0], f[1]) < min_dot || mb_ndot(N, f[1], f[2]) < min_dot ||
                mb_ndot(N, f[2], f[0]) < min_dot) ct[nct++] = t;
        }
        if (!nct) break;
        /* the candidate triangles' half-edges: local j = 3 * (index in ct) + k */
        if (!mb_map_init(&he, 3 * nct)) goto oom;
#define MB_A(j) tri[3 * ct[(j) / 3] + (j) % 3]
#define MB_B(j) tri[3 * ct[(j) / 3] + ((j) % 3 + 1) % 3]
#define MB_O(j) tri[3 * ct[(j) / 3] + ((j) % 3 + 2) % 3]
        for (int64_t j = 0; j < 3 * nct; ++j) mb_map_put(&he, MB_A(j) * nv + MB_B(j), j);
        cj = malloc((size_t)(3 * nct) * sizeof(int64_t));
        ctw = malloc((size_t)(3 * nct) * sizeof(int64_t));
        mark = calloc((size_t)nv, 1);
        if (!cj || !ctw || !mark) goto oom;
        for (int64_t j = 0; j < 3 * nct; ++j) {
            const int64_t a = MB_A(j), b = MB_B(j);
            if (!(a < b) || !(mb_ndot(N, a, b) < min_dot)) continue;
            const int64_t j2 = mb_map_get(&he, b * nv + a);
            if (j2 < 0) continue;
            cj[nc] = j; ctw[nc] = j2; ++nc;
            mark[MB_O(j)] = 1;
        }
        /* the half-edges leaving a candidate's x: whether x - y is an edge already */
        int64_t nmark = 0;
        for (int64_t c = 0; c < 3 * nt; ++c) nmark += mark[tri[c]];
        if (!mb_map_init(&ex, nmark)) goto oom;
        for (int64_t c = 0; c < 3 * nt; ++c)
            if (mark[tri[c]]) mb_map_put(&ex, tri[c] * nv + tri[c - c % 3 + (c % 3 + 1) % 3], c);
        imp = malloc((size_t)(nc > 0 ? nc : 1) * sizeof(double));
        q = malloc((size_t)(nc > 0 ? nc : 1) * 6 * sizeof(int64_t));
        if (!imp || !q) goto oom;
        int64_t m = 0;  /* the candidates that pass, in order: u, w, x, y, t1, t2 */
        for (int64_t i = 0; i < nc; ++i) {
            const int64_t j = cj[i], j2 = ctw[i];
            const int64_t u = MB_A(j), w = MB_B(j), x = MB_O(j), y = MB_O(j2);
            if (x == y || mb_map_get(&ex, x * nv + y) >= 0) continue;
            const double *Vu = V + 3 * u, *Vw = V + 3 * w, *Vx = V + 3 * x, *Vy = V + 3 * y;
            double Ns[3], d1, s1, d2, s2, e[3];
            for (int a = 0; a < 3; ++a) Ns[a] = N[3 * u + a] + N[3 * y + a] + N[3 * x + a];
            mb_cross_dot(Vu, Vy, Vx, Ns, &d1, &s1);
            for (int a = 0; a < 3; ++a) Ns[a] = N[3 * y + a] + N[3 * w + a] + N[3 * x + a];
            mb_cross_dot(Vy, Vw, Vx, Ns, &d2, &s2);
            for (int a = 0; a < 3; ++a) e[a] = Vu[a] - Vw[a];
            const double len = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]), scale = len * len;
            if (!(d1 > 0 && d2 > 0 && s1 > 1e-6 * scale && s2 > 1e-6 * scale)) continue;
            double P[6][3], d[6];
            for (int a = 0; a < 3; ++a) {
                P[0][a] = 0.5 * (Vu[a] + Vw[a]);
                P[1][a] = (Vu[a] + Vw[a] + Vx[a]) / 3;
                P[2][a] = (Vw[a] + Vu[a] + Vy[a]) / 3;
                P[3][a] = 0.5 * (Vx[a] + Vy[a]);
                P[4][a] = (Vu[a] + Vy[a] + Vx[a]) / 3;
                P[5][a] = (Vy[a] + Vw[a] + Vx[a]) / 3;
            }
            for (int r = 0; r < 6; ++r) d[r] = mb_first_order(&fd, P[r], T);
            stats[1] += 6;
            const double old = fmax(fmax(d[0], d[1]), d[2]), nwd = fmax(fmax(d[3], d[4]), d[5]);
            if (!(nwd < gain * old)) continue;
            imp[m] = old - nwd;
            int64_t *r6 = q + 6 * m;
            r6[0] = u; r6[1] = w; r6[2] = x; r6[3] = y; r6[4] = ct[j / 3]; r6[5] = ct[j2 / 3];
            ++m;
        }
#undef MB_A
#undef MB_B
#undef MB_O
        if (!m) { done = 1; goto next; }
        /* one flip per triangle, the largest improvement first (ties: the first candidate) */
        order = malloc((size_t)m * sizeof(mb_rank_item));
        best = malloc((size_t)nt * sizeof(int64_t));
        if (!order || !best || !mb_map_init(&nw, m)) goto oom;
        for (int64_t i = 0; i < m; ++i) { order[i].gain = imp[i]; order[i].index = i; }
        qsort(order, (size_t)m, sizeof(mb_rank_item), mb_rank_cmp);
        for (int64_t i = 0; i < m; ++i) best[q[6 * i + 4]] = best[q[6 * i + 5]] = m;
        for (int64_t r = 0; r < m; ++r) {  /* rank r: order[r].index */
            const int64_t *r6 = q + 6 * order[r].index;
            if (best[r6[4]] > r) best[r6[4]] = r;
            if (best[r6[5]] > r) best[r6[5]] = r;
        }
        int64_t flips = 0;
        for (int64_t r = 0; r < m; ++r) {  /* winners by rank; a new edge taken once */
            int64_t *r6 = q + 6 * order[r].index;
            if (best[r6[4]] != r || best[r6[5]] != r) continue;
            const int64_t lo = r6[2] < r6[3] ? r6[2] : r6[3], hi = r6[2] < r6[3] ? r6[3] : r6[2];
            if (!mb_map_put(&nw, lo * nv + hi, r)) continue;
            r6[4] = -1 - r6[4];  /* a winner: applied below */
            ++flips;
        }
        for (int64_t i = 0; i < m; ++i) {
            const int64_t *r6 = q + 6 * i;
            if (r6[4] >= 0) continue;
            int64_t *t1 = tri + 3 * (-1 - r6[4]), *t2 = tri + 3 * r6[5];
            t1[0] = r6[0]; t1[1] = r6[3]; t1[2] = r6[2];
            t2[0] = r6[3]; t2[1] = r6[1]; t2[2] = r6[2];
        }
        stats[0] += flips;
    next:
        free(cj); free(ctw); free(mark); free(imp); free(q); free(order); free(best);
        mb_map_free(&he); mb_map_free(&ex); mb_map_free(&nw);
        if (done) break;
        continue;
    oom:
        free(cj); free(ctw); free(mark); free(imp); free(q); free(order); free(best);
        mb_map_free(&he); mb_map_free(&ex); mb_map_free(&nw);
        stats[2] = -1;
        break;
    }
    free(ct);
}

/* implicit/closed_mesh.closed_topology in C: the edges (E = 3 nt / 2, sorted by (min, max)) and
 * corner edges of a closed, consistently oriented, edge- and vertex-manifold triangle mesh with
 * every vertex on a face, and its number of components (stats = {1: verified, components};
 * stats[0] = 0: not such a mesh, nothing else meaningful; -1: out of memory). Each half-edge's
 * twin is found in its head's list of outgoing half-edges (linear time, no sort), searched
 * once per edge from its smaller end (the larger end's half-edge must then have been paired).
 * Memory is what this costs (the lists are read in random order, and fresh pages fault): int32
 * lists with head and corner side by side, no head or cursor arrays. On the 100-ball benchmark
 * at 0.2 (68.8k triangles, the same output): 9.8 -> 5.1 ms into output arrays already touched,
 * 9.6 -> 9.1 ms into fresh ones (their page faults, ~4 ms, are then most of it). Meshes of
 * 2^31 corners or more get stats[0] = 0 (the general topology). */
static int32_t mb_root(int32_t *parent, int32_t x)
{
    while (parent[x] != x) { parent[x] = parent[parent[x]]; x = parent[x]; }
    return x;
}
/* a corner c at vertex v: its half-edge v -> head and the one into v, tail -> v, of its face */
typedef struct { int32_t head, tail, corner; } mb_half;
void advgfx_mb_closed_topology(int64_t n, int64_t nt, const int64_t *tri, int64_t *edges,
                               int64_t *corner_edge, int64_t *stats)
{
    const int64_t C = 3 * nt;
    stats[0] = 0; stats[1] = 0;
    if (n <= 0 || nt <= 0 || C % 2 || C >= INT32_MAX || n >= INT32_MAX) return;
    int32_t *off = calloc((size_t)(n + 1), sizeof(int32_t)), *perm = NULL;
    mb_half *out = malloc((size_t)C * sizeof(mb_half));
    if (!off || !out) { stats[0] = -1; goto done; }
#define MB_PREV(c) ((c) % 3 == 0 ? (c) + 2 : (c) - 1)
    for (int64_t t = 0; t < nt; ++t) {  /* by face: no corner index modulo 3 */
        const int64_t *f = tri + 3 * t;
        for (int k = 0; k < 3; ++k) {
            const int64_t a = f[k], b = f[k == 2 ? 0 : k + 1];
            if (a < 0 || a >= n || a == b) goto done;
            ++off[a];
        }
    }
    int32_t most = 0;
    for (int64_t v = 0; v < n; ++v) {
        if (off[v] == 0) goto done;  /* a vertex on no face (checked on the counts: after the
                                        running sum below every entry past the first is > 0) */
        if (off[v] > most) most = off[v];
    }
    perm = malloc((size_t)most * sizeof(int32_t));
    if (!perm) { stats[0] = -1; goto done; }
    for (int64_t v = 0; v < n; ++v) off[v + 1] += off[v];   /* off[v]: the end of v's run */
    for (int64_t t = nt - 1; t >= 0; --t) {  /* corners C - 1 down to 0 */
        const int64_t *f = tri + 3 * t;
        for (int k = 2; k >= 0; --k) {
            const int32_t j = --off[f[k]];
            out[j].corner = (int32_t)(3 * t + k); out[j].head = (int32_t)f[k == 2 ? 0 : k + 1];
            out[j].tail = (int32_t)f[k == 0 ? 2 : k - 1];
        }
    }
    /* off[v]: now the start of v's run (off[n] = C). Each vertex's faces are its run: the twin
     * of its half-edge v -> b is the half-edge b -> v into v of another of its faces, so every
     * check is on the run alone. Heads distinct (no v -> b twice), each head the tail of
     * exactly one of the run's faces (then the tails are the heads again: each edge of v has
     * two faces, traversing it in opposite directions), and the faces one cycle around v of
     * "the face across the outgoing edge" (manifold at v). */
    int64_t e = 0;
    for (int64_t v = 0; v < n; ++v) {
        const int32_t lo = off[v], hi = off[v + 1], deg = hi - lo;
        for (int32_t j = lo + 1; j < hi; ++j) {  /* v's few outgoing half-edges by head */
            const mb_half h = out[j];
            int32_t i = j - 1;
            while (i >= lo && out[i].head > h.head) { out[i + 1] = out[i]; --i; }
            out[i + 1] = h;
        }
        for (int32_t j = lo; j < hi; ++j) {
            const int32_t b = out[j].head;
            if (j > lo && out[j - 1].head == b) goto done;  /* v -> b twice */
            int32_t found = -1, hits = 0;  /* without a branch on where it is */
            for (int32_t i = lo; i < hi; ++i) {
                const int32_t hit = out[i].tail == b;
                hits += hit;
                found = hit ? i - lo : found;
            }
            /* none: v -> b without b -> v, open or misoriented; two: b -> v twice */
            if (hits != 1) goto done;
            perm[j - lo] = found;
        }
        int32_t steps = 0, i = 0;
        do { i = perm[i]; ++steps; } while (i != 0 && steps <= deg);
        if (steps != deg) goto done;  /* two fans at v: pinched */
        for (int32_t j = lo; j < hi; ++j) {
            const int32_t b = out[j].head;
            if (b < v) continue;  /* numbered from b */
            const int32_t mate = out[lo + perm[j - lo]].corner;  /* b -> v is its face's prev */
            edges[2 * e] = v; edges[2 * e + 1] = b;
            corner_edge[out[j].corner] = corner_edge[MB_PREV(mate)] = e;
            ++e;
        }
    }
    if (2 * e != C) goto done;
    int32_t *parent = off;
    for (int64_t v = 0; v < n; ++v) parent[v] = (int32_t)v;
    int64_t k = n;
    for (int64_t i = 0; i < e; ++i) {
        const int32_t ra = mb_root(parent, (int32_t)edges[2 * i]), rb = mb_root(parent, (int32_t)edges[2 * i + 1]);
        if (ra != rb) { parent[ra < rb ? rb : ra] = ra < rb ? ra : rb; --k; }
    }
    stats[0] = 1; stats[1] = k;
#undef MB_PREV
done:
    free(off); free(out); free(perm);
}

/* ---- #16: the mesh-side test of the critical-point check (polygonize._crossings) ---------- */

/* the crossing of segment p-q with triangle (A, B, C): occlusion.raycast.ray_triangle's
 * Moller-Trumbore arithmetic, a crossing where det != 0, u, v >= 0, u + v <= 1, 0 < t < 1;
 * only for a triangle whose box meets the segment's */
static int mb_segment_crosses(const double *p, const double *q, const double *A, const double *B,
                              const double *C)
{
    for (int a = 0; a < 3; ++a) {
        double lo = A[a] < B[a] ? A[a] : B[a], hi = A[a] > B[a] ? A[a] : B[a];
        lo = C[a] < lo ? C[a] : lo;
        hi = C[a] > hi ? C[a] : hi;
        if (lo > (p[a] > q[a] ? p[a] : q[a]) || hi < (p[a] < q[a] ? p[a] : q[a])) return 0;
    }
    const double d[3] = {q[0] - p[0], q[1] - p[1], q[2] - p[2]};
    const double e1[3] = {B[0] - A[0], B[1] - A[1], B[2] - A[2]};
    const double e2[3] = {C[0] - A[0], C[1] - A[1], C[2] - A[2]};
    const double pv[3] = {d[1] * e2[2] - d[2] * e2[1], d[2] * e2[0] - d[0] * e2[2],
                          d[0] * e2[1] - d[1] * e2[0]};
    const double det = e1[0] * pv[0] + e1[1] * pv[1] + e1[2] * pv[2];
    if (det == 0.0) return 0;
    const double inv = 1.0 / det, s[3] = {p[0] - A[0], p[1] - A[1], p[2] - A[2]};
    const double u = (s[0] * pv[0] + s[1] * pv[1] + s[2] * pv[2]) * inv;
    const double qv[3] = {s[1] * e1[2] - s[2] * e1[1], s[2] * e1[0] - s[0] * e1[2],
                          s[0] * e1[1] - s[1] * e1[0]};
    const double v = (d[0] * qv[0] + d[1] * qv[1] + d[2] * qv[2]) * inv;
    const double t = (e2[0] * qv[0] + e2[1] * qv[1] + e2[2] * qv[2]) * inv;
    return u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 0.0 && t < 1.0;
}

/* How many triangles tri (nt, 3) of V each segment P[i]-Q[i] (m, 3) crosses, into out (m,):
 * the triangles binned by their z range into 64 slabs of the mesh's height (counting sort),
 * each segment tests those of the slabs its own z range meets, each triangle once. Returns 0,
 * or -1 when out of memory. */
int64_t advgfx_mb_crossings(const double *V, int64_t nt, const int64_t *tri, int64_t m,
                            const double *P, const double *Q, int64_t *out)
{
    enum { NB = 64 };
    for (int64_t k = 0; k < m; ++k) out[k] = 0;
    if (nt <= 0 || m <= 0) return 0;
    int32_t *span = malloc((size_t)(2 * nt) * sizeof(int32_t)), *list = NULL;
    double *zr = malloc((size_t)(2 * nt) * sizeof(double));
    int64_t start[NB + 1] = {0};
    if (!span || !zr) { free(span); free(zr); return -1; }
    double z0 = INFINITY, z1 = -INFINITY;
    for (int64_t f = 0; f < nt; ++f) {
        const double a = V[3 * tri[3 * f] + 2], b = V[3 * tri[3 * f + 1] + 2], c = V[3 * tri[3 * f + 2] + 2];
        double lo = a < b ? a : b, hi = a > b ? a : b;
        lo = c < lo ? c : lo;
        hi = c > hi ? c : hi;
        zr[2 * f] = lo; zr[2 * f + 1] = hi;
        z0 = lo < z0 ? lo : z0;
        z1 = hi > z1 ? hi : z1;
    }
    const double inv = z1 > z0 ? NB / (z1 - z0) : 0.0;
#define MB_SLAB(z) ((z) <= z0 ? 0 : ((z) >= z1 ? NB - 1 : ((int32_t)(((z) - z0) * inv) < NB ? (int32_t)(((z) - z0) * inv) : NB - 1)))
    for (int64_t f = 0; f < nt; ++f) {
        span[2 * f] = MB_SLAB(zr[2 * f]); span[2 * f + 1] = MB_SLAB(zr[2 * f + 1]);
        for (int32_t b = span[2 * f]; b <= span[2 * f + 1]; ++b) ++start[b + 1];
    }
    free(zr);
    for (int b = 0; b < NB; ++b) start[b + 1] += start[b];
    list = malloc((size_t)(start[NB] > 0 ? start[NB] : 1) * sizeof(int32_t));
    if (!list) { free(span); return -1; }
    int64_t fill[NB];
    memcpy(fill, start, sizeof(fill));
    for (int64_t f = 0; f < nt; ++f)
        for (int32_t b = span[2 * f]; b <= span[2 * f + 1]; ++b) list[fill[b]++] = (int32_t)f;
    for (int64_t k = 0; k < m; ++k) {
        const double *p = P + 3 * k, *q = Q + 3 * k;
        const double za = p[2] < q[2] ? p[2] : q[2], zb = p[2] > q[2] ? p[2] : q[2];
        if (zb < z0 || za > z1) continue;
        const int32_t ba = MB_SLAB(za), bb = MB_SLAB(zb);
        int64_t count = 0;
        for (int32_t b = ba; b <= bb; ++b)
            for (int64_t j = start[b]; j < start[b + 1]; ++j) {
                const int64_t f = list[j];
                if ((span[2 * f] > ba ? span[2 * f] : ba) != b) continue;  /* met in an earlier slab */
                count += mb_segment_crosses(p, q, V + 3 * tri[3 * f], V + 3 * tri[3 * f + 1],
                                            V + 3 * tri[3 * f + 2]);
            }
        out[k] = count;
    }
#undef MB_SLAB
    free(span); free(list);
    return 0;
}

/* ======================================================================================== *
 * AO image target (#21): every texel from a local quadratic fit of its window of the same
 * surface patch (occlusion/smoothing.py, whose numpy form this follows step by step).
 * Everything of this section is prefixed advgfx_sm_.
 * ======================================================================================== */

/* The inverse of the symmetric positive definite 6 x 6 matrix ``a`` into ``inv`` by Cholesky;
 * 0 when a pivot is not positive (the caller keeps the texel). */
static int advgfx_sm_inverse6(const double *a, double *inv)
{
    double L[36] = {0};
    for (int i = 0; i < 6; ++i)
        for (int j = 0; j <= i; ++j) {
            double s = a[i * 6 + j];
            for (int q = 0; q < j; ++q) s -= L[i * 6 + q] * L[j * 6 + q];
            if (i == j) {
                if (!(s > 0.0)) return 0;
                L[i * 6 + i] = sqrt(s);
            } else {
                L[i * 6 + j] = s / L[j * 6 + j];
            }
        }
    for (int c = 0; c < 6; ++c) {  /* column c of the inverse: L L^T x = e_c */
        double z[6], x[6];
        for (int i = 0; i < 6; ++i) {
            double s = i == c ? 1.0 : 0.0;
            for (int q = 0; q < i; ++q) s -= L[i * 6 + q] * z[q];
            z[i] = s / L[i * 6 + i];
        }
        for (int i = 5; i >= 0; --i) {
            double s = z[i];
            for (int q = i + 1; q < 6; ++q) s -= L[q * 6 + i] * x[q];
            x[i] = s / L[i * 6 + i];
        }
        for (int i = 0; i < 6; ++i) inv[i * 6 + c] = x[i];
    }
    return 1;
}

/* Texels ``index`` (k) of a size x size image; images (size * size) ``patch`` (-1: not baked),
 * ``y`` the values, ``s`` the variances (floored); per texel ``var`` its own variance. The
 * window is (2 radius + 1)^2 with ``G`` (36) the inverse of a whole window's X^T X (monomials
 * 1, x, y, x^2, xy, y^2 of the offsets); other masks get (X^T M X + ridge I)^-1. A texel takes
 * the fit's value where it has >= 4 degrees of freedom, its residual sum of squares is at most
 * (1 + 3 sqrt(2 / dof)) sum (1 - h_jj) s_j, its variance sum w_j^2 s_j is below ``var`` and
 * its weights sum to 1 within 1e-6; out_ao, out_var and smoothed (0/1) per texel. */
void advgfx_sm_smooth(int64_t size, int64_t k, int64_t radius, const int64_t *index, const int64_t *patch,
                      const double *y, const double *s, const double *var, const double *G, double ridge,
                      double *out_ao, double *out_var, int8_t *smoothed)
{
    const int64_t side = 2 * radius + 1, W = side * side;
    double *xs = (double *)malloc(sizeof(double) * (size_t)W * 8);
    double *full = (double *)malloc(sizeof(double) * (size_t)W * 8);  /* per offset: x (6), w, h */
    if (!xs || !full) { free(xs); free(full); return; }
    for (int64_t q = 0; q < W; ++q) {  /* a whole window's monomials, centre weights and leverages */
        double *x = full + q * 8;
        x[0] = 1.0; x[1] = (double)(q % side - radius); x[2] = (double)(q / side - radius);
        x[3] = x[1] * x[1]; x[4] = x[1] * x[2]; x[5] = x[2] * x[2];
        x[6] = x[7] = 0.0;
        for (int i = 0; i < 6; ++i) {
            double gi = 0.0;
            for (int j = 0; j < 6; ++j) gi += G[i * 6 + j] * x[j];
            x[7] += x[i] * gi;
            x[6] += x[i] * G[i * 6];
        }
    }
    for (int64_t t = 0; t < k; ++t) {
        const int64_t at = index[t], r0 = at / size, c0 = at % size, p = patch[at];
        out_ao[t] = y[at];
        out_var[t] = var[t];
        smoothed[t] = 0;
        int whole = r0 >= radius && r0 < size - radius && c0 >= radius && c0 < size - radius;
        for (int64_t dy = -radius; whole && dy <= radius; ++dy)
            for (int64_t dx = -radius; dx <= radius; ++dx)
                if (patch[(r0 + dy) * size + c0 + dx] != p) { whole = 0; break; }
        double beta[6], wsum = 0.0, fvar = 0.0, rss = 0.0, expected = 0.0, dof;
        if (whole) {  /* the fixed weights */
            double b[6] = {0}, yy = 0.0;
            const double *x = full;
            for (int64_t dy = -radius; dy <= radius; ++dy) {
                const double *yr = y + (r0 + dy) * size + c0, *sr = s + (r0 + dy) * size + c0;
                const double fy = (double)dy;
                double b0 = 0.0, b1 = 0.0, b3 = 0.0;  /* sums of y, x y, x^2 y along the row */
                for (int64_t dx = -radius; dx <= radius; ++dx, x += 8) {
                    const double v = yr[dx], fx = (double)dx;
                    b0 += v;
                    b1 += fx * v;
                    b3 += fx * fx * v;
                    yy += v * v;
                    fvar += x[6] * x[6] * sr[dx];
                    expected += (1.0 - x[7]) * sr[dx];
                }
                b[0] += b0; b[1] += b1; b[2] += fy * b0; b[3] += b3; b[4] += fy * b1; b[5] += fy * fy * b0;
            }
            wsum = 1.0;  /* a whole window's weights: checked once, in the numpy form */
            double yhy = 0.0;  /* RSS = y.y - y^T H y, y^T H y = b^T G b */
            for (int i = 0; i < 6; ++i) {
                beta[i] = 0.0;
                for (int j = 0; j < 6; ++j) beta[i] += G[i * 6 + j] * b[j];
                yhy += b[i] * beta[i];
            }
            rss = yy - yhy;
            dof = (double)(W - 6);
        } else {  /* the window's own mask: (X^T M X + ridge I)^-1 */
            int64_t n = 0;
            double A[36] = {0}, b[6] = {0}, Ainv[36];
            for (int64_t dy = -radius; dy <= radius; ++dy) {
                const int64_t rr = r0 + dy;
                if (rr < 0 || rr >= size) continue;
                for (int64_t dx = -radius; dx <= radius; ++dx) {
                    const int64_t cc = c0 + dx;
                    if (cc < 0 || cc >= size || patch[rr * size + cc] != p) continue;
                    double *x = xs + n * 8;
                    x[0] = 1.0; x[1] = (double)dx; x[2] = (double)dy;
                    x[3] = x[1] * x[1]; x[4] = x[1] * x[2]; x[5] = x[2] * x[2];
                    x[6] = y[rr * size + cc]; x[7] = s[rr * size + cc];
                    for (int i = 0; i < 6; ++i) {
                        b[i] += x[i] * x[6];
                        for (int j = 0; j < 6; ++j) A[i * 6 + j] += x[i] * x[j];
                    }
                    ++n;
                }
            }
            dof = (double)(n - 6);
            if (dof < 4) continue;
            for (int i = 0; i < 6; ++i) A[i * 6 + i] += ridge;
            if (!advgfx_sm_inverse6(A, Ainv)) continue;
            for (int i = 0; i < 6; ++i) {
                beta[i] = 0.0;
                for (int j = 0; j < 6; ++j) beta[i] += Ainv[i * 6 + j] * b[j];
            }
            for (int64_t q = 0; q < n; ++q) {
                const double *x = xs + q * 8;
                double w = 0.0, fit = 0.0, h = 0.0;
                for (int i = 0; i < 6; ++i) {
                    double ai = 0.0;
                    for (int j = 0; j < 6; ++j) ai += Ainv[i * 6 + j] * x[j];
                    h += x[i] * ai;
                    w += x[i] * Ainv[i * 6];
                    fit += x[i] * beta[i];
                }
                wsum += w;
                fvar += w * w * x[7];
                rss += (x[6] - fit) * (x[6] - fit);
                expected += (1.0 - h) * x[7];
            }
        }
        if (rss <= (1.0 + 3.0 * sqrt(2.0 / dof)) * expected && fvar < var[t] && fabs(wsum - 1.0) < 1e-6) {
            out_ao[t] = beta[0] < 0.0 ? 0.0 : (beta[0] > 1.0 ? 1.0 : beta[0]);
            out_var[t] = fvar;
            smoothed[t] = 1;
        }
    }
    free(xs);
    free(full);
}

/* ======================================================================================== *
 * Limit error of the subdivision operator (#17, h_ops): the ring sums of the local limit
 * masks (catmull_clark._limit_offsets, loop._limit_offsets, whose numpy form is one bincount
 * per value column). Everything of this section is prefixed advgfx_ls_.
 * ======================================================================================== */

/* out[v] = sum over v's corners c of  w_next x[next corner of c] + w_opp x[the one after],
 * on F faces of ``size`` corners each (corners laid out face by face); out is (n, k),
 * overwritten. w_opp = 0 skips the second gather (triangles: Loop's ring). */
void advgfx_ls_ring_sums(int64_t n, int64_t F, int64_t size, int64_t k, const int64_t *corners,
                         const double *X, double w_next, double w_opp, double *out)
{
    memset(out, 0, (size_t)(n * k) * sizeof(double));
    for (int64_t f = 0; f < F; ++f) {
        const int64_t *c = corners + f * size;
        for (int64_t j = 0; j < size; ++j) {
            double *o = out + c[j] * k;
            const double *xn = X + c[(j + 1) % size] * k;
            if (w_opp != 0.0) {
                const double *xo = X + c[(j + 2) % size] * k;
                for (int64_t d = 0; d < k; ++d) o[d] += w_next * xn[d] + w_opp * xo[d];
            } else {
                for (int64_t d = 0; d < k; ++d) o[d] += w_next * xn[d];
            }
        }
    }
}

/* Topology steps of the subdivision operator (#17, h_ops, second round): the sort of the
 * face sides by edge and the walk around the vertices that the numpy paths
 * (mesh.topology.Topology, subdivision.triangles.triangle_edges,
 * subdivision.sharpness._vertex_fans_by_walking) do by argsorts and pointer doubling. */

/* order = the stable argsort of the sides (a[i], b[i]) by their key (min, max), i.e.
 * np.argsort(min * n + max, kind="stable"): two stable counting sorts (by max, then by min),
 * O(m + n); with b NULL, the stable argsort of a alone (one counting sort). Every a[i], b[i]
 * lies in [0, n). Returns 0, or -1 when out of memory. */
static void ls_counting_pass(int64_t n, int64_t m, const int64_t *a, const int64_t *b, int lower,
                             const int64_t *in, int64_t *out, int64_t *count)
{
#define LS_KEY(i) (b ? ((lower) == (a[i] < b[i]) ? a[i] : b[i]) : a[i])
    memset(count, 0, (size_t)(n + 1) * sizeof(int64_t));
    for (int64_t i = 0; i < m; ++i) count[LS_KEY(i) + 1]++;
    for (int64_t v = 0; v < n; ++v) count[v + 1] += count[v];
    for (int64_t j = 0; j < m; ++j) {
        int64_t i = in ? in[j] : j;
        out[count[LS_KEY(i)]++] = i;
    }
#undef LS_KEY
}

int advgfx_ls_side_order(int64_t n, int64_t m, const int64_t *a, const int64_t *b, int64_t *order)
{
    int64_t *count = (int64_t *)malloc((size_t)(n + 1) * sizeof(int64_t));
    int64_t *tmp = b ? (int64_t *)malloc((size_t)(m > 0 ? m : 1) * sizeof(int64_t)) : NULL;
    if (!count || (b && !tmp)) {
        free(count);
        free(tmp);
        return -1;
    }
    if (b) {
        ls_counting_pass(n, m, a, b, 0, NULL, tmp, count);     /* by the larger end */
        ls_counting_pass(n, m, a, b, 1, tmp, order, count);    /* then the smaller, stably */
    } else {
        ls_counting_pass(n, m, a, NULL, 1, NULL, order, count);
    }
    free(count);
    free(tmp);
    return 0;
}

/* fans[v] = the number of fans of faces around v, from succ (C,): the corner that follows
 * corner c around its vertex (-1: c's incoming side is a boundary). On the meshes the numpy
 * walk accepts (edge-manifold, consistently oriented) succ is injective, so the corners of a
 * vertex form chains and cycles: a chain is counted at its end (succ = -1), a cycle once, by
 * walking it from its first unvisited corner. fans is (n,), overwritten; visited is (C,)
 * scratch. */
void advgfx_ls_vertex_fans(int64_t n, int64_t C, const int64_t *corners, const int64_t *succ,
                           int64_t *fans, uint8_t *visited)
{
    memset(fans, 0, (size_t)n * sizeof(int64_t));
    memset(visited, 0, (size_t)C);
    /* chains: walk back is not needed; mark every corner reachable from a chain start */
    for (int64_t c = 0; c < C; ++c) {
        if (succ[c] < 0) fans[corners[c]]++;
    }
    /* corners on chains: those from which the walk reaches an end; mark them from the ends'
     * predecessors is costly, so walk forward from every unvisited corner and classify */
    for (int64_t c = 0; c < C; ++c) {
        if (visited[c]) continue;
        int64_t x = c;
        while (x >= 0 && !visited[x]) {
            visited[x] = 1;
            x = succ[x];
        }
        /* the walk closed on its own start: a new cycle (a walk that reaches -1 or an already
         * visited corner of another walk belongs to a chain or cycle counted before) */
        if (x == c) fans[corners[c]]++;
    }
}

/* ======================================================================================== *
 * The subdivision operator's 1-to-4 split (#17, h_ops, third round): the child edges and
 * corner edges that subdivision.triangles._ChildEdges derives from the parent's in numpy
 * (a counting sort of the face-interior edges and a dozen whole-array passes), in one call.
 * Prefixed advgfx_ls_ as the sections above.
 * ======================================================================================== */

/* A triangle mesh of F faces and E edges split 1-to-4 (child vertices n + e the edge
 * points): ce (F, 3) the edge from corner k to k + 1; own_sorted, edge_sorted (2E,) the
 * vertex and the edge of every edge end in (vertex, edge) order; pos (2E,) the rank of the
 * end 2 e + (end is hi) in that order; slot_out, slot_in (F, 3) the end of the outgoing and
 * of the incoming side of every corner. Writes child_edges (2E + 3F, 2): the halves
 * (own_sorted, n + edge_sorted), then the interior edges (n + lo, n + hi) of every corner
 * (joining the points of its incoming and outgoing edges) in stable (lo, hi) order; and
 * cedge (F, 12): corner triangle k is (half of its outgoing edge, interior edge k, half of
 * its incoming edge), then the middle triangle (interior edges 1, 2, 0). Returns 0; 1 when
 * two corners span the same two edges (the split would repeat an edge: nothing usable is
 * written); -1 when out of memory. */
int advgfx_ls_split_edges(int64_t n, int64_t E, int64_t F, const int64_t *ce, const int64_t *own_sorted,
                          const int64_t *edge_sorted, const int64_t *pos, const int64_t *slot_out,
                          const int64_t *slot_in, int64_t *child_edges, int64_t *cedge)
{
    int64_t m = 3 * F;
    int64_t *lo = (int64_t *)malloc((size_t)(m > 0 ? m : 1) * sizeof(int64_t));
    int64_t *hi = (int64_t *)malloc((size_t)(m > 0 ? m : 1) * sizeof(int64_t));
    int64_t *tmp = (int64_t *)malloc((size_t)(m > 0 ? m : 1) * sizeof(int64_t));
    int64_t *order = (int64_t *)malloc((size_t)(m > 0 ? m : 1) * sizeof(int64_t));
    int64_t *count = (int64_t *)malloc((size_t)(E + 1) * sizeof(int64_t));
    int status = 0;
    if (!lo || !hi || !tmp || !order || !count) {
        status = -1;
        goto done;
    }
    for (int64_t f = 0; f < F; ++f) {
        const int64_t *e = ce + 3 * f;
        for (int k = 0; k < 3; ++k) {
            int64_t a = e[k], b = e[(k + 2) % 3];     /* outgoing and incoming edge */
            lo[3 * f + k] = a < b ? a : b;
            hi[3 * f + k] = a < b ? b : a;
        }
    }
    ls_counting_pass(E, m, lo, hi, 0, NULL, tmp, count);     /* by hi, then by lo, stably */
    ls_counting_pass(E, m, lo, hi, 1, tmp, order, count);
    for (int64_t r = 1; r < m; ++r) {
        if (lo[order[r]] == lo[order[r - 1]] && hi[order[r]] == hi[order[r - 1]]) {
            status = 1;
            goto done;
        }
    }
    for (int64_t j = 0; j < 2 * E; ++j) {
        child_edges[2 * j] = own_sorted[j];
        child_edges[2 * j + 1] = n + edge_sorted[j];
    }
    for (int64_t r = 0; r < m; ++r) {
        int64_t i = order[r];
        child_edges[2 * (2 * E + r)] = n + lo[i];
        child_edges[2 * (2 * E + r) + 1] = n + hi[i];
        tmp[i] = 2 * E + r;                              /* inner[i]: the interior edge's index */
    }
    for (int64_t f = 0; f < F; ++f) {
        int64_t *out = cedge + 12 * f;
        const int64_t *inner = tmp + 3 * f;
        for (int k = 0; k < 3; ++k) {
            out[3 * k] = pos[slot_out[3 * f + k]];
            out[3 * k + 1] = inner[k];
            out[3 * k + 2] = pos[slot_in[3 * f + k]];
        }
        out[9] = inner[1];
        out[10] = inner[2];
        out[11] = inner[0];
    }
done:
    free(lo);
    free(hi);
    free(tmp);
    free(order);
    free(count);
    return status;
}

/* The limit error's offsets (#17, third round): advgfx_ls_ring_sums, then per vertex
 * out[v] = scale[v] * (out[v] - w_self[v] x[v]), the numpy forms' ``out -= w_self[:, None] * X;
 * out *= scale[:, None]`` (the same operations in the same order: no contraction, -std=c99). */
void advgfx_ls_ring_offsets(int64_t n, int64_t F, int64_t size, int64_t k, const int64_t *corners,
                            const double *X, double w_next, double w_opp, const double *w_self,
                            const double *scale, double *out)
{
    advgfx_ls_ring_sums(n, F, size, k, corners, X, w_next, w_opp, out);
    for (int64_t v = 0; v < n; ++v) {
        double *o = out + v * k;
        const double *x = X + v * k;
        for (int64_t d = 0; d < k; ++d) {
            double t = w_self[v] * x[d];
            o[d] = (o[d] - t) * scale[v];
        }
    }
}

/* The largest Euclidean length of a row of advgfx_ls_ring_offsets' (n, k) result, without
 * returning it (#17, fifth round: the limit error is that one number): the same offsets, the
 * squares summed column by column from 0 as bounds.largest_row_norm does, their largest
 * (NaN if any is NaN, as numpy's max); the caller takes the square root. -1 when out of
 * memory; 0 when n is 0. */
double advgfx_ls_ring_offset_max(int64_t n, int64_t F, int64_t size, int64_t k, const int64_t *corners,
                                 const double *X, double w_next, double w_opp, const double *w_self,
                                 const double *scale)
{
    double *out = (double *)malloc((size_t)(n * k > 0 ? n * k : 1) * sizeof(double));
    double best = 0.0;
    int nan = 0;
    if (!out) return -1.0;
    advgfx_ls_ring_offsets(n, F, size, k, corners, X, w_next, w_opp, w_self, scale, out);
    for (int64_t v = 0; v < n; ++v) {
        const double *o = out + v * k;
        double s = 0.0;
        for (int64_t d = 0; d < k; ++d) s += o[d] * o[d];
        if (s != s) nan = 1;
        else if (s > best) best = s;
    }
    free(out);
    return nan ? (double)NAN : best;
}

/* Loop's limit error on a triangle mesh in one call (#17, fifth round): the weights of
 * loop._ring_weights per vertex on the fly, then advgfx_ls_ring_offset_max's number. A vertex
 * is clean when its corner count equals its degree (and eligible[v], when eligible is not
 * NULL); val = max(degree, 1) as a double; chi = chi_of[val] when clean, else 0 (chi_of:
 * (max degree + 1,) the weight per valence, computed by the caller). *n_special is set to the
 * number of vertices not clean (their rows count 0 here). -1 when out of memory. */
double advgfx_ls_loop_limit_max(int64_t n, int64_t F, int64_t k, const int64_t *corners, const double *X,
                                const int64_t *degree, const int64_t *corner_count, const uint8_t *eligible,
                                const double *chi_of, int64_t *n_special)
{
    double *w = (double *)malloc((size_t)(2 * n > 0 ? 2 * n : 1) * sizeof(double));
    int64_t special = 0;
    double best;
    if (!w) return -1.0;
    for (int64_t v = 0; v < n; ++v) {
        int64_t d = degree[v] > 1 ? degree[v] : 1;
        int clean = corner_count[v] == degree[v] && (!eligible || eligible[v]);
        w[v] = (double)d;
        w[n + v] = clean ? chi_of[d] : 0.0;
        special += !clean;
    }
    best = advgfx_ls_ring_offset_max(n, F, 3, k, corners, X, 1.0, 0.0, w, w + n);
    free(w);
    *n_special = special;
    return best;
}

/* ======================================================================================== *
 * The edges of a mesh (#17, h_ops, fourth round): mesh.topology.Topology's edges and
 * subdivision.triangles.triangle_edges, whose numpy forms (the side keys, a counting sort, a
 * dozen whole-array passes over fresh arrays) are a third of Loop's and Butterfly's topology
 * step and most of a refined Doo-Sabin mesh's edges, in one call. Prefixed advgfx_ls_ as the
 * sections above.
 * ======================================================================================== */

/* The m sides (a[i], b[i]) sorted stably by (min, max) of their ends, every end in [0, n);
 * with b NULL, a holds triangles (m corners laid out face by face) and side i runs from
 * corner i to the next corner of its face. Writes order (m,), equal to np.argsort(min * n +
 * max, kind="stable"); side_edge (m,) the rank of every side's (min, max) among the distinct
 * ones; edges (m, 2) and count (m,) in their first E rows: the distinct (min, max) in that
 * order and how many sides each has. Returns E, or -1 when out of memory. */
int64_t advgfx_ls_side_edges(int64_t n, int64_t m, const int64_t *a, const int64_t *b, int64_t *order,
                             int64_t *side_edge, int64_t *edges, int64_t *count)
{
#define LS_OTHER(i) (b ? b[i] : a[(i) % 3 == 2 ? (i) - 2 : (i) + 1])
#define LS_LO(i) (a[i] < LS_OTHER(i) ? a[i] : LS_OTHER(i))
#define LS_HI(i) (a[i] < LS_OTHER(i) ? LS_OTHER(i) : a[i])
    int64_t *slot = (int64_t *)malloc((size_t)(n + 1) * sizeof(int64_t));
    int64_t *tmp = (int64_t *)malloc((size_t)(m > 0 ? m : 1) * sizeof(int64_t));
    int64_t E = 0;
    if (!slot || !tmp) {
        free(slot);
        free(tmp);
        return -1;
    }
    memset(slot, 0, (size_t)(n + 1) * sizeof(int64_t));       /* by the larger end */
    for (int64_t i = 0; i < m; ++i) slot[LS_HI(i) + 1]++;
    for (int64_t v = 0; v < n; ++v) slot[v + 1] += slot[v];
    for (int64_t i = 0; i < m; ++i) tmp[slot[LS_HI(i)]++] = i;
    memset(slot, 0, (size_t)(n + 1) * sizeof(int64_t));       /* then the smaller, stably */
    for (int64_t i = 0; i < m; ++i) slot[LS_LO(i) + 1]++;
    for (int64_t v = 0; v < n; ++v) slot[v + 1] += slot[v];
    for (int64_t j = 0; j < m; ++j) {
        int64_t i = tmp[j];
        order[slot[LS_LO(i)]++] = i;
    }
    for (int64_t r = 0; r < m; ++r) {
        int64_t i = order[r], lo = LS_LO(i), hi = LS_HI(i);
        if (!E || edges[2 * (E - 1)] != lo || edges[2 * (E - 1) + 1] != hi) {
            edges[2 * E] = lo;
            edges[2 * E + 1] = hi;
            count[E++] = 0;
        }
        count[E - 1]++;
        side_edge[i] = E - 1;
    }
    free(slot);
    free(tmp);
    return E;
#undef LS_OTHER
#undef LS_LO
#undef LS_HI
}

/* Butterfly's level-change estimate (#17, fourth round): the largest squared length over
 * r < m of X[first + r] - 0.5 (X[a[r]] + X[b[r]]) (k columns; the squares summed column by
 * column from 0, as mesh.bounds.largest_row_norm does; NaN if any is NaN), and in *abs_max
 * the largest |x| of the first n rows of X (0 when there are none): the numpy form's
 * whole-array temporaries, without them (the same operations in the same order). */
double advgfx_ls_midpoint_moves(int64_t m, int64_t k, int64_t first, const int64_t *a, const int64_t *b,
                                int64_t n, const double *X, double *abs_max)
{
    double best = 0.0, top = 0.0;
    int nan = 0;
    for (int64_t r = 0; r < m; ++r) {
        const double *xa = X + a[r] * k, *xb = X + b[r] * k, *xe = X + (first + r) * k;
        double sq = 0.0;
        for (int64_t d = 0; d < k; ++d) {
            double mid = 0.5 * (xa[d] + xb[d]);
            double t = xe[d] - mid;
            sq += t * t;
        }
        if (sq != sq) nan = 1;
        else if (sq > best) best = sq;
    }
    for (int64_t i = 0; i < n * k; ++i) {
        double v = fabs(X[i]);
        if (v != v) nan = 1;
        else if (v > top) top = v;
    }
    *abs_max = nan ? NAN : top;
    return nan ? NAN : best;
}

/* ======================================================================================== *
 * Radiosity vertex target (#18, h_rad): every vertex from a local quadratic fit of its
 * window on the same sheet (radiosity/smoothing.py, whose numpy form this follows step by
 * step; the 6 x 6 inverse is the AO fit's). Everything of this section is prefixed advgfx_rs_.
 * ======================================================================================== */

/* n vertices; the sheet's joined pairs as a symmetric CSR (adj_ptr (n + 1), adj); a vertex's
 * window: itself and the usable vertices within ``rings`` steps of it through adj, whose normals
 * N (n, 3, unit) are within acos(cos_window) of its own. Per vertex (usable, >= 10 in its
 * window): tangent coordinates (u, v) of the window in the frame of its normal (t1 = N x e_x,
 * or N x e_y when |N_x| >= 0.9), scaled by their RMS length (a window whose mean lies farther
 * than max_offset from the vertex is one-sided: not fitted); the ordinary least-squares
 * quadratic (monomials 1, u, v, u^2, uv, v^2; (X^T X + ridge I)^-1) of each of the 3 channels
 * of y (n, 3), with variances s (n, 3). Out per vertex and channel: est (the fit at the vertex),
 * fvar (sum w_j^2 s_j, times RSS / sum (1 - h_jj) s_j where that is above 1), kept (1 where the
 * fit has >= 4 degrees of freedom, RSS <= (1 + 3 sqrt(2 / dof)) sum (1 - h_jj) s_j, fvar < s
 * of the vertex, weights summing to 1 within 1e-6; else 0, est and fvar then undefined).
 * Returns 0, or -1 out of memory. */
int advgfx_rs_smooth(int64_t n, const int64_t *adj_ptr, const int64_t *adj, int64_t rings, double cos_window,
                     double max_offset, const double *V, const double *N, const int8_t *usable, const double *y,
                     const double *s, double ridge, double *est, double *fvar, int8_t *kept)
{
    int64_t *mark = (int64_t *)malloc(sizeof(int64_t) * (size_t)(n > 0 ? n : 1));
    int64_t *win = (int64_t *)malloc(sizeof(int64_t) * (size_t)(n > 0 ? n : 1));
    double *xs = (double *)malloc(sizeof(double) * 6 * (size_t)(n > 0 ? n : 1));
    if (!mark || !win || !xs) { free(mark); free(win); free(xs); return -1; }
    for (int64_t i = 0; i < n; ++i) {
        mark[i] = -1;
        kept[3 * i] = kept[3 * i + 1] = kept[3 * i + 2] = 0;
    }
    for (int64_t i = 0; i < n; ++i) {
        if (!usable[i]) continue;
        /* the window: breadth first, ring by ring */
        int64_t m = 0, lo = 0;
        win[m++] = i;
        mark[i] = i;
        for (int64_t r = 0; r < rings; ++r) {
            const int64_t hi = m;
            for (int64_t q = lo; q < hi; ++q)
                for (int64_t e = adj_ptr[win[q]]; e < adj_ptr[win[q] + 1]; ++e) {
                    const int64_t b = adj[e];
                    if (mark[b] == i || !usable[b]) continue;
                    mark[b] = i;
                    win[m++] = b;
                }
            lo = hi;
        }
        const double *ni = N + 3 * i;
        int64_t k = 0;  /* the window kept: normals within the window's angle */
        for (int64_t q = 0; q < m; ++q) {
            const double *nj = N + 3 * win[q];
            if (ni[0] * nj[0] + ni[1] * nj[1] + ni[2] * nj[2] >= cos_window) win[k++] = win[q];
        }
        if (k < 10) continue;
        /* the tangent frame */
        double t1[3];
        if (fabs(ni[0]) < 0.9) { t1[0] = 0.0; t1[1] = ni[2]; t1[2] = -ni[1]; }   /* N x e_x */
        else { t1[0] = -ni[2]; t1[1] = 0.0; t1[2] = ni[0]; }                      /* N x e_y */
        double len = sqrt(t1[0] * t1[0] + t1[1] * t1[1] + t1[2] * t1[2]);
        if (!(len > 1e-300)) continue;
        t1[0] /= len; t1[1] /= len; t1[2] /= len;
        const double t2[3] = {ni[1] * t1[2] - ni[2] * t1[1], ni[2] * t1[0] - ni[0] * t1[2],
                              ni[0] * t1[1] - ni[1] * t1[0]};
        double h2 = 0.0;
        for (int64_t q = 0; q < k; ++q) {
            const double *p = V + 3 * win[q], *c = V + 3 * i;
            const double d[3] = {p[0] - c[0], p[1] - c[1], p[2] - c[2]};
            double *x = xs + 6 * q;
            x[1] = d[0] * t1[0] + d[1] * t1[1] + d[2] * t1[2];
            x[2] = d[0] * t2[0] + d[1] * t2[1] + d[2] * t2[2];
            h2 += x[1] * x[1] + x[2] * x[2];
        }
        double h = sqrt(h2 / (double)k);
        if (!(h > 0.0)) h = 1.0;
        double A[36] = {0}, b[18] = {0}, Ainv[36], mu = 0.0, mv = 0.0;
        for (int64_t q = 0; q < k; ++q) {
            double *x = xs + 6 * q;
            x[0] = 1.0; x[1] /= h; x[2] /= h;
            mu += x[1]; mv += x[2];
            x[3] = x[1] * x[1]; x[4] = x[1] * x[2]; x[5] = x[2] * x[2];
            const double *yj = y + 3 * win[q];
            for (int a = 0; a < 6; ++a) {
                for (int c = 0; c < 3; ++c) b[a * 3 + c] += x[a] * yj[c];
                for (int e = a; e < 6; ++e) A[a * 6 + e] += x[a] * x[e];  /* the upper half */
            }
        }
        if (sqrt(mu * mu + mv * mv) > max_offset * (double)k) continue;  /* one-sided: it would extrapolate */
        for (int a = 0; a < 6; ++a) {
            A[a * 6 + a] += ridge;
            for (int e = 0; e < a; ++e) A[a * 6 + e] = A[e * 6 + a];
        }
        if (!advgfx_sm_inverse6(A, Ainv)) continue;
        double beta[18];
        for (int a = 0; a < 6; ++a)
            for (int c = 0; c < 3; ++c) {
                double t = 0.0;
                for (int e = 0; e < 6; ++e) t += Ainv[a * 6 + e] * b[e * 3 + c];
                beta[a * 3 + c] = t;
            }
        double wsum = 0.0, fv[3] = {0}, rss[3] = {0}, expected[3] = {0};
        for (int64_t q = 0; q < k; ++q) {
            const double *x = xs + 6 * q, *yj = y + 3 * win[q], *sj = s + 3 * win[q];
            double w = 0.0, lev = 0.0;  /* x^T Ainv e_0 and x^T Ainv x (Ainv symmetric) */
            for (int a = 0; a < 6; ++a) {
                double t = 0.5 * Ainv[a * 6 + a] * x[a];
                for (int e = a + 1; e < 6; ++e) t += Ainv[a * 6 + e] * x[e];
                lev += 2.0 * x[a] * t;
                w += x[a] * Ainv[a * 6];
            }
            wsum += w;
            for (int c = 0; c < 3; ++c) {
                double fit = 0.0;
                for (int a = 0; a < 6; ++a) fit += x[a] * beta[a * 3 + c];
                rss[c] += (yj[c] - fit) * (yj[c] - fit);
                fv[c] += w * w * sj[c];
                expected[c] += (1.0 - lev) * sj[c];
            }
        }
        const double dof = (double)(k - 6);
        for (int c = 0; c < 3; ++c) {
            /* the fit's variance scaled by its residuals' excess over the noise (Birge's ratio) */
            const double v = rss[c] > expected[c] ? fv[c] * rss[c] / expected[c] : fv[c];
            est[3 * i + c] = beta[c];
            fvar[3 * i + c] = v;
            kept[3 * i + c] = dof >= 4 && rss[c] <= (1.0 + 3.0 * sqrt(2.0 / dof)) * expected[c] &&
                              v < s[3 * i + c] && fabs(wsum - 1.0) < 1e-6;
        }
    }
    free(mark); free(win); free(xs);
    return 0;
}
