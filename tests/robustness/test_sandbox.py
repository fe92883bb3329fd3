"""Reading stays inside its place: a rig folder is a sandbox (no absolute paths, no '..', no
symbolic link out, only regular files), names from rig.json are plain names, study outputs
never follow planted links, and a FIFO never hangs a reader."""

import json
import os
import subprocess
import sys

import pytest

from lfsim.cli import main

from .conftest import one_line_error, snapshot


def _edit(folder, change):
    p = os.path.join(folder, "rig.json")
    with open(p) as f:
        spec = json.load(f)
    change(spec)
    with open(p, "w") as f:
        json.dump(spec, f)


def _first_pattern(spec):
    return next(iter(spec["patterns"]))


def _set_pattern(path):
    return lambda s: s["patterns"].__setitem__(_first_pattern(s), path)


def _set_frame(path):
    return lambda s: s["captures"]["s"]["shots"][0].__setitem__("file", path)


def _set_training(path):
    return lambda s: s["training"].__setitem__("t", {"lightfield": path})


ESCAPES = {
    "absolute pattern": _set_pattern("{ws}/outside/secret.png"),
    "absolute pattern, missing": _set_pattern("{ws}/outside/nothing.png"),
    "home pattern": _set_pattern("~/.ssh/id_rsa.png"),
    "dotdot pattern": _set_pattern("../outside/secret.png"),
    "dotdot pattern, missing": _set_pattern("../outside/nothing.png"),
    "dotdot frame": _set_frame("captures/../../outside/secret.png"),
    "symlink out": _set_pattern("masks/link.png"),
    "absolute training": _set_training("{ws}/lf.exr"),
    "dotdot training": _set_training("../lf.exr"),
}


@pytest.mark.parametrize("case", list(ESCAPES))
def test_rig_paths_stay_inside_and_reveal_nothing(ws, capsys, case):
    os.symlink(str(ws / "outside" / "secret.png"), ws / "rig0" / "masks" / "link.png")
    change = ESCAPES[case]

    def fmt(spec):
        change(spec)
        for sec in ("patterns",):
            spec[sec] = {k: v.format(ws=ws) for k, v in spec[sec].items()}
        if "lightfield" in spec["training"]["t"]:
            spec["training"]["t"]["lightfield"] = spec["training"]["t"]["lightfield"].format(ws=ws)
    _edit(ws / "rig0", fmt)
    before = snapshot(ws)
    for argv in (["rig", "check", "rig0"], ["rig", "training", "rig0", "-o", "tr"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert one_line_error(err) and "path escapes the rig folder" in err, err
        assert "does not exist" not in err and "no such file" not in err
    assert snapshot(ws) == before


@pytest.mark.parametrize("name", ["../../../outside/pwn", "/tmp/pwn", ".hidden", "a/b", ""])
def test_names_from_rig_json_are_plain(ws, capsys, name):
    _edit(ws / "rig0", lambda s: s["training"].__setitem__(name, s["training"].pop("t")))
    before = snapshot(ws)
    assert main(["rig", "training", "rig0", "-o", "tr"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "not a plain name" in err, err
    assert snapshot(ws) == before and not os.path.exists("tr")
    _edit(ws / "rig0", lambda s: s["captures"].__setitem__(name, s["captures"].pop("s")))


def _run(argv, cwd, timeout=60):
    code = "import sys; from lfsim.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *argv], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONPATH": os.getcwd()})


def test_a_fifo_never_hangs_a_reader(ws):
    spec = json.loads((ws / "rig0" / "rig.json").read_text())
    pat = ws / "rig0" / spec["patterns"][_first_pattern(spec)]
    pat.unlink()
    os.mkfifo(pat)
    os.mkfifo(ws / "fifo.exr")
    os.mkfifo(ws / "fifo.npz")
    for argv, what in ((["rig", "check", "rig0"], "not a regular file"), (["info", "fifo.exr"], "not a regular file"),
                       (["info", "fifo.npz"], "not a regular file"),
                       (["reconstruct", "cap0", "fifo.npz", "-o", "r.exr"], "not a regular file")):
        r = _run(argv, ws, timeout=30)
        assert r.returncode == 2 and one_line_error(r.stderr) and what in r.stderr, (argv, r.stderr)


def test_study_never_follows_planted_links(ws, capsys):
    from lfsim.study import Study, register

    @register
    class Tiny(Study):
        name = "tiny-robustness"
        description = "two cells"

        def grid(self, full):
            return [{"k": 1}, {"k": 2}]

        def run_cell(self, cell, ctx):
            return {"v": cell["k"] * 2}

        def finish(self, rows, ctx):
            return ["done"]

    out = ws / "st"
    assert main(["study", "tiny-robustness", "-o", "st"]) == 0
    assert (out / "study.json").exists() and (out / "findings.md").read_text().startswith("# tiny")
    victim = ws / "keep" / "notes.txt"
    for n in (".tmp-results.csv", ".tmp-findings.md", "findings.md", "results.json"):
        if (out / n).exists():
            (out / n).unlink()
        os.symlink(victim, out / n)
    cell = sorted((out / "cells").iterdir())[0]
    cell.unlink()
    os.symlink(victim, cell)
    before = snapshot(ws, skip=["st"])
    rc = main(["study", "tiny-robustness", "-o", "st"])
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]          # after the progress bar
    assert rc == 2 and one_line_error(last) and "Traceback" not in err and "symbolic link" in last, err
    assert snapshot(ws, skip=["st"]) == before
    assert victim.read_text() == "my notes\n"
    # another study's folder is refused
    assert main(["study", "compression", "-o", "st"]) == 2
    assert "tiny-robustness" in capsys.readouterr().err
