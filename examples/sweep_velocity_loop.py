"""A bandwidth x phase-margin sweep and a Monte Carlo over plant uncertainty, in parallel.

Run: .venv/bin/python examples/sweep_velocity_loop.py [OUT_DIR] [--dask] [--fresh] [-v]

Writes grid.csv, montecarlo.csv (and their .task.json), grid.png and montecarlo.png into
OUT_DIR (default out/examples/sweep). ``--dask`` runs the points on a dask.distributed
LocalCluster of two workers instead of a process pool; its INFO log lines are shown only with
``-v``. Set ``OMNICTRL_EXAMPLE_SHORT=1`` for a quick run (a 2 x 1 grid and 2 Monte Carlo
points of 1 s each; the test suite does).

Interrupt it (Ctrl-C) and run it again: finished points whose fingerprints (task, point, code)
match are kept, failed or torn rows are computed again. A folder holding another sweep (other
task or points) is refused: give another OUT_DIR or --fresh to replace it.
"""

import argparse
import contextlib
import logging
import os
import sys
from pathlib import Path

import omnictrl as oc
from omnictrl.fileio import savefig
from omnictrl.plotting import plot_monte_carlo, plot_sweep
from omnictrl.sweep import SweepTask, grid_points, monte_carlo_points, run_sweep

SHORT = os.environ.get("OMNICTRL_EXAMPLE_SHORT", "") not in ("", "0")


@contextlib.contextmanager
def dask_executor(verbose: bool):
    """A LocalCluster's executor, closed on exit; distributed's INFO lines only when verbose."""
    from dask.distributed import Client, LocalCluster

    logging.getLogger("distributed").setLevel(logging.INFO if verbose else logging.WARNING)
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster, Client(cluster) as client:
        yield client.get_executor()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default="out/examples/sweep", help="output folder")
    ap.add_argument("--dask", action="store_true", help="run on a dask.distributed LocalCluster")
    ap.add_argument("--fresh", action="store_true", help="replace the tables of another sweep in the folder")
    ap.add_argument("-v", "--verbose", action="store_true", help="show the INFO log lines (dask's too)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING)
    out = Path(args.out)
    task = SweepTask(params=oc.RobotParams(), T=1.0 if SHORT else 10.0, noise=5e-4)
    grid = grid_points([10, 20] if SHORT else [5, 10, 20, 40, 80], [60] if SHORT else [45, 60, 75], mass=1.2, Iz=1.2, friction=2e-3)
    mc = monte_carlo_points(2 if SHORT else 24, bandwidth=20, phase_margin=60, seed=0)

    def progress(done: int, total: int, row: dict) -> None:
        print(f"  {done}/{total}: id {row['id']} {row['status']}", flush=True)

    with dask_executor(args.verbose) if args.dask else contextlib.nullcontext() as executor:
        try:
            rows = run_sweep(grid, task, out / "grid.csv", executor=executor, progress=progress, fresh=args.fresh)
            mc_rows = run_sweep(mc, task, out / "montecarlo.csv", executor=executor, progress=progress, fresh=args.fresh)
        except oc.ConfigError as exc:  # another sweep in OUT_DIR
            print(exc, file=sys.stderr)
            return 2
        except KeyboardInterrupt as exc:  # Ctrl-C: SweepInterrupted says how many points are saved
            print(str(exc) or "interrupted; run again to resume", file=sys.stderr)
            return 130
    fig, _ = plot_sweep(rows)
    savefig(fig, out / "grid.png", dpi=100)
    fig, _ = plot_monte_carlo(mc_rows)
    savefig(fig, out / "montecarlo.png", dpi=100)
    print(f"tables grid.csv, montecarlo.csv and figures grid.png, montecarlo.png in {out}")
    return 0


if __name__ == "__main__":  # the workers of a process pool or cluster import this file again
    sys.exit(main())
