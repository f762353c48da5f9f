/* omnictrl_qp.c: the interior point of omnictrl_qp.h.
 *
 * Notation (per inequality side): a' z <= beta, written a' z - beta - s + t = 0 with the
 * slack t >= 0 and multiplier lam >= 0, and for a soft row the row's slack s >= 0 with
 * multiplier lam_s, where stationarity in s reads rho - lam - lam_s = 0 (hard: s = 0). The
 * Newton step eliminates t, s and their multipliers side by side:
 *
 *   dlam = sigma (a' dz + rt),  sigma = 1 / (t / lam + s / lam_s)   (hard: lam / t),
 *   rt   = r_i - r_c / lam + (r_cs + s r_s) / lam_s                 (hard: r_i - r_c / lam),
 *
 * with r_i the side's residual, r_s the slack's stationarity residual and r_c = t lam - target,
 * r_cs = s lam_s - target the complementarity residuals. What is left is an equality-
 * constrained LQ in (x, u) whose stage Hessians gain sigma a a' and whose gradients gain
 * sigma rt a: a backward Riccati sweep factorises it (P_k, K_k and the Cholesky factor of
 * each stage's input Hessian, which depend only on sigma), a backward and a forward
 * substitution solve it for the predictor's and the corrector's right-hand sides.
 */
#include "omnictrl_qp.h"

#include <math.h>
#include <string.h>

#define NX OC_QP_NX
#define NU OC_NU
#define NS OC_N
#define M OC_QP_M
#define FRACTION ((oc_real)0.995)
#define THETA ((oc_real)1) /* a side's least starting slack (rows' units) */

typedef oc_real real;

/* Small dense kernels (column-major), each written with the independent outputs innermost:
 * the compiler unrolls them at the fixed sizes, and no output waits on a chain of additions. */
static inline void mm_nn(int m, int n, int l, const real* A, const real* B, real* C) { /* C = A B, A m x l, B l x n */
  int i, j, c;
  for (c = 0; c < n; ++c) {
    real* cc = C + m * c;
    for (i = 0; i < m; ++i) cc[i] = 0;
    for (j = 0; j < l; ++j) {
      real b = B[j + l * c];
      const real* aj = A + m * j;
      for (i = 0; i < m; ++i) cc[i] += aj[i] * b;
    }
  }
}

static inline void mm_tn_add(int m, int n, int l, const real* A, const real* B, real* C) { /* C += A' B, A l x m, B l x n */
  int i, j, c;
  for (c = 0; c < n; ++c) {
    real acc[OC_QP_NX > OC_NU ? OC_QP_NX : OC_NU];
    const real* bc = B + l * c;
    for (i = 0; i < m; ++i) acc[i] = 0;
    for (j = 0; j < l; ++j) {
      real b = bc[j];
      for (i = 0; i < m; ++i) acc[i] += A[j + l * i] * b;
    }
    for (i = 0; i < m; ++i) C[i + m * c] += acc[i];
  }
}

static inline void mv_n_add(int m, int l, const real* A, const real* x, real* y) { /* y += A x, A m x l */
  int i, j;
  for (j = 0; j < l; ++j) {
    real b = x[j];
    const real* aj = A + m * j;
    for (i = 0; i < m; ++i) y[i] += aj[i] * b;
  }
}

static inline void mv_t_add(int m, int l, const real* A, const real* x, real* y) { /* y += A' x, A l x m */
  int i, j;
  for (j = 0; j < l; ++j) {
    real b = x[j];
    for (i = 0; i < m; ++i) y[i] += A[j + l * i] * b;
  }
}

/* y = -(L L')^{-1} b for the stage's input Hessian factor L (lower, NU x NU, column-major). */
static void chol_solve_neg(const real* L, const real* b, real* out) {
  real y[NU];
  int i, j;
  for (i = 0; i < NU; ++i) {
    real v = b[i];
    for (j = 0; j < i; ++j) v -= L[i + NU * j] * y[j];
    y[i] = v / L[i + NU * i];
  }
  for (i = NU - 1; i >= 0; --i) {
    real v = y[i];
    for (j = i + 1; j < NU; ++j) v -= L[j + NU * i] * y[j];
    y[i] = v / L[i + NU * i];
  }
  for (i = 0; i < NU; ++i) out[i] = -y[i];
}

