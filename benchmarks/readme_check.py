"""README honesty check: the README's command-line examples still run.

From the README's code blocks it takes every line that is an ``lfsim`` command (``$ lfsim ...``
or ``lfsim ...``) and

* runs the concrete ones that are cheap (``designs``, ``data``, ``info``, ``study --list``,
  ``import`` of a shared light field, ``capture`` of the imported file), in order, in a
  scratch folder, with ``../shared/data/lightfields`` replaced by this machine's data folder
  (:func:`lfsim.data.shared_lightfields_dir`; a line is skipped when the light field it names is
  not there, e.g. an empty folder);
* checks that every option a template line names (``lfsim import DIR -o lf.exr [--views 5 ...]``)
  is in that command's ``--help``;
* runs ``lfsim --help``, ``lfsim study --list``, ``lfsim data`` and ``lfsim info`` of the import.

It fails (exit 1) on a non-zero exit status or an unknown option and lists what it ran.
About 10 s with the shared light fields (the import and capture), 3 s without.

Usage::

    python benchmarks/readme_check.py [--readme README.md] [-v]
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHEAP = {"designs", "data", "info", "import", "capture", "study"}
RIG = {"simulate", "check", "calibrate", "training", "capture", "reconstruct", "compare"}
EXTRA = ["lfsim --help", "lfsim study --list", "lfsim data", "lfsim info a.exr"]  # a.exr: the README's import


def readme_commands(text: str) -> list[str]:
    """``lfsim`` command lines of the README's code blocks, prompts and comments stripped."""
    out = []
    for block in re.findall(r"^```[^\n]*\n(.*?)^```", text, re.S | re.M):
        for line in block.splitlines():
            line = line.strip()
            if line.startswith("$ "):
                line = line[2:]
            if not line.startswith("lfsim "):
                continue
            out.append(re.sub(r"\s+#.*$", "", line).strip())
    return out


def is_template(cmd: str) -> bool:
    """A usage line (placeholders, optional parts, alternatives) rather than a runnable command."""
    body = re.sub(r"'[^']*'", "''", cmd)  # quoted patterns may hold anything
    return bool(re.search(r"\[|\.\.\.|\||\b[A-Z][A-Z_]+\b|\$", body))


def command_path(words: list[str]) -> list[str]:
    path = words[1:2]
    if path == ["rig"] and len(words) > 2 and words[2] in RIG:
        path.append(words[2])
    return path


def _lfsim() -> list[str]:
    exe = shutil.which("lfsim", path=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    return [exe] if exe else [sys.executable, "-m", "lfsim.cli"]


def run(cmd: list[str], cwd: str) -> subprocess.CompletedProcess:
    return subprocess.run(_lfsim() + cmd, cwd=cwd, capture_output=True, text=True, timeout=300)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--readme", default=str(ROOT / "README.md"), help="README to check (default: the project's)")
    ap.add_argument("-v", "--verbose", action="store_true", help="print each command's output")
    a = ap.parse_args(argv)
    from lfsim.data import available, shared_lightfields_dir

    data = shared_lightfields_dir()
    cmds = readme_commands(Path(a.readme).read_text())
    failures, ran, checked, skipped = [], 0, 0, []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="lfsim-readme-") as work:
        for cmd in cmds + EXTRA:
            words = shlex.split(cmd.replace("''", "'x'"))
            path = command_path(words)
            if is_template(cmd):
                opts = sorted(set(re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", cmd)))
                r = run(path + ["--help"], work)
                missing = [o for o in opts if o not in r.stdout]
                checked += 1
                if r.returncode != 0 or missing:
                    failures.append(f"{cmd}\n    lfsim {' '.join(path)} --help: exit {r.returncode}"
                                    + (f", options not accepted: {', '.join(missing)}" if missing else ""))
                continue
            if path[0] not in CHEAP or (path[0] == "study" and "--list" not in words):
                skipped.append(cmd)
                continue
            if "../shared/data/lightfields" in cmd:
                names = re.findall(r"\.\./shared/data/lightfields/([^/\s'\"]+)", cmd)
                if data is None or not all(available(names).values()):
                    skipped.append(cmd + "   (its shared light field is not here)")
                    continue
                words = [w.replace("../shared/data/lightfields", str(data)) for w in words]
            inp = next((w for w in words[1 + len(path):] if not w.startswith("-")), None)
            if path[0] in ("info", "capture") and inp and not os.path.exists(os.path.join(work, inp)):
                skipped.append(cmd + "   (its input was not made here)")
                continue
            r = run(words[1:], work)
            ran += 1
            if a.verbose:
                print(f"$ {cmd}\n{r.stdout}{r.stderr}")
            if r.returncode != 0:
                failures.append(f"{cmd}\n    exit {r.returncode}: {(r.stderr.strip().splitlines() or [''])[-1]}")
    print(f"README {a.readme}: ran {ran} command(s), checked the options of {checked} usage line(s), "
          f"skipped {len(skipped)} (not cheap or needing data) in {time.perf_counter() - t0:.1f} s")
    for s in skipped if a.verbose else []:
        print(f"  skipped: {s}")
    for f in failures:
        print(f"FAILED: {f}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
