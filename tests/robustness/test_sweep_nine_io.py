"""Cases from a ninth pass over hostile input, on the readers and the output rule: image sizes
read from the headers before any pixel is decoded, damaged or huge stamps, two complete view
sets in one folder, clipping that noise causes, files and folders named for what they are, an
npz's kind checked before the work, and one field-of-view range."""

import json
import os
import shutil
import time

import numpy as np
import pytest

from lfsim.cli import main
from lfsim.io import Capture, import_lightfield

from .conftest import assert_refused, one_line_error, snapshot


def _png(path, shape, value=0):
    from PIL import Image

    Image.fromarray(np.full(shape, value, np.uint8)).save(path)


@pytest.fixture
def exr_reads(monkeypatch):
    """Every OpenEXR.File call lfsim makes: True for a header-only read, False for one decoding pixels."""
    import OpenEXR

    real, calls = OpenEXR.File, []

    def spy(*args, **kw):
        if args and isinstance(args[0], str):
            calls.append(bool(kw.get("header_only", False)))
        return real(*args, **kw)

    monkeypatch.setattr(OpenEXR, "File", spy)
    return calls


def _big_exr(path, side=3000):
    import OpenEXR

    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"Y": np.zeros((side, side), np.float32)}).write(str(path))


# -- 4. every image's size from its header, before any pixel is decoded -------------------------

def test_an_import_checks_every_views_header_before_decoding_any(tmp_path, capsys, monkeypatch):
    """View 0 an 8x8 PNG, view 1 a large one of zeros: the memory estimate read view 0's header only,
    so every view was decoded (5.6 GB for 9000x9000) before the shapes were compared."""
    import lfsim.io.importers as imp

    d = tmp_path / "views"
    d.mkdir()
    for k in range(4):
        _png(d / f"input_Cam{k:03d}.png", (3000, 3000, 3) if k == 1 else (8, 8, 3))
    decoded = []
    real = imp.read_png
    monkeypatch.setattr(imp, "read_png", lambda p, **kw: decoded.append(p) or real(p, **kw))
    assert_refused(tmp_path, capsys, ["import", str(d), "-o", str(tmp_path / "o.exr")],
                   "view input_Cam001.png is (3000, 3000, 3), others are (8, 8, 3)")
    assert decoded == []


def test_a_capture_shot_of_the_wrong_size_is_refused_from_its_header(base, tmp_path, exr_reads):
    from lfsim.errors import LfsimError

    c = tmp_path / "c"
    shutil.copytree(base / "cap0", c)
    _big_exr(c / "shot_00.exr")
    del exr_reads[:]
    with pytest.raises(LfsimError, match=r"shot_00.exr: a shot image of shape \(3000, 3000\).*operator's sensor is 12x12"):
        Capture.load(str(c))
    assert exr_reads and all(exr_reads), "pixels decoded before the size check"


def test_a_light_field_whose_channels_are_not_its_stated_size_is_refused_from_its_header(base, tmp_path, exr_reads):
    import OpenEXR

    from lfsim.errors import LfsimError
    from lfsim.io import read_lightfield

    h = OpenEXR.File(str(base / "lf.exr"), separate_channels=True, header_only=True).header()
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, "lfsim": h["lfsim"]},
                 {f"v{v}u{u}.Y": np.zeros((2000, 2000), np.float32) for v in range(5) for u in range(5)}
                 ).write(str(tmp_path / "liar.exr"))
    del exr_reads[:]
    with pytest.raises(LfsimError, match="metadata says 12x12 px views, the file's channels are 2000x2000 px"):
        read_lightfield(str(tmp_path / "liar.exr"))
    assert exr_reads and all(exr_reads)


def test_a_right_sized_capture_still_loads(base):
    cap = Capture.load(str(base / "cap0"))
    assert cap.images.shape[1:3] == cap.operator.oshape[1:]


# -- 3 and 5. a damaged or huge stamp: not lfsim's folder ----------------------------------------

@pytest.mark.parametrize("stamp, said", [
    (b"written by lfsim; manifest capture.json\n\xff\n", "is not UTF-8 text"),
    (b"written by lfsim; manifest capture.json\n" + b"file x\n" * 1_000_000, "is larger than the 4 MiB"),
])
def test_a_damaged_or_huge_stamp_makes_the_folder_not_lfsims(base, tmp_path, capsys, stamp, said):
    c = tmp_path / "c"
    shutil.copytree(base / "cap0", c)
    (c / ".lfsim-folder").write_bytes(stamp)
    t0 = time.perf_counter()
    assert_refused(tmp_path, capsys, ["capture", str(base / "lf.exr"), "--design", "mura", "-o", str(c), "--force"],
                   f".lfsim-folder {said}")
    assert time.perf_counter() - t0 < 10


def test_the_stamp_bound_lies_far_above_what_lfsim_writes(base):
    from lfsim.output import MAX_STAMP, _recorded

    for folder in ("cap0", "rig0"):
        assert os.path.getsize(base / folder / ".lfsim-folder") < MAX_STAMP / 100
        assert _recorded(str(base / folder))


def test_a_large_stamp_below_the_bound_is_judged_quickly(base, tmp_path):
    from lfsim.output import MAX_STAMP, _foreign

    c = tmp_path / "c"
    shutil.copytree(base / "cap0", c)
    with open(c / ".lfsim-folder", "a") as f:
        f.write("".join(f"file gone_{i}\n" for i in range(200_000)))
    assert os.path.getsize(c / ".lfsim-folder") < MAX_STAMP
    t0 = time.perf_counter()
    for _ in range(5):
        assert _foreign(str(c)) == []
    assert time.perf_counter() - t0 < 5


# -- 12. two complete view sets; hidden files are no views -------------------------------------

