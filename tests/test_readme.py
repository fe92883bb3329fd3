"""The README's command lines still run (cheap ones) or name only options that exist -- with the
shared light fields, and on a machine whose data folder is empty."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("data", ["as set", "empty folder"])
def test_readme_commands_run_and_name_real_options(tmp_path, data):
    env = dict(os.environ)
    if data == "empty folder":
        (tmp_path / "lightfields").mkdir()
        env["LFSIM_SHARED_LIGHTFIELDS"] = str(tmp_path / "lightfields")
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "readme_check.py")], capture_output=True,
                       text=True, timeout=300, cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "ran " in r.stdout and "usage line(s)" in r.stdout
