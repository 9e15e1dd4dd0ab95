/* The affine loop kernel of l1sym (l1sym/simulate/affine.py): z_{k+1} = M z_k + N r_k + b (+ F_k on z[0:NF]) and
 * row_k = C z_k + D r_k + e, for a batch of runs, each run possibly with its own coefficients.
 *
 * The caller defines, above this text, the shape: NZP (the loop state padded to a multiple of 4), NZ (the loop
 * state), NR (reference entries), NF (forced plant states, >= 1), NROW (rows computed per sample) and GROUP (runs
 * advanced together when each has its own coefficients).
 *
 * A run's state is its vector w = [z (NZP); r_k (NR); 1]: the augmented products [M N b] w and [C D e] w.  Both
 * matrices are stored block-sparse: blocks of 4 rows, and for each block only the columns of w where one of its
 * 4 rows is not zero, each column's 4 entries side by side (one vector).  ptr[i] .. ptr[i + 1] - 1 are block i's
 * entries (col: the column of w, val: 4 doubles each).  A run with its own coefficients has its own ptr row (its
 * own pattern: a delay of d samples uses 1 or 2 of the delay line's columns, not all of them), offsets into the
 * shared col / val arrays.
 *
 * Each sample, per run (skipped once the run has diverged):
 *   1. the rows from w_k (before the update: row_k belongs to z_k), when the sample's row is kept or reduced;
 *   2. divergence: a plant state (w[0 .. nx - 1]) beyond |bound| or not finite, or (metrics mode, a run whose
 *      limit met[run][5] > 0) a |y - y_M| beyond that limit or not finite, marks the run's first bad sample in
 *      bad[run]; the run stops there (its row of that sample is still stored, as the simulator keeps it);
 *   3. rows mode (out != NULL): the row of every sample ka with ka % every == 0 goes to out (run-major, row
 *      ka / every); metrics mode (met != NULL): the rows are y (m) then u_a (m), and the run's metrics are
 *      updated: peak and sum of |y - y_M|, peak |u_a|, and at the last sample max |r_out - y|;
 *   4. z_{k+1} = [M N b] w_k (+ F_k).
 */
#include <math.h>
#include <string.h>

/* the helpers are inlined into each clone of the exported functions (a helper left out of line would be compiled
   for the baseline target only: no AVX2, no FMA, other doubles on the AVX2 path) */
#define L1_INLINE static inline __attribute__((always_inline))

#define NB (NZP / 4)
#define NW (NZP + NR + 1)
#define NRB ((NROW + 3) / 4)
#define METRICS 6 /* per run: peak |y - y_M|, sum of |y - y_M| (closed blocks), the open block's sum, peak |u_a|, final error, the |y - y_M| limit (0: none) */

/* an AVX2 + FMA version beside the baseline one on x86-64 gcc, chosen at load time by what the CPU supports (not by
   its model: "arch=haswell" is never chosen on an AMD CPU), so a cached library is safe on any x86-64 machine */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && __GNUC__ >= 12
#define L1_CLONES __attribute__((target_clones("arch=x86-64-v3", "default")))
#elif defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define L1_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define L1_CLONES
#endif

typedef double v4 __attribute__((vector_size(32)));
typedef double v4u __attribute__((vector_size(32), aligned(8))); /* unaligned loads and stores */
#define LD(p) (*(const v4u *)(p))
typedef long v4l __attribute__((vector_size(32)));
/* |x| of each lane (the sign bit cleared: fabs, NaN included) and a lane-wise choice (mask lanes: -1, else 0) */
L1_INLINE v4 vabs(v4 x) { return (v4)((v4l)x & (v4l){~(1L << 63), ~(1L << 63), ~(1L << 63), ~(1L << 63)}); }
L1_INLINE v4 pick(v4l mask, v4 a, v4 b) { return (v4)((mask & (v4l)a) | (~mask & (v4l)b)); }

/* n entries of a block of the block-sparse matrix (columns c, values v: 4 each) times w: four accumulators hide the
   add latency, entry e into accumulator e % 4, the last n % 4 into the first. */
