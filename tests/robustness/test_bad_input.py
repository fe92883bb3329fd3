"""Hostile input, table-driven over every command: each case exits with status 2 and a one-line
reason naming the problem (no traceback), before any work or allocation, and changes nothing.

Sizes that would exhaust memory are refused against a memory estimate; the tests pin the
memory available to 1 GiB so that the refusal does not depend on the machine."""

import errno
import os

import numpy as np
import pytest

from lfsim.cli import main
from lfsim.errors import LfsimError

from .conftest import assert_refused, one_line_error

LF = ["lf.exr", "--design", "random"]
ONE_GIB = 2**30

#: (argv, what the one-line error must say)
CASES = [
    # sizes, counts and seeds out of range: refused while parsing
    (["capture", *LF, "-o", "o", "--tile", "100000"], "--tile: must be an integer in [1, 8192]"),
    (["capture", *LF, "-o", "o", "--tile", "-4"], "--tile: must be"),
    (["capture", *LF, "-o", "o", "--seed", "-1"], "--seed: must be an integer in [0, "),
    (["capture", *LF, "-o", "o", "--shots", "1000"], "--shots: must be an integer in [1, 64]"),
    (["capture", *LF, "-o", "o", "--noise", "nan"], "--noise: must be"),
    (["capture", "--physical", "cards", "--design", "random", "--views", "0", "-o", "o"], "--views: must be"),
    (["learn", "big.exr", "-o", "d.npz", "--epochs", "0"], "--epochs: must be an integer in [1, 1000]"),
    (["learn", "big.exr", "-o", "d.npz", "--random", "0"], "--random: must be"),
    (["learn", "big.exr", "-o", "d.npz", "--atoms", "10000000"], "--atoms: must be an integer in [1, 1000000]"),
    # refused before the training epochs, naming the real cause
    (["learn", "big.exr", "-o", "d.npz", "--patch", "1"], "patch 1 is too small for the sheared prior"),
    (["learn", "big.exr", "-o", "d.npz", "--holdout", "nan"], "nan: no such light field"),
    (["learn", "big.exr", "-o", "d.npz", "--scales", "0.5", "-2"], "--scales: must be"),
    (["import", "views", "--grid", "0x0", "-o", "x.exr"], "--grid"),
    (["reconstruct", "cap0", "dct", "--patch", "0", "-o", "r.exr"], "--patch: must be an integer in [1, 64]"),
    (["reconstruct", "cap0", "dct", "--patch", "-3", "-o", "r.exr"], "--patch: must be"),
    (["reconstruct", "cap0", "dct", "--patch", "1000", "-o", "r.exr"], "--patch: must be"),
    (["reconstruct", "cap0", "dct", "--stride", "100", "-o", "r.exr"], "--stride: must be an integer in [1, 64]"),
    (["optimise-mask", "dict.npz", "-o", "m.npz", "--tile", "-4"], "--tile: must be"),
    (["optimise-mask", "dict.npz", "-o", "m.npz", "--shots", "0"], "--shots: must be"),
    (["optimise-mask", "dict.npz", "-o", "m.npz", "--kind", "coded-aperture", "--tile", "3"],
     "--tile does not apply to --kind coded-aperture"),
    (["optimise-mask", "dict.npz", "-o", "m.npz", "--aperture-tau", "0.3"], "--aperture-tau does not apply to --kind mask"),
    (["optimise-mask", "dict.npz", "-o", "m.npz", "--iterations", "-5"], "--iterations: must be an integer in [1, 10000]"),
    (["optimise-mask", "dict.npz", "-o", "m.npz", "--tau", "0"], "--tau: must be a number in [0.001, 1]"),
    (["render", "cards", "--size", "100000", "100000", "-o", "r.exr"], "--size: must be an integer in [1, 16384]"),
    (["render", "cards", "--views", "1000", "-o", "r.exr"], "--views: must be an integer in [1, 64]"),
    (["designs", "--views", "100000"], "--views: must be"),
    (["rig", "simulate", "cards", "--encoding", "gamma", "--gamma", "0", "-o", "rr"], "--gamma: must be a number in [0.1, 10]"),
    (["show-setup", "cards", "--window", "100000", "100000", "-o", "s.png"], "--window: must be"),
    (["evaluate", "lf.exr", "--border", "-5"], "--border: must be an integer >= 0"),
    # extreme floats the arithmetic downstream cannot carry: refused where they enter
    (["capture", *LF, "-o", "o", "--noise", "1e308"], "--noise: must be a number in [0, 1000"),
    (["evaluate", "lf.exr", "--noise", "1e308"], "--noise: must be a number in [0, 1000"),
    (["rig", "compare", "cards", "dict.npz", "--border", "-5"], "--border: must be"),
    (["evaluate", "lf.exr", "--scale", "0"], "--scale: must be a number in (0, 16]"),
    # settings checked against the data
    (["learn", "big.exr", "-o", "d.npz", "--patch", "41"], "41 px patches do not fit"),
    (["learn", "big.exr", "-o", "d.npz", "--sparsity", "100000", "--atoms", "50"], "sparsity 100000 exceeds"),
    (["reconstruct", "cap0", "dct", "--method", "atoms", "--patch", "13", "-o", "r.exr"], "patch 13 larger than"),
    (["reconstruct", "cap0", "dct", "--method", "atoms", "--patch", "5", "--stride", "6", "-o", "r.exr"],
     "stride 6 exceeds the patch size 5"),
    (["rig", "simulate", "cards", "--size", "1", "2", "3", "-o", "rr"], "--size takes N (square) or W H"),
    (["capture", *LF, "--physical", "cards", "-o", "o"], "not both"),
    (["capture", "lf.exr", "--design", "custom", "--mask", "zero_mask.npz", "-o", "o"], "lets no light through"),
    (["import", "views", "-o", "i.txt"], "must end in .exr"),
    (["import", "views", "--pattern", "v_{v:01000000000d}_{u}.png", "-o", "x.exr"], "1000000000 characters wide"),
    # requests beyond the memory available (pinned to 1 GiB): the estimate is in the message
    (["learn", "big.exr", "-o", "d.npz", "--patch", "40"], "needs about"),
    (["reconstruct", "cap0", "dct", "--method", "atoms", "--patch", "40", "-o", "r.exr"], "needs about"),
    (["render", "cards", "--views", "64", "-o", "r.exr"], "needs about"),
    (["render", "cards", "--size", "16384", "16384", "-o", "r.exr"], "2^31 limit"),
    (["designs", "--views", "64"], "needs about"),
    (["show-setup", "cards", "--window", "8192", "8192", "-o", "s.png"], "needs about"),
    # files that lie about themselves
    (["info", "neg_shape.exr"], "metadata shape must be 5 positive integers"),
    (["info", "more_views.exr"], "metadata says 9x9 views"),
    (["info", "far.exr"], "focus must be a positive number"),
    (["capture", "far.exr", "--design", "random", "-o", "o"], "focus must be a positive number"),
    (["learn", "nan.exr", "-o", "d.npz", "--patch", "3", "--atoms", "20"], "1 NaN/Inf values"),
    (["evaluate", "negative.exr"], "goes negative"),
    (["info", "cap_list"], "expected a JSON object, got list"),
    (["info", "cap_brace"], "corrupt JSON"),
    (["reconstruct", "cap_deep", "dict.npz", "-o", "r.exr"], "nested too deeply"),
    (["reconstruct", "cap_shots", "dict.npz", "-o", "r.exr"], "'shots' is 1000, the operator has 1"),
    (["info", "cap_lfshape"], "'lf_shape' [5, 5, 120000000, 12, 1] does not match"),
    (["reconstruct", "cap0", "d_junk.npz", "-o", "r.exr"], "not a dictionary file"),
    (["reconstruct", "cap0", "d_bytes.npz", "-o", "r.exr"], "not a dictionary file"),
    (["reconstruct", "cap0", "d_shape.npz", "-o", "r.exr"], "atoms have 7 rows"),
    (["rig", "check", "rig_deep"], "nested too deeply"),
    (["rig", "calibrate", "rig_inf", "-o", "c.npz"], "white_radiance: expected number"),
    (["rig", "check", "rig_dirpattern"], "is a folder; expected a file"),
    # options the request would ignore, and combinations that make no sense
    (["capture", "lf.exr", "--design", "mura", "--tau", "0.2", "-o", "o"], "has a fixed transmission"),
    (["capture", "lf.exr", "--design", "open", "--tile", "7", "-o", "o"], "has no tile to set"),
    (["capture", *LF, "--mask", "zero_mask.npz", "-o", "o"], "--mask goes with --design optimised or custom"),
    (["capture", *LF, "--spp", "16", "-o", "o"], "go with --physical"),
    (["render", "cards", "--all-frames", "--frame", "3", "-o", "r.exr"], "not both"),
    (["rig", "simulate", "cards", "--gamma", "3", "-o", "rr"], "--gamma is the exponent of --encoding gamma"),
    (["rig", "simulate", "cards", "--misalign", "1e9,0", "-o", "rr"], "--misalign: shifts must lie in"),
    (["rig", "capture", "rig0", "--ideal", "--calibration", "dict.npz", "-o", "c"], "give one of them"),
    (["render", "occluded", "--set", "leaves=100000000", "-o", "r.exr"], "leaves must lie in [0, 5000]"),
    (["render", "carousel", "--set", "seed=-1", "-o", "r.exr"], "seed must lie in"),
    (["render", "cards", "--focus", "1e30", "-o", "r.exr"], "--focus: must be"),
    (["learn", "big.exr", "-o", "d.npz", "--coreset", "500", "--random", "100"], "coreset (500) cannot be larger"),
    (["learn", "big.exr", "-o", "d.npz", "--views", "1"], "no angular dimension"),
    (["study", "nosuch", "--list"], "unknown study 'nosuch'"),
    (["study", "--force"], "go with a study name"),
    (["learn", "big.exr", "-o", "d.npz", "--atoms", "600", "--coreset", "500", "--random", "1000"],
     "600 atoms from 500 training patches"),
    (["rig", "capture", "rig0", "-o", "c", "--bogus"], "lfsim rig capture: error: unrecognized arguments"),
    (["capture", "lf.exr", "--design", "open", "--shear", "0.3", "-o", "o"], "no shear to set"),
    (["capture", *LF, "--tau", "1e-320", "-o", "o"], "--tau: must be a number in [0.001, 1]"),
    (["capture", *LF, "--photons", "1e20", "-o", "o"], "--photons: must be"),
    (["rig", "simulate", "cards", "--full-well", "1e300", "-o", "rr"], "--full-well: must be"),
    (["reconstruct", "cap0", "dict.npz", "--sparsity", "3", "-o", "r.exr"], "method 'sheared-capture' does not use it"),
    (["evaluate", "lf.exr", "--method", "no-angle", "--solver", "lasso"], "--solver sets the sparse coder"),
    (["reconstruct", "cap0", "dct", "--method", "atoms", "--lam", "0.5", "-o", "r.exr"], "--lam and --max-iter go with"),
    (["capture", *LF, "-o", "o", "--bogus"], "lfsim capture: error: unrecognized arguments: --bogus"),
    # found by the second hostile sweep
    (["reconstruct", "cap0", "dct", "--method", "atoms", "--solver", "fista", "--max-iter", "99999999999999999999",
      "-o", "r.exr"], "--max-iter: must be an integer in [1, 10000]"),
    (["capture", *LF, "--exposure", "5e-324", "-o", "o"], "--exposure: must be a number in [1e-12"),
    (["reconstruct", "cap0", "dct", "--method", "atoms", "--sparsity", "100000", "-o", "r.exr"],
     "is more than a patch carries"),
    (["import", "views", "--pattern", "lf_{v[0]}_{u}.png", "-o", "x.exr"], "must use plain"),
    (["capture", *LF, "--scale", "0.001", "-o", "o"], "at least 2 px a side"),
    (["reconstruct", "cap0", "dct", "--border", "99999", "-o", "r.exr"], "--border go(es) with --truth"),
    (["rig", "reconstruct", "rig0", "dict.npz", "--lam", "0.5", "-o", "r.exr"], "--lam goes with the L1 solvers"),
    (["rig", "simulate", "lf.exr", "--spp", "4", "-o", "rr"], "--spp goes with rendered scenes"),
    (["rig", "simulate", "lf.exr", "--size", "16384", "--preset", "ideal", "-o", "rr"], "raw px and 5x5 views needs about"),
    (["reconstruct", "cap0", "dct", "--scale", "0.5", "--linear", "-o", "r.exr"], "--scale, --linear go(es) with --truth"),
    # outputs that name an existing folder
    (["evaluate", "lf.exr", "--json", "adir"], "is a folder; the output must be a file"),
    (["learn", "big.exr", "-o", "adir"], "is a folder"),
    (["import", "views", "-o", "adir"], "is a folder"),
    (["reconstruct", "cap0", "dict.npz", "-o", "adir"], "is a folder"),
    (["optimise-mask", "dict.npz", "-o", "adir"], "is a folder"),
    (["designs", "--json", "adir"], "is a folder"),
]