@pytest.mark.parametrize("names, grids", [(("left_{v}_{u}.png", "right_{v}_{u}.png"), (3, 3)),
                                          (("img_{v}_{u}.png", "img_{v}_{u}.tif"), (3, 3)),
                                          (("img_{v}_{u}.png", "view_{v}_{u}.png"), (3, 5))])
def test_two_complete_view_sets_are_an_error_naming_both(tmp_path, capsys, names, grids):
    """Two complete sets -- of one size (picked alphabetically) or of two (the larger taken) --
    are the user's to choose between."""
    d = tmp_path / "views"
    d.mkdir()
    for n, g in zip(names, grids):
        for v in range(g):
            for u in range(g):
                _png(d / n.format(v=v, u=u), (4, 4, 3), 10 * v + u)
    assert_refused(tmp_path, capsys, ["import", str(d), "-o", str(tmp_path / "o.exr")],
                   f"2 sets of views ({names[0]} ({grids[0] ** 2}), {names[1]} ({grids[1] ** 2})); give --pattern")
    lf = import_lightfield(str(d), pattern=names[1])
    assert lf.shape[:2] == (grids[1], grids[1])


def test_macos_appledouble_files_are_not_views(tmp_path):
    d = tmp_path / "views"
    d.mkdir()
    for v in range(3):
        for u in range(3):
            _png(d / f"img_{v}_{u}.png", (4, 4, 3), 10 * v + u)
            (d / f"._img_{v}_{u}.png").write_bytes(b"\x00\x05\x16\x07AppleDouble junk")
    lf = import_lightfield(str(d), srgb=False)
    assert lf.shape[:2] == (3, 3)
    assert np.allclose(lf.data[2, 1, 0, 0], 21 / 255)


# -- 11. clipping that noise causes is counted -------------------------------------------------

@pytest.mark.parametrize("extra", [["--noise", "1"], ["--photons", "1"]])
def test_the_saturation_report_counts_what_noise_clipped(base, tmp_path, capsys, extra):
    out = tmp_path / "k"
    assert main(["capture", str(base / "lf.exr"), "--design", "random", "-o", str(out), *extra]) == 0
    cap = Capture.load(str(out))
    white = cap.images * cap.meta["sensor"]["exposure"] >= 1.0
    assert white.mean() > 0.01
    assert cap.meta["saturated_fraction"] == pytest.approx(float(white.mean()))
    assert f"saturated {100 * white.mean():.2f} %" in capsys.readouterr().out


def test_the_sensor_counts_clipping_at_both_ends():
    from lfsim.sensor import SensorModel

    clean = np.full((2, 50, 50, 1), 0.5, np.float32)
    img, clipped = SensorModel(read_noise=1.0).record(clean, np.random.default_rng(0))
    assert clipped["saturated_fraction"] == pytest.approx(float((img >= 1).mean()))
    assert clipped["clipped_black_fraction"] == pytest.approx(float((img <= 0).mean()))
    assert 0.2 < clipped["saturated_fraction"] < 0.4 and 0.2 < clipped["clipped_black_fraction"] < 0.4
    _, none = SensorModel().record(clean, np.random.default_rng(0))
    assert none == {"saturated_fraction": 0.0, "clipped_black_fraction": 0.0}


# -- 18b. a file or folder named for what it is ------------------------------------------------

@pytest.mark.parametrize("name, said", [("cap0/capture.json", "a JSON file, the manifest of the capture folder cap0"),
                                        ("rig0/rig.json", "a JSON file, the manifest of the rig folder rig0"),
                                        ("other.json", "other.json: a JSON file, not an OpenEXR file")])
def test_info_on_a_json_file_says_it_is_json(ws, capsys, name, said):
    (ws / "other.json").write_text(json.dumps({"a": 1}))
    assert_refused(ws, capsys, ["info", name], said)


@pytest.mark.parametrize("argv", [["reconstruct", "cap0", "dct", "-o", "r.exr", "--truth", "cap0"],
                                  ["learn", "lf.exr", "-o", "d2.npz", "--holdout", "cap0"]])
def test_a_capture_folder_given_as_a_light_field_is_named_as_one(ws, capsys, argv):
    argv = [str(ws / "dict.npz") if a == "dct" else a for a in argv]
    assert_refused(ws, capsys, argv, "cap0: is an lfsim capture folder (it holds capture.json), not a light field")


# -- M1. an npz's kind checked before the work, with or without --force ------------------------

@pytest.mark.parametrize("argv, theirs, ours", [
    (["learn", "lf.exr", "-o", "other.npz", "--atoms", "20", "--patch", "3"], "mask", "dictionary"),
    (["optimise-mask", "dict.npz", "-o", "other.npz", "--iterations", "1"], "calibration", "mask"),
])
def test_an_npz_of_another_kind_is_refused_before_the_work(ws, capsys, argv, theirs, ours):
    members = {"meta": np.array("{}"), **({"tile": np.ones((5, 5), np.float32)} if theirs == "mask"
                                          else {"w__open": np.ones((2, 2), np.float32)})}
    np.savez(ws / "other.npz", **members)
    before = snapshot(ws)
    assert main(argv + ["--force"]) == 2
    out, err = capsys.readouterr()
    assert one_line_error(err) and f"holds an lfsim {theirs} file, not a {ours}" in err, err
    assert out == "", "the work started before the output was checked"
    assert snapshot(ws) == before


# -- M2. one field-of-view range ---------------------------------------------------------------

def test_the_fov_parser_states_the_renderers_range(tmp_path, capsys):
    assert_refused(tmp_path, capsys, ["render", "cards", "-o", str(tmp_path / "r.exr"), "--fov", "179.9"],
                   "--fov: must be a number in (0, 179)")
