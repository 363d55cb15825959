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

#define ADVGFX_NATIVE_VERSION 7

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
