"""The ``Trajectory`` result type: sampled states, torques and wheel speeds."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ConfigError
from .fileio import savez, write_text

__all__ = ["Trajectory", "STATE_NAMES", "STATE_UNITS"]

STATE_NAMES = ("X", "Y", "phi", "Xdot", "Ydot", "phidot")
STATE_UNITS = ("m", "m", "rad", "m/s", "m/s", "rad/s")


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
    meta: dict = field(default_factory=dict)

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
        if K > 0 and np.any(np.diff(t) <= 0):
            raise ConfigError.field("Trajectory.t", "non-increasing times", "strictly increasing")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "omega", om)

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
        n = self.n_wheels
        return (
            ["t[s]"]
            + [f"{s}[{u}]" for s, u in zip(STATE_NAMES, STATE_UNITS)]
            + [f"tau{i + 1}[N m]" for i in range(n)]
            + [f"omega{i + 1}[rad/s]" for i in range(n)]
        )

    def limit_report(self, limits, *, fine: "Trajectory | None" = None, requested: object | None = None):
        """Torque and wheel-speed violations against ``limits`` (see :func:`omnictrl.limits.limit_report`)."""
        from .limits import limit_report

        return limit_report(self, limits, fine=fine, requested=requested)

    # ------------------------------------------------------------------ files
    def to_csv(self, path: str | Path) -> Path:
        """Write one row per sample; the torque of the last row is empty (zero-order hold).

        Written atomically (a temporary file beside ``path``, renamed into place)."""
        path = Path(path)
        u = np.vstack([self.u, np.full((1, self.n_wheels), np.nan)])
        data = np.column_stack([self.t, self.x, u, self.omega])
        rows = [",".join(self.column_names())]
        for row in data:
            rows.append(",".join("" if np.isnan(v) else repr(float(v)) for v in row))
        return write_text(path, "\n".join(rows) + "\n")

    def to_npz(self, path: str | Path) -> Path:
        """Write the arrays (and the name) to a NumPy ``.npz`` file; no pickled objects."""
        path = Path(path)
        path = path if path.suffix == ".npz" else path.with_name(path.name + ".npz")
        return savez(path, t=self.t, x=self.x, u=self.u, omega=self.omega, name=np.array(self.name))

    @classmethod
    def from_npz(cls, path: str | Path) -> "Trajectory":
        """Read a file written by :meth:`to_npz`."""
        with np.load(Path(path), allow_pickle=False) as d:
            return cls(t=d["t"], x=d["x"], u=d["u"], omega=d["omega"], name=str(d["name"]))
