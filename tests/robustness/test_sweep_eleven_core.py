"""Interrupts while the environment is checked, memory the process's limits leave, resampling
up, and an allocation that fails anyway: each one line."""

import resource
import subprocess
import sys

import numpy as np
import pytest

import lfsim
from lfsim import errors
from lfsim.cli import main
from lfsim.errors import LfsimError


def test_ctrl_c_while_the_environment_is_checked_is_one_line(monkeypatch, capsys):
    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(errors, "check_environment", interrupted)
    assert main(["info", "x.exr"]) == 130
    assert capsys.readouterr().err == "lfsim: interrupted\n"


def test_lfsims_own_openmp_setting_asks_no_runtime(monkeypatch):
    """The OpenMP check starts a subprocess only for settings the user made: lfsim's own
    ``OMP_WAIT_POLICY`` is known good (every command paid for a subprocess before)."""
    calls = []
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: calls.append(a) or subprocess.CompletedProcess(a, 0, "", ""))
    import os

    for k in [k for k in list(os.environ) if k.startswith(("OMP_", "GOMP_"))]:
        monkeypatch.delenv(k)
    monkeypatch.setenv("OMP_WAIT_POLICY", "PASSIVE")
    monkeypatch.setitem(lfsim.OWN_ENVIRONMENT, "OMP_WAIT_POLICY", "PASSIVE")
    errors._OPENMP_OK.clear()
    errors.check_openmp_environment()
    assert calls == []
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")   # the user's own value is asked about
    errors.check_openmp_environment()
    assert len(calls) == 1


def test_the_address_space_already_mapped_counts_against_its_limit(monkeypatch):
    mapped = errors._status_bytes("VmSize")
    assert mapped > 0
    monkeypatch.setattr(resource, "getrlimit", lambda r: (mapped + 2 ** 30, resource.RLIM_INFINITY)
                        if r == resource.RLIMIT_AS else (resource.RLIM_INFINITY, resource.RLIM_INFINITY))
    assert errors.available_memory() <= 2 ** 30 + 2 ** 26   # what the limit leaves, not the limit


def test_a_memory_limit_is_honoured_by_the_estimates():
    """Under ``ulimit -v`` the estimate refuses what the process could not allocate."""
    code = ("import resource\n"
            "from lfsim.errors import _status_bytes, available_memory\n"
            "resource.setrlimit(resource.RLIMIT_AS, (_status_bytes('VmSize') + 512 * 2 ** 20, resource.RLIM_INFINITY))\n"
            "print(available_memory())\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert int(r.stdout.strip()) <= 512 * 2 ** 20


def test_resampling_up_on_import_is_estimated_first(tmp_path, monkeypatch):
    """--scale > 1 grows every view: the estimate counts the growth before any view is read."""
    from lfsim.io import importers

    d = tmp_path / "views"
    d.mkdir()
    from PIL import Image

    for v in range(3):
        for u in range(3):
            Image.fromarray(np.full((64, 64, 3), 100, np.uint8)).save(d / f"lf_{v}_{u}.png")
    monkeypatch.setattr(errors, "available_memory", lambda: 200 * 2 ** 20)
    with pytest.raises(LfsimError, match="needs about"):
        importers.import_lightfield(str(d), scale=16)   # 9 views of 1024 x 1024 x 3 float32, twice: 216 MiB
    assert importers.import_lightfield(str(d), scale=2).data.shape[2:4] == (128, 128)


def test_an_allocation_that_fails_anyway_is_one_line(monkeypatch, capsys, tmp_path):
    import lfsim.cli as cli

    real = cli.build_parser

    def parser(argv):
        p = real(argv)
        for a in p._subparsers._group_actions:
            for sp in a.choices.values():
                sp.set_defaults(func=lambda args: np.zeros((2 ** 62,), np.uint8))
        return p

    monkeypatch.setattr(cli, "build_parser", parser)
    assert main(["info", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "out of memory" in err and "Traceback" not in err, err
