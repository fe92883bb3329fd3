"""The one output rule, end to end through the command line: nothing is deleted or replaced
without --force, --force replaces only what lfsim wrote, no command writes into an input,
temporaries never survive, outputs honour the umask, concurrent writers do not crash."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lfsim.cli import main
from lfsim.io import Capture

from .conftest import assert_refused, one_line_error, snapshot, temporaries

LF = ["lf.exr", "--design", "random"]

#: (argv, what the one-line error must say); every case is refused with status 2 and changes nothing
REFUSED = [
    (["capture", *LF, "-o", "precious"], "not a folder lfsim wrote"),
    (["capture", *LF, "-o", "precious", "--force"], "not a folder lfsim wrote"),
    (["capture", *LF, "-o", "."], "working directory"),
    (["capture", *LF, "-o", ".", "--force"], "working directory"),
    (["capture", *LF, "-o", "..", "--force"], "working directory"),
    (["capture", *LF, "-o", "keep/notes.txt", "--force"], "not a folder"),
    (["capture", *LF, "-o", "cap0"], "exists; not replacing it"),
    (["capture", "cap0/shot_00.exr", "--design", "random", "-o", "cap0", "--force"], "input"),
    (["rig", "calibrate", "rig0", "-o", "rig0/cal.npz"], "inside the input"),
    (["rig", "calibrate", "rig0", "-o", "rig0/rig.json", "--force"], "inside the input"),
    (["rig", "calibrate", "rig0", "-o", "keep/notes.txt", "--force"], "not an npz file"),
    (["rig", "reconstruct", "rig0", "dict.npz", "-o", "rig0/rec.exr"], "inside the input"),
    (["rig", "training", "rig0", "-o", "rig0/train"], "inside the input"),
    (["rig", "training", "rig0", "-o", "rig0"], "inside the input"),
    (["rig", "capture", "rig0", "-o", "rig0/cap"], "inside the input"),
    (["rig", "capture", "rig0", "-o", "precious", "--force"], "not a folder lfsim wrote"),
    (["rig", "simulate", "cards", "-o", "precious", "--force"], "not a folder lfsim wrote"),
    (["rig", "simulate", "cards", "-o", "cap0", "--force"], "no rig.json"),
    (["import", "views", "-o", "views/lf.exr"], "inside the input"),
    (["import", "views", "-o", "lf.exr"], "exists; not replacing it"),
    (["import", "views", "-o", "keep/pic.png", "--force"], "not an EXR file"),
    (["learn", "lf.exr", "-o", "dict.npz"], "exists; not replacing it"),
    (["learn", "lf.exr", "-o", "lf.exr", "--force"], "input"),
    (["optimise-mask", "dict.npz", "-o", "dict.npz", "--force"], "input"),
    (["reconstruct", "cap0", "dict.npz", "-o", "cap0/rec.exr"], "inside the input"),
    (["reconstruct", "cap0", "dict.npz", "-o", "lf.exr"], "exists; not replacing it"),
    (["reconstruct", "cap0", "dict.npz", "-o", "r.exr", "--json", "keep/notes.txt", "--force"], "not a JSON file"),
    (["evaluate", "lf.exr", "--json", "keep/notes.txt"], "exists; not replacing it"),
    (["evaluate", "lf.exr", "--json", "r.json", "-o", "lf.exr", "--force"], "input"),
    (["render", "cards", "-o", "lf.exr"], "exists; not replacing it"),
    (["designs", "--json", "keep/notes.txt"], "exists; not replacing it"),
    (["designs", "--json", "keep/notes.txt", "--force"], "not a JSON file"),
    (["show-setup", "cards", "-o", "keep/pic.png"], "exists; not replacing it"),
    (["study", "compression", "-o", "precious"], "not a folder lfsim wrote"),
    (["study", "compression", "-o", "precious", "--force"], "not a folder lfsim wrote"),
    (["demo", "-o", "precious"], "not a folder lfsim wrote"),
    (["demo", "-o", "keep", "--force"], "not a folder lfsim wrote"),
    (["capture", *LF, "-o", "link"], "symbolic link"),
]


@pytest.mark.parametrize("argv,message", REFUSED, ids=[" ".join(a) for a, _ in REFUSED])
def test_refused_and_nothing_changed(ws, capsys, argv, message):
    os.symlink("precious", ws / "link")
    assert_refused(ws, capsys, argv, message)


def test_every_writing_command_takes_force():
    from lfsim.cli import build_parser

    p = build_parser()
    writing = [["import", "d", "-o", "x"], ["capture", "-o", "x", "--design", "r"], ["learn", "x", "-o", "x"],
               ["optimise-mask", "d", "-o", "x"], ["reconstruct", "c", "d", "-o", "x"], ["evaluate", "x"],
               ["render"], ["designs"], ["show-setup", "s", "-o", "x"], ["study"], ["demo"],
               ["rig", "simulate", "s", "-o", "x"], ["rig", "calibrate", "f", "-o", "x"],
               ["rig", "training", "f", "-o", "x"], ["rig", "capture", "f", "-o", "x"],
               ["rig", "reconstruct", "f", "d", "-o", "x"], ["rig", "compare", "s", "d"]]
    for argv in writing:
        assert p.parse_args(argv + ["--force"]).force, argv


def test_capture_refuses_then_force_replaces_only_its_own_folder(ws, capsys):
    before = snapshot(ws, skip=["out"])
    assert main(["capture", *LF, "-o", "out"]) == 0
    first = snapshot(ws / "out")
    assert main(["capture", *LF, "-o", "out", "--seed", "3"]) == 2
    assert snapshot(ws / "out") == first
    assert main(["capture", *LF, "-o", "out", "--seed", "3", "--force"]) == 0
    assert Capture.load("out").meta["shots"] == 1
    assert snapshot(ws, skip=["out"]) == before
    assert not temporaries(ws)


def test_npz_outputs_are_whole_files_with_their_own_name(ws, capsys):
    assert main(["rig", "calibrate", "rig0", "-o", "cal.bin"]) == 2   # the name says what is written
    assert "must end in .npz" in capsys.readouterr().err and not os.path.exists("cal.bin")
    assert main(["rig", "calibrate", "rig0", "-o", "cal.npz"]) == 0
    assert os.path.getsize("cal.npz") > 1000
    z = np.load("cal.npz")
    assert any(k.startswith("w__") for k in z.files)
    assert not temporaries(ws)
    assert main(["rig", "training", "rig0", "-o", "train"]) == 0
    assert main(["rig", "training", "rig0", "-o", "train"]) == 2
    assert main(["rig", "training", "rig0", "-o", "train", "--force"]) == 0
    assert sorted(os.listdir("train")) == [".lfsim-folder", "t.exr"]
    assert main(["rig", "training", "rig0", "-o", "keep"]) == 2    # a user's folder with other files


@pytest.mark.parametrize("umask,fmode,dmode", [(0o022, 0o644, 0o755), (0o002, 0o664, 0o775)])
def test_outputs_honour_the_umask(ws, umask, fmode, dmode):
    old = os.umask(umask)
    try:
        assert main(["capture", *LF, "-o", "out"]) == 0
        assert main(["rig", "calibrate", "rig0", "-o", "cal.npz"]) == 0
        assert main(["designs", "--json", "d.json"]) == 0
    finally:
        os.umask(old)
    assert stat_mode("out") == dmode
    for p in ["cal.npz", "d.json"] + [os.path.join("out", n) for n in os.listdir("out")]:
        assert stat_mode(p) == fmode, p


def stat_mode(p):
    return os.stat(p).st_mode & 0o777


KILLED = r"""
import os, sys, time
from lfsim.output import write_folder, write_file
parent = sys.argv[1]
def slow(tmp):
    open(os.path.join(parent, "ready"), "w").close()
    time.sleep(60)