static int upper_on(const oc_qp* p, int k, int j) { return p->ghi[k][j] < INFINITY; }
static int lower_on(const oc_qp* p, int k, int j) { return p->glo[k][j] > -INFINITY; }
static int soft(const oc_qp* p, int k, int j) { return p->rho[k][j] > 0; }

/* C_kj x_k + D_kj u_k (D only for k < N) */
static real row_value(const oc_qp* p, int k, int j, const real* x, const real* u) {
  real v = 0;
  int i;
  for (i = 0; i < NX; ++i) v += p->C[k][j][i] * x[i];
  if (k < NS)
    for (i = 0; i < NU; ++i) v += p->D[k][j][i] * u[i];
  return v;
}

/* Everything a side needs in one place: value of t, lam (and s, lam_s for a soft row). */
static void start(oc_qp* p) {
  int k, i, j;
  real mu0 = 1;
  memcpy(p->x[0], p->x0, sizeof(p->x0));
  for (k = 0; k < NS; ++k)
    for (i = 0; i < NU; ++i) {
      real lo = p->ulo[k][i], hi = p->uhi[k][i], w = hi - lo, v = p->u[k][i];
      real in = (real)0.05 * w;
      if (!(v > lo + in)) v = lo + in;
      if (!(v < hi - in)) v = hi - in;
      p->u[k][i] = v;
      p->tb[k][2 * i] = hi - v;
      p->tb[k][2 * i + 1] = v - lo;
      p->lb[k][2 * i] = mu0 / p->tb[k][2 * i];
      p->lb[k][2 * i + 1] = mu0 / p->tb[k][2 * i + 1];
    }
  /* the states by the dynamics, from the bounded inputs */
  for (k = 0; k < NS; ++k)
    for (i = 0; i < NX; ++i) {
      real v = p->b[k][i];
      for (j = 0; j < NX; ++j) v += p->A[k][i + NX * j] * p->x[k][j];
      for (j = 0; j < NU; ++j) v += p->B[k][i + NX * j] * p->u[k][j];
      p->x[k + 1][i] = v;
    }
  memset(p->pi, 0, sizeof(p->pi));
  for (k = 0; k <= NS; ++k)
    for (j = 0; j < M; ++j) {
      real v = j < p->nrow[k] ? row_value(p, k, j, p->x[k], k < NS ? p->u[k] : NULL) : 0;
      int sd;
      for (sd = 0; sd < 2; ++sd) {
        int e = 2 * j + sd, on = j < p->nrow[k] && (sd == 0 ? upper_on(p, k, j) : lower_on(p, k, j));
        real gap = sd == 0 ? p->ghi[k][j] - v : v - p->glo[k][j];
        if (!on) {
          p->tg[k][e] = 1;
          p->lg[k][e] = 0;
          p->sg[k][e] = 0;
          p->lsg[k][e] = 0;
          continue;
        }
        if (soft(p, k, j)) {
          /* t - s = gap exactly (the side's residual starts at zero) and lam + lam_s = rho
           * (so does the slack's): a kept row starts with its slack nearly zero, the
           * penalty's multiplier on it, as it ends */
          real rho = p->rho[k][j], ls = rho - mu0 / (gap > 0 ? gap + THETA : THETA);
          if (ls < (real)0.5 * rho) ls = (real)0.5 * rho;
          p->lsg[k][e] = ls;
          p->sg[k][e] = (gap < 0 ? -gap : 0) + mu0 / ls;
          p->tg[k][e] = p->sg[k][e] + gap;
          p->lg[k][e] = rho - ls;
          continue;
        } else {
          p->tg[k][e] = gap > THETA ? gap : THETA;
          p->sg[k][e] = 0;
          p->lsg[k][e] = 0;
        }
        p->lg[k][e] = mu0 / p->tg[k][e];
      }
    }
}

/* The KKT residuals of the iterate; their max norms and mu in p->stats; returns the number
 * of complementarity pairs. */
