"""Issue 21: a kill during every verb that writes a folder leaves the earlier run or the new
one, never a mix. Each verb writes into a folder beside ``--out`` that takes its place when
every file is written (``omnictrl.fileio.replaced_dir``); before, the files were replaced one
at a time, so a kill left new files beside an earlier run's (an infeasible ``plan`` even left
an earlier plan.csv beside its new summary.json)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from omnictrl import fileio
from omnictrl.cli import main
from omnictrl.cli._common import VERB_FILES

ENV = os.environ | {"MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}


def _stamps(folder: Path) -> dict[str, tuple[int, int]]:
    """Each file's (inode, mtime in ns): a file written again, even with the same bytes, differs."""
    out = {}
    for p in sorted(folder.rglob("*")):
        try:
            if p.is_file():
                st = p.stat()
                out[str(p.relative_to(folder))] = (st.st_ino, st.st_mtime_ns)
        except FileNotFoundError:  # replaced while listed
            pass
    return out


VERBS = [
    ("cases", ["cases", "--dt", "0.01"], "summary.md"),
    ("inverse", ["inverse", "--reference", "lemniscate", "--period", "10"], "summary.json"),
    ("tune", ["tune"], "gains.json"),
]


@pytest.mark.parametrize("verb, argv, probe", VERBS, ids=[v[0] for v in VERBS])
def test_kill_9_during_a_verb_leaves_the_earlier_run_or_the_new_one(verb, argv, probe, tmp_path):
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 0  # the earlier, complete run
    (out / "notes.txt").write_text("mine")  # and a file of the user's
    before = _stamps(out)
    proc = subprocess.Popen([sys.executable, "-m", "omnictrl", *argv, "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV)
    try:
        # Kill it as soon as it writes anything: a staged folder beside --out, or a file of --out.
        while proc.poll() is None:
            staged = any(p.name.startswith(".out.") and p.is_dir() and any(p.iterdir()) for p in tmp_path.iterdir())
            if staged or _stamps(out) != before:
                proc.send_signal(signal.SIGKILL)
                break
            time.sleep(0.002)
    finally:
        proc.wait(timeout=300)
    now = _stamps(out)
    written = {f for f in now if now[f] != before.get(f)}
    own = [f for f in now if f != "notes.txt"]
    # Nothing of the new run, or all of it: never an earlier run's file beside a new one.
    assert not written or set(own) <= written, (sorted(written), sorted(own))
    assert probe in now and "notes.txt" in now and (out / "notes.txt").read_text() == "mine"
    assert all(p.name.startswith(".out.omnictrl-tmp-") for p in tmp_path.iterdir() if p.name != "out"), list(tmp_path.iterdir())
    # The next run removes the leftover and swaps in a complete run; the user's file stays.
    assert main([*argv, "--out", str(out)]) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    names = {p.name for p in out.iterdir()}
    assert names <= set(VERB_FILES[verb]) | {"notes.txt"} and probe in names and fileio.TEMP_MARKER not in names
    assert (out / "notes.txt").read_text() == "mine"


@pytest.mark.parametrize("verb", ["cases", "tune", "identify"])
def test_the_working_folder_as_out_is_refused_before_anything_runs(verb, tmp_path, monkeypatch, capsys):
    """A kill while writing into the working folder (which cannot be swapped) lost the earlier run
    (found trying it as a user): such an --out is refused, in one line, before the verb runs."""
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path / "sub")
    for out in (".", ".."):
        argv = [verb, "log.csv"] if verb == "identify" else [verb]
        assert main([*argv, "--out", out]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--out" in err and "working folder" in err, err
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["sub"]
