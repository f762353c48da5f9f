/* omnictrl_obs.c: the obstacles of omnictrl_obs.h (the Python RTI's rules, see there). */
#include "omnictrl_obs.h"

#include <math.h>
#include <string.h>

#define NX 6
#define NXV (6 * (OC_N + 1))

void oc_obs_clear(oc_obs* o) {
  o->nc = o->nw = 0;
  o->esc_on = 0;
  o->esc_j = -1;
  o->esc_side = 0;
  o->esc_until = 0;
}

int oc_obs_set(oc_obs* o, int n_c, const oc_real* circles, int n_w, const oc_real* walls) {
  int j, i;
  oc_real pad = (oc_real)OC_OBS_PAD;
  if (n_c < 0 || n_w < 0 || n_c > OC_OBS || n_w > OC_OBS - n_c) return OC_OBS_TOO_MANY; /* no overflow */
  if ((n_c > 0 && !circles) || (n_w > 0 && !walls)) return OC_OBS_NONFINITE;
  for (j = 0; j < n_c; ++j) {
    for (i = 0; i < 6; ++i)
      if (!isfinite(circles[6 * j + i])) return OC_OBS_NONFINITE;
    if (circles[6 * j + 2] < 0) return OC_OBS_BAD_RADIUS;
  }
  for (j = 0; j < n_w; ++j) {
    for (i = 0; i < 3; ++i)
      if (!isfinite(walls[3 * j + i])) return OC_OBS_NONFINITE;
    if (!(hypot(walls[3 * j], walls[3 * j + 1]) > 0)) return OC_OBS_BAD_NORMAL;
    if (!isfinite(walls[3 * j + 2] / hypot(walls[3 * j], walls[3 * j + 1]))) return OC_OBS_NONFINITE; /* a tiny normal */
  }
  for (j = 0; j < n_c; ++j) {
    for (i = 0; i < 6; ++i) o->circ[j][i] = circles[6 * j + i];
    o->circ[j][2] += pad;
  }
  for (j = 0; j < n_w; ++j) {
    oc_real nrm = hypot(walls[3 * j], walls[3 * j + 1]);
    o->wall[j][0] = walls[3 * j] / nrm;
    o->wall[j][1] = walls[3 * j + 1] / nrm;
    o->wall[j][2] = walls[3 * j + 2] / nrm + pad;
  }
  o->nc = n_c;
  o->nw = n_w;
  return OC_OBS_OK;
}

void oc_obs_nodes(oc_obs* o, oc_real t) {
  int k, j;
  for (k = 0; k <= OC_N; ++k) {
    oc_real tk = t + (oc_real)OC_DT * k;
    for (j = 0; j < o->nc; ++j) {
      o->ctr[k][j][0] = o->circ[j][0] + o->circ[j][3] * (tk - o->circ[j][5]);
      o->ctr[k][j][1] = o->circ[j][1] + o->circ[j][4] * (tk - o->circ[j][5]);
    }
  }
}

/* Gap (m) of the point (px, py) at node k to obstacle j's pad (circles first). */
static oc_real gap_at(const oc_obs* o, int k, int j, oc_real px, oc_real py) {
  if (j < o->nc) return hypot(px - o->ctr[k][j][0], py - o->ctr[k][j][1]) - o->circ[j][2];
  j -= o->nc;
  return o->wall[j][0] * px + o->wall[j][1] * py - o->wall[j][2];
}

