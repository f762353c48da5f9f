"""Real-time loop benchmark (issue 14, section 3): ``omnictrl serve-plant`` + ``omnictrl run``
as two processes over UDP on 127.0.0.1.

Rows: the NMPC (RTI, N = 20) at 20 Hz and the velocity loop (PI tuned as ``omnictrl tune``'s
defaults) at 200 Hz on the default lemniscate, each on a clean link and with
``--loss 0.05 --delay 2ms`` (each direction). Per row: late samples (command written after the
next deadline), samples without a new measurement, wake-up jitter and controller compute time
(p50 / p99 / max), measurements missing (sequence gaps) and dropped, and the position RMSE, as
measured and of the plant at the sample times (from its own record).

Run: ``python benchmarks/bench_realtime.py [--T 60] [--out DIR]`` (``--T 5`` for a quick check).
Each row starts its own plant server on a free loopback port and stops it afterwards.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, table

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from robot_bridge_adapter import start_plant_server

ROWS = [
    ("NMPC (RTI, N = 20)", "rti", 20.0, ()),
    ("velocity loop", "velocity", 200.0, ()),
    ("NMPC (RTI, N = 20)", "rti", 20.0, ("--loss", "0.05", "--delay", "2ms")),
    ("velocity loop", "velocity", 200.0, ("--loss", "0.05", "--delay", "2ms")),
]
#: Issue 26's real-time check (``--fast``): the velocity loop at 1 kHz and the NMPC (N = 20,
#: the Python RTI and the exported C step) at 200 Hz, the plant stepping at 2 kHz.
FAST_ROWS = [
    ("velocity loop", "velocity", 1000.0, ()),  # --watchdog 20 (20 ms; 3 periods is 3 ms at 1 kHz: see FAST_RUN)
    ("NMPC (RTI, N = 20)", "rti", 200.0, ()),
    ("NMPC (C step, N = 20)", "c", 200.0, ()),
]
FAST_PLANT = ("--rate", "2000")
#: At 1 kHz the default watchdog (3 periods) is 3 ms: a start-up with the other process still
#: loading stopped it once; the rows use 20 periods.
FAST_RUN = ("--watchdog", "20")
ENV = os.environ | {"MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}


def start_server(args: tuple, timeout: float = 120.0) -> tuple[subprocess.Popen, str]:
    """The example's server start-up (examples/robot_bridge_adapter.py), for an hour."""
    return start_plant_server(timeout, args=args, duration=3600.0, env=ENV)


def c_export(rate: float, folder: Path) -> Path:
    """The NMPC (N = 20) at the loop's period, exported to C for ``run --controller c``."""
    import omnictrl as oc

    oc.export_c(oc.NMPC(oc.OmniRobot(), horizon=20, dt=1.0 / rate), folder)
    return folder


def one(label: str, controller: str, rate: float, link: tuple, T: float, out: Path, plant: tuple = (), run: tuple = ()) -> list:
    extra = ["--library", str(c_export(rate, out.parent / f"{out.name}-export"))] if controller == "c" else []
    extra += list(run)
    server, url = start_server((*link, *plant))
    try:
        p = subprocess.run(
            [sys.executable, "-m", "omnictrl", "run", "--connect", url, "--controller", controller, "--rate", f"{rate:g}", "--T", f"{T:g}", "--out", str(out),
             *extra],
            capture_output=True, text=True, env=ENV, timeout=T + 600,
        )
    finally:
        try:
            server.wait(15)
        except subprocess.TimeoutExpired:
            server.send_signal(signal.SIGINT)
            server.wait(15)
    if p.returncode != 0:
        raise SystemExit(f"run failed ({p.returncode}): {p.stderr.strip().splitlines()[-1:]}")
    s = json.loads((out / "summary.json").read_text())
    rt = s["realtime"]
    j, c = rt["jitter [ms]"], rt["compute [ms]"]
    drops = rt["dropped packets total"]
    return [
        label, f"{rate:g} Hz", "5 % loss, 2 ms delay" if link else "clean", f"{rt['late samples']} / {rt['samples']}", rt["samples without a new measurement"],
        f"{j['p50']:.3f} / {j['p99']:.3f} / {j['max']:.2f}", f"{c['p50']:.3f} / {c['p99']:.3f} / {c['max']:.2f}",
        f"{rt['measurements missing (sequence gaps)']} / {drops}",
        f"{s['position RMSE [m]'] * 1e3:.3f}", f"{rt['plant position RMSE at the samples [m]'] * 1e3:.3f}",
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--T", type=float, default=60.0, help="seconds per row")
    ap.add_argument("--out", default=None, help="keep each row's run folder here (default: a temporary folder)")
    ap.add_argument("--fast", action="store_true", help="issue 26's rows: the velocity loop at 1 kHz, the NMPC at 200 Hz (Python and C), plant at 2 kHz")
    args = ap.parse_args([] if argv is None else argv)  # run_all.py calls main() with none
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_realtime.") as tmp:
        base = Path(args.out) if args.out else Path(tmp)
        for i, (label, ctrl, rate, link) in enumerate(FAST_ROWS if args.fast else ROWS):
            rows.append(one(label, ctrl, rate, link, args.T, base / f"row{i}", *((FAST_PLANT, FAST_RUN) if args.fast else ((), ()))))
            print(f"  done: {' | '.join(str(c) for c in rows[-1])}", file=sys.stderr)
    print(f"serve-plant (rigid, {'2000' if args.fast else '500'} Hz) + run, {args.T:g} s each, default lemniscate; {machine()}")
    print()
    print(table(
        ["controller", "rate", "link", "late", "no new meas.", "jitter p50/p99/max [ms]", "compute p50/p99/max [ms]", "missing / dropped", "RMSE meas. [mm]", "RMSE plant [mm]"],
        rows,
    ))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
