/* omnictrl_obs.h: the obstacles of the exported NMPC (C99, no heap; sizes fixed at export by
 * omnictrl_rti_data.h: OC_OBS slots, OC_OBS_ROWS half-planes per interval).
 *
 * The same rules as omnictrl's Python RTI (omnictrl.obstacles, omnictrl.mpc.nmpc):
 * - each circle (radius grown by the pad: the footprint radius plus the margin) moves at a
 *   constant velocity; each wall keeps the robot to n . p >= offset + pad;
 * - per interval k of the linearisation, the half-planes of the OC_OBS_ROWS nearest obstacles:
 *   for a circle, with q the point of the relative motion's segment nearest the centre and
 *   n = q / |q|, the rows n . (p_k - c_k) >= R and n . (p_{k+1} - c_{k+1}) >= R (the second
 *   through the linearised dynamics), soft with an exact L1 penalty per metre
 *   (OC_OBS_PENALTY); a circle the plan is held at turns its half-planes round it for the next
 *   horizon (the escape, OC_ESCAPE_TURN in all);
 * - a solved plan is judged on its nodes against every obstacle (oc_obs_judge).
 */
#ifndef OMNICTRL_OBS_H
#define OMNICTRL_OBS_H

#include "omnictrl_rti_data.h"

#ifdef __cplusplus
extern "C" {
#endif

#define OC_OBS_SLOTS (OC_OBS > 0 ? OC_OBS : 1)
#define OC_OBS_S (OC_OBS_ROWS > 0 ? OC_OBS_ROWS : 1)

/* What a step said about the obstacles (omnictrl_rti_info.obs_verdict). */
#define OC_OBS_CLEAR 0       /* every margin kept (or no obstacles) */
#define OC_OBS_MARGIN 1      /* ok: the plan comes value m into the margin of index in when s, clear of it by value2 m */
#define OC_OBS_MOVING_OUT 2  /* ok: the robot is value m inside a margin (value2 < 0: in collision, by -value2 m); the plan moves out */
#define OC_OBS_BRAKE 3       /* stop: no motion found keeps clear (the plan runs value m into index in when s); braking to rest */
#define OC_OBS_EVADE 4       /* stop: as BRAKE, but standing would be run into by other: the plan of least intrusion is followed */
#define OC_OBS_HOLD 5        /* stop: blocked, at rest value m clear of index's margin; the plan runs into it: holding still */
#define OC_OBS_BLOCKED_REF 6 /* stop: the reference runs into index's margin in when s and no way round keeps it: holding clear */
#define OC_OBS_BLOCKED_HELD 7/* stop: held at index's margin value m short of the reference, no way round: holding clear */
#define OC_OBS_NO_PLAN 8     /* stop: the solve failed and no plan is left to follow: braking (the feed-forward knows no obstacle) */
#define OC_OBS_INTRUDE 9     /* stop: the plan runs value m into index (moving) in when s, less than the margin: followed */

/* Return codes of oc_obs_set (and omnictrl_rti_set_obstacles). */
#define OC_OBS_OK 0
#define OC_OBS_TOO_MANY -1   /* n_circles + n_walls > OC_OBS (or negative) */
#define OC_OBS_NONFINITE -2  /* a value is not finite */
#define OC_OBS_BAD_RADIUS -3 /* a radius below 0 */
#define OC_OBS_BAD_NORMAL -4 /* a wall's normal is zero */

typedef struct {
  int verdict;   /* OC_OBS_* above */
  int index;     /* the obstacle it names: circles 0..nc-1 in the order set, then walls nc.. ; -1 none */
  int other;     /* EVADE: the obstacle that would run into the robot standing; else -1 */
  oc_real value, value2, when;
} oc_obs_verdict;

typedef struct {
  int nc, nw;
  oc_real circ[OC_OBS_SLOTS][6];          /* x, y (m) at t0, radius + pad (m), vx, vy (m/s), t0 (s) */
  oc_real wall[OC_OBS_SLOTS][3];          /* unit normal nx, ny, offset + pad (m) */
  oc_real ctr[OC_N + 1][OC_OBS_SLOTS][2]; /* the circles' centres at the step's node times */
  int nrow[OC_N];                         /* half-planes carried by interval k */
  oc_real hn[OC_N][OC_OBS_S][2], hb0[OC_N][OC_OBS_S], hb1[OC_N][OC_OBS_S];
  int esc_on, esc_j;                      /* the escape: circle esc_j turned to side esc_side until esc_until */
  oc_real esc_side, esc_until;
} oc_obs;

/* Forget the obstacles and the escape. */
void oc_obs_clear(oc_obs* o);
/* Set the obstacles: circles n_c rows of [x, y, radius, vx, vy, t0] (the centre (x, y) at time
 * t0, m, m/s, s), walls n_w rows of [nx, ny, offset] (keep nx X + ny Y >= offset, the normal
 * any length, offset in its units). OC_OBS_OK or a negative code (nothing changed). */
int oc_obs_set(oc_obs* o, int n_c, const oc_real* circles, int n_w, const oc_real* walls);
/* The circles' centres at the node times t + k dt. */
void oc_obs_nodes(oc_obs* o, oc_real t);
/* Each interval's half-planes from the linearisation's nodes xs ((OC_N + 1) x 6), turned by
 * the escape while it lasts (t: the step's time). */
void oc_obs_halfplanes(oc_obs* o, const oc_real* xs, oc_real t);
/* Whether the positions xbar + z (the step z over the plan xbar, QP layout) keep every row. */
int oc_obs_keeps(const oc_obs* o, const oc_real* xbar, const oc_real* z);
/* The least gap (m) of the nodes' positions to any obstacle's pad (negative inside; +inf without). */
oc_real oc_obs_min_gap(const oc_obs* o, const oc_real* xs);
/* What the solved plan xs says (see the verdicts), for the reference xref; may start the escape. */
void oc_obs_judge(oc_obs* o, const oc_real* xs, const oc_real* xref, oc_real t, oc_obs_verdict* v);

#ifdef __cplusplus
}
#endif
#endif