void oc_obs_halfplanes(oc_obs* o, const oc_real* xs, oc_real t) {
  int k, j, M = o->nc + o->nw;
  oc_real turn = 0;
  int tj = -1;
  if (o->esc_on && t <= o->esc_until && o->esc_j >= 0 && o->esc_j < o->nc) {
    tj = o->esc_j;
    turn = o->esc_side * (oc_real)OC_ESCAPE_TURN / OC_N;
  }
  for (k = 0; k < OC_N; ++k) {
    const oc_real *P0 = xs + NX * k, *P1 = xs + NX * (k + 1);
    oc_real gap[OC_OBS_SLOTS], nn[OC_OBS_SLOTS][2], b0[OC_OBS_SLOTS], b1[OC_OBS_SLOTS];
    int pick[OC_OBS_SLOTS], taken[OC_OBS_SLOTS], m = 0, r, i;
    for (j = 0; j < o->nc; ++j) {
      const oc_real *c0 = o->ctr[k][j], *c1 = o->ctr[k + 1][j];
      oc_real r0x = P0[0] - c0[0], r0y = P0[1] - c0[1], dx = (P1[0] - c1[0]) - r0x, dy = (P1[1] - c1[1]) - r0y;
      oc_real dd = dx * dx + dy * dy, s = 0, qx, qy, qn, nx, ny, R = o->circ[j][2];
      if (dd > 0) {
        s = -(r0x * dx + r0y * dy) / dd;
        s = s < 0 ? 0 : (s > 1 ? 1 : s);
      }
      qx = r0x + s * dx;
      qy = r0y + s * dy;
      qn = hypot(qx, qy);
      if (qn > (oc_real)OC_OBS_THROUGH) {
        nx = qx / qn;
        ny = qy / qn;
      } else if (dd > 0) { /* through the centre: the normal across the segment */
        oc_real dn = sqrt(dd), den = dn > (oc_real)OC_OBS_THROUGH ? dn : (oc_real)OC_OBS_THROUGH;
        nx = -dy / den;
        ny = dx / den;
      } else {
        nx = 1;
        ny = 0;
      }
      if (j == tj) { /* interval k's half-plane turned by k turn round the circle: still tangent to it */
        oc_real a = turn * k, cs = cos(a), sn = sin(a), ux = cs * nx - sn * ny;
        ny = sn * nx + cs * ny;
        nx = ux;
      }
      nn[j][0] = nx;
      nn[j][1] = ny;
      b0[j] = nx * c0[0] + ny * c0[1] + R;
      b1[j] = nx * c1[0] + ny * c1[1] + R;
      gap[j] = qn - R;
    }
    for (j = o->nc; j < M; ++j) {
      const oc_real* w = o->wall[j - o->nc];
      oc_real g0 = w[0] * P0[0] + w[1] * P0[1] - w[2], g1 = w[0] * P1[0] + w[1] * P1[1] - w[2];
      nn[j][0] = w[0];
      nn[j][1] = w[1];
      b0[j] = b1[j] = w[2];
      gap[j] = g0 < g1 ? g0 : g1;
    }
    /* the OC_OBS_ROWS nearest, in the obstacles' order */
    for (j = 0; j < M; ++j) taken[j] = M <= OC_OBS_ROWS;
    if (M > OC_OBS_ROWS)
      for (r = 0; r < OC_OBS_ROWS; ++r) {
        int best = -1;
        for (j = 0; j < M; ++j)
          if (!taken[j] && (best < 0 || gap[j] < gap[best])) best = j;
        taken[best] = 1;
      }
    for (j = 0; j < M; ++j)
      if (taken[j]) pick[m++] = j;
    for (i = 0; i < m; ++i) {
      o->hn[k][i][0] = nn[pick[i]][0];
      o->hn[k][i][1] = nn[pick[i]][1];
      o->hb0[k][i] = b0[pick[i]];
      o->hb1[k][i] = b1[pick[i]];
    }
    o->nrow[k] = m;
  }
}

int oc_obs_keeps(const oc_obs* o, const oc_real* xbar, const oc_real* z) {
  int k, i;
  for (k = 0; k < OC_N; ++k)
    for (i = 0; i < o->nrow[k]; ++i) {
      const oc_real* n = o->hn[k][i];
      oc_real p0x = xbar[NX * k] + z[NX * k], p0y = xbar[NX * k + 1] + z[NX * k + 1];
      oc_real p1x = xbar[NX * (k + 1)] + z[NX * (k + 1)], p1y = xbar[NX * (k + 1) + 1] + z[NX * (k + 1) + 1];
      if (k > 0 && !(n[0] * p0x + n[1] * p0y >= o->hb0[k][i])) return 0;
      if (!(n[0] * p1x + n[1] * p1y >= o->hb1[k][i])) return 0;
    }
  return 1;
}

