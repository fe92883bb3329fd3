"""Cases from a fifth pass over hostile input: EXR files whose metadata or data are damaged,
captures whose images or design contradict what they must be."""

import json
import os

import numpy as np
import pytest

from lfsim.cli import main
from lfsim.errors import LfsimError
from lfsim.io import Capture, read_image, read_lightfield
from .conftest import assert_refused, one_line_error


def _rewrite_exr(src, dst, meta=None, scale=None):
    """``src`` written again as ``dst``, with its ``lfsim`` attribute replaced by ``meta`` (a
    string) or its pixels multiplied by ``scale``."""
    import OpenEXR

    f = OpenEXR.File(str(src), separate_channels=True)
    ch = {k: np.ascontiguousarray(np.asarray(v.pixels)) for k, v in f.channels().items()}
    if scale is not None:
        ch = {k: (v.astype(np.float64) * scale).astype(np.float32) for k, v in ch.items()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage,
              "lfsim": f.header()["lfsim"] if meta is None else meta}
    OpenEXR.File(header, ch).write(str(dst))


def _manifest(folder, **entries):
    path = os.path.join(folder, "capture.json")
    with open(path) as f:
        meta = json.load(f)
    meta.update(entries)
    with open(path, "w") as f:
        json.dump(meta, f)


# -- the 'lfsim' attribute is JSON, but not an object ----------------------------------
@pytest.mark.parametrize("text,kind", [("[1, 2]", "list"), ('"str"', "string"), ("5", "number"), ("null", "null")])
def test_metadata_that_is_not_a_json_object_is_refused_by_every_reader(ws, capsys, text, kind):
    _rewrite_exr("lf.exr", "badmeta.exr", meta=text)
    said = f"badmeta.exr: corrupt 'lfsim' metadata attribute (a JSON {kind}, not an object)"
    assert_refused(ws, capsys, ["info", "badmeta.exr"], said)
    assert_refused(ws, capsys, ["capture", "badmeta.exr", "-o", "c", "--design", "random"], said)
    for read in (read_lightfield, read_image):
        with pytest.raises(LfsimError, match=r"\(a JSON " + kind):
            read(str(ws / "badmeta.exr"))


def test_a_shot_image_whose_metadata_is_not_an_object_is_refused(ws, capsys):
    _rewrite_exr("cap0/shot_00.exr", "cap0/shot_00.exr", meta="[]")
    assert_refused(ws, capsys, ["info", "cap0"], "cap0/shot_00.exr: corrupt 'lfsim' metadata attribute (a JSON list")


# -- a truncated or damaged EXR: one line, nothing from the library --------------------
def _assert_one_line(capfd, argv, message):
    rc = main(argv)
    out, err = capfd.readouterr()
    assert rc == 2 and out == "", (out, err)
    assert one_line_error(err) and message in err and "part index" not in err, err


