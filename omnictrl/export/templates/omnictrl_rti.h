/* omnictrl_rti.h: the RTI NMPC exported by omnictrl (C99, no heap, no Python, no libcasadi).
 *
 * One sample:  omnictrl_rti_step(&mem, x, t, xref, uref, u)
 *   x     measured state [X, Y, phi, Xdot, Ydot, phidot] (m, rad, m/s, rad/s), world frame
 *   t     time (s); used only for the safe stop (seconds without a good solve)
 *   xref  reference states over the horizon, OC_N + 1 rows of 6, row after row
 *   uref  feed-forward torques over the horizon (N m), OC_N rows of OC_NU
 *   u     out: the torques to apply (N m), OC_NU values, always within +-tau_max
 * It returns the step's status (OMNICTRL_RTI_OK, _FALLBACK, _SAFE, _STOP) or
 * OMNICTRL_RTI_BAD_INPUT (a non-finite measurement: u is then zero).
 *
 * The model, horizon, weights and period are fixed at export (omnictrl_rti_data.h); the
 * torque and wheel-speed limits and the fallback settings are in omnictrl_rti_config and may be
 * changed before omnictrl_rti_init. Memory: one omnictrl_rti_mem, allocated by the caller
 * (static or on the stack; about sizeof(omnictrl_rti_mem) bytes); no function allocates.
 */
#ifndef OMNICTRL_RTI_H
#define OMNICTRL_RTI_H

#include "omnictrl_rti_data.h"
#include "omnictrl_qp.h"
#include "omnictrl_obs.h"

