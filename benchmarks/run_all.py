"""Run every benchmark and print the tables (paste them into benchmarks/README.md)."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

SCRIPTS = ["bench_core", "bench_inverse", "bench_plan", "bench_mpc", "bench_codegen", "bench_animation", "bench_estimation", "bench_mujoco", "bench_identify", "bench_identify_mujoco", "bench_export", "bench_realtime", "bench_robustness", "bench_independent_slip"]

if __name__ == "__main__":
    only = sys.argv[1:] or SCRIPTS
    for name in only:
        table = importlib.import_module(name).main()
        if isinstance(table, str):  # the others print their own tables
            print(table)