L1_INLINE v4 block_sum(const double *v, const int *c, long n, const double *restrict w)
{
  const v4 zero = {0.0, 0.0, 0.0, 0.0};
  v4 a0 = zero, a1 = zero, a2 = zero, a3 = zero;
  long e = 0;
  for (; e + 4 <= n; e += 4) {
    a0 += *(const v4u *)(v + 4 * e) * w[c[e]];
    a1 += *(const v4u *)(v + 4 * e + 4) * w[c[e + 1]];
    a2 += *(const v4u *)(v + 4 * e + 8) * w[c[e + 2]];
    a3 += *(const v4u *)(v + 4 * e + 12) * w[c[e + 3]];
  }
  for (; e < n; ++e) a0 += *(const v4u *)(v + 4 * e) * w[c[e]];
  return (a0 + a1) + (a2 + a3);
}

/* block i of the block-sparse matrix (ptr, col, val) times w */
L1_INLINE v4 block(long i, const long *ptr, const int *col, const double *val, const double *restrict w)
{
  return block_sum(val + 4 * ptr[i], col + ptr[i], ptr[i + 1] - ptr[i], w);
}

/* out[0 .. 4 nb) = the block-sparse matrix (ptr, col, val) times w. */
L1_INLINE void product(long nb, const long *ptr, const int *col, const double *val, const double *restrict w,
                       double *restrict out)
{
  for (long i = 0; i < nb; ++i) *(v4u *)(out + 4 * i) = block(i, ptr, col, val, w);
}

/* l1sym_affine for one run in rows mode (B = 1, no metrics: the simulator's run), 1.7x faster on the seed loop
   (36 -> 21 ns a sample, measured): the loop below for its one run, operation for operation -- the same entries
   (block_sum) into the same accumulators, so the same doubles (tests/test_affine.py: against a batch of two, which
   takes the loop below) -- without the batch's bookkeeping per sample: each block's entries found once per call,
   not per sample; the kept row's index counted, not divided; the row written straight into out (its NROW entries:
   the last block's lanes beyond them are not stored); the divergence test four states to a vector. */
L1_INLINE void one_run(long K, long k0, const long *ptr, const int *col, const double *val, const long *rptr,
                       const int *rcol, const double *rval, const double *R, const double *F, double *zw, long *bad,
                       long nx, double bound, double *out, long every)
{
  if (*bad >= 0) return;
  long next = (k0 + every - 1) / every * every; /* the next sample whose row is kept */
  double *dst = out ? out + next / every * NROW : NULL;
  /* the divergence test a block of 4 states at a time: lanes i < nx of blocks 0 .. nxb - 1 */
  const long nxb = nx <= 0 ? 0 : nx >= NZP ? NB : (nx + 3) / 4;
  const v4 bnd = {bound, bound, bound, bound};
  const double *sv[NB], *rv[NRB];
  const int *sc[NB], *rc[NRB];
  long sn[NB], rn[NRB];
  for (long i = 0; i < NB; ++i) sv[i] = val + 4 * ptr[i], sc[i] = col + ptr[i], sn[i] = ptr[i + 1] - ptr[i];
  for (long i = 0; i < NRB; ++i) rv[i] = rval + 4 * rptr[i], rc[i] = rcol + rptr[i], rn[i] = rptr[i + 1] - rptr[i];
  v4l watched[NB];
  for (long j = 0; j < NB; ++j)
    for (int l = 0; l < 4; ++l) watched[j][l] = 4 * j + l < nx ? -1 : 0;
  for (long k = 0; k < K; ++k) {
    const long ka = k0 + k;
    double *restrict w = zw + (k & 1) * NW;
    double *restrict wn = zw + (1 - (k & 1)) * NW;
    memcpy(w + NZP, R + k * NR, NR * sizeof(double));
    if (dst && ka == next) {
      for (long i = 0; i < NRB; ++i) {
        const v4 s = block_sum(rv[i], rc[i], rn[i], w);
        if (4 * i + 4 <= NROW)
          *(v4u *)(dst + 4 * i) = s;
        else
          for (long j = 0; 4 * i + j < NROW; ++j) dst[4 * i + j] = s[j];
      }
      dst += NROW;
      next += every;
    }
    v4l beyond = {0, 0, 0, 0};
    for (long j = 0; j < nxb; ++j) beyond |= watched[j] & ~(vabs(LD(w + 4 * j)) <= bnd);
    if (beyond[0] | beyond[1] | beyond[2] | beyond[3]) {
      *bad = ka;
      if (k & 1) memcpy(wn, w, NZP * sizeof(double)); /* the state where the caller reads it */
      return;
    }
    for (long i = 0; i < NB; ++i) *(v4u *)(wn + 4 * i) = block_sum(sv[i], sc[i], sn[i], w);
    if (F)
      for (int i = 0; i < NF; ++i) wn[i] += F[k * NF + i];
  }
  if (K & 1) memcpy(zw, zw + NW, NZP * sizeof(double));
}

