/* omnictrl_vel.c: one sample of the exported wheel-velocity PI loop (see omnictrl_vel.h), the
 * same arithmetic in the same order as omnictrl.VelocityLoop.step: set-points from the outer
 * pose loop through the inverse kinematics, PI on the wheel speeds with feed-forward,
 * saturation and conditional integration. */
#include "omnictrl_vel.h"

#include <math.h>
#include <string.h>

int omnictrl_vel_sizes(long* mem_bytes, int* real_bytes, int* nu) {
  if (mem_bytes) *mem_bytes = (long)sizeof(omnictrl_vel_mem);
  if (real_bytes) *real_bytes = (int)sizeof(oc_real);
  if (nu) *nu = OC_NU;
  return 0;
}

int omnictrl_vel_init(omnictrl_vel_mem* m) {
  casadi_int a, r, i, w;
  memset(m, 0, sizeof(*m));
  oc_vel_speeds_work(&a, &r, &i, &w);
  if (a > OC_SZ_ARG || r > OC_SZ_RES || i > OC_SZ_IW || w > OC_SZ_W) return -2;
  return 0;
}

void omnictrl_vel_reset(omnictrl_vel_mem* m) { memset(m->integral, 0, sizeof(m->integral)); }

/* Python's float modulo (the result has the sign of b). */
static oc_real pymod(oc_real a, oc_real b) {
  oc_real r = fmod(a, b);
  if (r != 0) {
    if ((b < 0) != (r < 0)) r += b;
  } else {
    r = copysign((oc_real)0, b);
  }
  return r;
}

int omnictrl_vel_step(omnictrl_vel_mem* m, const oc_real* x, const oc_real* xref, const oc_real* uref, oc_real* u) {
  oc_real cmd[6], wm[OC_NU], ws[OC_NU];
  int i;
  m->n_steps++;
  for (i = 0; i < 6; ++i)
    if (!isfinite(x[i])) {
      for (i = 0; i < OC_NU; ++i) u[i] = 0;
      return OMNICTRL_VEL_BAD_INPUT;
    }
#if OC_POSE_LOOP
  {
    oc_real e[3];
    for (i = 0; i < 3; ++i) e[i] = xref[i] - x[i];
    e[2] = pymod(e[2] + (oc_real)OC_PI, 2 * (oc_real)OC_PI) - (oc_real)OC_PI;
    for (i = 0; i < 3; ++i) {
      cmd[i] = x[i];
      cmd[3 + i] = xref[3 + i] + (oc_real)OC_POSE_GAIN[i] * e[i];
    }
  }
#else
  for (i = 0; i < 6; ++i) cmd[i] = xref[i];
#endif
  m->arg[0] = x;
  m->res[0] = wm;
  oc_vel_speeds(m->arg, m->res, m->iw, m->w, 0);
  m->arg[0] = cmd;
  m->res[0] = ws;
  oc_vel_speeds(m->arg, m->res, m->iw, m->w, 0);
  for (i = 0; i < OC_NU; ++i) {
    oc_real err = ws[i] - wm[i];
    oc_real uff = OC_FEEDFORWARD ? uref[i] : 0;
    oc_real ui = uff + (oc_real)OC_KP * err + m->integral[i];
    oc_real tmax = (oc_real)OC_TAU_MAX;
    int hold = ((ui > tmax && err > 0) || (ui < -tmax && err < 0)) && OC_ANTIWINDUP;
    if (!hold) m->integral[i] = m->integral[i] + (oc_real)OC_KI * err * (oc_real)OC_DT;
    u[i] = ui > tmax ? tmax : (ui < -tmax ? -tmax : ui);
  }
  return OMNICTRL_VEL_OK;
}