oc_real oc_obs_min_gap(const oc_obs* o, const oc_real* xs) {
  int k, j;
  oc_real g = INFINITY;
  for (k = 0; k <= OC_N; ++k)
    for (j = 0; j < o->nc + o->nw; ++j) {
      oc_real v = gap_at(o, k, j, xs[NX * k], xs[NX * k + 1]);
      if (v < g) g = v;
    }
  return g;
}

static int is_static(const oc_obs* o, int j) { return j >= o->nc || (o->circ[j][3] == 0 && o->circ[j][4] == 0); }

/* Turn circle j's half-planes round it for the next horizon, towards the side of the
 * reference's end (left when straight behind); a wall has no way round. */
static void set_escape(oc_obs* o, int j, const oc_real* xs, const oc_real* xref, oc_real t) {
  const oc_real *c = o->ctr[0][j], *p = xs, *r = xref + NX * OC_N;
  oc_real cross, side;
  if (j >= o->nc) return;
  cross = (c[0] - p[0]) * (r[1] - c[1]) - (c[1] - p[1]) * (r[0] - c[0]);
  if (o->esc_on && o->esc_j == j && t <= o->esc_until)
    side = o->esc_side; /* keep the side chosen: turning back would undo the escape */
  else
    side = cross >= 0 ? 1 : -1;
  o->esc_on = 1;
  o->esc_j = j;
  o->esc_side = side;
  o->esc_until = t + OC_N * (oc_real)OC_DT;
}

static void verdict(oc_obs_verdict* v, int what, int index, oc_real value, oc_real value2, oc_real when) {
  v->verdict = what;
  v->index = index;
  v->other = -1;
  v->value = value;
  v->value2 = value2;
  v->when = when;
}

/* The blocked case of oc_obs_judge: the plan waits at rest short of the reference. */
static void judge_blocked(oc_obs* o, const oc_real* xs, const oc_real* xref, oc_real t, oc_real tol, oc_obs_verdict* v) {
  int k, j, M = o->nc + o->nw, hit = -1, jh = -1, held = 0;
  const oc_real *e = xs + NX * OC_N, *re = xref + NX * OC_N;
  oc_real behind = hypot(e[0] - re[0], e[1] - re[1]), path = 0, best = INFINITY, ghit = INFINITY;
  oc_real v0 = hypot(xs[3], xs[4]), vN = hypot(e[3], e[4]);
  for (k = 0; k < OC_N; ++k) path += hypot(xs[NX * (k + 1)] - xs[NX * k], xs[NX * (k + 1) + 1] - xs[NX * k + 1]);
  if (!((v0 > vN ? v0 : vN) < (oc_real)OC_BLOCKED_SPEED && behind > (oc_real)OC_BLOCKED_DISTANCE && path < (oc_real)OC_BLOCKED_FRACTION * behind)) return;
  for (k = 0; k <= OC_N && hit < 0; ++k)
    for (j = 0; j < M; ++j) {
      oc_real g = gap_at(o, k, j, xref[NX * k], xref[NX * k + 1]);
      if (g < 0 && (hit < 0 || g < ghit)) {
        hit = k;
        ghit = g;
        jh = j;
      }
    }
  for (j = 0; j < M; ++j) /* the obstacle the plan's nodes 1..N come nearest */
    for (k = 1; k <= OC_N; ++k) {
      oc_real g = gap_at(o, k, j, xs[NX * k], xs[NX * k + 1]);
      if (g < best) {
        best = g;
        held = j;
      }
    }
  if (best < tol) {
    if (gap_at(o, OC_N, held, re[0], re[1]) >= 0) set_escape(o, held, xs, xref, t); /* the reference goes on beyond it */
  }
  if (hit >= 0) {
    /* the reference's first node inside a margin, and the obstacle it is deepest in there */
    oc_real gm = INFINITY;
    for (j = 0; j < M; ++j) {
      oc_real g = gap_at(o, hit, j, xref[NX * hit], xref[NX * hit + 1]);
      if (g < gm) {
        gm = g;
        jh = j;
      }
    }
    verdict(v, OC_OBS_BLOCKED_REF, jh, -gm, 0, hit * (oc_real)OC_DT);
  } else if (best < tol) {
    verdict(v, OC_OBS_BLOCKED_HELD, held, behind, 0, 0);
  }
}