@pytest.fixture
def little_memory(monkeypatch):
    monkeypatch.setattr("lfsim.errors.available_memory", lambda: ONE_GIB)


@pytest.mark.parametrize("argv,message", CASES, ids=[" ".join(a)[:80] for a, _ in CASES])
def test_refused_in_one_line_and_nothing_changed(ws, capsys, little_memory, argv, message):
    assert_refused(ws, capsys, argv, message)


def test_memory_estimates_name_the_request(little_memory):
    from lfsim.errors import LfsimError, check_memory

    check_memory(0.5 * ONE_GIB, "a small request")
    with pytest.raises(LfsimError, match=r"a big request needs about 2 GiB of memory, more than the 819 MiB"):
        check_memory(2 * ONE_GIB, "a big request")
    with pytest.raises(LfsimError, match="needs about"):
        check_memory(float("inf"), "an endless request")


def test_scale_resamples_exr_light_fields(ws):
    from lfsim.io import load_lightfield

    lf = load_lightfield("big.exr", scale=0.5)
    assert lf.shape == (5, 5, 20, 20, 1) and lf.geometry.source["resampled"] == 0.5
    assert load_lightfield("big.exr").shape == (5, 5, 40, 40, 1)


def test_an_unwritable_output_folder_is_refused_before_any_work(ws, capsys, monkeypatch):
    os.makedirs("ro")
    real = os.access
    monkeypatch.setattr("lfsim.output.os.access", lambda p, m: False if os.path.abspath(p).endswith("/ro")
                        else real(p, m))
    for argv in (["capture", *LF, "-o", "ro/c"], ["designs", "--json", "ro/d.json"],
                 ["learn", "big.exr", "-o", "ro/sub/d.npz"], ["study", "compression", "-o", "ro/s"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert one_line_error(err) and "ro: cannot write here" in err, err
    assert os.listdir("ro") == []


def test_a_full_disk_is_a_one_line_error_and_replaces_nothing(ws, capsys, monkeypatch):
    import OpenEXR

    def full(*a, **k):
        raise RuntimeError('Failed to write pixel data to image file "x"')

    monkeypatch.setattr(OpenEXR.File, "write", full)
    assert main(["capture", *LF, "-o", "c"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "c/shot_00.exr: could not be written (failed to write pixel data" in err, err
    assert not os.path.exists("c") and not [n for n in os.listdir(".") if n.startswith(".tmp-")]
    monkeypatch.undo()

    def enospc(f):
        raise OSError(errno.ENOSPC, "No space left on device")

    from lfsim.output import write_file

    (ws / "d.json").write_text("{}")
    with pytest.raises(Exception, match=r"could not be written \(No space left on device\); nothing was replaced"):
        write_file("d.json", enospc, fileobj=True, force=True, kind="json")
    assert (ws / "d.json").read_text() == "{}"


def test_a_corrupt_study_cell_is_computed_again(tmp_path):
    from lfsim.study.runner import _cached_cell

    p = tmp_path / "cell.json"
    assert _cached_cell(p) is None                       # absent
    p.write_text("")
    assert _cached_cell(p, log=lambda m: None) is None   # empty: a killed writer
    p.write_text("[1, 2]")
    assert _cached_cell(p, log=lambda m: None) is None   # not a row
    p.write_text('{"psnr": 30.0}')
    assert _cached_cell(p) == {"psnr": 30.0}


def test_every_number_in_a_rig_folder_is_finite():
    from lfsim.rig.schema import _TYPES

    assert _TYPES["number"](1.5) and not _TYPES["number"](float("inf")) and not _TYPES["number"](float("nan"))


def test_two_files_for_one_view_are_an_error_not_a_guess(ws, capsys):
    import shutil

    from PIL import Image

    os.makedirs("grid")
    for v in range(2):
        for u in range(2):
            Image.fromarray(np.full((4, 4, 3), 40 * (v + u), np.uint8)).save(f"grid/lf_{v}_{u}.png")
    shutil.copy("grid/lf_1_1.png", "grid/lf_1_1.PNG")
    assert main(["import", "grid", "-o", "g.exr"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "two files for view (1, 1)" in err, err
    assert main(["import", "grid", "--pattern", "lf_{v}_{u}.png", "-o", "g.exr"]) == 0


def test_a_bad_pass_size_in_the_environment_is_refused(monkeypatch):
    from lfsim.errors import LfsimError
    from lfsim.render import core

    monkeypatch.setenv("LFSIM_PASS_SAMPLES", "abc")
    with pytest.raises(LfsimError, match="LFSIM_PASS_SAMPLES must be an integer"):
        core._passes(64, 100, None)


@pytest.mark.parametrize("faint", [1e-40, 1e-7])
def test_mask_pixels_fainter_than_measurable_are_refused(faint):
    """A tile value between 0 and 1e-6 is named as such (it used to surface as Inf downstream)."""
    from lfsim.optics.patterns import user_tile

    t = np.full((5, 5), 0.5)
    t[0, 0] = faint
    with pytest.raises(LfsimError, match="between 0 and 1e-06"):
        user_tile(t)
    t[0, 0] = 0.0
    assert user_tile(t)[0, 0] == 0.0


def test_ctrl_c_while_the_command_line_is_built_is_one_line(monkeypatch, capsys):
    """An interrupt while a command's modules load (inside the parser's construction) ends like
    one during the work: one line, status 130."""
    import lfsim.cli as cli

    def interrupted(argv):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["reconstruct", "cap0", "dct", "-o", "r.exr"]) == 130
    assert capsys.readouterr().err == "lfsim reconstruct cap0: interrupted\n"


def test_tampered_headers_are_named(ws, capsys):
    """A dictionary header without patch_shape, a mask meta nested beyond the parser's depth and
    a rig folder claiming 10^15 views: each one line."""
    import json

    z = dict(np.load("dict.npz"))
    h = json.loads(str(z["header"]))
    del h["patch_shape"]
    z["header"] = np.array(json.dumps(h))
    np.savez("d_nops.npz", **z)
    assert main(["reconstruct", "cap0", "d_nops.npz", "--method", "atoms", "-o", "r.exr"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "patch_shape must be four positive integers" in err
    np.savez("m_deep.npz", tile=np.full((3, 3), 0.5, "f4"), meta=np.array("[" * 100000 + "]" * 100000))
    assert main(["capture", "lf.exr", "--design", "custom", "--mask", "m_deep.npz", "-o", "c1"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "nested too deeply" in err
    d = json.load(open("rig0/rig.json"))
    d["views"] = 10 ** 15
    json.dump(d, open("rig0/rig.json", "w"))
    assert main(["rig", "check", "rig0"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "above the maximum 64" in err


def test_an_exr_whose_metadata_claims_a_huge_size_is_refused_before_allocating(ws, capsys):
    import json

    import OpenEXR

    f = OpenEXR.File("lf.exr", separate_channels=True)
    h = f.header()
    ch = {k: np.array(v.pixels) for k, v in f.channels().items()}
    m = json.loads(h["lfsim"])
    m["shape"] = m["shape"][:2] + [99999, 99999] + m["shape"][4:]
    h["lfsim"] = json.dumps(m)
    OpenEXR.File(h, ch).write("liar.exr")
    assert main(["info", "liar.exr"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "metadata says 99999x99999 px views" in err
