/* omnictrl_rti.c: one real-time iteration of the exported NMPC (see omnictrl_rti.h).
 *
 * The same step as omnictrl's Python RTI backend, in the same order: shift the last plan,
 * linearise every stage (oc_lin), solve the QP without its bounds by Riccati (oc_lq); if that
 * step keeps every torque, wheel-speed and supply bound it is the QP's solution, else the
 * bounded QP is solved by the interior point of omnictrl_qp.c from the Riccati step (the
 * speed and supply rows soft with an exact penalty, at most cfg.qp_max_iter iterations, its
 * result used only when its own KKT residuals certify it). A failed solve falls back like the
 * Python NMPC: the last good plan for at most fallback_samples samples, then the clipped
 * feed-forward torque, and braking to rest after safe_stop_after s.
 *
 * With obstacles (OC_OBS slots, omnictrl_obs.c) each iteration's QP carries the half-planes of
 * every interval's nearest few as soft rows, the Riccati step is used only where it keeps them,
 * and a solved plan is judged against every obstacle: followed, or a stop (braking where no
 * motion keeps clear, holding where blocked) that says why in the info. The feed-forward knows
 * no obstacle, so where it would be the fallback the step brakes instead.
 */
#include "omnictrl_rti.h"

#include <math.h>
#include <string.h>

#define NX 6
#define NXV (6 * (OC_N + 1))
#define NZC (12 + OC_NU)

static oc_real clipv(oc_real v, oc_real lim) { return v > lim ? lim : (v < -lim ? -lim : v); }

void omnictrl_rti_default_config(omnictrl_rti_config* cfg) {
  cfg->tau_max = OC_TAU_MAX;
  cfg->omega_max = OC_OMEGA_MAX;
  cfg->fallback_samples = OC_FALLBACK_SAMPLES;
  cfg->safe_stop_after = OC_SAFE_STOP_AFTER;
  cfg->qp_max_iter = OC_QP_MAX_ITER;
}

int omnictrl_rti_sizes(long* mem_bytes, int* real_bytes, int* N, int* nu) {
  if (mem_bytes) *mem_bytes = (long)sizeof(omnictrl_rti_mem);
  if (real_bytes) *real_bytes = (int)sizeof(oc_real);
  if (N) *N = OC_N;
  if (nu) *nu = OC_NU;
  return 0;
}

static int work_fits(void) {
  casadi_int a, r, i, w;
  oc_lin_work(&a, &r, &i, &w);
  if (a > OC_SZ_ARG || r > OC_SZ_RES || i > OC_SZ_IW || w > OC_SZ_W) return 0;
  oc_lq_work(&a, &r, &i, &w);
  if (a > OC_SZ_ARG || r > OC_SZ_RES || i > OC_SZ_IW || w > OC_SZ_W) return 0;
  oc_speeds_work(&a, &r, &i, &w);
  if (a > OC_SZ_ARG || r > OC_SZ_RES || i > OC_SZ_IW || w > OC_SZ_W) return 0;
  oc_invdyn_work(&a, &r, &i, &w);
  if (a > OC_SZ_ARG || r > OC_SZ_RES || i > OC_SZ_IW || w > OC_SZ_W) return 0;
  return 1;
}

void omnictrl_rti_reset(omnictrl_rti_mem* m) {
  m->have_plan = 0;
  m->age = 0;
  m->have_t_good = 0;
  m->t_good = 0;
  m->last_status = OMNICTRL_RTI_OK;
  memset(m->d, 0, sizeof(m->d));
  m->obs.esc_on = 0;
}

int omnictrl_rti_init(omnictrl_rti_mem* m, const omnictrl_rti_config* cfg) {
  memset(m, 0, sizeof(*m));
  if (cfg) m->cfg = *cfg; else omnictrl_rti_default_config(&m->cfg);
  if (!(m->cfg.tau_max > 0) || (OC_SPEED_LIMITED && !(m->cfg.omega_max > 0))) return -1;
  if (m->cfg.qp_max_iter < 1) return -1;
  if (m->cfg.fallback_samples < 0) m->cfg.fallback_samples = 0;
  if (m->cfg.fallback_samples > OC_N - 1) m->cfg.fallback_samples = OC_N - 1;
  if (!work_fits()) return -2;
  oc_obs_clear(&m->obs);
  omnictrl_rti_reset(m);
  return 0;
}

