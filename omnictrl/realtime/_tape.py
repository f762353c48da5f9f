"""Bounded memory for :func:`omnictrl.realtime.run`: the newest samples in a ring, the whole
run folded into fixed-size statistics as it goes, and every sample streamed to a CSV.

A loop of hours keeps the same memory after its first ``keep`` seconds: the ring holds
``keep * rate`` samples; the timing percentiles come from log-spaced histograms (exact
maximum, percentiles to 1 %), the tracking errors from running sums, the plant's own
record is folded into its error at the sample times as it arrives.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..trajectory import STATE_NAMES, STATE_UNITS

log = logging.getLogger(__name__)

#: Bins per decade of the timing histograms (a percentile is within 10**(1/200) - 1 = 1.2 %).
BINS_PER_DECADE = 200
_LO, _HI = -7.0, 2.0  # 0.1 us to 100 s


class Quantiles:
    """Percentiles of a stream of non-negative values (s) in fixed memory.

    Values are counted in log-spaced bins from 1e-7 to 100 s (:data:`BINS_PER_DECADE` per
    decade; below the first bin as zero, above the last in it); the maximum is exact. A
    percentile is interpolated within its bin: within 1.2 % of the exact one.
    """

    def __init__(self) -> None:
        self.edges = 10.0 ** np.linspace(_LO, _HI, int((_HI - _LO) * BINS_PER_DECADE) + 1)
        self.counts = np.zeros(self.edges.size + 1, dtype=np.int64)  # [0]: below edges[0]
        self.n = 0
        self.max = 0.0

    def add(self, v: float) -> None:
        v = float(v) if math.isfinite(v) else 0.0
        i = int(np.searchsorted(self.edges, v, side="right"))
        self.counts[min(i, self.counts.size - 1)] += 1
        self.n += 1
        self.max = max(self.max, v)

    def quantile(self, q: float) -> float:
        """The ``q``-th percentile (0..100), 0 without values."""
        if self.n == 0:
            return 0.0
        rank = q / 100.0 * (self.n - 1) + 1.0  # 1-based rank as numpy's linear method
        c = np.cumsum(self.counts)
        i = int(np.searchsorted(c, rank, side="left"))
        if i == 0:
            return 0.0
        lo = self.edges[i - 1]
        hi = self.edges[i] if i < self.edges.size else max(self.max, lo)
        before = c[i - 1]
        frac = (rank - before) / max(self.counts[i], 1)
        v = lo * (hi / lo) ** min(max(frac, 0.0), 1.0)
        return float(min(v, self.max))

    def stats(self) -> tuple[float, float, float]:
        """(p50, p99, max) (s)."""
        return self.quantile(50), self.quantile(99), self.max


class ReferenceChunks:
    """The reference's state at sample times ``k * period``, evaluated a chunk at a time."""

    def __init__(self, reference, period: float, chunk: int = 2048) -> None:
        self.ref, self.period, self.chunk = reference, period, chunk
        self._cache: dict[int, np.ndarray] = {}

    def at(self, k: int) -> np.ndarray:
        c = k // self.chunk
        got = self._cache.get(c)
        if got is None:
            if len(self._cache) >= 3:
                self._cache.pop(min(self._cache))
            ks = np.arange(c * self.chunk, (c + 1) * self.chunk)
            got = self._cache[c] = np.asarray(self.ref.state(ks * self.period), dtype=float).reshape(ks.size, -1)
        return got[k - c * self.chunk]


class PlantFold:
    """The plant's own position error at the sample times, folded in as its record arrives.

    Each new plant record (plant time, state) is put on the loop's clock (``t - t0``); every
    sample time between the previous record and it gets the plant position interpolated
    linearly and its distance from the reference. Samples before the first record or after
    the last are not counted (as the record does not cover them).
    """

    def __init__(self, refs: ReferenceChunks, period: float) -> None:
        self.refs, self.period = refs, period
        self.t0: float | None = None
        self.prev: tuple[float, float, float] | None = None
        self.next_k = 0
        self.sumsq = 0.0
        self.max = 0.0
        self.count = 0
        self.last_seq = None

    def start(self, t0: float) -> None:
        self.t0 = t0

    def feed(self, records: Iterable, limit_k: int) -> None:
        """Fold ``records`` (plant measurements, oldest first) into the error at samples
        ``< limit_k`` (the samples run so far)."""
        if self.t0 is None:
            return
        for r in records:
            tr = float(r.t) - self.t0
            x, y = float(r.x[0]), float(r.x[1])
            if self.prev is not None and tr <= self.prev[0]:
                continue
            while self.next_k < limit_k:
                tk = self.next_k * self.period
                if tk > tr:
                    break
                if self.prev is None:
                    if tk < tr - 1e-12:
                        self.next_k += 1  # before the record starts
                        continue
                    px, py = x, y
                else:
                    t_a, x_a, y_a = self.prev
                    w = (tk - t_a) / (tr - t_a) if tr > t_a else 1.0
                    px, py = x_a + w * (x - x_a), y_a + w * (y - y_a)
                ref = self.refs.at(self.next_k)
                e = math.hypot(px - ref[0], py - ref[1])
                self.sumsq += e * e
                self.max = max(self.max, e)
                self.count += 1
                self.next_k += 1
            self.prev = (tr, x, y)

    @property
    def rmse(self) -> float:
        return math.sqrt(self.sumsq / self.count) if self.count else math.nan


def new_records(io_log, seen_seq):
    """The records of ``io_log`` (oldest first) with a sequence number above ``seen_seq``
    (all of them for None), oldest first, found from the newest end."""
    if not io_log:
        return []
    out = []
    for r in reversed(io_log):
        if seen_seq is not None and r.seq <= seen_seq:
            break
        out.append(r)
    out.reverse()
    return out


class CsvRecord:
    """Every sample of a run as a CSV row, streamed (the columns of
    :meth:`omnictrl.ClosedLoopResult.to_csv`), flushed about once a second of loop time.

    A failure to write (disk full, the folder removed) stops the recording with a warning and
    is reported in :attr:`error`; it never ends the loop.
    """

    def __init__(self, path: Path, n: int, rate: float) -> None:
        self.path = Path(path)
        self.error: str | None = None
        self.rows = 0
        self._every = max(1, int(round(rate)))
        self._f = None
        head = (
            ["t[s]"] + [f"{a}[{u}]" for a, u in zip(STATE_NAMES, STATE_UNITS)] + [f"{a}_ref[{u}]" for a, u in zip(STATE_NAMES, STATE_UNITS)]
            + [f"tau{i + 1}[N m]" for i in range(n)] + ["status", "solve_time[s]"]
        )
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "w", encoding="utf-8", newline="\n")
            self._f.write(",".join(head) + "\n")
            self._f.flush()
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        self.error = f"{self.path}: {exc.strerror or exc}"
        log.warning("realtime.run: the record stopped: %s", self.error)
        if self._f is not None:
            try:
                self._f.close()
            except OSError:
                pass
        self._f = None

    def row(self, t: float, x: np.ndarray, ref: np.ndarray, u: np.ndarray, status: str, solve_time: float) -> None:
        if self._f is None:
            return
        vals = [t, *x, *ref[:6], *u]
        try:
            self._f.write(",".join(repr(float(v)) for v in vals) + f",{status},{float(solve_time)!r}\n")
            self.rows += 1
            if self.rows % self._every == 0:
                self._f.flush()
        except OSError as exc:
            self._fail(exc)

    def close(self) -> None:
        if self._f is not None:
            try:
                self._f.close()
            except OSError as exc:
                self._fail(exc)
            self._f = None
