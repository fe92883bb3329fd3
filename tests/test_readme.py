"""The README's command lines still run (cheap ones) or name only options that exist."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_readme_commands_run_and_name_real_options(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "readme_check.py")], capture_output=True,
                       text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "ran " in r.stdout and "usage line(s)" in r.stdout