void omnictrl_rti_set_disturbance(omnictrl_rti_mem* m, const oc_real* d) {
  int i;
  for (i = 0; i < OC_NU; ++i) m->d[i] = d ? d[i] : 0;
}

int omnictrl_rti_set_obstacles(omnictrl_rti_mem* m, int n_c, const oc_real* circles, int n_w, const oc_real* walls) {
  return oc_obs_set(&m->obs, n_c, circles, n_w, walls);
}

const omnictrl_rti_info* omnictrl_rti_get_info(const omnictrl_rti_mem* m) { return &m->info; }

const oc_qp* omnictrl_rti_last_qp(const omnictrl_rti_mem* m) { return &m->qp; }

void omnictrl_rti_plan(const omnictrl_rti_mem* m, oc_real* x_plan, oc_real* u_plan) {
  if (x_plan) memcpy(x_plan, m->xs, sizeof(m->xs));
  if (u_plan) memcpy(u_plan, m->us, sizeof(m->us));
}

#if OC_VOLTAGE_LIMITED
/* The wheel speeds (rad/s) at the measured state, for the supply's rows of the first torque. */
static void measured_speeds(omnictrl_rti_mem* m, const oc_real* x0) {
  m->arg[0] = x0;
  m->res[0] = m->om_meas;
  oc_speeds(m->arg, m->res, m->iw, m->w, 0);
}

/* Whether the torques ubar + du keep the supply: each interval's at the speeds om it ends at,
 * and the first at the measured speeds. */
static int volts_ok(const omnictrl_rti_mem* m, const oc_real* ubar, const oc_real* du, const oc_real* om) {
  int i;
  oc_real a = (oc_real)OC_V_PER_TORQUE, b = (oc_real)OC_V_PER_SPEED, vb = (oc_real)OC_V_BUS;
  for (i = 0; i < OC_N * OC_NU; ++i)
    if (fabs(a * (ubar[i] + du[i]) + b * om[i]) > vb) return 0;
  for (i = 0; i < OC_NU; ++i)
    if (fabs(a * (ubar[i] + du[i]) + b * m->om_meas[i]) > vb) return 0;
  return 1;
}
#endif

/* The Riccati step in m->lq_z if it keeps every bound (1), else 0. */
static int solve_lq(omnictrl_rti_mem* m, const oc_real* x0, const oc_real* xbar, const oc_real* ubar) {
  int i;
  oc_real tmax = m->cfg.tau_max;
  for (i = 0; i < NX; ++i) m->e0[i] = x0[i] - xbar[i];
  m->arg[0] = m->Z;
  m->arg[1] = m->L;
  m->arg[2] = m->q;
  m->arg[3] = m->e0;
  m->res[0] = m->lq_z;
  m->res[1] = m->lq_lam;
  m->res[2] = m->lq_om;
  if (oc_lq(m->arg, m->res, m->iw, m->w, 0)) return 0;
  for (i = 0; i < OC_NZ; ++i)
    if (!isfinite(m->lq_z[i])) return 0;
  for (i = 0; i < OC_N * OC_NU; ++i)
    if (fabs(ubar[i] + m->lq_z[NXV + i]) > tmax) return 0;
#if OC_SPEED_LIMITED
  for (i = 0; i < OC_N * OC_NU; ++i)
    if (fabs(m->lq_om[i]) > m->cfg.omega_max) return 0;
#endif
#if OC_VOLTAGE_LIMITED
  if (!volts_ok(m, ubar, m->lq_z + NXV, m->lq_om)) return 0;
#endif
#if OC_OBS > 0
  if (!oc_obs_keeps(&m->obs, xbar, m->lq_z)) return 0;
#endif
  return 1;
}