L1_CLONES
void l1sym_affine(long K, long B, long per_run, long k0, long last, const long *ptr, const int *col, const double *val,
                  const long *rptr, const int *rcol, const double *rval, const double *R, const double *F, double *zw,
                  long *bad, long nx, double bound, double *out, long every, long kept, const double *ym, long ym_run,
                  const double *r_out, double *met, long m)
{
  if (B == 1 && !met) { /* one run, rows kept: its own loop (above) */
    one_run(K, k0, ptr, col, val, rptr, rcol, rval, R, F, zw, bad, nx, bound, out, every);
    return;
  }
  /* with per-run coefficients, runs in groups of GROUP, sample-major inside a group: the group's chains are
     independent (the CPU overlaps them) and its coefficients stay in L1.  Each run holds two w vectors (zw: B x 2 x
     NW), read and written in turn, so that z_{k+1} is written where it is read next: no copy per sample. */
  const long G = per_run ? GROUP : B;
  for (long g0 = 0; g0 < B; g0 += G) {
    const long g1 = g0 + G < B ? g0 + G : B;
    long next = (k0 + every - 1) / every * every; /* the next sample whose row is kept (rows mode) */
    for (long k = 0; k < K; ++k) {
      const long ka = k0 + k;
      const int keep = out && ka == next;
      for (long run = g0; run < g1; ++run) {
        if (bad[run] >= 0) continue;
        double *restrict w = zw + (2 * run + (k & 1)) * NW;
        double *restrict wn = zw + (2 * run + 1 - (k & 1)) * NW;
        const long o = per_run ? run : 0;
        memcpy(w + NZP, R + k * NR, NR * sizeof(double));
        double row[4 * NRB];
        if (met || keep) /* a row that is neither kept nor reduced is not computed */
          product(NRB, rptr + o * (NRB + 1), rcol, rval, w, row);
        int diverged = 0;
        for (long i = 0; i < nx; ++i) diverged |= !(fabs(w[i]) <= bound);
        if (met && !keep && !diverged && met[run * METRICS + 5] > 0.0) { /* beyond the run's own scale */
          const double lim = met[run * METRICS + 5];
          const double *y_M = ym + run * ym_run + ka * m;
          for (long i = 0; i < m; ++i) diverged |= !(fabs(row[i] - y_M[i]) <= lim);
        }
        if (keep) {
          memcpy(out + (run * kept + ka / every) * NROW, row, NROW * sizeof(double));
        } else if (met && !diverged) {
          double *mt = met + run * METRICS;
          const double *y_M = ym + run * ym_run + ka * m;
          for (long i = 0; i < m; ++i) {
            const double d = fabs(row[i] - y_M[i]), u = fabs(row[m + i]);
            if (d > mt[0]) mt[0] = d;
            mt[2] += d;
            if (u > mt[3]) mt[3] = u;
          }
          if ((ka & 63) == 63) { /* the sum in blocks of 64 samples: its rounding stays near the pairwise sum's */
            mt[1] += mt[2];
            mt[2] = 0.0;
          }
          if (ka == last) {
            double f = 0.0;
            for (long i = 0; i < m; ++i) {
              const double e = fabs(r_out[ka * m + i] - row[i]);
              if (e > f) f = e;
            }
            mt[4] = f;
          }
        }
        if (diverged) {
          bad[run] = ka;
          if (k & 1) memcpy(wn, w, NZP * sizeof(double)); /* the state where the caller reads it (below) */
          continue;
        }
        product(NB, ptr + o * (NB + 1), col, val, w, wn);
        if (F)
          for (int i = 0; i < NF; ++i) wn[i] += F[k * NF + i];
      }
      if (keep) next += every;
    }
  }
  if (K & 1) /* a running run's last state is in its second vector: back to the first, where the caller reads it */
    for (long run = 0; run < B; ++run)
      if (bad[run] < 0) memcpy(zw + 2 * run * NW, zw + (2 * run + 1) * NW, NZP * sizeof(double));
}

