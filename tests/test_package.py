"""Package-level promises: importing omnictrl is light and writes nothing."""

from __future__ import annotations

import os
import subprocess
import sys


def test_import_loads_no_matplotlib_and_writes_nothing(tmp_path):
    code = "import sys, omnictrl; print('matplotlib' in sys.modules)"
    env = dict(os.environ, OMNICTRL_CACHE=str(tmp_path / "cache"))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env, check=True)
    assert out.stdout.split() == ["False"]
    assert list(tmp_path.iterdir()) == []  # not even the cache folder