void oc_obs_judge(oc_obs* o, const oc_real* xs, const oc_real* xref, oc_real t, oc_obs_verdict* v) {
  int k, j, M = o->nc + o->nw, kk = 1, jk = 0, j0 = 0;
  oc_real margin = (oc_real)OC_OBS_MARGIN_M, tol = (oc_real)OC_OBS_TOL, gmin0 = INFINITY, gk = INFINITY;
  verdict(v, OC_OBS_CLEAR, -1, 0, 0, 0);
  if (M == 0) return;
  for (j = 0; j < M; ++j) {
    oc_real g = gap_at(o, 0, j, xs[0], xs[1]);
    if (g < gmin0) {
      gmin0 = g;
      j0 = j;
    }
  }
  for (k = 1; k <= OC_N; ++k) /* the node nearest an obstacle, and that obstacle */
    for (j = 0; j < M; ++j) {
      oc_real g = gap_at(o, k, j, xs[NX * k], xs[NX * k + 1]);
      if (g < gk) {
        gk = g;
        kk = k;
        jk = j;
      }
    }
  if (gk < (gmin0 < 0 ? gmin0 : 0) - tol) {
    oc_real depth, lim = gmin0 + margin < 0 ? gmin0 + margin : 0;
    set_escape(o, jk, xs, xref, t);
    /* deeper than now: with something static braking is safe (standing keeps clear of it);
     * with something moving only by more than the margin (a plan that only grazes is followed) */
    depth = is_static(o, jk) ? tol : (margin > tol ? margin : tol);
    if (gk + margin < lim - depth) {
      oc_real stand = INFINITY;
      int js = 0;
      if (gmin0 >= -tol && hypot(xs[3], xs[4]) < (oc_real)OC_BLOCKED_SPEED && is_static(o, jk)) {
        verdict(v, OC_OBS_HOLD, jk, gmin0, 0, 0); /* at rest and clear of a static obstacle: the plan was poor */
        return;
      }
      for (k = 0; k <= OC_N; ++k) /* standing where it is */
        for (j = 0; j < M; ++j) {
          oc_real g = gap_at(o, k, j, xs[0], xs[1]);
          if (g < stand) {
            stand = g;
            js = j;
          }
        }
      if (stand >= (gmin0 < 0 ? gmin0 : 0) - tol) {
        verdict(v, OC_OBS_BRAKE, jk, -(gk + margin), 0, kk * (oc_real)OC_DT);
      } else { /* standing would be run into too: braking there doubled the intrusion */
        verdict(v, OC_OBS_EVADE, jk, -(gk + margin), 0, kk * (oc_real)OC_DT);
        v->other = js;
      }
      return;
    }
    if (gk + margin < lim - tol) { /* into a moving obstacle itself, less than the margin: followed, never "ok" */
      verdict(v, OC_OBS_INTRUDE, jk, -(gk + margin), 0, kk * (oc_real)OC_DT);
      return;
    }
    verdict(v, OC_OBS_MARGIN, jk, -gk, gk + margin, kk * (oc_real)OC_DT);
    return;
  }
  if (gmin0 < -tol) {
    verdict(v, OC_OBS_MOVING_OUT, j0, -gmin0, gmin0 + margin, 0);
    return;
  }
  judge_blocked(o, xs, xref, t, tol, v);
}