@pytest.mark.parametrize("damage", ["truncated", "zeroed"])
def test_a_damaged_exr_gives_one_line_and_nothing_on_stdout(ws, capfd, damage):
    raw = (ws / "big.exr").read_bytes()
    bad = raw[: len(raw) // 2] if damage == "truncated" else raw[:-600] + bytes(300) + raw[-300:]
    (ws / "t.exr").write_bytes(bad)
    said = "t.exr: not a readable OpenEXR file (truncated or damaged: "
    _assert_one_line(capfd, ["info", "t.exr"], said)
    _assert_one_line(capfd, ["capture", "t.exr", "-o", "c", "--design", "random"], said)
    assert not (ws / "c").exists()
    os.write(1, b"fd 1 is back\n")  # the descriptors the library wrote to are restored
    assert capfd.readouterr().out == "fd 1 is back\n"


def test_a_truncated_shot_image_gives_one_line(ws, capfd):
    raw = (ws / "cap0" / "shot_00.exr").read_bytes()
    (ws / "cap0" / "shot_00.exr").write_bytes(raw[: len(raw) - 100])
    _assert_one_line(capfd, ["info", "cap0"], "cap0/shot_00.exr: not a readable OpenEXR file (truncated or damaged: ")


def test_a_file_that_is_no_exr_keeps_its_reason(ws, capfd):
    (ws / "junk.exr").write_bytes(b"not an exr at all")
    _assert_one_line(capfd, ["info", "junk.exr"], "junk.exr: not a readable OpenEXR file (Unable to open")


# -- sensor images beyond the light fields' bound --------------------------------------
def test_sensor_images_near_the_float32_limit_are_refused(ws, capsys):
    _rewrite_exr("cap0/shot_00.exr", "cap0/shot_00.exr", scale=1e38)
    said = "cap0: implausibly large sensor values (max "
    assert_refused(ws, capsys, ["info", "cap0"], said)
    assert_refused(ws, capsys, ["reconstruct", "cap0", "dict.npz", "-o", "r.exr", "--method", "lmmse"], said)


def test_raw_counts_of_a_real_rig_are_not_refused(ws):
    _rewrite_exr("cap0/shot_00.exr", "cap0/shot_00.exr", scale=1e6)
    cap = Capture.load("cap0")
    assert 1e5 < cap.images.max() < 1e6
    with pytest.raises(LfsimError, match="capture: implausibly large sensor values"):
        Capture(cap.images * 1e10, cap.operator, cap.meta)


# -- a design that does not produce the stored operator --------------------------------
@pytest.mark.parametrize("design,label", [({"kind": "lenslet"}, "lenslet"), ("open", "open"),
                                          ({"kind": "mask", "pattern": "random", "tile": 11, "seed": 1}, "random"),
                                          ({"kind": "mask", "pattern": "random", "tile": 11, "shots": 2}, "random x2")])
def test_a_design_that_does_not_produce_the_operator_is_refused(ws, capsys, design, label):
    _manifest("cap0", design=design)
    said = f"cap0/capture.json: its design ({label}"
    assert_refused(ws, capsys, ["info", "cap0"], said)
    assert_refused(ws, capsys, ["reconstruct", "cap0", "dict.npz", "-o", "r.exr", "--method", "lmmse"],
                   "does not produce the stored operator (random, 1 shot(s))")


def test_a_design_of_more_shots_than_a_camera_takes_is_refused_unbuilt(ws, capsys):
    """2^40 shots: refused by the shot bound (lfsim.optics.pixelwise.MAX_SHOTS) before anything is built."""
    _manifest("cap0", design={"kind": "mask", "pattern": "random", "shots": 2 ** 40})
    for argv in (["info", "cap0"], ["reconstruct", "cap0", "dict.npz", "-o", "r.exr", "--method", "lmmse"]):
        assert_refused(ws, capsys, argv, "cap0/capture.json: its design does not build: design mask: 1099511627776 "
                                         "shots, more than the 64")


def test_a_design_that_does_not_build_for_the_operator_is_refused(ws, capsys):
    _manifest("cap0", design={"kind": "coded-aperture", "codes": [[[0.5] * 3] * 3]})
    assert_refused(ws, capsys, ["info", "cap0"], "cap0/capture.json: its design (coded-aperture) does not build for "
                                                 "the operator's 5x5x12x12 light field: coded-aperture: codes are "
                                                 "(3, 3) but the light field has 5x5 views")


@pytest.mark.parametrize("name,kw", [("random", {"shots": 2}), ("mura", {"shear": 0.3}), ("coded-aperture", {}),
                                     ("lenslet", {}), ("dual-layer", {}), ("ideal-per-view", {"shots": 3})])
def test_captures_lfsim_writes_still_load(tmp_path, name, kw):
    from lfsim.capture import simulate_capture
    from lfsim.lightfield import LightField
    from lfsim.optics import get_design
    from lfsim.sensor import IDEAL

    lf = LightField(np.random.default_rng(0).uniform(0.1, 0.9, (5, 5, 10, 10, 1)).astype(np.float32))
    simulate_capture(lf, get_design(name, **kw), IDEAL).save(str(tmp_path / "c"))
    assert Capture.load(str(tmp_path / "c")).operator.weights.shape[0] == kw.get("shots", 1)


def test_a_custom_mask_capture_still_loads(ws, capsys):
    np.savez("m.npz", tile=np.random.default_rng(3).uniform(0.05, 0.95, (7, 7)).astype(np.float32))
    assert main(["capture", "lf.exr", "--design", "custom", "--mask", "m.npz", "-o", "c"]) == 0
    assert main(["info", "c"]) == 0 and "design" in capsys.readouterr().out


def test_huge_operators_are_not_rebuilt(ws, capsys, monkeypatch):
    """An operator beyond MAX_DESIGN_CHECK weights is not rebuilt (the documented limit); a rig
    capture's operator is held to its design by the calibration's rule (test_sweep_six)."""
    _manifest("cap0", design={"kind": "lenslet"})
    monkeypatch.setattr("lfsim.io.capture.MAX_DESIGN_CHECK", 5 * 5 * 12 * 12 - 1)
    assert Capture.load("cap0").meta["design"] == {"kind": "lenslet"}


def test_a_catalogue_name_is_held_with_the_operators_shots(ws, capsys):
    from lfsim.optics import get_design

    lf = read_lightfield("lf.exr")
    op = get_design("mura", shots=2).build(lf.shape)
    Capture(op.forward(lf.data), op, {"design": "mura"}).save("m2")
    assert Capture.load("m2").operator.weights.shape[0] == 2
    _manifest("m2", design="lenslet")
    assert_refused(ws, capsys, ["info", "m2"], "m2/capture.json: its design (lenslet) does not produce the stored "
                                               "operator (mura x2, 2 shot(s))")
