/* omnictrl_vel.h: the wheel-velocity PI loop exported by omnictrl (C99, no heap, no Python).
 *
 * One sample:  omnictrl_vel_step(&mem, x, xref, uref, u)
 *   x     measured state [X, Y, phi, Xdot, Ydot, phidot] (m, rad, m/s, rad/s)
 *   xref  the reference state at this sample (6 values)
 *   uref  the reference's feed-forward torque at this sample (N m, OC_NU values)
 *   u     out: torques (N m), within +-OC_TAU_MAX
 * Gains, period, pose-loop gains and limit are fixed at export (omnictrl_vel_data.h).
 */
#ifndef OMNICTRL_VEL_H
#define OMNICTRL_VEL_H

#include "omnictrl_vel_data.h"

#ifdef __cplusplus
extern "C" {
#endif

#define OMNICTRL_VEL_OK 0
#define OMNICTRL_VEL_BAD_INPUT -1
#define OMNICTRL_VEL_API_VERSION 1

typedef struct {
  oc_real integral[OC_NU];
  long n_steps;
  const oc_real* arg[OC_SZ_ARG];
  oc_real* res[OC_SZ_RES];
  casadi_int iw[OC_SZ_IW];
  oc_real w[OC_SZ_W];
} omnictrl_vel_mem;

/* 0 on success, -2 if the generated code needs larger work vectors than reserved. */
int omnictrl_vel_init(omnictrl_vel_mem* mem);
/* Zero the integrators. */
void omnictrl_vel_reset(omnictrl_vel_mem* mem);
int omnictrl_vel_step(omnictrl_vel_mem* mem, const oc_real* x, const oc_real* xref, const oc_real* uref, oc_real* u);
int omnictrl_vel_sizes(long* mem_bytes, int* real_bytes, int* nu);
/* The SHA-256 (64 hex digits) of this export's manifest.json, compiled in from
 * omnictrl_vel_manifest.c; omnictrl.load_c refuses a manifest that does not hash to it. */
const char* omnictrl_vel_manifest_sha256(void);

#ifdef __cplusplus
}
#endif
#endif
