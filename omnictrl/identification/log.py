"""Experiment logs: what a robot (real or simulated) recorded during an identification run.

A :class:`Log` holds, per sample row ``k`` at time ``t[k]``:

- ``tau[k]``: the commanded wheel torques (N m), held from ``t[k]`` to ``t[k + 1]``;
- ``wheel_angles[k]``: the wheel angles (rad) since some reference (encoders), required;
  given directly or as integer encoder ``counts`` with ``counts_per_rev``;
- optional ``wheel_speeds[k]`` (rad/s), ``gyro[k]`` (yaw rate, rad/s) and ``pose[k]`` (``X``,
  ``Y`` in m, ``phi`` in rad). An optional channel may miss rows (a pose fix at 10 Hz in a
  100 Hz log): NaN in the arrays, an empty cell in a CSV.

Logs come from :func:`record` (a torque schedule run on any :class:`omnictrl.plants.Plant`:
:class:`~omnictrl.plants.RigidPlant`, a MuJoCo plant or a hardware bridge) or from a robot's own
CSV (:meth:`Log.from_csv`, with its own column names and units).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import validation as V
from ..errors import ConfigError
from ..fileio import column, savez, write_csv

__all__ = ["Log", "record", "CHANNELS", "DEFAULT_STD", "UNITS", "GAP_FACTOR", "PERIOD_RTOL", "RATE_FACTOR"]

#: The measured channels a log may hold, in the order of a CSV's columns.
CHANNELS = ("wheel_angles", "wheel_speeds", "gyro", "pose")

#: Noise standard deviations assumed for weighting when a log does not state its own (per
#: channel, in its units): a 2048 counts/rev encoder's quantisation (8.9e-4 rad), a consumer
#: gyro at 100 Hz, a wheel-speed estimate from such encoders, a motion-capture pose.
DEFAULT_STD = {"wheel_angles": 8.9e-4, "wheel_speeds": 1e-2, "gyro": 1e-3, "pose": 1e-3}

#: Unit conversions of :meth:`Log.from_csv` to SI: factor to multiply by.
UNITS = {
    "s": 1.0, "ms": 1e-3, "us": 1e-6,
    "rad": 1.0, "deg": math.pi / 180.0, "rev": 2.0 * math.pi,
    "N m": 1.0, "Nm": 1.0, "mN m": 1e-3, "mNm": 1e-3,
    "rad/s": 1.0, "deg/s": math.pi / 180.0, "rpm": 2.0 * math.pi / 60.0, "rev/s": 2.0 * math.pi,
    "m": 1.0, "mm": 1e-3, "cm": 1e-2, "1": 1.0,
}


#: An interval between time stamps longer than this many times the log's median sample period is
#: a gap (a logger drop-out): what the robot did in it is not in the log, so the identification
#: splits the log there (each part predicted from its own fitted initial state). One missed
#: sample (2x) is not a gap: its torque row is held over both periods.
GAP_FACTOR = 2.5

#: A declared sample period (``meta["dt"]``) and the median of the time-stamp differences may
#: differ by this fraction (jitter, a clock a few per cent off); more is a time column in
#: another unit.
PERIOD_RTOL = 0.1

#: Two of a log's own channels that measure the same rate (the wheel angles and the wheel
#: speeds; the heading of the pose and the gyro) may disagree by this factor at most, at three
#: standard errors: a factor 10 is a time column (or a rate column) in another unit.
RATE_FACTOR = 3.0


def _units_text() -> str:
    return ", ".join(UNITS)


#: Most header columns a message lists (then how many more there are).
HEADER_SHOWN = 24


def _header_text(header: Sequence[str]) -> str:
    """A CSV header for a one-line message: in full, or its first :data:`HEADER_SHOWN` names
    and how many were left out."""
    head = list(header)
    if len(head) <= HEADER_SHOWN:
        return repr(head)
    return repr(head[:HEADER_SHOWN])[:-1] + f", ... and {len(head) - HEADER_SHOWN} more]"


def _table(name: str, value: Any, n: int | None, K: int, *, allow_missing: bool, row0: int = 0) -> np.ndarray:
    """``value`` as a float array of K rows (and n columns when n is given), every entry finite
    (NaN allowed when ``allow_missing``); the first bad entry is named by column and row."""
    cols = 1 if n is None else n
    what = f"{K} rows" + ("" if n is None else f" x {n} columns")
    if isinstance(value, (str, bytes)):
        raise ConfigError.field(name, V.shown(value), f"an array of {what}")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError.field(name, V.shown(value), f"an array of {what} of numbers") from None
    if n is None and a.ndim == 2 and a.shape[1] == 1:
        a = a[:, 0]
    expect = (K,) if n is None else (K, n)
    if a.shape != expect:
        raise ConfigError.field(f"{name} shape", a.shape, f"{expect} ({what}, one row per time stamp)")
    bad = ~np.isfinite(a) if not allow_missing else np.isinf(a)
    if bad.any():
        k, j = np.argwhere(bad.reshape(K, cols))[0]
        col = name if n is None else f"{name}[{j}]"
        raise ConfigError.field(f"column {col} row {k + row0}", float(a.reshape(K, cols)[k, j]), "a finite number" + (" (NaN or an empty cell marks a missing sample)" if allow_missing else ""))
    return a


def _rate_scale(rate: np.ndarray, ref: np.ndarray, sd: float) -> float | None:
    """How many times ``ref`` the measured ``rate`` is (least squares through the origin over the
    samples where both are finite), when that factor is positive and beyond :data:`RATE_FACTOR`
    either way at three standard errors; None when they agree, or the data cannot tell (fewer
    than 10 samples, ``ref`` within 5 times its noise level ``sd``, opposite signs: a sign
    convention, not a unit)."""
    rate, ref = np.ravel(rate), np.ravel(ref)
    m = np.isfinite(rate) & np.isfinite(ref)
    rate, ref = rate[m], ref[m]
    if rate.size < 10:
        return None
    ss = float(ref @ ref)
    if ss <= (5.0 * sd) ** 2 * rate.size:  # ref barely above its noise: the fit would be biased
        return None
    s = float(rate @ ref) / ss
    se = math.sqrt(float(np.sum((rate - s * ref) ** 2)) / (rate.size - 1) / ss)
    lo, hi = s - 3.0 * se, s + 3.0 * se
    if lo > RATE_FACTOR or 0.0 < lo <= hi < 1.0 / RATE_FACTOR:
        return s
    return None


class Log:
    """One experiment: time stamps, commanded torques and what the sensors measured.

    Parameters
    ----------
    t : array, shape (K,)
        Time stamps (s), strictly increasing, finite; K >= 3.
    tau : array, shape (K, n)
        Commanded wheel torques (N m); row ``k`` is held from ``t[k]`` to ``t[k + 1]`` (the
        last row is not used).
    wheel_angles : array, shape (K, n), optional
        Wheel angles (rad). Give this or ``counts``.
    counts : integer array, shape (K, n), optional
        Encoder counts; the angles are the mid-bin ``(counts + 0.5) 2 pi / counts_per_rev``.
    counts_per_rev : int, optional
        Encoder counts per wheel revolution (with ``counts``).
    wheel_speeds : array, shape (K, n), optional
        Measured wheel speeds (rad/s); NaN where not measured.
    gyro : array, shape (K,), optional
        Yaw rate (rad/s); NaN where not measured.
    pose : array, shape (K, 3), optional
        ``X, Y`` (m) and ``phi`` (rad) from an external fix; NaN rows where none was taken.
    meta : mapping, optional
        Free-form facts (name, source, plant, sensors). The key ``"std"`` (a mapping from
        channel to noise standard deviation, in the channel's units) sets the weights of the
        identification (:data:`DEFAULT_STD` for a channel it omits); ``"dt"`` (s) is the
        sample period the log was recorded at, which :meth:`check_timing` holds the time
        stamps to.

    Attributes
    ----------
    lines : integer array, shape (K,), or None
        The file line of each row, for a log read by :meth:`from_csv` (messages name it).

    Raises
    ------
    ConfigError
        A non-finite entry, a time stamp that does not increase, mismatched sizes, a
        ``meta["dt"]`` that is not a positive number: one line naming the column and the row.
    """

    def __init__(
        self,
        t: Any,
        tau: Any,
        wheel_angles: Any = None,
        *,
        counts: Any = None,
        counts_per_rev: int | None = None,
        wheel_speeds: Any = None,
        gyro: Any = None,
        pose: Any = None,
        meta: Mapping[str, Any] | None = None,
    ) -> None:
        t = np.asarray(_table("t", t, None, np.size(t) if not isinstance(t, (str, bytes)) else 0, allow_missing=False), dtype=float)
        K = t.size
        if K < 3:
            raise ConfigError.field("t", f"{K} samples", "at least 3 time stamps")
        d = np.diff(t)
        if np.any(d <= 0.0):
            k = int(np.argmax(d <= 0.0)) + 1
            raise ConfigError.field(f"column t row {k}", float(t[k]), f"greater than the previous time stamp {float(t[k - 1])!r} s (time must increase strictly)")
        tau_a = np.asarray(tau, dtype=float) if not isinstance(tau, (str, bytes)) else tau
        n = tau_a.shape[1] if isinstance(tau_a, np.ndarray) and tau_a.ndim == 2 else None
        if n is None or n < 3:
            raise ConfigError.field("tau shape", getattr(tau_a, "shape", V.shown(tau)), f"({K}, n) with n >= 3 wheels (one row per time stamp)")
        self.t = t
        self.tau = _table("tau", tau_a, n, K, allow_missing=False)
        if (wheel_angles is None) == (counts is None):
            raise ConfigError.field("wheel_angles/counts", "both" if counts is not None else None, "exactly one of wheel_angles (rad) or counts (with counts_per_rev)")
        self.counts: np.ndarray | None = None
        self.counts_per_rev: int | None = None
        if counts is not None:
            self.counts_per_rev = V.integer("counts_per_rev", counts_per_rev, minimum=1)
            c = np.asarray(counts)
            if c.dtype.kind not in "iu":
                cf = _table("counts", c, n, K, allow_missing=False)
                if np.any(cf != np.round(cf)):
                    k, j = np.argwhere(cf != np.round(cf))[0]
                    raise ConfigError.field(f"column counts[{j}] row {k}", float(cf[k, j]), "a whole number of encoder counts")
                c = cf.astype(np.int64)
            elif c.shape != (K, n):
                raise ConfigError.field("counts shape", c.shape, f"({K}, {n}) (one row per time stamp)")
            self.counts = c.astype(np.int64)
            self.wheel_angles = (self.counts + 0.5) * (2.0 * math.pi / self.counts_per_rev)
        else:
            if counts_per_rev is not None:
                raise ConfigError.field("counts_per_rev", counts_per_rev, "None when wheel_angles are given (it goes with counts)")
            self.wheel_angles = _table("wheel_angles", wheel_angles, n, K, allow_missing=False)
        self.wheel_speeds = None if wheel_speeds is None else _table("wheel_speeds", wheel_speeds, n, K, allow_missing=True)
        self.gyro = None if gyro is None else _table("gyro", gyro, None, K, allow_missing=True)
        self.pose = None if pose is None else _table("pose", pose, 3, K, allow_missing=True)
        for name in ("wheel_speeds", "gyro", "pose"):
            a = getattr(self, name)
            if a is not None and not np.isfinite(a).any():
                setattr(self, name, None)  # a column with no sample at all: absent
        if meta is not None and not isinstance(meta, Mapping):
            raise ConfigError.field("meta", V.shown(meta), "a mapping (dict) or None")
        self.meta: dict[str, Any] = dict(meta or {})
        if self.meta.get("dt") is not None:
            self.meta["dt"] = V.positive("meta['dt'] (the declared sample period)", self.meta["dt"], unit="s")
        #: File line of each row (from_csv), for messages; None otherwise.
        self.lines: np.ndarray | None = None
        std = self.meta.get("std", {})
        if not isinstance(std, Mapping) or set(std) - set(CHANNELS):
            raise ConfigError.field("meta['std']", V.shown(std), f"a mapping from channels {list(CHANNELS)} to noise standard deviations")
        for k_, v in std.items():
            a = np.atleast_1d(np.asarray(v, dtype=float))
            if a.size not in (1, 3 if k_ == "pose" else 1) or not np.all(np.isfinite(a)) or np.any(a <= 0):
                raise ConfigError.field(f"meta['std']['{k_}']", V.shown(v), "a positive noise standard deviation" + (" (or 3: X, Y, phi)" if k_ == "pose" else ""))
        for a in (self.t, self.tau, self.wheel_angles, self.wheel_speeds, self.gyro, self.pose, self.counts):
            if a is not None:
                a.setflags(write=False)

    # ------------------------------------------------------------------ facts
    @property
    def n(self) -> int:
        """Number of wheels."""
        return self.tau.shape[1]

    @property
    def rows(self) -> int:
        """Number of sample rows (a Trajectory's ``K`` counts intervals, one fewer)."""
        return self.t.size

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` (s)."""
        return float(self.t[-1] - self.t[0])

    @property
    def period(self) -> float:
        """The sample period (s): the median of the time-stamp differences."""
        return float(np.median(np.diff(self.t)))

    def gaps(self) -> list[tuple[int, float, float]]:
        """The gaps in the time stamps: ``(k, t[k], t[k + 1] - t[k])`` (row, s, s) for every
        interval longer than :data:`GAP_FACTOR` times :attr:`period`."""
        d = np.diff(self.t)
        return [(int(k), float(self.t[k]), float(d[k])) for k in np.flatnonzero(d > GAP_FACTOR * self.period)]

    def row_text(self, k: int) -> str:
        """``"row k"``, with its file line when the log was read from CSV: ``"row 7 (line 9)"``."""
        return f"row {k}" if self.lines is None else f"row {k} (line {int(self.lines[k])})"

    @property
    def name(self) -> str:
        """``meta["name"]``, or ``"log"``."""
        return str(self.meta.get("name", "log"))

    @property
    def channels(self) -> tuple[str, ...]:
        """The measured channels present (wheel angles always)."""
        return tuple(c for c in CHANNELS if getattr(self, c) is not None)

    def std(self, channel: str) -> np.ndarray:
        """Noise standard deviation of ``channel`` used as its weight (``meta["std"]``, else the
        encoder quantisation for counts, else :data:`DEFAULT_STD`), one value per column."""
        ncol = {"wheel_angles": self.n, "wheel_speeds": self.n, "gyro": 1, "pose": 3}[V.choice("channel", channel, CHANNELS)]
        given = self.meta.get("std", {}).get(channel)
        if given is None and channel == "wheel_angles" and self.counts_per_rev is not None:
            given = 2.0 * math.pi / self.counts_per_rev / math.sqrt(12.0)
        if given is None:
            given = DEFAULT_STD[channel]
        return np.broadcast_to(np.asarray(given, dtype=float), (ncol,)).copy()

    def __repr__(self) -> str:
        return f"Log({self.name!r}, rows={self.rows}, n={self.n}, {self.duration:.4g} s, channels={list(self.channels)})"

    def check_excitation(self, where: str = "log") -> None:
        """Refuse a log that cannot inform an identification: torques all zero, or wheels that
        never turned (a ConfigError naming the column and the rows)."""
        rows = f"rows 0-{self.rows - 2}"
        tau_max = float(np.max(np.abs(self.tau[:-1])))
        if tau_max <= 1e-12:
            raise ConfigError(f"{where} {self.name!r}: column tau {rows}: every torque is 0 (no excitation): must drive the wheels (see omnictrl.excitation)")
        span = np.ptp(self.wheel_angles, axis=0)
        res = float(np.max(self.std("wheel_angles")))
        if float(np.max(span)) <= 3.0 * res:
            raise ConfigError(
                f"{where} {self.name!r}: column wheel_angles rows 0-{self.rows - 1}: the wheels turned at most {float(np.max(span)):.3g} rad "
                f"(no motion; noise {res:.3g} rad): must move (larger or longer torques, see omnictrl.excitation)"
            )

    def check_timing(self, where: str = "log") -> None:
        """Refuse a time column in another unit than seconds (a ConfigError naming the measured
        and the expected sample period).

        The median sample period :attr:`period` must be within :data:`PERIOD_RTOL` of the one the
        log declares (``meta["dt"]``: :func:`record`, the ``# omnictrl log dt=`` line
        :meth:`to_csv` writes, ``from_csv(dt=...)``). Whatever it declares, the log's own
        channels that measure one rate twice must agree on the time scale to within
        :data:`RATE_FACTOR` (at three standard errors): the wheel angles' differences over the
        time stamps against the wheel speeds, and the pose's heading against the gyro. A log
        holding only torques and wheel angles, declaring no period, is not checked here (its
        time scale shows only through the model: see :func:`omnictrl.identify`).
        """
        period = self.period
        dt = self.meta.get("dt")
        if dt is not None and abs(period / dt - 1.0) > PERIOD_RTOL:
            raise ConfigError.field(
                f"{where} ({self.name!r}): column t: sample period (s)", float(f"{period:.4g}"),
                f"the declared {dt:.4g} s (meta['dt'], the '# omnictrl log dt=' line or --dt) within {100 * PERIOD_RTOL:g} %: "
                f"{period / dt:.3g}x it, a time column in another unit? (give its unit: columns={{'t': [name, 'ms']}})")
        ok = np.diff(self.t) <= GAP_FACTOR * period  # intervals within gap-free stretches
        pairs = []
        if self.wheel_speeds is not None:
            rate = np.diff(self.wheel_angles, axis=0) / np.diff(self.t)[:, None]
            mean = 0.5 * (self.wheel_speeds[1:] + self.wheel_speeds[:-1])
            pairs.append(("the wheel angles' rate", "the wheel speeds", rate[ok], mean[ok], float(np.max(self.std("wheel_speeds"))),
                          "omega1"))
        if self.gyro is not None and self.pose is not None:
            fix = np.flatnonzero(np.isfinite(self.pose[:, 2]))
            if fix.size >= 3:
                phi = np.unwrap(self.pose[fix, 2])
                rate, mean = [], []
                for a, b, d in zip(fix[:-1], fix[1:], np.diff(phi), strict=True):
                    g = self.gyro[a:b + 1]
                    if ok[a:b].all() and np.isfinite(g).sum() >= 2:
                        rate.append(d / (self.t[b] - self.t[a]))
                        mean.append(float(np.nanmean(g)))
                pairs.append(("the heading's rate (pose phi)", "the gyro", np.array(rate), np.array(mean), float(self.std("gyro")[0]), "gyro"))
        for what, other, rate, mean, sd, col in pairs:
            scale = _rate_scale(rate, mean, sd)
            if scale is not None:
                raise ConfigError.field(
                    f"{where} ({self.name!r}): column t: sample period (s)", float(f"{period:.4g}"),
                    f"about {period * scale:.3g} s, the period at which {what} matches {other} ({what} is {scale:.3g}x "
                    f"{other}): the time column or the {col} column is in another unit (give it: columns={{'t': [name, 'ms']}} "
                    f"or {{'{col}': [name, 'rpm']}})")

    # ------------------------------------------------------------------ files
    def _columns(self) -> list[tuple[str, np.ndarray]]:
        n = self.n
        cols: list[tuple[str, np.ndarray]] = [(column("t", "s"), self.t)]
        cols += [(column(f"tau{i + 1}", "N m"), self.tau[:, i]) for i in range(n)]
        if self.counts is not None:
            cols += [(f"counts{i + 1}", self.counts[:, i]) for i in range(n)]
        else:
            cols += [(column(f"theta{i + 1}", "rad"), self.wheel_angles[:, i]) for i in range(n)]
        if self.wheel_speeds is not None:
            cols += [(column(f"omega{i + 1}", "rad/s"), self.wheel_speeds[:, i]) for i in range(n)]
        if self.gyro is not None:
            cols += [(column("gyro", "rad/s"), self.gyro)]
        if self.pose is not None:
            cols += [(column(nm, u), self.pose[:, j]) for j, (nm, u) in enumerate((("X", "m"), ("Y", "m"), ("phi", "rad")))]
        return cols

    def to_csv(self, path: str | Path) -> Path:
        """Write the log as CSV (``t[s], tau1[N m], ..., theta1[rad] or counts1, ...``); a
        missing sample is an empty cell. Read back with :meth:`from_csv`; the encoder's
        ``counts_per_rev`` and the noise levels go into a comment line (starting with ``#``) at the top.

        Returns
        -------
        Path
        """
        cols = self._columns()
        header = [c[0] for c in cols]
        data = [c[1] for c in cols]

        def cell(v):
            if isinstance(v, (np.integer, int)):
                return int(v)
            return None if not math.isfinite(v) else float(v)

        rows = ([cell(a[k]) for a in data] for k in range(self.rows))
        V.output_file("path", path)
        write_csv(path, header, rows)
        note = self._note()
        if note:
            text = Path(path).read_text()
            from ..fileio import write_text

            write_text(path, note + text)
        return Path(path)

    def _note(self) -> str:
        parts = []
        if self.counts_per_rev is not None:
            parts.append(f"counts_per_rev={self.counts_per_rev}")
        if self.meta.get("dt") is not None:
            parts.append(f"dt={float(self.meta['dt'])!r}")
        for k, v in self.meta.get("std", {}).items():
            parts.append(f"std.{k}=" + ";".join(repr(float(x)) for x in np.atleast_1d(v)))
        if "name" in self.meta:
            # Last, and read to the end of the line: a name may hold spaces (not line breaks).
            parts.append("name=" + " ".join(str(self.meta["name"]).split()))
        return ("# omnictrl log " + " ".join(parts) + "\n") if parts else ""

    def to_npz(self, path: str | Path) -> Path:
        """Write the log as NumPy ``.npz`` (arrays as they are; read back with :meth:`from_npz`)."""
        V.output_file("path", path)
        arrays: dict[str, Any] = {"t": self.t, "tau": self.tau}
        if self.counts is not None:
            arrays |= {"counts": self.counts, "counts_per_rev": np.array(self.counts_per_rev)}
        else:
            arrays["wheel_angles"] = self.wheel_angles
        for c in ("wheel_speeds", "gyro", "pose"):
            if getattr(self, c) is not None:
                arrays[c] = getattr(self, c)
        import json

        from ..fileio import strict

        arrays["meta"] = np.array(json.dumps(strict(self.meta)))
        return savez(path, **arrays)

    @classmethod
    def from_npz(cls, path: str | Path) -> Log:
        """Read a log written by :meth:`to_npz`."""
        import json

        p = Path(path)
        if not p.is_file():
            raise ConfigError.field("log file", str(p), "an existing .npz file written by Log.to_npz")
        try:
            with np.load(p, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except Exception as exc:
            raise ConfigError.field("log file", str(p), f"an .npz file written by Log.to_npz ({type(exc).__name__})") from None
        missing = [k for k in ("t", "tau", "meta") if k not in d]
        if missing:
            raise ConfigError.field("log file", str(p), f"an .npz with arrays t, tau, meta and wheel_angles or counts (missing {missing})")
        meta = json.loads(str(d.pop("meta")))
        cpr = d.pop("counts_per_rev", None)
        return cls(
            d.pop("t"), d.pop("tau"), d.pop("wheel_angles", None), counts=d.pop("counts", None),
            counts_per_rev=None if cpr is None else int(cpr), meta=meta, **{k: d.get(k) for k in ("wheel_speeds", "gyro", "pose")},
        )

    @classmethod
    def from_csv(cls, path: str | Path, columns: Mapping[str, Any] | None = None, *, counts_per_rev: int | None = None,
                 dt: float | None = None, meta: Mapping[str, Any] | None = None) -> Log:
        """Read a log from CSV, with the robot's own column names and units.

        Parameters
        ----------
        path : str or Path
            A CSV file with one header row (lines starting with ``#`` are comments; an
            ``# omnictrl log`` line written by :meth:`to_csv` restores ``counts_per_rev`` and
            the noise levels).
        columns : mapping, optional
            Which of the file's columns holds each quantity: keys ``"t"``, ``"tau1"`` ...
            ``"tauN"``, ``"theta1"`` ... (wheel angles) or ``"counts1"`` ... (encoder counts),
            optionally ``"omega1"`` ... (wheel speeds), ``"gyro"``, ``"X"``, ``"Y"``, ``"phi"``;
            each value is the file's column name, or ``(name, unit)`` with a unit among
            :data:`UNITS` (``"ms"``, ``"deg"``, ``"rpm"``, ``"mm"`` ...) converted to SI.
            Omitted: the names :meth:`to_csv` writes (``t[s]``, ``tau1[N m]``, ``theta1[rad]``
            ...); a key not given falls back to that default name when the file has it.
        counts_per_rev : int, optional
            Encoder resolution, when the file holds counts.
        dt : float, optional
            The sample period the robot logged at (s), ``meta["dt"]``: :func:`omnictrl.identify`
            refuses a log whose time stamps disagree with it (by more than :data:`PERIOD_RTOL`),
            e.g. a time column in tenths of seconds labelled as seconds. Default: the ``dt=`` of
            the file's ``# omnictrl log`` line (which :meth:`to_csv` writes), else none declared.
        meta : mapping, optional
            Merged over what the file's comment line says (e.g. ``{"std": {...}}``).

        Raises
        ------
        ConfigError
            A missing or unknown column, a unit not known, a row with more or fewer cells than
            the header has columns, a cell that is not a number, NaN, time that does not
            increase: one line naming the column and the row (data rows count from 0; the file
            line is given too).
        """
        text = V.input_file("log file", path, what="CSV file")
        p = Path(path)
        where = str(path)
        lines = text.splitlines()
        note: dict[str, Any] = {}
        body_start = 0
        while body_start < len(lines) and (lines[body_start].startswith("#") or not lines[body_start].strip()):
            ln = lines[body_start]
            if ln.startswith("# omnictrl log"):
                body, sep, name = ln[len("# omnictrl log"):].partition(" name=")
                if sep:
                    note["name"] = name.strip()
                for part in body.split():
                    k, _, v = part.partition("=")
                    note[k] = v
            body_start += 1
        # Every row with its line in the file (1-based); blank lines carry nothing and are skipped.
        rows, line_of = [], []
        reader = csv.reader(io.StringIO("\n".join(lines[body_start:])))
        for row in reader:
            if not row or (len(row) == 1 and not row[0].strip()):
                continue
            rows.append(row)
            line_of.append(body_start + reader.line_num)
        if not rows:
            raise ConfigError.field(f"{where}", "no header row", "a CSV with a header row and data rows")
        header = [h.strip() for h in rows[0]]
        data = rows[1:]
        lines_no = line_of[1:]
        if len(data) < 3:
            raise ConfigError.field(f"{where}: rows", len(data), "at least 3 data rows")
        # A row with a cell too many or too few has its cells under the wrong columns (a torque
        # read as an angle): refused, not guessed.
        for k, row in enumerate(data):
            if len(row) != len(header):
                raise ConfigError.field(f"{where}: line {lines_no[k]} (data row {k})", f"{len(row)} cells",
                                        f"{len(header)} cells, one per column of the header (line {line_of[0]})")
        spec = dict(columns or {})
        defaults = {"t": "t[s]", "gyro": "gyro[rad/s]", "X": "X[m]", "Y": "Y[m]", "phi": "phi[rad]"}
        n = 0
        while f"tau{n + 1}" in spec or column(f"tau{n + 1}", "N m") in header:
            n += 1
        if n < 3:
            miss = column(f"tau{n + 1}", "N m")
            raise ConfigError(
                f"{where}: column {miss!r} (tau{n + 1}) not found among the header's columns {_header_text(header)}: "
                f"must hold torque columns for at least 3 wheels (tau1[N m], tau2[N m], tau3[N m] ..., or map yours with "
                f"columns={{'tau{n + 1}': NAME, ...}}; --columns in the CLI)"
            )
        for i in range(1, n + 1):
            defaults |= {f"tau{i}": column(f"tau{i}", "N m"), f"theta{i}": column(f"theta{i}", "rad"), f"counts{i}": f"counts{i}", f"omega{i}": column(f"omega{i}", "rad/s")}
        unknown = sorted(set(spec) - set(defaults))
        if unknown:
            raise ConfigError.field(f"{where}: columns keys", unknown, f"among {sorted(defaults)} (for {n} wheels)")
        head_ix = {h: j for j, h in enumerate(header)}
        K = len(data)

        def get(key: str, required: bool, allow_missing: bool = False) -> np.ndarray | None:
            given = key in spec
            name, unit = spec.get(key, defaults[key]), None
            if isinstance(name, (tuple, list)):
                if len(name) != 2:
                    raise ConfigError.field(f"columns[{key!r}]", V.shown(name), "a column name or (name, unit)")
                name, unit = name
            if not isinstance(name, str):
                raise ConfigError.field(f"columns[{key!r}]", V.shown(name), "a column name (str) or (name, unit)")
            if name not in head_ix:
                if given or required:
                    raise ConfigError.field(f"{where}: column {name!r} ({key})", "not found", f"one of the header's columns {_header_text(header)}")
                return None
            factor = 1.0
            if unit is not None:
                if unit not in UNITS:
                    raise ConfigError.field(f"columns[{key!r}] unit", unit, f"one of {_units_text()}")
                factor = UNITS[unit]
            j = head_ix[name]
            out = np.empty(K)
            for k, row in enumerate(data):
                cell = row[j].strip()
                if cell == "":
                    if not allow_missing:
                        raise ConfigError.field(f"{where}: column {name!r} row {k} (line {lines_no[k]})", "an empty cell", "a finite number")
                    out[k] = math.nan
                    continue
                try:
                    v = float(cell)
                except ValueError:
                    raise ConfigError.field(f"{where}: column {name!r} row {k} (line {lines_no[k]})", cell, "a number") from None
                if not math.isfinite(v) and not (allow_missing and math.isnan(v)):
                    raise ConfigError.field(f"{where}: column {name!r} row {k} (line {lines_no[k]})", v, "a finite number")
                out[k] = v * factor
            return out

        t = get("t", True)
        d = np.diff(t)
        if np.any(d <= 0):
            k = int(np.argmax(d <= 0)) + 1
            raise ConfigError.field(f"{where}: column {spec.get('t', defaults['t'])!r} row {k} (line {lines_no[k]})", float(t[k]), f"greater than the previous time stamp {float(t[k - 1])!r} s (time must increase strictly)")
        tau = np.column_stack([get(f"tau{i}", True) for i in range(1, n + 1)])
        use_counts = any(f"counts{i}" in spec for i in range(1, n + 1)) or (
            not any(f"theta{i}" in spec for i in range(1, n + 1)) and "counts1" in head_ix and column("theta1", "rad") not in head_ix
        )
        cpr = counts_per_rev if counts_per_rev is not None else (int(note["counts_per_rev"]) if "counts_per_rev" in note else None)
        kw: dict[str, Any] = {}
        if use_counts:
            if cpr is None:
                raise ConfigError.field("counts_per_rev", None, "the encoder's counts per revolution (the log holds counts)")
            c = np.column_stack([get(f"counts{i}", True) for i in range(1, n + 1)])
            kw |= {"counts": c, "counts_per_rev": cpr}
            angles = None
        else:
            angles = np.column_stack([get(f"theta{i}", True) for i in range(1, n + 1)])
        ws = [get(f"omega{i}", False, True) for i in range(1, n + 1)]
        if any(w is not None for w in ws):
            if any(w is None for w in ws):
                raise ConfigError.field(f"{where}: wheel-speed columns", [defaults[f"omega{i}"] for i in range(1, n + 1) if ws[i - 1] is None], "all present or none (one per wheel)")
            kw["wheel_speeds"] = np.column_stack(ws)
        g = get("gyro", False, True)
        if g is not None:
            kw["gyro"] = g
        pz = [get(k, False, True) for k in ("X", "Y", "phi")]
        if any(v is not None for v in pz):
            if any(v is None for v in pz):
                raise ConfigError.field(f"{where}: pose columns", [k for k, v in zip(("X", "Y", "phi"), pz) if v is None], "X, Y and phi all present or none")
            kw["pose"] = np.column_stack(pz)
        m: dict[str, Any] = {"name": note.get("name", p.stem), "source": str(p)}
        if dt is not None:
            m["dt"] = V.positive("dt (the log's sample period)", dt, unit="s")
        elif "dt" in note:
            try:
                m["dt"] = float(note["dt"])
            except ValueError:
                raise ConfigError.field(f"{where}: the '# omnictrl log' line's dt", note["dt"], "a sample period in s") from None
        std = {k[4:]: [float(x) for x in v.split(";")] for k, v in note.items() if k.startswith("std.")}
        if std:
            m["std"] = {k: (v[0] if len(v) == 1 else v) for k, v in std.items()}
        m |= dict(meta or {})
        try:
            log = cls(t, tau, angles, meta=m, **kw)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        log.lines = np.asarray(lines_no, dtype=np.int64)
        return log


def record(
    plant: Any,
    torques: Any,
    dt: float,
    sensors: Any = None,
    *,
    x0: Any = None,
    noise: Mapping[str, Any] | None = None,
    seed: int | None = 0,
    name: str = "record",
) -> Log:
    """Run a torque schedule on a plant and log it.

    Parameters
    ----------
    plant : Plant or OmniRobot
        Anything with the plant protocol (:class:`omnictrl.plants.Plant`): ``RigidPlant``,
        a MuJoCo plant, a hardware bridge; an ``OmniRobot`` is wrapped in a ``RigidPlant``.
    torques : array, shape (K, n)
        Row ``k`` is applied from ``k dt`` to ``(k + 1) dt`` (N m). The log has ``K + 1`` rows
        (the readings before each row and after the last); its last torque row repeats the
        last command.
    dt : float
        Sample period (s).
    sensors : SensorSuite or sequence of Encoders, Gyro, PoseFix, optional
        Sensor models read at every sample (``SensorSuite(sensors, dt, seed)``); the log holds
        what they measured (counts, the gyro, the pose fix at the row it was taken, NaN
        elsewhere). Without it the log holds the plant's true wheel angles, wheel speeds, yaw
        rate and pose, plus ``noise``.
    x0 : array (6,), optional
        Initial world state (default: at rest at the origin).
    noise : mapping, optional
        Without ``sensors``: white Gaussian noise standard deviations per channel
        (``"wheel_angles"`` rad, ``"wheel_speeds"`` rad/s, ``"gyro"`` rad/s, ``"pose"`` m and
        rad: one or 3 values); only the channels named are logged (wheel angles always) and
        their noise levels go into ``meta["std"]``.
    seed : int or None
        Seed of the noise.
    name : str
        ``meta["name"]``.

    Returns
    -------
    Log
    """
    from ..plants import as_plant
    from ..sensors import SensorSuite

    plant = as_plant(plant)
    dt = V.positive("dt", dt, unit="s")
    n = int(plant.nu)
    U = np.asarray(torques, dtype=float) if not isinstance(torques, (str, bytes)) else torques
    if not isinstance(U, np.ndarray) or U.ndim != 2 or U.shape[1] != n or U.shape[0] < 2:
        raise ConfigError.field("torques shape", getattr(U, "shape", V.shown(torques)), f"(K, {n}) with K >= 2 rows")
    U = _table("torques", U, n, U.shape[0], allow_missing=False)
    V.sample_count("record", U.shape[0] * dt, dt)
    seed = V.seed("seed", seed)
    K = U.shape[0]
    plant.reset(np.zeros(6) if x0 is None else x0)
    t0 = float(plant.t)
    suite = None
    if sensors is not None:
        suite = sensors if isinstance(sensors, SensorSuite) else SensorSuite(list(sensors), dt, seed)
        if abs(suite.dt - dt) > 1e-12 * dt:
            raise ConfigError.field("sensors.dt", suite.dt, f"the log's dt = {dt:g} s")
        suite.reset(plant)
    if noise is not None:
        if suite is not None:
            raise ConfigError.field("noise", V.shown(noise), "None when sensors are given (the sensors make the noise)")
        if not isinstance(noise, Mapping) or set(noise) - set(CHANNELS):
            raise ConfigError.field("noise", V.shown(noise), f"a mapping from channels {list(CHANNELS)} to standard deviations")
    rng = np.random.default_rng(seed)
    th = np.empty((K + 1, n))
    ws = np.full((K + 1, n), np.nan)
    gy = np.full(K + 1, np.nan)
    ps = np.full((K + 1, 3), np.nan)
    cnt = np.zeros((K + 1, n), dtype=np.int64)
    read = np.zeros(K + 1, dtype=bool)
    for k in range(K + 1):
        if suite is not None:
            for ms in suite.poll(plant):
                row = int(round((ms.t_taken - t0) / dt))
                if ms.kind == "encoders":
                    cnt[row] = ms.value
                    read[row] = True
                elif ms.kind == "gyro":
                    gy[row] = ms.value[0]
                else:
                    ps[row] = ms.value
        else:
            x = np.asarray(plant.state, dtype=float)
            th[k] = plant.wheel_angles
            ws[k] = plant.wheel_speeds
            gy[k] = x[5]
            ps[k] = x[:3]
        if k < K:
            plant.step(U[k], dt)
    t = t0 + dt * np.arange(K + 1)
    tau = np.vstack([U, U[-1]])
    meta: dict[str, Any] = {"name": name, "source": f"record on {type(plant).__name__}", "dt": dt, "seed": seed}
    if suite is not None:
        enc = suite.get("encoders")
        if enc is None:
            raise ConfigError.field("sensors", V.shown(suite.sensors), "sensors that include Encoders (a log needs the wheel angles)")
        if not read.all():
            raise ConfigError.field("Encoders.rate", enc.rate, "None (read at every sample of the log: each row needs the wheel angles)")
        std: dict[str, Any] = {}
        gyro_s = suite.get("gyro")
        if gyro_s is not None and gyro_s.noise_density > 0:
            std["gyro"] = math.sqrt(gyro_s.variance(suite.period("gyro")))
        pose_s = suite.get("pose")
        if pose_s is not None:
            std["pose"] = [max(s, 1e-9) for s in pose_s.std]
        meta["std"] = std
        meta["sensors"] = [repr(s) for s in suite.sensors]
        return Log(t, tau, counts=cnt, counts_per_rev=enc.counts_per_rev,
                   gyro=gy if suite.get("gyro") is not None else None, pose=ps if pose_s is not None else None, meta=meta)
    if noise is None:
        return Log(t, tau, th, wheel_speeds=ws, gyro=gy, pose=ps, meta=meta)
    std = {}
    out: dict[str, Any] = {}
    truth = {"wheel_angles": th, "wheel_speeds": ws, "gyro": gy, "pose": ps}
    for ch in CHANNELS:
        if ch not in noise and ch != "wheel_angles":
            continue
        s = noise.get(ch)
        a = truth[ch]
        if s is not None:
            sv = np.atleast_1d(np.asarray(s, dtype=float))
            if sv.size not in (1, 3 if ch == "pose" else 1) or not np.all(np.isfinite(sv)) or np.any(sv < 0):
                raise ConfigError.field(f"noise['{ch}']", V.shown(s), "a non-negative standard deviation" + (" (or 3: X, Y, phi)" if ch == "pose" else ""))
            a = a + rng.standard_normal(a.shape) * (sv if a.ndim == 2 else sv[0])
            if np.all(sv > 0):
                std[ch] = float(sv[0]) if sv.size == 1 else sv.tolist()
        out[ch] = a
    meta["std"] = std
    return Log(t, tau, out["wheel_angles"], wheel_speeds=out.get("wheel_speeds"), gyro=out.get("gyro"), pose=out.get("pose"), meta=meta)


def _as_logs(logs: Any, name: str = "logs") -> list[Log]:
    """One Log or a sequence of them, as a non-empty list."""
    if isinstance(logs, Log):
        return [logs]
    if isinstance(logs, (str, bytes)) or not isinstance(logs, Sequence) or not logs:
        raise ConfigError.field(name, V.shown(logs), "a Log or a non-empty list of Log")
    for i, lg in enumerate(logs):
        if not isinstance(lg, Log):
            raise ConfigError.field(f"{name}[{i}]", type(lg).__name__, "a Log (Log.from_csv, record)")
    return list(logs)
