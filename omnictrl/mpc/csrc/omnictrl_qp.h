/* omnictrl_qp.h: the exported NMPC's QP, a primal-dual interior point on the Riccati recursion
 * (C99, no heap; sizes fixed at export by omnictrl_rti_data.h, or for the Python RTI by
 * omnictrl.mpc.ipqp, which defines OC_QP_STANDALONE, the sizes and oc_real before including it).
 *
 * The problem, in the deviations x_k (k = 0..N, x_0 given) and u_k (k = 0..N-1):
 *
 *   min  sum_k 1/2 x_k' diag(Qd_k) x_k + q_k' x_k + 1/2 u_k' diag(Rd_k) u_k + r_k' u_k
 *        + 1/2 x_N' diag(Qd_N) x_N + q_N' x_N  +  sum over soft rows rho (s_lo + s_hi)
 *   s.t. x_{k+1} = A_k x_k + B_k u_k + b_k
 *        ulo_k <= u_k <= uhi_k                                       (hard)
 *        glo_kj - s_lo <= C_kj x_k + D_kj u_k <= ghi_kj + s_hi,  s >= 0 (row j of stage k;
 *                                                 rho_kj = 0: hard, s = 0)
 *
 * A soft row's slack costs rho per unit (an exact L1 penalty: where the rows can be kept and
 * rho exceeds their multipliers, the solution is the hard problem's; where they cannot, the QP
 * stays solvable and the slacks say by how much). Each iteration is Mehrotra's predictor-
 * corrector: one factorisation of the Newton system (a backward Riccati sweep whose cost does
 * not depend on which rows are active) and two solves with it. So the solve's worst case is
 * its iteration cap times one iteration; it stops earlier when the KKT residuals are below the
 * tolerance. The result is certified by those residuals, computed here, not claimed.
 */
#ifndef OMNICTRL_QP_H
#define OMNICTRL_QP_H

#ifndef OC_QP_STANDALONE
#include "omnictrl_rti_data.h" /* OC_N, OC_NU, OC_QP_ROWS and oc_real; standalone: defined before */
#endif

#ifdef __cplusplus
extern "C" {
#endif

#define OC_QP_NX 6
#define OC_QP_M (OC_QP_ROWS > 0 ? OC_QP_ROWS : 1)

/* Return codes of oc_qp_solve. */
#define OC_QP_SOLVED 0
#define OC_QP_CAPPED 1     /* the cap was reached before the residuals met the tolerance */
#define OC_QP_NONFINITE 2  /* a non-finite value in the data or the iterate */
#define OC_QP_STALLED 3    /* the Newton system lost definiteness (to round-off, near a solution) */

typedef struct {
  int iterations;   /* iterations of the last solve */
  oc_real res_stat; /* its KKT residuals: stationarity (relative to 1 + the largest gradient entry or multiplier) */
  oc_real res_eq;   /* dynamics */
  oc_real res_ineq; /* rows and bounds */
  oc_real mu;       /* mean complementarity */
  oc_real max_slack;/* largest slack of a soft row (in the row's units) */
} oc_qp_stats;

typedef struct {
  /* the data, filled by the caller (matrices column-major) */
  oc_real A[OC_N][OC_QP_NX * OC_QP_NX], B[OC_N][OC_QP_NX * OC_NU], b[OC_N][OC_QP_NX];
  oc_real Qd[OC_N + 1][OC_QP_NX], q[OC_N + 1][OC_QP_NX], Rd[OC_N][OC_NU], r[OC_N][OC_NU];
  oc_real ulo[OC_N][OC_NU], uhi[OC_N][OC_NU];
  int nrow[OC_N + 1];
  oc_real C[OC_N + 1][OC_QP_M][OC_QP_NX], D[OC_N + 1][OC_QP_M][OC_NU];
  oc_real glo[OC_N + 1][OC_QP_M], ghi[OC_N + 1][OC_QP_M], rho[OC_N + 1][OC_QP_M];
  oc_real x0[OC_QP_NX];
  /* the iterate; x and u are the solution after a solve (x, u on entry: the starting guess) */
  oc_real x[OC_N + 1][OC_QP_NX], u[OC_N][OC_NU], pi[OC_N][OC_QP_NX];
  oc_real tb[OC_N][2 * OC_NU], lb[OC_N][2 * OC_NU];           /* bounds: upper, lower side */
  oc_real tg[OC_N + 1][2 * OC_QP_M], lg[OC_N + 1][2 * OC_QP_M]; /* rows: [2 j] upper, [2 j + 1] lower */
  oc_real sg[OC_N + 1][2 * OC_QP_M], lsg[OC_N + 1][2 * OC_QP_M];/* soft rows' slacks and their multipliers */
  /* work */
  oc_real P[OC_N + 1][OC_QP_NX * OC_QP_NX], pv[OC_N + 1][OC_QP_NX];
  oc_real K[OC_N][OC_NU * OC_QP_NX], Lc[OC_N][OC_NU * OC_NU], kff[OC_N][OC_NU], hu[OC_N][OC_NU];
  oc_real ru[OC_N][OC_NU], rx[OC_N + 1][OC_QP_NX], re[OC_N][OC_QP_NX];
  oc_real rib[OC_N][2 * OC_NU], rig[OC_N + 1][2 * OC_QP_M], rsg[OC_N + 1][2 * OC_QP_M];
  oc_real sib[OC_N][2 * OC_NU], sig[OC_N + 1][2 * OC_QP_M];   /* sigma of each side */
  oc_real rcb[OC_N][2 * OC_NU], rcg[OC_N + 1][2 * OC_QP_M], rcs[OC_N + 1][2 * OC_QP_M];
  oc_real wb[OC_N][2 * OC_NU], wg[OC_N + 1][2 * OC_QP_M];
  oc_real dx[OC_N + 1][OC_QP_NX], du[OC_N][OC_NU], dpi[OC_N][OC_QP_NX];
  oc_real dtb[OC_N][2 * OC_NU], dlb[OC_N][2 * OC_NU];
  oc_real dtg[OC_N + 1][2 * OC_QP_M], dlg[OC_N + 1][2 * OC_QP_M], dsg[OC_N + 1][2 * OC_QP_M], dlsg[OC_N + 1][2 * OC_QP_M];
  oc_real atb[OC_N][2 * OC_NU], alb[OC_N][2 * OC_NU];           /* the predictor's step, for the corrector */
  oc_real atg[OC_N + 1][2 * OC_QP_M], alg[OC_N + 1][2 * OC_QP_M], asg[OC_N + 1][2 * OC_QP_M], alsg[OC_N + 1][2 * OC_QP_M];
  oc_real lam_max;
  oc_qp_stats stats;
} oc_qp;

/* Solve from the starting guess in qp->x, qp->u (x[0] is overwritten with x0): at most
 * max_iter iterations, stopping when every KKT residual is below tol. */
int oc_qp_solve(oc_qp* qp, int max_iter, oc_real tol);

#ifdef __cplusplus
}
#endif
#endif