#if OC_OBS > 0
/* The obstacles' rows, after the others of each stage: interval k's half-planes at its start
 * (node k, k >= 1, on x_k) and at its end (node k + 1, through the linearised dynamics:
 * n . (A dx_k + B du_k) >= b1 - n . F_k, with F_k the model's next position), soft. */
static void obstacle_rows(omnictrl_rti_mem* m, const oc_real* xbar) {
  oc_qp* p = &m->qp;
  const oc_obs* o = &m->obs;
  int k, i, c;
  for (k = 0; k < OC_N; ++k) {
    const oc_real* F = m->L + OC_NROW * k + OC_CUT0;
    int r = p->nrow[k];
    for (i = 0; i < o->nrow[k]; ++i) {
      const oc_real* n = o->hn[k][i];
      if (k > 0) {
        for (c = 0; c < NX; ++c) p->C[k][r][c] = c < 2 ? n[c] : 0;
        for (c = 0; c < OC_NU; ++c) p->D[k][r][c] = 0;
        p->glo[k][r] = o->hb0[k][i] - n[0] * xbar[NX * k] - n[1] * xbar[NX * k + 1];
        p->ghi[k][r] = INFINITY;
        p->rho[k][r] = (oc_real)OC_OBS_PENALTY;
        ++r;
      }
      for (c = 0; c < NX; ++c) p->C[k][r][c] = n[0] * p->A[k][NX * c] + n[1] * p->A[k][NX * c + 1];
      for (c = 0; c < OC_NU; ++c) p->D[k][r][c] = n[0] * p->B[k][NX * c] + n[1] * p->B[k][NX * c + 1];
      p->glo[k][r] = o->hb1[k][i] - n[0] * F[0] - n[1] * F[1];
      p->ghi[k][r] = INFINITY;
      p->rho[k][r] = (oc_real)OC_OBS_PENALTY;
      ++r;
    }
    p->nrow[k] = r;
  }
}
#endif