/* ---- the lanes kernel: a sweep's runs reduced to their metrics, four runs of one pattern per vector ----------------
 * Runs whose block-sparse patterns are the same (a sweep's draws of one delay-line shape) go in groups of four,
 * each group's w vectors interleaved (zw: G x 2 x NW x 4, the four runs innermost) and its coefficients too (val:
 * per entry 4 rows x 4 runs): one vector operation steps the group's four runs, where the kernel above steps one
 * run's four rows.  Each run's arithmetic is the kernel's own, operation for operation: the same entries in the
 * same order into the same four accumulators, summed as (a0 + a1) + (a2 + a3), so its numbers are the same doubles.
 * Per run (lane L = 4 g + l, its run lane_run[L]: the same run may fill a group's spare lanes, its copies' results
 * ignored): the divergence and the metrics as in l1sym_affine's metrics mode (no rows kept, no forcing). */

/* rows 4 i .. 4 i + 3 of the group's product for rows < nrows, two rows at a time (8 accumulators, in registers) */
L1_INLINE void product_lanes(long nb, long nrows, const long *ptr, const int *col, const double *val,
                                 const double *restrict w, double *restrict out)
{
  for (long i = 0; i < nb; ++i) {
    const long start = ptr[i], end = ptr[i + 1];
    for (long rr = 0; rr < 4 && 4 * i + rr < nrows; rr += 2) {
      const v4 zero = {0.0, 0.0, 0.0, 0.0};
      v4 a0 = zero, a1 = zero, a2 = zero, a3 = zero, b0 = zero, b1 = zero, b2 = zero, b3 = zero;
      const double *v = val + 4 * rr;
      long e = start;
      for (; e + 4 <= end; e += 4) {
        const v4 w0 = LD(w + 4 * col[e]), w1 = LD(w + 4 * col[e + 1]);
        const v4 w2 = LD(w + 4 * col[e + 2]), w3 = LD(w + 4 * col[e + 3]);
        a0 += LD(v + 16 * e) * w0;
        b0 += LD(v + 16 * e + 4) * w0;
        a1 += LD(v + 16 * e + 16) * w1;
        b1 += LD(v + 16 * e + 20) * w1;
        a2 += LD(v + 16 * e + 32) * w2;
        b2 += LD(v + 16 * e + 36) * w2;
        a3 += LD(v + 16 * e + 48) * w3;
        b3 += LD(v + 16 * e + 52) * w3;
      }
      for (; e < end; ++e) {
        const v4 w0 = LD(w + 4 * col[e]);
        a0 += LD(v + 16 * e) * w0;
        b0 += LD(v + 16 * e + 4) * w0;
      }
      *(v4u *)(out + 4 * (4 * i + rr)) = (a0 + a1) + (a2 + a3);
      *(v4u *)(out + 4 * (4 * i + rr + 1)) = (b0 + b1) + (b2 + b3);
    }
  }
}