static int residuals(oc_qp* p) {
  int k, i, j, n = 0;
  real rs = 0, re = 0, ri = 0, comp = 0, smax = 0, lmax = 0;
  for (k = 0; k < NS; ++k) {
    const real *x = p->x[k], *u = p->u[k], *pk = p->pi[k];
    for (i = 0; i < NU; ++i) {
      real v = p->Rd[k][i] * u[i] + p->r[k][i] + p->lb[k][2 * i] - p->lb[k][2 * i + 1];
      for (j = 0; j < NX; ++j) v += p->B[k][j + NX * i] * pk[j];
      p->ru[k][i] = v;
    }
    for (i = 0; i < NX; ++i) {
      real v = p->b[k][i] - p->x[k + 1][i];
      for (j = 0; j < NX; ++j) v += p->A[k][i + NX * j] * x[j];
      for (j = 0; j < NU; ++j) v += p->B[k][i + NX * j] * u[j];
      p->re[k][i] = v;
      if (fabs(v) > re) re = fabs(v);
    }
    if (k > 0)
      for (i = 0; i < NX; ++i) {
        real v = p->Qd[k][i] * x[i] + p->q[k][i] - p->pi[k - 1][i];
        for (j = 0; j < NX; ++j) v += p->A[k][j + NX * i] * pk[j];
        p->rx[k][i] = v;
      }
    for (i = 0; i < NU; ++i) {
      real a = u[i] - p->uhi[k][i] + p->tb[k][2 * i], b = p->ulo[k][i] - u[i] + p->tb[k][2 * i + 1];
      p->rib[k][2 * i] = a;
      p->rib[k][2 * i + 1] = b;
      if (fabs(a) > ri) ri = fabs(a);
      if (fabs(b) > ri) ri = fabs(b);
      comp += p->tb[k][2 * i] * p->lb[k][2 * i] + p->tb[k][2 * i + 1] * p->lb[k][2 * i + 1];
      n += 2;
    }
  }
  for (i = 0; i < NX; ++i) p->rx[NS][i] = p->Qd[NS][i] * p->x[NS][i] + p->q[NS][i] - p->pi[NS - 1][i];
  for (k = 0; k <= NS; ++k)
    for (j = 0; j < p->nrow[k]; ++j) {
      real v = row_value(p, k, j, p->x[k], k < NS ? p->u[k] : NULL), dl = 0;
      int sd;
      for (sd = 0; sd < 2; ++sd) {
        int e = 2 * j + sd;
        real r;
        if (!(sd == 0 ? upper_on(p, k, j) : lower_on(p, k, j))) {
          p->rig[k][e] = 0;
          p->rsg[k][e] = 0;
          continue;
        }
        r = (sd == 0 ? v - p->ghi[k][j] : p->glo[k][j] - v) - p->sg[k][e] + p->tg[k][e];
        p->rig[k][e] = r;
        if (fabs(r) > ri) ri = fabs(r);
        comp += p->tg[k][e] * p->lg[k][e];
        n += 1;
        dl += sd == 0 ? p->lg[k][e] : -p->lg[k][e];
        if (soft(p, k, j)) {
          real s = p->rho[k][j] - p->lg[k][e] - p->lsg[k][e];
          p->rsg[k][e] = s;
          if (fabs(s) > rs) rs = fabs(s);
          comp += p->sg[k][e] * p->lsg[k][e];
          n += 1;
          if (p->sg[k][e] > smax) smax = p->sg[k][e];
        } else {
          p->rsg[k][e] = 0;
        }
      }
      /* the row's multipliers in the stationarity of x_k (k >= 1) and u_k */
      if (k > 0)
        for (i = 0; i < NX; ++i) p->rx[k][i] += dl * p->C[k][j][i];
      if (k < NS)
        for (i = 0; i < NU; ++i) p->ru[k][i] += dl * p->D[k][j][i];
    }
  for (k = 0; k < NS; ++k)
    for (i = 0; i < NU; ++i)
      if (fabs(p->ru[k][i]) > rs) rs = fabs(p->ru[k][i]);
  for (k = 1; k <= NS; ++k)
    for (i = 0; i < NX; ++i)
      if (fabs(p->rx[k][i]) > rs) rs = fabs(p->rx[k][i]);
  /* the multipliers' scale, for the stationarity test */
  for (k = 0; k < NS; ++k)
    for (i = 0; i < 2 * NU; ++i)
      if (p->lb[k][i] > lmax) lmax = p->lb[k][i];
  for (k = 0; k <= NS; ++k)
    for (i = 0; i < 2 * p->nrow[k]; ++i) {
      if (p->lg[k][i] > lmax) lmax = p->lg[k][i];
      if (p->lsg[k][i] > lmax) lmax = p->lsg[k][i];
    }
  p->lam_max = lmax;
  p->stats.res_stat = rs;
  p->stats.res_eq = re;
  p->stats.res_ineq = ri;
  p->stats.mu = n > 0 ? comp / n : 0;
  p->stats.max_slack = smax;
  return n;
}