/* The stagewise data of the bounded QP (omnictrl_qp.h) from this linearisation. */
static void fill_qp(omnictrl_rti_mem* m, const oc_real* xbar, const oc_real* ubar) {
  oc_qp* p = &m->qp;
  int k, i, j, e;
  oc_real tmax = m->cfg.tau_max;
  for (k = 0; k < OC_N; ++k) {
    const oc_real* col = m->L + OC_NROW * k;
    memset(p->A[k], 0, sizeof(p->A[k]));
    memset(p->B[k], 0, sizeof(p->B[k]));
    for (e = 0; e < OC_NNZ_A; ++e) p->A[k][OC_SPA_IDX[e]] = col[OC_CUT1 + e];
    for (e = 0; e < OC_NNZ_B; ++e) p->B[k][OC_SPB_IDX[e]] = col[OC_CUT2 + e];
    for (i = 0; i < NX; ++i) {
      p->b[k][i] = col[OC_CUT0 + i] - xbar[NX * (k + 1) + i];
      p->Qd[k][i] = (oc_real)OC_Q[i];
      p->q[k][i] = m->q[NX * k + i];
    }
    for (i = 0; i < OC_NU; ++i) {
      p->Rd[k][i] = (oc_real)OC_R[i];
      p->r[k][i] = m->q[NXV + OC_NU * k + i];
      p->ulo[k][i] = -tmax - ubar[OC_NU * k + i];
      p->uhi[k][i] = tmax - ubar[OC_NU * k + i];
    }
  }
  for (i = 0; i < NX; ++i) {
    p->Qd[OC_N][i] = (oc_real)OC_QF[i];
    p->q[OC_N][i] = m->q[NX * OC_N + i];
    p->x0[i] = m->e0[i];
  }
  for (k = 0; k <= OC_N; ++k) p->nrow[k] = 0;
#if OC_SPEED_LIMITED || OC_VOLTAGE_LIMITED
  for (k = 0; k <= OC_N; ++k) {
    int r = 0;
    oc_real W[OC_NU * NX];
    if (k > 0) {
      const oc_real* col = m->L + OC_NROW * (k - 1);
      memset(W, 0, sizeof(W));
      for (e = 0; e < OC_NNZ_W; ++e) W[OC_SPW_IDX[e]] = col[OC_CUT4 + e];
    }
#if OC_SPEED_LIMITED
    /* the wheel speeds at this stage's state, linearised at the end of interval k - 1 */
    if (k > 0)
      for (i = 0; i < OC_NU; ++i, ++r) {
        oc_real ws = (oc_real)OC_W_SCALE[i], om = m->L[OC_NROW * (k - 1) + OC_CUT3 + i];
        for (j = 0; j < NX; ++j) p->C[k][r][j] = ws * W[i + OC_NU * j];
        for (j = 0; j < OC_NU; ++j) p->D[k][r][j] = 0;
        p->glo[k][r] = (-m->cfg.omega_max - om) * ws;
        p->ghi[k][r] = (m->cfg.omega_max - om) * ws;
        p->rho[k][r] = (oc_real)OC_SOFT_PENALTY;
      }
#endif
#if OC_VOLTAGE_LIMITED
    /* the supply at the end of interval k: a (ubar + du) + b (om + W dx_{k+1}), with
     * dx_{k+1} = A dx_k + B du + gap; and at stage 0, the first torque at the measured speeds */
    if (k < OC_N) {
      const oc_real* col = m->L + OC_NROW * k;
      oc_real Wk[OC_NU * NX], a = (oc_real)OC_V_PER_TORQUE, b = (oc_real)OC_V_PER_SPEED, vb = (oc_real)OC_V_BUS;
      int c;
      memset(Wk, 0, sizeof(Wk));
      for (e = 0; e < OC_NNZ_W; ++e) Wk[OC_SPW_IDX[e]] = col[OC_CUT4 + e];
      for (i = 0; i < OC_NU; ++i, ++r) {
        oc_real vs = (oc_real)OC_V_SCALE[i], v0 = a * ubar[OC_NU * k + i] + b * col[OC_CUT3 + i];
        for (j = 0; j < NX; ++j) v0 += b * Wk[i + OC_NU * j] * p->b[k][j];
        for (c = 0; c < NX; ++c) {
          oc_real v = 0;
          for (j = 0; j < NX; ++j) v += Wk[i + OC_NU * j] * p->A[k][j + NX * c];
          p->C[k][r][c] = vs * b * v;
        }
        for (c = 0; c < OC_NU; ++c) {
          oc_real v = 0;
          for (j = 0; j < NX; ++j) v += Wk[i + OC_NU * j] * p->B[k][j + NX * c];
          p->D[k][r][c] = vs * (b * v + (c == i ? a : 0));
        }
        p->glo[k][r] = (-vb - v0) * vs;
        p->ghi[k][r] = (vb - v0) * vs;
        p->rho[k][r] = (oc_real)OC_SOFT_PENALTY;
      }
      if (k == 0)
        for (i = 0; i < OC_NU; ++i, ++r) {
          oc_real vs = (oc_real)OC_V_SCALE[i], v0 = a * ubar[i] + b * m->om_meas[i];
          for (j = 0; j < NX; ++j) p->C[0][r][j] = 0;
          for (j = 0; j < OC_NU; ++j) p->D[0][r][j] = j == i ? vs * a : 0;
          p->glo[0][r] = (-vb - v0) * vs;
          p->ghi[0][r] = (vb - v0) * vs;
          p->rho[0][r] = (oc_real)OC_SOFT_PENALTY;
        }
    }
#endif
    p->nrow[k] = r;
  }
#endif
#if OC_OBS > 0
  obstacle_rows(m, xbar);
#endif
  /* start from the Riccati step; with obstacles from the linearisation itself (du = 0: the
   * last plan, which kept them, where the Riccati step runs through them: on the obstacle
   * suite the interior point then took at most 13 iterations in the corridor instead of 57,
   * and 17 instead of 26 on a static circle) */
  for (k = 0; k <= OC_N; ++k)
    for (i = 0; i < NX; ++i) p->x[k][i] = m->lq_z[NX * k + i];
  for (k = 0; k < OC_N; ++k)
    for (i = 0; i < OC_NU; ++i) p->u[k][i] = isfinite(m->lq_z[NXV + OC_NU * k + i]) ? m->lq_z[NXV + OC_NU * k + i] : 0;
#if OC_OBS > 0
  if (m->obs.nc + m->obs.nw > 0)
    for (k = 0; k < OC_N; ++k)
      for (i = 0; i < OC_NU; ++i) p->u[k][i] = 0;
#endif
}

