"""Memory of a long real-time loop (issue 21, finding 1): ``omnictrl serve-plant`` +
``omnictrl run`` as two processes over UDP on 127.0.0.1, the resident set size (RSS) of
both sampled from ``/proc/PID/status`` while they run.

Rows: the NMPC (RTI, N = 20) at 20 Hz and the velocity loop at 200 Hz, each against the rigid
plant at 500 Hz on the default lemniscate. Per row: RSS after the first minute, at the end,
the growth after the first minute and that growth per hour (extrapolated linearly from the
run), for the controller's process and for the plant server's.

Run: ``python benchmarks/bench_realtime_memory.py [--T 3600] [--rows rti,velocity]``
(``--T 180`` for a quick check; the goal is a growth below 10 MB after the first minute of a
one-hour run). The runs use ``--watchdog 1000``: the benchmark measures memory, and a stall of
the busy machine must not end it with a safe stop (late and held samples are in the table).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine, table

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from robot_bridge_adapter import start_plant_server

ROWS = {"rti": ("NMPC (RTI, N = 20)", 20.0), "velocity": ("velocity loop", 200.0)}
ENV = os.environ | {"MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}


def rss_mb(pid: int) -> float | None:
    """The resident set size of process ``pid`` (MB), None once it has ended."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError, ValueError):
        return None
    return None


def one(kind: str, T: float, out: Path, every: float, watchdog: int) -> list:
    label, rate = ROWS[kind]
    server, url = start_server(T)
    cmd = [sys.executable, "-m", "omnictrl", "run", "--connect", url, "--controller", kind, "--rate", f"{rate:g}", "--T", f"{T:g}", "--out", str(out), "--watchdog", str(watchdog)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    samples: list[tuple[float, float, float]] = []  # (time since start, run RSS, server RSS)
    t0 = time.monotonic()
    try:
        while proc.poll() is None:
            a, b = rss_mb(proc.pid), rss_mb(server.pid)
            if a is not None and b is not None:
                samples.append((time.monotonic() - t0, a, b))
            time.sleep(every)
        _, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
        try:
            server.wait(15)
        except subprocess.TimeoutExpired:  # the run ended without a bye (it failed)
            server.send_signal(signal.SIGINT)
            server.wait(15)
    if proc.returncode != 0:
        raise SystemExit(f"run failed ({proc.returncode}): {err.strip().splitlines()[-1:]}")
    # The loop starts after the imports and the controller's build: a minute after the
    # first sample at which the RSS has reached most of its start-up size.
    start = next((t for t, a, _ in samples if a > 0.8 * max(s[1] for s in samples[: max(1, len(samples) // 10)])), samples[0][0])
    after = [s for s in samples if s[0] >= start + 60.0]
    if len(after) < 2:
        raise SystemExit(f"--T {T:g} s is too short to measure after the first minute (give at least 120)")
    (ta, ra, sa), (tb, rb, sb) = after[0], after[-1]
    per_h = 3600.0 / max(tb - ta, 1e-9)
    import json

    rt = json.loads((out / "summary.json").read_text())["realtime"]
    return [
        label, f"{rate:g} Hz", f"{T:g}", f"{rt['samples']} ({rt['late samples']} late, {rt['samples without a new measurement']} held)", f"{ra:.1f}", f"{rb:.1f}", f"{rb - ra:+.1f}", f"{(rb - ra) * per_h:+.1f}",
        f"{sa:.1f}", f"{sb:.1f}", f"{(sb - sa) * per_h:+.1f}",
    ]


def start_server(T: float):
    return start_plant_server(120.0, duration=T + 600.0, env=ENV)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--T", type=float, default=3600.0, help="seconds per row (at least 120)")
    ap.add_argument("--rows", default="rti,velocity", help="comma-separated: rti, velocity")
    ap.add_argument("--every", type=float, default=2.0, help="RSS sampling interval (s)")
    ap.add_argument("--watchdog", type=int, default=1000, help="run --watchdog K (periods)")
    args = ap.parse_args([] if argv is None else argv)
    kinds = [k.strip() for k in args.rows.split(",") if k.strip()]
    bad = [k for k in kinds if k not in ROWS]
    if bad or not kinds:
        print(f"bench_realtime_memory: --rows {args.rows!r}: must be a comma-separated list of {', '.join(ROWS)}", file=sys.stderr)
        return 2
    if not args.T >= 120.0:
        print(f"bench_realtime_memory: --T {args.T!r}: must be at least 120 s (the growth is measured after the first minute)", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_realtime_memory.") as tmp:
        for kind in kinds:
            rows.append(one(kind, args.T, Path(tmp) / kind, args.every, args.watchdog))
            print(f"  done: {' | '.join(rows[-1])}", file=sys.stderr)
    print(f"serve-plant (rigid, 500 Hz) + run on the default lemniscate, RSS from /proc; {machine()}")
    print()
    print(table(
        ["controller", "rate", "T [s]", "samples", "run RSS at 1 min [MB]", "at end [MB]", "growth [MB]", "growth per hour [MB/h]",
         "server RSS at 1 min [MB]", "at end [MB]", "server growth per hour [MB/h]"],
        rows,
    ))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