/* sigma of every side, and the factorisation: P_k, K_k, chol(Huu_k). 0 if a stage's input
 * Hessian is not positive definite (a non-finite iterate). */
static int factorise(oc_qp* p) {
  int k, i, j, c, e;
  real PA[NX * NX], PB[NX * NU], H[NU * NU], Hux[NU * NX];
  for (k = 0; k < NS; ++k)
    for (e = 0; e < 2 * NU; ++e) p->sib[k][e] = p->lb[k][e] / p->tb[k][e];
  for (k = 0; k <= NS; ++k)
    for (j = 0; j < p->nrow[k]; ++j)
      for (e = 2 * j; e < 2 * j + 2; ++e) {
        if (!((e & 1) ? lower_on(p, k, j) : upper_on(p, k, j))) {
          p->sig[k][e] = 0;
        } else if (soft(p, k, j)) {
          p->sig[k][e] = 1 / (p->tg[k][e] / p->lg[k][e] + p->sg[k][e] / p->lsg[k][e]);
        } else {
          p->sig[k][e] = p->lg[k][e] / p->tg[k][e];
        }
      }
  /* P_N = diag(Qd_N) + sum sigma C C' */
  for (k = NS; k >= 0; --k) {
    real* P = p->P[k];
    if (k == NS) {
      memset(P, 0, sizeof(p->P[k]));
      for (i = 0; i < NX; ++i) P[i + NX * i] = p->Qd[k][i];
      for (j = 0; j < p->nrow[k]; ++j) {
        real s = p->sig[k][2 * j] + p->sig[k][2 * j + 1];
        const real* cr = p->C[k][j];
        for (c = 0; c < NX; ++c)
          for (i = 0; i < NX; ++i) P[i + NX * c] += s * cr[i] * cr[c];
      }
      continue;
    }
    {
      const real *Pn = p->P[k + 1], *A = p->A[k], *B = p->B[k];
      real *L = p->Lc[k], *K = p->K[k];
      /* PA = Pn A, PB = Pn B */
      mm_nn(NX, NX, NX, Pn, A, PA);
      mm_nn(NX, NU, NX, Pn, B, PB);
      /* H = diag(Rd + bound sigmas) + sum sigma D D' + B' PB; Hux = sum sigma D C' + B' PA */
      memset(H, 0, sizeof(H));
      memset(Hux, 0, sizeof(Hux));
      for (i = 0; i < NU; ++i) H[i + NU * i] = p->Rd[k][i] + p->sib[k][2 * i] + p->sib[k][2 * i + 1];
      mm_tn_add(NU, NU, NX, B, PB, H);
      mm_tn_add(NU, NX, NX, B, PA, Hux);
      for (j = 0; j < p->nrow[k]; ++j) {
        real s = p->sig[k][2 * j] + p->sig[k][2 * j + 1];
        const real *cr = p->C[k][j], *dr = p->D[k][j];
        if (s == 0) continue;
        for (c = 0; c < NU; ++c)
          for (i = 0; i < NU; ++i) H[i + NU * c] += s * dr[i] * dr[c];
        for (c = 0; c < NX; ++c)
          for (i = 0; i < NU; ++i) Hux[i + NU * c] += s * dr[i] * cr[c];
      }
      /* Cholesky H = L L' (lower, column-major) */
      for (c = 0; c < NU; ++c) {
        real d = H[c + NU * c];
        for (j = 0; j < c; ++j) d -= L[c + NU * j] * L[c + NU * j];
        if (!(d > 0)) return 0;
        d = sqrt(d);
        L[c + NU * c] = d;
        for (i = c + 1; i < NU; ++i) {
          real v = H[i + NU * c];
          for (j = 0; j < c; ++j) v -= L[i + NU * j] * L[c + NU * j];
          L[i + NU * c] = v / d;
        }
        for (i = 0; i < c; ++i) L[i + NU * c] = 0;
      }
      /* K = -H^{-1} Hux, column by column */
      for (c = 0; c < NX; ++c) chol_solve_neg(L, Hux + NU * c, K + NU * c);
      if (k == 0) break;
      /* P_k = diag(Qd) + sum sigma C C' + A' PA + Hux' K (symmetrised) */
      memset(P, 0, sizeof(p->P[k]));
      for (i = 0; i < NX; ++i) P[i + NX * i] = p->Qd[k][i];
      mm_tn_add(NX, NX, NX, A, PA, P);
      mm_tn_add(NX, NX, NU, Hux, K, P);
      for (j = 0; j < p->nrow[k]; ++j) {
        real s = p->sig[k][2 * j] + p->sig[k][2 * j + 1];
        const real* cr = p->C[k][j];
        if (s == 0) continue;
        for (c = 0; c < NX; ++c)
          for (i = 0; i < NX; ++i) P[i + NX * c] += s * cr[i] * cr[c];
      }
      for (c = 0; c < NX; ++c)
        for (i = c + 1; i < NX; ++i) P[i + NX * c] = P[c + NX * i] = (real)0.5 * (P[i + NX * c] + P[c + NX * i]);
    }
  }
  return 1;
}