def fill(tmp):
    open(os.path.join(tmp, "capture.json"), "w").write("{}")
    write_file(os.path.join(parent, "side.npz"), slow)
write_folder(os.path.join(parent, "out"), fill, marker="capture.json")
"""


def test_kill_9_mid_write_leaves_nothing_after_the_next_run(ws):
    p = subprocess.Popen([sys.executable, "-c", KILLED, str(ws)])
    try:
        t0 = time.time()
        while not (ws / "ready").exists():
            assert time.time() - t0 < 30 and p.poll() is None
            time.sleep(0.05)
        assert len(temporaries(ws)) == 2   # the folder and the file beside it
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
    finally:
        if p.poll() is None:
            p.kill()
    assert not (ws / "out").exists() and not (ws / "side.npz").exists()
    assert main(["capture", *LF, "-o", "out"]) == 0   # its next write beside them sweeps them
    assert not temporaries(ws)
    Capture.load("out")


def test_an_interrupted_forced_replacement_gives_the_old_folder_back(ws):
    from lfsim.output import _tmp_path, sweep

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    aside = Path(_tmp_path(str(ws / "mine"), "old-", pid=dead.pid))
    aside.mkdir()
    (aside / "capture.json").write_text("{}")
    sweep(str(ws))
    assert (ws / "mine" / "capture.json").exists() and not aside.exists()


def _run_many(ws, n, extra):
    cmd = [sys.executable, "-c", "import sys; from lfsim.cli import main; sys.exit(main(sys.argv[1:]))", "capture", *LF, "-o", "shared/out"] + extra
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    ps = [subprocess.Popen(cmd + ["--seed", str(k)], cwd=ws, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, env=env) for k in range(n)]
    return [(p.wait(timeout=120), p.stderr.read()) for p in ps]


def test_concurrent_writers_never_crash(ws):
    os.makedirs(ws / "shared")
    res = _run_many(ws, 3, [])
    assert all(rc in (0, 2) for rc, _ in res) and any(rc == 0 for rc, _ in res), res
    assert all("Traceback" not in err and (rc == 0 or one_line_error(err)) for rc, err in res), res
    Capture.load(str(ws / "shared" / "out"))
    res = _run_many(ws, 3, ["--force"])
    assert all(rc == 0 and "Traceback" not in err for rc, err in res), res
    Capture.load(str(ws / "shared" / "out"))
    assert not temporaries(ws / "shared")


def test_demo_and_study_folders_are_their_own_workspace(ws):
    from lfsim.errors import LfsimError
    from lfsim.output import check

    from lfsim.output import claim_folder

    (ws / "demo-out").mkdir()
    (ws / "demo-out" / "groundtruth.exr").write_bytes(b"")          # a user's file of the demo's name: not the demo's
    with pytest.raises(LfsimError, match="not a folder lfsim wrote"):
        check("demo-out", folder="report.json", reuse=True, own=("groundtruth.exr", "capture"))
    (ws / "demo3").mkdir()
    claim_folder("demo3", "report.json")                             # an interrupted demo: stamped, its own files only
    (ws / "demo3" / "groundtruth.exr").write_bytes(b"")
    assert check("demo3", folder="report.json", reuse=True, own=("groundtruth.exr", "capture"))
    (ws / "demo3" / "mine.txt").write_text("x")
    with pytest.raises(LfsimError, match="not a folder lfsim wrote"):
        check("demo3", folder="report.json", reuse=True, own=("groundtruth.exr", "capture"))
    (ws / "demo-out" / "mine.txt").write_text("x")
    with pytest.raises(LfsimError, match="not a folder lfsim wrote"):
        check("demo-out", folder="report.json", reuse=True, own=("groundtruth.exr", "capture"))
    (ws / "demo-out" / "report.json").write_text("{}")
    # a manifest's name alone does not make a folder lfsim's: the stamp lfsim writes does
    with pytest.raises(LfsimError, match="not a folder lfsim wrote"):
        check("demo-out", folder="report.json", reuse=True)
    (ws / "demo2").mkdir()
    claim_folder("demo2", "report.json")
    (ws / "demo2" / "report.json").write_text("{}")
    (ws / "demo2" / "extra.txt").write_text("x")
    assert check("demo2", folder="report.json", reuse=True)
    with pytest.raises(LfsimError, match="home folder"):
        check(os.path.expanduser("~"), folder="report.json", force=True)


def test_a_folder_lfsim_did_not_write_is_never_replaced_or_swept(ws):
    """A rig folder recorded by hardware has a rig.json but no stamp: --force refuses it; a
    user's folder that happens to look like a temporary of a dead run is not removed."""
    import shutil as _sh

    from lfsim.errors import LfsimError
    from lfsim.output import STAMP, check, sweep, write_folder

    (ws / "hw").mkdir()
    (ws / "hw" / "rig.json").write_text("{}")
    (ws / "hw" / "frame.png").write_bytes(b"data")
    with pytest.raises(LfsimError, match="not a folder lfsim wrote.*even with --force"):
        check("hw", folder="rig.json", force=True)

    def fill(d):
        with open(os.path.join(d, "rig.json"), "w") as f:
            f.write("{}")

    with pytest.raises(LfsimError, match="not a folder lfsim wrote"):
        write_folder("hw", fill, marker="rig.json", force=True)
    assert (ws / "hw" / "frame.png").read_bytes() == b"data"
    # lfsim's own folder is stamped and can be replaced with force
    write_folder("mine", fill, marker="rig.json")
    assert (ws / "mine" / STAMP).is_file()
    write_folder("mine", fill, marker="rig.json", force=True)
    # a dead run's pattern on a folder lfsim did not stamp: kept
    odd = ws / ".tmp-lfsim-999999999-abcd-precious"
    odd.mkdir()
    (odd / "keep.txt").write_text("x")
    sweep(str(ws))
    assert (odd / "keep.txt").exists()
    _sh.rmtree(odd)


