"""Start-up benchmark: how long the ``lfsim`` command takes before it does any work.

Cases, each in a fresh interpreter (median of ``--repeat`` runs, wall time):

* ``python -c pass``            the interpreter alone: the baseline every number stands beside;
* ``python -c "import lfsim"``  the package (no LLVM search, no Mitsuba, no solvers);
* ``lfsim --help``              the command list (no command module imported);
* ``lfsim capture``             an argument error (only the capture command's module imported).

Usage::

    python benchmarks/startup.py [--repeat 5] [--json out.json]

Target: ``lfsim --help`` and argument errors well under 0.5 s.  The 1-minute load average is
printed: on a busy machine every number, the baseline included, grows.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time


def _lfsim() -> list[str]:
    exe = shutil.which("lfsim", path=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    return [exe] if exe else [sys.executable, "-m", "lfsim.cli"]


CASES = {
    "python -c pass": [sys.executable, "-c", "pass"],
    "python -c 'import lfsim'": [sys.executable, "-c", "import lfsim"],
    "lfsim --help": _lfsim() + ["--help"],
    "lfsim capture (argument error)": _lfsim() + ["capture"],
}
EXPECTED_RC = {"lfsim capture (argument error)": 2}


def time_case(argv: list[str], repeat: int, expect_rc: int = 0) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        out.append(time.perf_counter() - t0)
        if r.returncode != expect_rc:
            raise SystemExit(f"{' '.join(argv)}: exit {r.returncode}, expected {expect_rc}: {r.stderr.strip()[-300:]}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per case, the median reported (default: %(default)s)")
    ap.add_argument("--json", help="also write the numbers here (default: none)")
    a = ap.parse_args(argv)
    time_case(CASES["lfsim --help"], 1)  # warm the file cache and bytecode
    rows = {}
    for name, cmd in CASES.items():
        ts = time_case(cmd, a.repeat, EXPECTED_RC.get(name, 0))
        rows[name] = {"median_s": statistics.median(ts), "min_s": min(ts), "max_s": max(ts)}
    base = rows["python -c pass"]["median_s"]
    print(f"start-up, median of {a.repeat} fresh processes (load average {os.getloadavg()[0]:.2f}):")
    for name, r in rows.items():
        extra = "" if name == "python -c pass" else f"  (+{r['median_s'] - base:.3f} s over the interpreter)"
        print(f"  {name:32s} {r['median_s']:.3f} s  [{r['min_s']:.3f}-{r['max_s']:.3f}]{extra}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"repeat": a.repeat, "loadavg": os.getloadavg()[0], "cases": rows}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
