"""The ``Trajectory`` result type: sampled states, torques and wheel speeds."""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import _display as _d
from . import validation as V
from .errors import ConfigError
from .fileio import column, savez, write_csv

__all__ = ["Trajectory", "STATE_NAMES", "STATE_UNITS", "RESULT_KIND_KEY", "read_npz"]

STATE_NAMES = ("X", "Y", "phi", "Xdot", "Ydot", "phidot")
STATE_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")

#: Key of a result's ``.npz`` naming its type (``"PlanResult"``, ``"ClosedLoopResult"``). Every
#: result file also holds its main trajectory under the keys of :meth:`Trajectory.to_npz`
#: (``t``, ``x``, ``u``, ``omega``, ``name``), so :meth:`Trajectory.from_npz` reads any of them.
RESULT_KIND_KEY = "omnictrl_result"


def read_npz(path: str | Path, *, name: str = "path") -> dict[str, np.ndarray]:
    """Every array of a NumPy ``.npz`` file, read without unpickling anything.

    Parameters
    ----------
    path : str or Path
    name : str
        The field named in an error message (e.g. ``"RESULT"`` on the command line).

    Raises
    ------
    ConfigError
        The file is missing, a folder, unreadable, or not an ``.npz`` of plain arrays.
    """
    if not isinstance(path, (str, os.PathLike)) or str(path) == "":
        raise ConfigError.field(name, V.shown(path), "the path of an .npz file")
    p = Path(path)
    if p.is_dir():
        raise ConfigError.field(name, str(p), "an .npz file (it is a folder)")
    if not p.exists():
        raise ConfigError.field(name, str(p), "an existing .npz file")
    try:
        if not zipfile.is_zipfile(p):
            raise ValueError("not a zip archive of arrays")
        d = np.load(p, allow_pickle=False)
        with d:
            return {k: d[k] for k in d.files}
    except OSError as exc:
        raise ConfigError.field(name, str(p), f"a readable .npz file ({exc.strerror or exc})") from None
    except (ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ConfigError.field(name, str(p), f"an .npz file of plain arrays (cannot read it: {' '.join(str(exc).split())[:80]})") from None


@dataclass(frozen=True)
class Trajectory:
    """A sampled motion of the robot.

    ``u[k]`` is the torque held on ``[t[k], t[k+1])`` (zero-order hold), so there is one
    torque sample fewer than state samples.

    Attributes
    ----------
    t : numpy.ndarray, shape (K+1,)
        Sample times (s).
    x : numpy.ndarray, shape (K+1, 6)
        States ``[X, Y, phi, Xdot, Ydot, phidot]`` (m, m, rad, m/s, m/s, rad/s).
    u : numpy.ndarray, shape (K, n)
        Wheel torques (N m).
    omega : numpy.ndarray, shape (K+1, n)
        Wheel angular speeds (rad/s).
    name : str
        A label for files and plots.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    omega: np.ndarray
    name: str = ""

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        x = np.asarray(self.x, dtype=float)
        u = np.asarray(self.u, dtype=float)
        om = np.asarray(self.omega, dtype=float)
        if t.ndim != 1 or t.size < 1:
            raise ConfigError.field("Trajectory.t", f"shape {t.shape}", "shape (K+1,) with K >= 0")
        K = t.size - 1
        if x.shape != (K + 1, 6):
            raise ConfigError.field("Trajectory.x", f"shape {x.shape}", f"shape ({K + 1}, 6)")
        if u.ndim != 2 or u.shape[0] != K:
            raise ConfigError.field("Trajectory.u", f"shape {u.shape}", f"shape ({K}, n)")
        if om.shape != (K + 1, u.shape[1]):
            raise ConfigError.field(
                "Trajectory.omega", f"shape {om.shape}", f"shape ({K + 1}, {u.shape[1]})"
            )
        for name, a in (("t", t), ("x", x), ("u", u), ("omega", om)):
            bad = ~np.isfinite(a)
            if bad.any():
                k = int(np.flatnonzero(bad.reshape(a.shape[0], -1).any(axis=1))[0])
                raise ConfigError.field(f"Trajectory.{name}", f"non-finite values from sample {k}", "finite (a NaN or inf sample is no motion to plot, track or save)")
        if K > 0 and np.any(np.diff(t) <= 0):
            raise ConfigError.field("Trajectory.t", "non-increasing times", "strictly increasing")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "omega", om)

    def __repr__(self) -> str:
        """Samples, time span, final pose and peaks in a few lines (the arrays stay attributes)."""
        t, x, K = self.t, self.x, self.K
        steps = np.diff(t)
        if K and np.allclose(steps, steps[0], rtol=1e-9, atol=0.0):
            dt = f", dt {_d.num(steps[0], 's')}"
        else:
            dt = ", uneven steps" if K else ""
        head = f"{_d.title('Trajectory', self.name)}: {K + 1} samples, t = {_d.num(t[0])} .. {_d.num(t[-1], 's')}{dt}, {self.n_wheels} wheels"
        X, Y, phi, Xd, Yd, phid = x[-1]
        final = (
            f"final pose X {_d.fixed(X, 'm')}, Y {_d.fixed(Y, 'm')}, phi {_d.fixed(phi, 'rad')}; "
            f"speed {_d.fixed(np.hypot(Xd, Yd), 'm/s')}, phidot {_d.fixed(phid, 'rad/s')}"
        )
        tau = f"peak |tau| {_d.num(np.abs(self.u).max(), 'N m')}" if self.u.size else "no torques"
        om = f"peak |omega| {_d.num(np.abs(self.omega).max(), 'rad/s')}" if self.omega.size else ""
        return _d.block(head, [final, ", ".join(s for s in (tau, om) if s)])

    # ------------------------------------------------------------------ views
    @property
    def K(self) -> int:
        """Number of intervals."""
        return self.t.size - 1

    @property
    def n_wheels(self) -> int:
        """Number of wheels."""
        return self.u.shape[1]

    @property
    def T(self) -> float:
        """Duration (s)."""
        return float(self.t[-1] - self.t[0])

    @property
    def q(self) -> np.ndarray:
        """Poses ``[X, Y, phi]``, shape (K+1, 3)."""
        return self.x[:, :3]

    @property
    def qdot(self) -> np.ndarray:
        """World velocities, shape (K+1, 3)."""
        return self.x[:, 3:]

    def column_names(self) -> list[str]:
        """CSV column names with units."""
        return self._csv_names(self.n_wheels)

    def limit_report(self, limits, *, fine: Trajectory | None = None, requested: object | None = None):
        """Torque and wheel-speed violations against ``limits`` (see :func:`omnictrl.limits.limit_report`)."""
        from .limits import limit_report

        return limit_report(self, limits, fine=fine, requested=requested)

    # ------------------------------------------------------------------ files
    def to_csv(self, path: str | Path) -> Path:
        """Write one row per sample, with the columns of :meth:`column_names` and units in the header.

        Row ``k`` holds ``t[k]``, the state ``x[k]``, the torque ``u[k]`` held on
        ``[t[k], t[k+1])`` and the wheel speeds ``omega[k]``. The last row holds the final
        time, state and wheel speeds; its torque cells are empty, because no interval starts
        there (zero-order hold: there is one torque fewer than states). Numbers are written
        with ``repr``, so :meth:`from_csv` reads back the same floats.

        Written atomically (a temporary file beside ``path``, renamed into place)."""
        path = Path(path)
        u = np.vstack([self.u, np.full((1, self.n_wheels), np.nan)])
        data = np.column_stack([self.t, self.x, u, self.omega])
        # An empty cell for every NaN (the last row's torques; a diverged run's NaN states).
        rows = ([None if v != v else v for v in row] for row in data.tolist())
        return write_csv(path, self.column_names(), rows)

    def to_npz(self, path: str | Path) -> Path:
        """Write the arrays (and the name) to a NumPy ``.npz`` file; no pickled objects."""
        path = Path(path)
        path = path if path.suffix == ".npz" else path.with_name(path.name + ".npz")
        return savez(path, t=self.t, x=self.x, u=self.u, omega=self.omega, name=np.array(self.name))

    @classmethod
    def from_csv(cls, path: str | Path, *, name: str | None = None) -> Trajectory:
        """Read a file written by :meth:`to_csv`.

        Parameters
        ----------
        path : str or Path
            The CSV file: a header ``t[s],X[m],...,tau1[N m],...,omega1[rad/s],...`` for any
            number of wheels, one row per sample, the torque cells of the last row empty.
        name : str, optional
            The trajectory's label; default the file's stem (the CSV does not hold one).

        Returns
        -------
        Trajectory

        Raises
        ------
        ConfigError
            The file is missing or unreadable, its header is not the one :meth:`to_csv`
            writes, or a cell is not a number (the message names the line and column).
        """
        p = Path(path)
        text = V.input_file("Trajectory.from_csv(path)", p, what="trajectory CSV")
        lines = [ln for ln in text.splitlines() if ln.strip()]
        head = lines[0].split(",") if lines else []
        n = (len(head) - 7) // 2
        if n < 1 or len(head) != 7 + 2 * n or head != cls._csv_names(n):
            raise ConfigError.field(
                f"{p}: header", V.shown(",".join(head)), "the columns Trajectory.to_csv writes: t[s],X[m],Y[m],phi[rad],...,tau1[N m],...,omega1[rad/s],..."
            )
        if len(lines) < 2:
            raise ConfigError.field(f"{p}: rows", 0, "at least one sample row")
        data = np.full((len(lines) - 1, len(head)), np.nan)
        for k, line in enumerate(lines[1:]):
            cells = line.split(",")
            last = k == len(lines) - 2
            if len(cells) != len(head):
                raise ConfigError.field(f"{p}: line {k + 2}", f"{len(cells)} cells", f"{len(head)} cells, as the header")
            for j, c in enumerate(cells):
                torque = 7 <= j < 7 + n
                if last and torque:
                    if c.strip():
                        raise ConfigError.field(f"{p}: line {k + 2}, {head[j]}", c, "empty in the last row (no interval starts at the final time)")
                    continue
                try:
                    data[k, j] = float(c)
                except ValueError:
                    raise ConfigError.field(f"{p}: line {k + 2}, {head[j]}", V.shown(c), "a number") from None
        label = p.stem if name is None else V.text("name", name)
        try:
            return cls(t=data[:, 0], x=data[:, 1:7], u=data[:-1, 7 : 7 + n], omega=data[:, 7 + n :], name=label)
        except ConfigError as exc:  # e.g. a "nan" cell: name the file
            raise ConfigError(f"{p}: {exc}") from None

    @staticmethod
    def _csv_names(n: int) -> list[str]:
        return (
            [column("t", "s")]
            + [column(s, u) for s, u in zip(STATE_NAMES, STATE_UNITS)]
            + [column(f"tau{i + 1}", "N m") for i in range(n)]
            + [column(f"omega{i + 1}", "rad/s") for i in range(n)]
        )

    @classmethod
    def from_npz(cls, path: str | Path) -> Trajectory:
        """Read a file written by :meth:`to_npz`."""
        with np.load(Path(path), allow_pickle=False) as d:
            return cls(t=d["t"], x=d["x"], u=d["u"], omega=d["omega"], name=str(d["name"]))
