"""A bandwidth x phase-margin sweep and a Monte Carlo over plant uncertainty, in parallel.

Run: .venv/bin/python examples/sweep_velocity_loop.py [OUT_DIR] [--dask] [--fresh]
Interrupt it (Ctrl-C) and run it again: finished points whose fingerprints (task, point, code)
match are kept, failed or torn rows are computed again. A folder holding another sweep (other
task or points) is refused: give another OUT_DIR or --fresh to replace it.
"""

import sys
from pathlib import Path

import omnictrl as oc
from omnictrl.fileio import savefig
from omnictrl.plotting import plot_monte_carlo, plot_sweep
from omnictrl.sweep import SweepTask, grid_points, monte_carlo_points, run_sweep

args = [a for a in sys.argv[1:] if not a.startswith("--")]
out = Path(args[0] if args else "out/examples/sweep")
task = SweepTask(params=oc.RobotParams(), T=10.0, noise=5e-4)
executor, client = None, None
if "--dask" in sys.argv:
    from dask.distributed import Client, LocalCluster

    client = Client(LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None))
    executor = client.get_executor()

fresh = "--fresh" in sys.argv
progress = lambda done, total, row: print(f"  {done}/{total}: id {row['id']} {row['status']}", flush=True)  # noqa: E731
grid = grid_points([5, 10, 20, 40, 80], [45, 60, 75], mass=1.2, Iz=1.2, friction=2e-3)
try:
    rows = run_sweep(grid, task, out / "grid.csv", executor=executor, progress=progress, fresh=fresh)
    mc = run_sweep(monte_carlo_points(24, bandwidth=20, phase_margin=60, seed=0), task, out / "montecarlo.csv", executor=executor, progress=progress, fresh=fresh)
except (oc.ConfigError, KeyboardInterrupt) as exc:  # another sweep in OUT_DIR, or Ctrl-C (SweepInterrupted)
    if client is not None:
        client.close()
    raise SystemExit(str(exc) or "interrupted; run again to resume")
fig, _ = plot_sweep(rows)
savefig(fig, out / "grid.png", dpi=100)
fig, _ = plot_monte_carlo(mc)
savefig(fig, out / "montecarlo.png", dpi=100)
if client is not None:
    client.close()
print(f"tables and figures in {out}")