#ifdef __cplusplus
extern "C" {
#endif

#define OMNICTRL_RTI_OK 0
#define OMNICTRL_RTI_FALLBACK 1
#define OMNICTRL_RTI_SAFE 2
#define OMNICTRL_RTI_STOP 3
#define OMNICTRL_RTI_BAD_INPUT -1

#define OMNICTRL_RTI_API_VERSION 3

typedef struct {
  oc_real tau_max;        /* torque limit (N m) */
  oc_real omega_max;      /* wheel-speed limit (rad/s); ignored unless OC_SPEED_LIMITED */
  int fallback_samples;   /* samples the last good plan is followed after a failure (<= N - 1) */
  oc_real safe_stop_after;/* s without a good solve before braking; < 0: never */
  int qp_max_iter;        /* iteration cap of each bounded QP (>= 1): the step's worst case is OC_RTI_ITERATIONS
                           * times this many; below about 15 a cold start is seldom certified (the step falls back) */
} omnictrl_rti_config;

typedef struct {
  int status;             /* of the last step (OMNICTRL_RTI_*) */
  int qp_iterations;      /* interior-point iterations of the last step (0: the Riccati step kept every bound) */
  int used_qp;            /* 1 when the last step needed the bounded QP */
  int qp_flag;            /* the last bounded QP's return code (OC_QP_SOLVED, _CAPPED, _NONFINITE, _STALLED) */
  oc_real qp_residual;    /* its largest KKT residual (relative) */
  oc_real qp_max_slack;   /* the largest slack of a soft row in the last step (scaled row units; 0: all kept) */
  int obs_verdict;        /* what the last step said about the obstacles (OC_OBS_CLEAR, _MARGIN, ... omnictrl_obs.h) */
  int obs_index;          /* the obstacle it names (circles in the order set, then walls), -1: none */
  int obs_other;          /* OC_OBS_EVADE: the obstacle that would run into the robot standing, else -1 */
  oc_real obs_value, obs_value2, obs_when; /* the verdict's numbers (m, m, s: omnictrl_obs.h) */
  long n_fallbacks;       /* steps whose solve failed (the fallback chain) since init */
  long n_obstacle_stops;  /* steps stopped for an obstacle (a good solve judged OC_OBS_BRAKE .. _BLOCKED_HELD, or _INTRUDE) */
  long n_qp;              /* steps that needed the bounded QP since init */
  long n_qp_capped;       /* bounded QPs not certified within the cap (or stalled): the step fell back */
  long n_steps;
} omnictrl_rti_info;

typedef struct {
  omnictrl_rti_config cfg;
  omnictrl_rti_info info;
  /* warm start: the last plan (shifted each sample), its age and the time of the last good solve */
  oc_real xbar[(OC_N + 1) * 6], ubar[OC_N * OC_NU];
  oc_real xs[(OC_N + 1) * 6], us[OC_N * OC_NU];
  int have_plan, age, have_t_good, last_status;
  oc_real t_good;
  oc_real d[OC_NU];
  /* the linearisation and the QP's data */
  oc_real Z[(12 + OC_NU) * OC_N], L[OC_NROW * OC_N], q[OC_NZ], e0[6];
  oc_real lq_z[OC_NZ], lq_lam[6 * (OC_N + 1)], lq_om[OC_NU * OC_N], om_meas[OC_NU];
  oc_qp qp;
  oc_real qp_x[OC_NZ];
  oc_obs obs;
  /* CasADi work vectors, shared by the generated functions */
  const oc_real* arg[OC_SZ_ARG];
  oc_real* res[OC_SZ_RES];
  casadi_int iw[OC_SZ_IW];
  oc_real w[OC_SZ_W];
} omnictrl_rti_mem;

/* The limits and fallback settings of the exported controller. */
void omnictrl_rti_default_config(omnictrl_rti_config* cfg);
/* 0 on success; -1 if cfg is invalid (limits not positive), -2 if the generated code needs
 * larger work vectors than this header reserves (a build from mismatched sources). */
int omnictrl_rti_init(omnictrl_rti_mem* mem, const omnictrl_rti_config* cfg);
/* Forget the warm start, the duals, the disturbance and the time of the last good solve. */
void omnictrl_rti_reset(omnictrl_rti_mem* mem);
/* The obstacles to keep clear of from the next step on (OC_OBS slots; omnictrl_obs.h):
 * circles n_c rows of [x, y, radius, vx, vy, t0] (centre (x, y) at time t0, moving at (vx, vy);
 * m, m/s, s), walls n_w rows of [nx, ny, offset] (the robot keeps to nx X + ny Y >= offset).
 * The radii and offsets are grown by the footprint radius and the margin of the export. Call
 * it again whenever they change (each sample for predictions that are not straight lines).
 * Returns OC_OBS_OK or a negative OC_OBS_* code (then the obstacles set before are kept). */
int omnictrl_rti_set_obstacles(omnictrl_rti_mem* mem, int n_c, const oc_real* circles, int n_w, const oc_real* walls);
/* A torque offset d (N m, OC_NU values) that the plant adds to every command, e.g. an
 * estimator's; the prediction then uses u + d. NULL sets it to zero. */
void omnictrl_rti_set_disturbance(omnictrl_rti_mem* mem, const oc_real* d);
int omnictrl_rti_step(omnictrl_rti_mem* mem, const oc_real* x, oc_real t, const oc_real* xref, const oc_real* uref, oc_real* u);
/* The plan of the last step: (OC_N + 1) x 6 states and OC_N x OC_NU torques, row after row. */
void omnictrl_rti_plan(const omnictrl_rti_mem* mem, oc_real* x_plan, oc_real* u_plan);
const omnictrl_rti_info* omnictrl_rti_get_info(const omnictrl_rti_mem* mem);
/* The last bounded QP (its data and its iterate; omnictrl_qp.h), for checking and debugging. */
const oc_qp* omnictrl_rti_last_qp(const omnictrl_rti_mem* mem);
/* sizeof(omnictrl_rti_mem), sizeof(oc_real) and the dimensions, for foreign-function callers. */
int omnictrl_rti_sizes(long* mem_bytes, int* real_bytes, int* N, int* nu);
/* The SHA-256 (64 hex digits) of this export's manifest.json, compiled in from
 * omnictrl_rti_manifest.c; omnictrl.load_c refuses a manifest that does not hash to it. */
const char* omnictrl_rti_manifest_sha256(void);

#ifdef __cplusplus
}
#endif
#endif