/* The Newton step for the complementarity residuals rcb, rcg, rcs (filled by the caller). */
static void newton(oc_qp* p) {
  int k, i, j, e;
  real qt[NX], rt[NU], g[NX];
  /* each side's sigma * rt */
  for (k = 0; k < NS; ++k)
    for (e = 0; e < 2 * NU; ++e) p->wb[k][e] = p->sib[k][e] * (p->rib[k][e] - p->rcb[k][e] / p->lb[k][e]);
  for (k = 0; k <= NS; ++k)
    for (j = 0; j < p->nrow[k]; ++j)
      for (e = 2 * j; e < 2 * j + 2; ++e) {
        real r;
        if (p->sig[k][e] == 0) {
          p->wg[k][e] = 0;
          continue;
        }
        r = p->rig[k][e] - p->rcg[k][e] / p->lg[k][e];
        if (soft(p, k, j)) r += (p->rcs[k][e] + p->sg[k][e] * p->rsg[k][e]) / p->lsg[k][e];
        p->wg[k][e] = p->sig[k][e] * r;
      }
  /* backward substitution */
  for (k = NS; k >= 0; --k) {
    for (i = 0; i < NX; ++i) qt[i] = k > 0 ? p->rx[k][i] : 0;
    if (k < NS)
      for (i = 0; i < NU; ++i) rt[i] = p->ru[k][i] + p->wb[k][2 * i] - p->wb[k][2 * i + 1];
    for (j = 0; j < p->nrow[k]; ++j) {
      real w = p->wg[k][2 * j] - p->wg[k][2 * j + 1];
      if (w == 0) continue;
      for (i = 0; i < NX; ++i) qt[i] += w * p->C[k][j][i];
      if (k < NS)
        for (i = 0; i < NU; ++i) rt[i] += w * p->D[k][j][i];
    }
    if (k == NS) {
      memcpy(p->pv[NS], qt, sizeof(qt));
      continue;
    }
    {
      const real *Pn = p->P[k + 1], *pn = p->pv[k + 1], *A = p->A[k], *B = p->B[k], *L = p->Lc[k], *K = p->K[k];
      real *hu = p->hu[k], *kf = p->kff[k];
      memcpy(g, pn, sizeof(g));
      mv_n_add(NX, NX, Pn, p->re[k], g);
      memcpy(hu, rt, sizeof(rt));
      mv_t_add(NU, NX, B, g, hu);
      chol_solve_neg(L, hu, kf);
      if (k > 0) {
        real* pk = p->pv[k];
        memcpy(pk, qt, sizeof(qt));
        mv_t_add(NX, NX, A, g, pk);
        mv_t_add(NX, NU, K, hu, pk);
      }
    }
  }
  /* forward substitution */
  memset(p->dx[0], 0, sizeof(p->dx[0]));
  for (k = 0; k < NS; ++k) {
    const real *A = p->A[k], *B = p->B[k], *K = p->K[k], *Pn = p->P[k + 1], *pn = p->pv[k + 1];
    real *dxk = p->dx[k], *du = p->du[k], *dxn = p->dx[k + 1];
    memcpy(du, p->kff[k], sizeof(p->kff[k]));
    mv_n_add(NU, NX, K, dxk, du);
    memcpy(dxn, p->re[k], sizeof(p->re[k]));
    mv_n_add(NX, NX, A, dxk, dxn);
    mv_n_add(NX, NU, B, du, dxn);
    memcpy(p->dpi[k], pn, sizeof(p->pv[k + 1]));
    mv_n_add(NX, NX, Pn, dxn, p->dpi[k]);
  }
  /* the sides' steps */
  for (k = 0; k < NS; ++k)
    for (i = 0; i < NU; ++i)
      for (e = 2 * i; e < 2 * i + 2; ++e) {
        real ad = (e & 1) ? -p->du[k][i] : p->du[k][i];
        real dl = p->sib[k][e] * ad + p->wb[k][e];
        p->dlb[k][e] = dl;
        p->dtb[k][e] = -(p->rcb[k][e] + p->tb[k][e] * dl) / p->lb[k][e];
      }
  for (k = 0; k <= NS; ++k)
    for (j = 0; j < p->nrow[k]; ++j) {
      real av = row_value(p, k, j, p->dx[k], k < NS ? p->du[k] : NULL);
      for (e = 2 * j; e < 2 * j + 2; ++e) {
        real dl;
        if (p->sig[k][e] == 0) {
          p->dlg[k][e] = p->dtg[k][e] = p->dsg[k][e] = p->dlsg[k][e] = 0;
          continue;
        }
        dl = p->sig[k][e] * ((e & 1) ? -av : av) + p->wg[k][e];
        p->dlg[k][e] = dl;
        p->dtg[k][e] = -(p->rcg[k][e] + p->tg[k][e] * dl) / p->lg[k][e];
        if (soft(p, k, j)) {
          real dls = p->rsg[k][e] - dl;
          p->dlsg[k][e] = dls;
          p->dsg[k][e] = -(p->rcs[k][e] + p->sg[k][e] * dls) / p->lsg[k][e];
        } else {
          p->dlsg[k][e] = p->dsg[k][e] = 0;
        }
      }
    }
}

