"""A small world for hostile-input tests: a light field, a rig folder, a capture folder, a
dictionary, and sentinel files that must come through every command untouched."""

import hashlib
import os
import shutil
import stat

import numpy as np
import pytest

from lfsim.atoms.bases import dct4
from lfsim.atoms.dictionary import Dictionary
from lfsim.io import Capture, write_lightfield
from lfsim.lightfield import LightField
from lfsim.optics import get_design
from lfsim.capture import simulate_capture
from lfsim.rig import Prototype, SimulatedRig
from lfsim.sensor import SensorModel


@pytest.fixture(scope="session")
def base(tmp_path_factory):
    root = tmp_path_factory.mktemp("robust-base")
    rng = np.random.default_rng(5)
    lf = LightField(rng.uniform(0.1, 0.9, (5, 5, 12, 12, 1)).astype(np.float32))
    write_lightfield(str(root / "lf.exr"), lf)
    SimulatedRig("random", Prototype.ideal(), size=(12, 12), dark_frames=0).write_folder(
        str(root / "rig0"), captures={"s": lf}, training={"t": lf})
    Dictionary(dct4((3, 3, 5, 5)), (3, 3, 5, 5), {"kind": "dct"}).save(str(root / "dict.npz"))
    simulate_capture(lf, get_design("random"), SensorModel(), 0).save(str(root / "cap0"))
    os.makedirs(root / "views")
    (root / "views" / "notes.txt").write_text("not a view\n")
    return root


@pytest.fixture
def ws(base, tmp_path, monkeypatch):
    """A fresh copy of the world as the working directory, with sentinels."""
    w = tmp_path / "ws"
    shutil.copytree(base, w, symlinks=True)
    (w / "precious" / "sub").mkdir(parents=True)
    (w / "precious" / "a.txt").write_text("precious a\n")
    (w / "precious" / "sub" / "b.bin").write_bytes(b"\x00\x01precious")
    (w / "keep").mkdir()
    (w / "keep" / "notes.txt").write_text("my notes\n")
    (w / "keep" / "pic.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    (w / "outside").mkdir()
    (w / "outside" / "secret.png").write_bytes(b"secret")
    monkeypatch.chdir(w)
    return w


def snapshot(root, skip=()):
    """Every entry under ``root`` (but ``skip``): type, mode, mtime, content hash, link target."""
    root = str(root)
    skip = {os.path.abspath(os.path.join(root, s)) for s in skip}
    out = {}
    for d, dirs, files in os.walk(root):
        dirs[:] = [x for x in dirs if os.path.join(d, x) not in skip]
        for n in dirs + files:
            p = os.path.join(d, n)
            if p in skip:
                continue
            st = os.lstat(p)
            rec = (stat.S_IFMT(st.st_mode), stat.S_IMODE(st.st_mode), st.st_mtime_ns)
            if stat.S_ISLNK(st.st_mode):
                rec += (os.readlink(p),)
            elif stat.S_ISREG(st.st_mode):
                with open(p, "rb") as f:
                    rec += (hashlib.sha1(f.read()).hexdigest(),)
            out[os.path.relpath(p, root)] = rec
    return out


def temporaries(root):
    return [os.path.relpath(os.path.join(d, n), root) for d, dirs, files in os.walk(root)
            for n in dirs + files if n.startswith(".tmp-")]


def one_line_error(err: str) -> bool:
    lines = err.strip().splitlines()
    return len(lines) == 1 and "Traceback" not in err and ": error: " in lines[0]