def test_files_a_user_added_to_an_lfsim_folder_are_never_removed(ws, capsys, monkeypatch):
    """--force replaces only what lfsim recorded writing: a capture folder the user added notes
    to is refused; a set-aside folder that gained files is neither removed by the replacement
    nor by a later sweep; a workspace made on a full disk takes back only what it made."""
    import shutil as _sh

    from lfsim import output as O
    from lfsim.errors import LfsimError

    assert main(["capture", *LF, "-o", "out"]) == 0
    (ws / "out" / "notes.txt").write_text("mine")
    (ws / "out" / "sub").mkdir()
    before = snapshot(ws / "out")
    assert main(["capture", *LF, "-o", "out", "--force"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "holds files lfsim did not write (notes.txt ...)" in err, err
    assert snapshot(ws / "out") == before
    (ws / "out" / "notes.txt").unlink()
    (ws / "out" / "sub").rmdir()
    assert main(["capture", *LF, "-o", "out", "--force"]) == 0          # clean again: replaced
    # a set-aside copy (a dead run's "old-" temporary) that holds a user's file survives the sweep
    old = Path(O._tmp_path(str(ws / "out2"), "old-", pid=999999999))
    _sh.copytree(ws / "out", old)
    (old / "notes.txt").write_text("mine")
    (ws / "out2").mkdir()
    O.sweep(str(ws))
    assert (old / "notes.txt").read_text() == "mine"
    (old / "notes.txt").unlink()
    O.sweep(str(ws))
    assert not old.exists()                                            # clean: removed
    # claim_folder on a full disk: an existing folder is left as it was
    (ws / "ws2").mkdir()
    (ws / "ws2" / "a.txt").write_text("a")
    monkeypatch.setattr(O, "_stamp", lambda *a, **k: (_ for _ in ()).throw(OSError(28, "No space left on device")))
    with pytest.raises(LfsimError, match="No space left"):
        O.claim_folder(str(ws / "ws2"), "report.json")
    assert (ws / "ws2" / "a.txt").read_text() == "a"
    with pytest.raises(LfsimError, match="No space left"):
        O.claim_folder(str(ws / "ws3"), "report.json")
    assert not (ws / "ws3").exists()


def test_only_temporaries_lfsim_sealed_are_swept(ws, capsys):
    """A dead run's temporary goes only when its seal proves lfsim made it: a user's file or
    folder named like one survives every write beside it, and an output name in the
    temporary namespace is refused before any work."""
    from lfsim import output as O

    assert main(["capture", *LF, "-o", "out"]) == 0
    mine = ws / "out2" / ".tmp-lfsim-4000000-cafe-notes.txt"
    mine.parent.mkdir()
    mine.write_text("data")
    forged = ws / "out2" / f".tmp-lfsim-4000001-0000cafe-{'0' * 16}-r.exr"   # the right shape, no seal
    forged.write_text("data")
    sealed = Path(O._tmp_path(str(ws / "out2" / "r.exr"), pid=999999999))   # lfsim's own, of a dead run
    sealed.write_bytes(b"partial")
    assert main(["reconstruct", "cap0", "dct", "--method", "no-angle", "-o", "out2/r.exr"]) == 0
    assert mine.read_text() == "data" and forged.read_text() == "data" and not sealed.exists()
    for name in (".tmp-lfsim-4000002-aa-mine.exr", f"{O.PREFIX}x.exr"):
        assert_refused(ws, capsys, ["reconstruct", "cap0", "dct", "--method", "no-angle", "-o", f"out2/{name}"],
                       "lfsim's temporaries")
    assert_refused(ws, capsys, ["capture", *LF, "-o", f"{O.PREFIX}1-2-old-cap"], "lfsim's temporaries")
    assert mine.read_text() == "data"


def test_without_a_key_nothing_is_swept(ws, monkeypatch):
    """No usable key (a cache folder that cannot hold it): temporaries still work, none is removed."""
    from lfsim import output as O

    monkeypatch.setattr(O, "_key", lambda: None)
    t = Path(O._tmp_path(str(ws / "x.exr"), pid=999999999))
    t.write_text("x")
    assert O.sweep(str(ws)) == [] and t.exists()
    assert O.write_text(str(ws / "y.txt"), "y") and (ws / "y.txt").read_text() == "y"


def test_a_replaced_folder_loses_only_what_lfsim_recorded(tmp_path, monkeypatch):
    """The old folder of a ``--force`` replacement is removed file by file from its stamp's record
    and ``rmdir``-ed bottom-up: a file the user added after the last check still survives."""
    from lfsim import output

    d = tmp_path / "out"
    (d / "sub").mkdir(parents=True)
    (d / "a.json").write_text("{}")
    (d / "sub" / "b.json").write_text("{}")
    output._stamp(str(d), "a.json", sorted(output._files_in(str(d))))
    (d / "sub" / "mine.txt").write_text("user data")          # added after the check below would pass
    monkeypatch.setattr(output, "_ours", lambda folder: True)   # the race: the check saw it clean
    assert output._remove_recorded(str(d)) is False
    assert (d / "sub" / "mine.txt").read_text() == "user data"
    assert not (d / "a.json").exists() and not (d / "sub" / "b.json").exists()
    monkeypatch.undo()
    (d / "sub" / "mine.txt").unlink()
    e = tmp_path / "clean"
    e.mkdir()
    (e / "a.json").write_text("{}")
    output._stamp(str(e), "a.json", sorted(output._files_in(str(e))))
    assert output._remove_recorded(str(e)) is True and not e.exists()