static real max_step(const real* v, const real* dv, int n, real a) {
  int i;
  for (i = 0; i < n; ++i)
    if (dv[i] < 0 && -v[i] / dv[i] < a) a = -v[i] / dv[i];
  return a;
}

/* The largest step in (0, 1] that keeps every slack and multiplier nonnegative. */
static real step_length(const oc_qp* p) {
  real a = 1;
  int k;
  for (k = 0; k < NS; ++k) {
    a = max_step(p->tb[k], p->dtb[k], 2 * NU, a);
    a = max_step(p->lb[k], p->dlb[k], 2 * NU, a);
  }
  for (k = 0; k <= NS; ++k) {
    int n = 2 * p->nrow[k];
    a = max_step(p->tg[k], p->dtg[k], n, a);
    a = max_step(p->lg[k], p->dlg[k], n, a);
    a = max_step(p->sg[k], p->dsg[k], n, a);
    a = max_step(p->lsg[k], p->dlsg[k], n, a);
  }
  return a;
}

/* Mean complementarity after a step a along the current direction. */
static real mu_after(const oc_qp* p, real a, int n) {
  real s = 0;
  int k, e;
  for (k = 0; k < NS; ++k)
    for (e = 0; e < 2 * NU; ++e) s += (p->tb[k][e] + a * p->dtb[k][e]) * (p->lb[k][e] + a * p->dlb[k][e]);
  for (k = 0; k <= NS; ++k)
    for (e = 0; e < 2 * p->nrow[k]; ++e) {
      if (p->sig[k][e] == 0) continue;
      s += (p->tg[k][e] + a * p->dtg[k][e]) * (p->lg[k][e] + a * p->dlg[k][e]);
      s += (p->sg[k][e] + a * p->dsg[k][e]) * (p->lsg[k][e] + a * p->dlsg[k][e]);
    }
  return n > 0 ? s / n : 0;
}