L1_CLONES
void l1sym_affine_lanes(long K, long G, long k0, long last, const long *ptr, const int *col, const double *val,
                        const long *rptr, const int *rcol, const double *rval, const double *R, double *zw, long *bad,
                        long nx, double bound, const double *ym, long ym_run, const long *lane_run,
                        const double *r_out, double *met, long m)
{
  for (long g = 0; g < G; ++g) {
    long *gbad = bad + 4 * g;
    double *gmet = met + 4 * g * METRICS;
    const long *p = ptr + g * (NB + 1), *rp = rptr + g * (NRB + 1);
    const double *y_run[4];
    v4 mt[METRICS]; /* the group's metrics, a vector each (lane l: run lane_run[4 g + l]) */
    v4l live;
    for (int l = 0; l < 4; ++l) {
      y_run[l] = ym + lane_run[4 * g + l] * ym_run;
      for (int j = 0; j < METRICS; ++j) mt[j][l] = gmet[l * METRICS + j];
      live[l] = gbad[l] < 0 ? -1 : 0;
    }
    const v4 zero = {0.0, 0.0, 0.0, 0.0};
    const v4 bnd = {bound, bound, bound, bound};
    const v4l checked = mt[5] > zero; /* a run with its own |y - y_M| limit */
    for (long k = 0; k < K; ++k) {
      if (!(live[0] | live[1] | live[2] | live[3])) break;
      const long ka = k0 + k;
      double *restrict w = zw + (2 * g + (k & 1)) * NW * 4;
      double *restrict wn = zw + (2 * g + 1 - (k & 1)) * NW * 4;
      for (long j = 0; j < NR; ++j) {
        const double rj = R[k * NR + j];
        for (int l = 0; l < 4; ++l) w[4 * (NZP + j) + l] = rj;
      }
      double row[4 * 4 * NRB + 8]; /* rows x 4 runs (two rows at a time: one beyond the last) */
      product_lanes(NRB, NROW, rp, rcol, rval, w, row);
      /* the kernel's metrics mode, lane by lane as vectors: each lane's operations and their order as there */
      v4l diverged = {0, 0, 0, 0};
      for (long i = 0; i < nx; ++i) diverged |= ~(vabs(LD(w + 4 * i)) <= bnd);
      v4 y_M[m > 0 ? m : 1];
      for (long i = 0; i < m; ++i)
        for (int l = 0; l < 4; ++l) y_M[i][l] = y_run[l][ka * m + i];
      const v4l limited = ~diverged & checked;
      for (long i = 0; i < m; ++i) diverged |= limited & ~(vabs(LD(row + 4 * i) - y_M[i]) <= mt[5]);
      const v4l fresh = live & diverged;
      if (fresh[0] | fresh[1] | fresh[2] | fresh[3])
        for (int l = 0; l < 4; ++l)
          if (fresh[l]) gbad[l] = ka;
      const v4l ok = live & ~diverged;
      live = ok;
      for (long i = 0; i < m; ++i) {
        const v4 d = vabs(LD(row + 4 * i) - y_M[i]), u = vabs(LD(row + 4 * (m + i)));
        mt[0] = pick(ok & (d > mt[0]), d, mt[0]);
        mt[2] = pick(ok, mt[2] + d, mt[2]);
        mt[3] = pick(ok & (u > mt[3]), u, mt[3]);
      }
      if ((ka & 63) == 63) { /* the sum in blocks of 64 samples, as above */
        mt[1] = pick(ok, mt[1] + mt[2], mt[1]);
        mt[2] = pick(ok, zero, mt[2]);
      }
      if (ka == last) {
        v4 f = zero;
        for (long i = 0; i < m; ++i) {
          v4 ro;
          for (int l = 0; l < 4; ++l) ro[l] = r_out[ka * m + i];
          const v4 e = vabs(ro - LD(row + 4 * i));
          f = pick(e > f, e, f);
        }
        mt[4] = pick(ok, f, mt[4]);
      }
      product_lanes(NB, NZ, p, col, val, w, wn);
    }
    for (int l = 0; l < 4; ++l)
      for (int j = 0; j < METRICS; ++j) gmet[l * METRICS + j] = mt[j][l];
    if (K & 1) /* the group's last state is in its second vector: back to the first, where the next call reads it */
      memcpy(zw + 2 * g * NW * 4, zw + (2 * g + 1) * NW * 4, 4 * NW * sizeof(double));
  }
}
