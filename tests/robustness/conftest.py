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
    _hostile_files(root, lf)
    return root


def _hostile_files(root, lf):
    """Files that lie: EXR metadata, capture manifests, dictionaries, rig folders, masks."""
    import json

    import OpenEXR

    write_lightfield(str(root / "big.exr"), LightField(np.random.default_rng(6).uniform(
        0.1, 0.9, (5, 5, 40, 40, 1)).astype(np.float32)))
    raw = (root / "lf.exr").read_bytes()
    lies = {"neg_shape": (b'"shape": [5, 5, 12, 12, 1]', b'"shape": [5, 5, 12, -1, 1]'),
            "more_views": (b'"shape": [5, 5, 12, 12, 1]', b'"shape": [9, 9, 12, 12, 1]'),
            "far": (b'"focus": null', b'"focus":"far"')}
    for name, (a, b) in lies.items():
        assert a in raw
        (root / f"{name}.exr").write_bytes(raw.replace(a, b))
    f = OpenEXR.File(str(root / "lf.exr"), separate_channels=True)
    header, ch = f.header(), {k: np.array(v.pixels) for k, v in f.channels().items()}
    for name, value in (("nan", np.nan), ("negative", -5.0)):
        bad = {k: v.copy() for k, v in ch.items()}
        bad["v0u0.Y"][3, 3] = value
        OpenEXR.File(header, bad).write(str(root / f"{name}.exr"))

    good = json.loads((root / "cap0" / "capture.json").read_text())
    for name, text in {"cap_list": "[]", "cap_brace": "{", "cap_deep": "[" * 100000 + "]" * 100000,
                       "cap_shots": json.dumps({**good, "shots": 1000}),
                       "cap_lfshape": json.dumps({**good, "lf_shape": [5, 5, 120000000, 12, 1]})}.items():
        shutil.copytree(root / "cap0", root / name)
        (root / name / "capture.json").write_text(text)

    np.savez(root / "d_junk.npz", foo=np.ones(3))
    (root / "d_bytes.npz").write_bytes(b"PK\x03\x04garbage" * 10)
    z = dict(np.load(root / "dict.npz"))
    np.savez(root / "d_shape.npz", **{**z, "atoms": np.ones((7, 3), np.float32)})
    np.savez(root / "zero_mask.npz", tile=np.zeros((5, 5), np.float32))

    spec = json.loads((root / "rig0" / "rig.json").read_text())
    for name, text in {"rig_deep": "[" * 100000 + "]" * 100000,
                       "rig_inf": json.dumps(spec).replace('"white_radiance": 1.0', '"white_radiance": Infinity'),
                       "rig_dirpattern": json.dumps({**spec, "patterns": {k: "masks" for k in spec["patterns"]}})}.items():
        shutil.copytree(root / "rig0", root / name)
        (root / name / "rig.json").write_text(text)
    os.makedirs(root / "adir")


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


def assert_refused(ws, capsys, argv, message) -> None:
    """``lfsim ARGV`` exits 2 with one line saying ``message`` and changes nothing under ``ws``."""
    from lfsim.cli import main

    before = snapshot(ws)
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert one_line_error(err) and message in err, err
    assert snapshot(ws) == before


def one_line_error(err: str) -> bool:
    lines = err.strip().splitlines()
    return len(lines) == 1 and "Traceback" not in err and ": error: " in lines[0]
