import os
import re

import numpy as np
import pytest

from lfsim import LightField
from lfsim.cli import main
from lfsim.io import Capture, read_lightfield, write_lightfield


@pytest.mark.needs_lightfields("lytro1-img0001")
def test_import_capture_info(tmp_path, shared_lf_dir, capsys):
    out = tmp_path / "a.exr"
    assert main(["import", os.path.join(shared_lf_dir, "lytro1-img0001"), "-o", str(out), "--views", "5", "--scale", "0.5"]) == 0
    text = capsys.readouterr().out
    assert "lytro layout: 10x10 views" in text and "5x5 views of 128x128" in text
    lf = read_lightfield(str(out))
    assert lf.shape == (5, 5, 128, 128, 3)
    cap = tmp_path / "cap"
    assert main(["capture", str(out), "-o", str(cap), "--design", "random", "--shots", "2", "--noise", "0.01", "--seed", "3"]) == 0
    text = capsys.readouterr().out
    assert re.search(r"tau = 0\.[45]\d\d", text)
    c = Capture.load(str(cap))
    assert c.images.shape == (2, 128, 128, 3)
    assert main(["info", str(cap)]) == 0
    assert main(["info", str(out)]) == 0


def test_designs_lists_every_design(capsys):
    from lfsim.optics import design_names

    assert main(["designs"]) == 0
    text = capsys.readouterr().out
    for n in design_names():
        assert n in text


@pytest.mark.parametrize("args,msg", [
    (["capture", "missing.exr", "-o", "x", "--design", "random"], "no such light field"),
    (["capture", "LF", "-o", "x", "--design", "nope"], "unknown design"),
    (["capture", "LF", "-o", "x", "--design", "random", "--tau", "1.5"], "tau"),
    (["capture", "LF", "-o", "x", "--design", "optimised"], "mask"),
    (["import", "/nonexistent", "-o", "x.exr"], "no such folder"),
])
def test_bad_input_is_one_line(tmp_path, capsys, args, msg):
    lfp = tmp_path / "lf.exr"
    write_lightfield(str(lfp), LightField(np.ones((5, 5, 12, 12, 1), np.float32)))
    args = [str(lfp) if a == "LF" else (str(tmp_path / a) if a in ("x", "x.exr") else a) for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and len(err.splitlines()) == 1