/* The bounded QP by the interior point; 1 when its residuals certify the result (in m->qp_x):
 * every KKT residual below the tolerance within the iteration cap. */
static int solve_qp(omnictrl_rti_mem* m, const oc_real* xbar, const oc_real* ubar) {
  oc_qp* p = &m->qp;
  const oc_qp_stats* st = &p->stats;
  int i, k, flag;
  oc_real tol = (oc_real)(sizeof(oc_real) == sizeof(float) ? OC_QP_TOL_FLOAT : OC_QP_TOL_DOUBLE), tmax = m->cfg.tau_max;
  fill_qp(m, xbar, ubar);
  flag = oc_qp_solve(p, m->cfg.qp_max_iter, tol);
  m->info.qp_flag = flag;
  m->info.qp_iterations += st->iterations;
  if (st->max_slack > m->info.qp_max_slack) m->info.qp_max_slack = st->max_slack;
  {
    oc_real r = st->res_stat;
    if (st->res_eq > r) r = st->res_eq;
    if (st->res_ineq > r) r = st->res_ineq;
    if (st->mu > r) r = st->mu;
    m->info.qp_residual = r;
  }
  if (flag != OC_QP_SOLVED) {
    /* not certified within the cap: never used (a capped iterate was seen 3e-5 N m off) */
    if (flag != OC_QP_NONFINITE) m->info.n_qp_capped++;
    return 0;
  }
  for (k = 0; k <= OC_N; ++k)
    for (i = 0; i < NX; ++i) m->qp_x[NX * k + i] = p->x[k][i];
  for (k = 0; k < OC_N; ++k)
    for (i = 0; i < OC_NU; ++i) m->qp_x[NXV + OC_NU * k + i] = p->u[k][i];
  /* the hard torque bounds, to the tolerance (the iterate keeps them up to its residual) */
  for (i = 0; i < OC_N * OC_NU; ++i)
    if (!isfinite(m->qp_x[NXV + i]) || fabs(ubar[i] + m->qp_x[NXV + i]) > tmax * (1 + 10 * tol)) return 0;
  return 1;
}

static void brake(omnictrl_rti_mem* m, const oc_real* x, oc_real* u) {
  oc_real z3[3] = {0, 0, 0}, qdd[3], tau0[OC_NU], tau1[OC_NU], s = INFINITY, tmax = m->cfg.tau_max;
  int i;
  for (i = 0; i < 3; ++i) qdd[i] = -x[3 + i] / ((oc_real)OC_BRAKE_PERIODS * (oc_real)OC_DT);
  m->arg[0] = x;
  m->arg[1] = z3;
  m->res[0] = tau0;
  oc_invdyn(m->arg, m->res, m->iw, m->w, 0);
  m->arg[1] = qdd;
  m->res[0] = tau1;
  oc_invdyn(m->arg, m->res, m->iw, m->w, 0);
  for (i = 0; i < OC_NU; ++i) {
    oc_real b, room;
    tau0[i] -= m->d[i];
    tau1[i] -= m->d[i];
    b = tau1[i] - tau0[i];
    room = b > 0 ? (tmax - tau0[i]) / b : (b < 0 ? (-tmax - tau0[i]) / b : INFINITY);
    if (room < s) s = room;
  }
  s = s < 0 ? 0 : (s > 1 ? 1 : s);
  for (i = 0; i < OC_NU; ++i) u[i] = clipv(tau0[i] + s * (tau1[i] - tau0[i]), tmax);
}

