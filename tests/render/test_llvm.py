"""Rendering code never aborts, whatever LLVM the machine has; ``import lfsim`` does not look."""

import glob
import os
import subprocess
import sys

import pytest


def _run(code, **env):
    e = {k: v for k, v in os.environ.items() if k != "DRJIT_LIBLLVM_PATH"}
    e.update(env)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e, timeout=120)


def test_import_lfsim_does_not_look_for_llvm():
    r = _run("import os, sys, lfsim, lfsim.cli; print(os.environ.get('DRJIT_LIBLLVM_PATH', ''), "
             "'lfsim._llvm' in sys.modules, 'drjit' in sys.modules)")
    assert r.returncode == 0 and r.stdout.split() == ["False", "False"], r.stdout + r.stderr


def test_render_import_picks_a_usable_llvm():
    r = _run("import os, lfsim.render; print(os.environ.get('DRJIT_LIBLLVM_PATH', ''))")
    assert r.returncode == 0
    path = r.stdout.strip()
    if not path:
        pytest.skip("no LLVM >= 17 on this machine")
    assert os.path.exists(path)


def test_missing_llvm_warns_once_and_does_not_abort():
    r = _run("import lfsim.render, lfsim.render.setup as s; s._llvm.ensure(); print('alive')",
             DRJIT_LIBLLVM_PATH="/nonexistent/libLLVM.so")
    assert r.returncode == 0 and "alive" in r.stdout
    warn = [ln for ln in r.stderr.splitlines() if "no usable LLVM" in ln]
    assert len(warn) == 1 and "scalar_rgb" in warn[0]


@pytest.mark.skipif(not glob.glob("/usr/lib/x86_64-linux-gnu/libLLVM-15.so*"), reason="no LLVM 15 here")
def test_broken_llvm_is_detected_in_a_subprocess():
    lib = sorted(glob.glob("/usr/lib/x86_64-linux-gnu/libLLVM-15.so*"))[0]
    r = _run("import lfsim\nfrom lfsim.render.setup import probe_backends\n"
             "print(probe_backends(refresh=True)['llvm'])\nprint('alive')", DRJIT_LIBLLVM_PATH=lib)
    assert r.returncode == 0 and "alive" in r.stdout
    assert r.stdout.startswith("False")
