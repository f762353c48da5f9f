/* harness.c: test program of an exported omnictrl controller.
 *
 *   ./harness [reference.txt] [torques.csv] [starts.txt]
 *
 * Runs the controller in closed loop on its own prediction model (oc_sim: the exported model
 * stepped over one control period) along the reference in reference.txt (written by
 * omnictrl.export_c: a line "K N nu", then K + N + 1 states of 6 values and K + N torques of nu
 * values on the control grid), writes the torques to torques.csv (optional) and prints the
 * step's compute time (median, p99, max, in microseconds), the tracking error and the number
 * of heap allocations made after init (linked with -Wl,--wrap=malloc,...: must be 0).
 * Exit status 0 when the run tracked and allocated nothing after init.
 *
 * With starts.txt (RTI only; a line "S J", then S lines "k0 x0 .. x5"): the worst-case run
 * instead. From each start the controller is reset (a cold start) and run J samples along the
 * reference from its sample k0; it prints the step's time over all S J steps (median, p99,
 * p99.9, max, in microseconds), the histogram of the bounded QP's iterations per step, the
 * steps that were not "ok", and the heap allocations after init.
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include CONTROLLER_HEADER

static long n_alloc = 0;
static int counting = 0;
void* __real_malloc(size_t n);
void* __real_calloc(size_t n, size_t s);
void* __real_realloc(void* p, size_t n);
void* __wrap_malloc(size_t n) { if (counting) ++n_alloc; return __real_malloc(n); }
void* __wrap_calloc(size_t n, size_t s) { if (counting) ++n_alloc; return __real_calloc(n, s); }
void* __wrap_realloc(void* p, size_t n) { if (counting) ++n_alloc; return __real_realloc(p, n); }

static double now_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec * 1e6 + ts.tv_nsec * 1e-3;
}

static int cmp(const void* a, const void* b) {
  double x = *(const double*)a, y = *(const double*)b;
  return x < y ? -1 : x > y;
}

#ifdef HARNESS_RTI
#define CTRL_N OC_N
static omnictrl_rti_mem mem;
#else
#define CTRL_N 0
static omnictrl_vel_mem mem;
#endif

#ifdef HARNESS_RTI
static int cold_starts(const char* path, const double* X, const double* U, long K) {
  FILE* f = fopen(path, "r");
  long S, J, s, j, i, n = 0, notok = 0, hist[64];
  double* times;
  char line[1024];
  oc_real x[6], xn[6], u[OC_NU], xwin[6 * (OC_N + 1)], uwin[OC_NU * OC_N];
  const oc_real* sarg[OC_SZ_ARG];
  oc_real* sres[OC_SZ_RES];
  static casadi_int siw[OC_SZ_IW];
  static oc_real sw[OC_SZ_W];
  int used;
  if (!f) { fprintf(stderr, "harness: cannot open %s\n", path); return 2; }
  if (!fgets(line, sizeof(line), f) || sscanf(line, "%ld %ld %n", &S, &J, &used) != 2 || line[used] != '\0' || S < 1 || J < 1 || S > 1000000 || J > K) {
    fprintf(stderr, "harness: %s: expected a header \"S J\" (1 <= S <= 1000000 starts, 1 <= J <= %ld samples each)\n", path, K);
    return 2;
  }
  times = malloc(sizeof(double) * S * J);
  if (!times) { fprintf(stderr, "harness: %s: no memory for %ld x %ld step times\n", path, S, J); return 2; }
  memset(hist, 0, sizeof(hist));
  if (omnictrl_rti_init(&mem, NULL)) { fprintf(stderr, "harness: init failed\n"); return 1; }
  counting = 1;
  for (s = 0; s < S; ++s) {
    long k0;
    double v[6];
    if (!fgets(line, sizeof(line), f)) { fprintf(stderr, "harness: %s: too few starts (%ld of %ld)\n", path, s, S); return 2; }
    if (sscanf(line, "%ld %lf %lf %lf %lf %lf %lf %n", &k0, &v[0], &v[1], &v[2], &v[3], &v[4], &v[5], &used) != 7 || line[used] != '\0') {
      fprintf(stderr, "harness: %s: start %ld: expected a line \"k0 x0 x1 x2 x3 x4 x5\" (k0 an integer)\n", path, s);
      return 2;
    }
    if (k0 < 0 || k0 + J > K) { fprintf(stderr, "harness: %s: start %ld: k0 = %ld outside the reference (0 <= k0 <= %ld)\n", path, s, k0, K - J); return 2; }
    for (i = 0; i < 6; ++i) x[i] = (oc_real)v[i];
    omnictrl_rti_reset(&mem);
    for (j = 0; j < J; ++j) {
      long k = k0 + j;
      double t0;
      int st, it;
      for (i = 0; i < 6 * (OC_N + 1); ++i) xwin[i] = (oc_real)X[6 * k + i];
      for (i = 0; i < OC_NU * OC_N; ++i) uwin[i] = (oc_real)U[OC_NU * k + i];
      t0 = now_us();
      st = omnictrl_rti_step(&mem, x, (oc_real)(j * OC_DT), xwin, uwin, u);
      times[n++] = now_us() - t0;
      notok += st != OMNICTRL_RTI_OK;
      it = omnictrl_rti_get_info(&mem)->qp_iterations;
      hist[it < 63 ? it : 63]++;
      sarg[0] = x; sarg[1] = u; sres[0] = xn;
      oc_sim(sarg, sres, siw, sw, 0);
      memcpy(x, xn, sizeof(x));
    }
  }
  counting = 0;
  fclose(f);
  qsort(times, n, sizeof(double), cmp);
  printf("cold_starts %ld\nsteps %ld\nstep_us_median %.3f\nstep_us_p99 %.3f\nstep_us_p999 %.3f\nstep_us_max %.3f\n", S, n, times[n / 2],
         times[(long)(0.99 * (n - 1))], times[(long)(0.999 * (n - 1))], times[n - 1]);
  printf("qp_iterations_histogram");
  for (i = 0; i < 64; ++i)
    if (hist[i]) printf(" %ld:%ld", i, hist[i]);
  printf("\nnot_ok %ld\nheap_allocations_after_init %ld\n", notok, n_alloc);
  free(times);
  return n_alloc == 0 ? 0 : 1;
}
#endif

int main(int argc, char** argv) {
  const char* ref_path = argc > 1 ? argv[1] : "reference.txt";
  const char* out_path = argc > 2 ? argv[2] : NULL;
  FILE* f = fopen(ref_path, "r");
  long K, N, nu, k, i;
  double *X, *U, *times, *torques, err2 = 0, errmax = 0;
  oc_real x[6], xn[6], u[OC_NU];
  const oc_real* sarg[OC_SZ_ARG];
  oc_real* sres[OC_SZ_RES];
  static casadi_int siw[OC_SZ_IW];
  static oc_real sw[OC_SZ_W];
  oc_real *xwin, *uwin;
  if (!f) { fprintf(stderr, "harness: cannot open %s\n", ref_path); return 2; }
  if (fscanf(f, "%ld %ld %ld", &K, &N, &nu) != 3 || N != CTRL_N || nu != OC_NU || K < 1) {
    fprintf(stderr, "harness: %s: expected a header \"K %d %d\"\n", ref_path, CTRL_N, OC_NU);
    return 2;
  }
  X = malloc(sizeof(double) * 6 * (K + N + 1));
  U = malloc(sizeof(double) * OC_NU * (K + N));
  times = malloc(sizeof(double) * K);
  torques = malloc(sizeof(double) * OC_NU * K);
  xwin = malloc(sizeof(oc_real) * 6 * (N + 1));
  uwin = malloc(sizeof(oc_real) * OC_NU * (N > 0 ? N : 1));
  for (i = 0; i < 6 * (K + N + 1); ++i)
    if (fscanf(f, "%lf", &X[i]) != 1) { fprintf(stderr, "harness: %s: too few states\n", ref_path); return 2; }
  for (i = 0; i < OC_NU * (K + N); ++i)
    if (fscanf(f, "%lf", &U[i]) != 1) { fprintf(stderr, "harness: %s: too few torques\n", ref_path); return 2; }
  fclose(f);
#ifdef HARNESS_RTI
  if (argc > 3) return cold_starts(argv[3], X, U, K);
  if (omnictrl_rti_init(&mem, NULL)) { fprintf(stderr, "harness: init failed\n"); return 1; }
#else
  if (omnictrl_vel_init(&mem)) { fprintf(stderr, "harness: init failed\n"); return 1; }
#endif
  for (i = 0; i < 6; ++i) x[i] = (oc_real)X[i];
  counting = 1;
  for (k = 0; k < K; ++k) {
    double t0, e;
    for (i = 0; i < 6 * (N + 1); ++i) xwin[i] = (oc_real)X[6 * k + i];
    for (i = 0; i < OC_NU * (N > 0 ? N : 1); ++i) uwin[i] = (oc_real)U[OC_NU * k + i];
    t0 = now_us();
#ifdef HARNESS_RTI
    omnictrl_rti_step(&mem, x, (oc_real)(k * OC_DT), xwin, uwin, u);
#else
    omnictrl_vel_step(&mem, x, xwin, uwin, u);
#endif
    times[k] = now_us() - t0;
    for (i = 0; i < OC_NU; ++i) torques[OC_NU * k + i] = u[i];
    sarg[0] = x; sarg[1] = u; sres[0] = xn;
    oc_sim(sarg, sres, siw, sw, 0);
    memcpy(x, xn, sizeof(x));
    e = hypot(x[0] - X[6 * (k + 1)], x[1] - X[6 * (k + 1) + 1]);
    err2 += e * e;
    if (e > errmax) errmax = e;
  }
  counting = 0;
  if (out_path) {
    FILE* o = fopen(out_path, "w");
    if (!o) { fprintf(stderr, "harness: cannot write %s\n", out_path); return 2; }
    for (k = 0; k < K; ++k) {
      for (i = 0; i < OC_NU; ++i) fprintf(o, i ? ",%.17g" : "%.17g", torques[OC_NU * k + i]);
      fprintf(o, "\n");
    }
    fclose(o);
  }
  qsort(times, K, sizeof(double), cmp);
  printf("samples %ld\nstep_us_median %.3f\nstep_us_p99 %.3f\nstep_us_max %.3f\n", K, times[K / 2], times[(long)(0.99 * (K - 1))], times[K - 1]);
  printf("position_rmse_m %.3e\nposition_max_m %.3e\nheap_allocations_after_init %ld\n", sqrt(err2 / K), errmax, n_alloc);
  return (n_alloc == 0 && errmax < 0.05) ? 0 : 1;
}