int omnictrl_rti_step(omnictrl_rti_mem* m, const oc_real* x, oc_real t, const oc_real* xref, const oc_real* uref, oc_real* u) {
  int i, k, it, ok = 1, status;
  oc_real tmax = m->cfg.tau_max;
  m->info.n_steps++;
  m->info.qp_iterations = 0;
  m->info.used_qp = 0;
  m->info.qp_flag = 0;
  m->info.qp_residual = 0;
  m->info.qp_max_slack = 0;
  for (i = 0; i < NX; ++i)
    if (!isfinite(x[i])) {
      for (k = 0; k < OC_NU; ++k) u[k] = 0;
      m->info.status = OMNICTRL_RTI_BAD_INPUT;
      return OMNICTRL_RTI_BAD_INPUT;
    }
  if (!m->have_t_good) {
    m->t_good = t;
    m->have_t_good = 1;
  }
  /* The guess: the reference from the measured state, or the last plan shifted one sample. */
  if (!m->have_plan) {
    memcpy(m->xbar, xref, sizeof(m->xbar));
    for (i = 0; i < NX; ++i) m->xbar[i] = x[i];
    for (i = 0; i < OC_N * OC_NU; ++i) m->ubar[i] = clipv(uref[i], tmax);
  } else {
    memmove(m->xbar, m->xbar + NX, sizeof(oc_real) * NX * OC_N);
    memmove(m->ubar, m->ubar + OC_NU, sizeof(oc_real) * OC_NU * (OC_N - 1));
  }
#if OC_OBS > 0
  m->info.obs_verdict = OC_OBS_CLEAR;
  m->info.obs_index = m->info.obs_other = -1;
  m->info.obs_value = m->info.obs_value2 = m->info.obs_when = 0;
  oc_obs_nodes(&m->obs, t);
  if (!m->have_plan && oc_obs_min_gap(&m->obs, m->xbar) < 0) {
    /* linearised inside an obstacle the half-planes face the wrong way (the QP was seen to fail
     * sample after sample): start from standing where the robot is */
    for (k = 0; k <= OC_N; ++k)
      for (i = 0; i < NX; ++i) m->xbar[NX * k + i] = i < 3 ? x[i] : 0;
    for (i = 0; i < OC_N * OC_NU; ++i) m->ubar[i] = 0;
  }
#endif
  memcpy(m->xs, m->xbar, sizeof(m->xs));
  memcpy(m->us, m->ubar, sizeof(m->us));
#if OC_VOLTAGE_LIMITED
  measured_speeds(m, x);
#endif
  for (it = 0; it < OC_RTI_ITERATIONS; ++it) {
    oc_real *xs = m->xs, *us = m->us, *z, step = 0;
#if OC_OBS > 0
    oc_obs_halfplanes(&m->obs, xs, t);
#endif
    for (k = 0; k < OC_N; ++k) {
      oc_real* col = m->Z + NZC * k;
      for (i = 0; i < NX; ++i) col[i] = xs[NX * k + i];
      for (i = 0; i < OC_NU; ++i) col[NX + i] = us[OC_NU * k + i] + m->d[i];
      for (i = 0; i < NX; ++i) col[NX + OC_NU + i] = xs[NX * (k + 1) + i];
    }
    m->arg[0] = m->Z;
    m->res[0] = m->L;
    if (oc_lin(m->arg, m->res, m->iw, m->w, 0)) {
      ok = 0;
      break;
    }
    for (k = 0; k < OC_N; ++k)
      for (i = 0; i < NX; ++i) m->q[NX * k + i] = (xs[NX * k + i] - xref[NX * k + i]) * (oc_real)OC_Q[i];
    for (i = 0; i < NX; ++i) m->q[NX * OC_N + i] = (xs[NX * OC_N + i] - xref[NX * OC_N + i]) * (oc_real)OC_QF[i];
    for (k = 0; k < OC_N; ++k)
      for (i = 0; i < OC_NU; ++i) m->q[NXV + OC_NU * k + i] = (us[OC_NU * k + i] + m->d[i] - uref[OC_NU * k + i]) * (oc_real)OC_R[i];
    if (solve_lq(m, x, xs, us)) {
      z = m->lq_z;
    } else {
      if (!m->info.used_qp) m->info.n_qp++;
      m->info.used_qp = 1;
      if (!solve_qp(m, xs, us)) {
        ok = 0;
        break;
      }
      z = m->qp_x;
    }
    for (i = 0; i < NXV; ++i) {
      xs[i] += z[i];
      if (fabs(z[i]) > step) step = fabs(z[i]);
    }
    for (i = 0; i < OC_N * OC_NU; ++i) {
      us[i] += z[NXV + i];
      if (fabs(z[NXV + i]) > step) step = fabs(z[NXV + i]);
    }
    if (OC_RTI_ITERATIONS > 1 && step < (oc_real)OC_RTI_TOL) break;
  }
  if (ok) {
    for (i = 0; i < NXV; ++i)
      if (!isfinite(m->xs[i])) ok = 0;
    for (i = 0; i < OC_N * OC_NU; ++i)
      if (!isfinite(m->us[i])) ok = 0;
  }
  if (ok) {
    memcpy(m->xbar, m->xs, sizeof(m->xs));
    memcpy(m->ubar, m->us, sizeof(m->us));
    m->have_plan = 1;
    m->age = 0;
    m->t_good = t;
    for (i = 0; i < OC_NU; ++i) u[i] = clipv(m->us[i], tmax);
    status = OMNICTRL_RTI_OK;
#if OC_OBS > 0
    {
      oc_obs_verdict v;
      oc_obs_judge(&m->obs, m->xs, xref, t, &v);
      m->info.obs_verdict = v.verdict;
      m->info.obs_index = v.index;
      m->info.obs_other = v.other;
      m->info.obs_value = v.value;
      m->info.obs_value2 = v.value2;
      m->info.obs_when = v.when;
      if (v.verdict >= OC_OBS_BRAKE && v.verdict != OC_OBS_NO_PLAN) {
        /* the plan stays the next solve's guess (it is near where the robot is) */
        status = OMNICTRL_RTI_STOP;
        m->info.n_obstacle_stops++;
        if (v.verdict == OC_OBS_BRAKE) brake(m, x, u);
      }
    }
#endif
    m->last_status = m->info.status = status;
    return status;
  }
  /* The bounded fallback chain (the Python NMPC's). */
  m->info.n_fallbacks++;
  memcpy(m->xs, m->xbar, sizeof(m->xs));
  memcpy(m->us, m->ubar, sizeof(m->us));
  if (m->cfg.safe_stop_after >= 0 && t - m->t_good >= m->cfg.safe_stop_after - (oc_real)OC_TIME_RTOL * (oc_real)OC_DT) {
    status = OMNICTRL_RTI_STOP;
    brake(m, x, u);
  } else if (m->have_plan && m->age + 1 <= m->cfg.fallback_samples) {
    m->age++;
    status = OMNICTRL_RTI_FALLBACK;
    for (i = 0; i < OC_NU; ++i) u[i] = clipv(m->ubar[i], tmax);
  } else if (m->obs.nc + m->obs.nw > 0) {
    /* the feed-forward knows no obstacle (one drove into a wall that way): brake instead */
    status = OMNICTRL_RTI_STOP;
    m->info.obs_verdict = OC_OBS_NO_PLAN;
    brake(m, x, u);
  } else {
    status = OMNICTRL_RTI_SAFE;
    for (i = 0; i < OC_NU; ++i) u[i] = clipv(uref[i] - m->d[i], tmax);
  }
  if (status != OMNICTRL_RTI_FALLBACK && m->have_plan) m->have_plan = 0;
  m->last_status = m->info.status = status;
  return status;
}