static void take_step(oc_qp* p, real a) {
  int k, i, e;
  for (k = 0; k < NS; ++k) {
    for (i = 0; i < NX; ++i) {
      p->x[k + 1][i] += a * p->dx[k + 1][i];
      p->pi[k][i] += a * p->dpi[k][i];
    }
    for (i = 0; i < NU; ++i) p->u[k][i] += a * p->du[k][i];
    for (e = 0; e < 2 * NU; ++e) {
      p->tb[k][e] += a * p->dtb[k][e];
      p->lb[k][e] += a * p->dlb[k][e];
    }
  }
  for (k = 0; k <= NS; ++k)
    for (e = 0; e < 2 * p->nrow[k]; ++e) {
      p->tg[k][e] += a * p->dtg[k][e];
      p->lg[k][e] += a * p->dlg[k][e];
      p->sg[k][e] += a * p->dsg[k][e];
      p->lsg[k][e] += a * p->dlsg[k][e];
    }
}

/* The complementarity residuals for a target mu, with the predictor's second-order term
 * when corr is set. */
static void comp_rhs(oc_qp* p, real target, int corr) {
  int k, e;
  for (k = 0; k < NS; ++k)
    for (e = 0; e < 2 * NU; ++e) p->rcb[k][e] = p->tb[k][e] * p->lb[k][e] + (corr ? p->atb[k][e] * p->alb[k][e] : 0) - target;
  for (k = 0; k <= NS; ++k)
    for (e = 0; e < 2 * p->nrow[k]; ++e) {
      p->rcg[k][e] = p->tg[k][e] * p->lg[k][e] + (corr ? p->atg[k][e] * p->alg[k][e] : 0) - target;
      p->rcs[k][e] = p->sg[k][e] * p->lsg[k][e] + (corr ? p->asg[k][e] * p->alsg[k][e] : 0) - target;
    }
}

static int finite_iterate(const oc_qp* p) {
  int k, i;
  for (k = 1; k <= NS; ++k)
    for (i = 0; i < NX; ++i)
      if (!isfinite(p->x[k][i])) return 0;
  for (k = 0; k < NS; ++k)
    for (i = 0; i < NU; ++i)
      if (!isfinite(p->u[k][i])) return 0;
  return 1;
}

int oc_qp_solve(oc_qp* p, int max_iter, real tol) {
  int it, n, k, i;
  real gscale = 0;
  for (k = 0; k <= NS; ++k)
    for (i = 0; i < NX; ++i)
      if (fabs(p->q[k][i]) > gscale) gscale = fabs(p->q[k][i]);
  for (k = 0; k < NS; ++k)
    for (i = 0; i < NU; ++i)
      if (fabs(p->r[k][i]) > gscale) gscale = fabs(p->r[k][i]);
  if (!isfinite(gscale)) return OC_QP_NONFINITE;
  start(p);
  for (it = 0;; ++it) {
    real mu, a, mu_aff, sc;
    n = residuals(p);
    mu = p->stats.mu;
    p->stats.iterations = it;
    if (!finite_iterate(p) || !isfinite(mu) || !isfinite(p->stats.res_stat)) return OC_QP_NONFINITE;
    p->stats.res_stat /= 1 + (gscale > p->lam_max ? gscale : p->lam_max);
    if (p->stats.res_stat <= tol && p->stats.res_eq <= tol && p->stats.res_ineq <= tol && mu <= (real)1e-3 * tol) return OC_QP_SOLVED;
    if (it >= max_iter) return OC_QP_CAPPED;
    /* near the solution the Newton system can lose definiteness to round-off (a slack at
     * 1e-16): the iterate stands, for the caller to judge by its residuals */
    if (!factorise(p)) return OC_QP_STALLED;
    /* predictor: the affine step */
    comp_rhs(p, 0, 0);
    newton(p);
    a = step_length(p);
    mu_aff = mu_after(p, a, n);
    memcpy(p->atb, p->dtb, sizeof(p->atb));
    memcpy(p->alb, p->dlb, sizeof(p->alb));
    memcpy(p->atg, p->dtg, sizeof(p->atg));
    memcpy(p->alg, p->dlg, sizeof(p->alg));
    memcpy(p->asg, p->dsg, sizeof(p->asg));
    memcpy(p->alsg, p->dlsg, sizeof(p->alsg));
    /* corrector: centred on (mu_aff / mu)^3 mu, with the affine step's second-order term */
    sc = mu > 0 ? mu_aff / mu : 0;
    comp_rhs(p, sc * sc * sc * mu, 1);
    newton(p);
    a = FRACTION * step_length(p);
    if (a > 1) a = 1;
    take_step(p, a);
  }
}
