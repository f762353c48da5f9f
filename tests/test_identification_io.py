"""Identification's inputs under stress (issue 21): ragged CSV rows. Short logs (2 s at 100 Hz) on
the rigid plant keep every identification here to about a second."""

from __future__ import annotations

import functools
import importlib
import os

import numpy as np
import pytest

import omnictrl as oc
from omnictrl.errors import ConfigError
from omnictrl.identification import Log, record
from omnictrl.plants import RigidPlant

TRUTH = oc.RobotParams(friction=0.02)
PRIOR = TRUTH.scaled(mass=1.2, Iz=0.8, J=1.3, friction=0.01)
identify_module = importlib.import_module("omnictrl.identification.identify")  # the module (its function shadows it)
ENV = os.environ | {"MPLBACKEND": "Agg"}


def _sines(T: float = 2.0, dt: float = 0.01, amp: float = 0.25) -> np.ndarray:
    t = np.arange(int(round(T / dt))) * dt
    return amp * np.sin(2 * np.pi * np.array([0.7, 1.1, 1.7]) * t[:, None] + np.array([0.0, 1.0, 2.0]))


@functools.cache
def _log(noise: bool = False) -> Log:
    """2 s of three sines on the rigid plant: every channel, noise-free (or with sensor noise)."""
    kw = {"noise": {"wheel_angles": 1e-3, "wheel_speeds": 1e-2, "gyro": 1e-3, "pose": 1e-3}, "seed": 1} if noise else {}
    return record(RigidPlant(TRUTH), _sines(), 0.01, name="sines", **kw)


def _variant(log: Log, *, t=None, tau=None, meta=None, channels=("wheel_angles", "wheel_speeds", "gyro", "pose")) -> Log:
    kw = {c: getattr(log, c) for c in ("wheel_speeds", "gyro", "pose") if c in channels}
    return Log(log.t if t is None else t, log.tau if tau is None else tau, log.wheel_angles, meta=log.meta if meta is None else meta, **kw)


def _undeclared(log: Log) -> dict:
    return {k: v for k, v in log.meta.items() if k != "dt"}


def _one_line(call, *fields: str, error=ConfigError) -> str:
    with pytest.raises(error) as info:
        call()
    msg = str(info.value)
    assert "\n" not in msg and len(msg) < 500, msg
    for f in fields:
        assert f in msg, msg
    return msg


# ------------------------------------------------------------------------------ CSV rows
@pytest.mark.parametrize("change, cells", [("extra", 15), ("missing", 13)], ids=["a cell too many", "a cell missing"])
def test_from_csv_refuses_a_ragged_row_naming_its_line_and_the_count(tmp_path, change, cells):
    _log(True).to_csv(tmp_path / "log.csv")
    lines = (tmp_path / "log.csv").read_text().splitlines()
    assert lines[0].startswith("# omnictrl log") and lines[1].count(",") == 13  # 14 columns, data from line 3
    # Line 9 is data row 6; a blank line before it is skipped and does not shift the count.
    lines[8] = lines[8] + ",0.5" if change == "extra" else lines[8].rsplit(",", 1)[0]
    lines.insert(5, "")
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    _one_line(lambda: Log.from_csv(tmp_path / "bad.csv"), "line 10 (data row 6)", f"{cells} cells", "must be 14 cells")


def test_from_csv_names_the_file_line_of_a_bad_cell_after_blank_lines(tmp_path):
    _log(True).to_csv(tmp_path / "log.csv")
    lines = (tmp_path / "log.csv").read_text().splitlines()
    lines.insert(4, "")
    lines[10] = lines[10].replace(lines[10].split(",")[1], "x", 1)  # data row 7, file line 11
    (tmp_path / "bad.csv").write_text("\n".join(lines) + "\n")
    _one_line(lambda: Log.from_csv(tmp_path / "bad.csv"), "column 'tau1[N m]' row 7 (line 11)")
    back = Log.from_csv(tmp_path / "log.csv")
    assert back.row_text(0) == "row 0 (line 3)"
