"""Bad hardware folders get precise one-line errors, and nothing is ever overwritten."""

import hashlib
import json
import os
import re
import shutil

import numpy as np
import pytest
from PIL import Image

from lfsim.errors import LfsimError
from lfsim.lightfield import LightField
from lfsim.rig import FolderRig, Prototype, SimulatedRig

PROTO = Prototype.typical()


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    rng = np.random.default_rng(5)
    lf = LightField(rng.uniform(0.1, 0.9, (5, 5, 12, 12, 1)).astype(np.float32))
    folder = str(tmp_path_factory.mktemp("rigs") / "good")
    SimulatedRig("random", PROTO, size=(12, 12)).write_folder(folder, captures={"s": lf}, training={"t": lf})
    return folder


@pytest.fixture
def copy(good, tmp_path):
    dst = str(tmp_path / "rig")
    shutil.copytree(good, dst)
    return dst


def _spec(folder):
    with open(os.path.join(folder, "rig.json")) as f:
        return json.load(f)


def _write_spec(folder, spec):
    with open(os.path.join(folder, "rig.json"), "w") as f:
        json.dump(spec, f)


def _digest(folder):
    h = hashlib.sha1()
    for root, _, files in sorted(os.walk(folder)):
        for fn in sorted(files):
            with open(os.path.join(root, fn), "rb") as f:
                h.update(fn.encode() + f.read())
    return h.hexdigest()


def _everything(folder):
    rig = FolderRig(folder)
    rig.calibrate()
    rig.capture(scene="s")
    rig.training_lightfields()
    return rig


def test_good_folder_reads_and_is_not_modified(good):
    before = _digest(good)
    _everything(good)
    assert _digest(good) == before


def test_missing_calibration_scans_are_listed(copy):
    spec = _spec(copy)
    spec["calibration"]["scans"]["mask_00"] = spec["calibration"]["scans"]["mask_00"][3:]
    _write_spec(copy, spec)
    with pytest.raises(LfsimError, match=r"calibration scans of pattern 'mask_00': 3 of 25 pinhole scans missing"):
        FolderRig(copy).calibrate()


def test_missing_scan_file(copy):
    os.remove(os.path.join(copy, "calibration", "open", "pin_2_3.png"))
    with pytest.raises(LfsimError, match=r"1 file\(s\) named in rig.json do not exist \(first: calibration/open/pin_2_3.png\)"):
        FolderRig(copy)


def test_missing_scan_set_for_a_captured_pattern(copy):
    spec = _spec(copy)
    del spec["calibration"]["scans"]["mask_00"]
    _write_spec(copy, spec)
    with pytest.raises(LfsimError, match=r"shows pattern 'mask_00', which has no calibration scans"):
        FolderRig(copy)


def test_missing_flat_field_for_training(copy):
    spec = _spec(copy)
    del spec["calibration"]["scans"]["open"]
    _write_spec(copy, spec)
    with pytest.raises(LfsimError, match=r"training scans need the plain-pinhole flat field"):
        FolderRig(copy)


def test_wrong_image_size(copy):
    path = os.path.join(copy, "captures", "s", "shot_00.png")
    a = np.asarray(Image.open(path))
    Image.fromarray(np.ascontiguousarray(a[:40])).save(path)
    with pytest.raises(LfsimError, match=r"shot_00.png: a sensor frame of shape \(40, 48\) \(48x40 px\), where rig.json's sensor is 48x48 px"):
        FolderRig(copy).capture(scene="s")


def test_wrong_bit_depth(copy):
    path = os.path.join(copy, "calibration", "mask_00", "pin_0_0.png")
    a = np.asarray(Image.open(path)).astype(np.float64)
    Image.fromarray((a / 16).astype(np.uint8)).save(path)
    with pytest.raises(LfsimError, match=r"pin_0_0.png: 8-bit image, rig.json says 16-bit files"):
        FolderRig(copy).calibrate()


def test_values_beyond_the_white_level(copy):
    path = os.path.join(copy, "captures", "s", "shot_00.png")
    a = np.asarray(Image.open(path)).astype(np.uint16)
    Image.fromarray((a * 16).astype(np.uint16)).save(path)   # 16-bit full range, not 12-bit
    with pytest.raises(LfsimError, match=r"exceed the white level 4095"):
        FolderRig(copy).capture(scene="s")


def test_saturated_calibration_frames_are_counted(tmp_path):
    folder = str(tmp_path / "sat")
    SimulatedRig("random", PROTO, size=(12, 12), calibration_exposure=3.0).write_folder(folder)
    with pytest.raises(LfsimError, match=r"calibration scans of pattern '\w+': 25 of 25 frames saturated .* with \d+ pixels"):
        FolderRig(folder).calibrate()


def test_a_few_saturated_frames(copy):
    spec = _spec(copy)
    frames = spec["calibration"]["scans"]["mask_00"]
    for f in frames[:2]:
        path = os.path.join(copy, f["file"])
        a = np.asarray(Image.open(path)).astype(np.uint16)
        a[:5] = 4095
        Image.fromarray(a).save(path)
    with pytest.raises(LfsimError, match=r"2 of 25 frames saturated"):
        FolderRig(copy).calibrate()


def test_mask_pattern_not_matching_the_scans(copy):
    path = os.path.join(copy, "masks", "mask_00.png")
    a = np.asarray(Image.open(path))
    rng = np.random.default_rng(9)
    Image.fromarray(rng.permutation(a.ravel()).reshape(a.shape).astype(np.uint16)).save(path)
    with pytest.raises(LfsimError, match=r"calibration scans of pattern 'mask_00' do not match the displayed pattern "
                                         r"masks/mask_00.png \(correlation -?0\.\d\d"):
        FolderRig(copy).calibrate()


def test_mask_pattern_of_the_wrong_size(copy):
    path = os.path.join(copy, "masks", "mask_00.png")
    a = np.asarray(Image.open(path))
    Image.fromarray(np.ascontiguousarray(a[:, :-3])).save(path)
    with pytest.raises(LfsimError, match=r"pattern 'mask_00' \(.*mask_00.png\) is \d+x\d+ macropixels, rig.json mask.size"):
        FolderRig(copy).calibrate()


def test_mask_origin_off_by_one_macropixel(copy):
    spec = _spec(copy)
    good_origin = list(spec["mask"]["origin"])
    spec["mask"]["origin"][1] += 1
    _write_spec(copy, spec)
    with pytest.raises(LfsimError, match=r"do not match the displayed pattern.*with mask.origin "
                                         + re.escape(str(good_origin)) + " they match"):
        FolderRig(copy).calibrate()


def test_dark_frame_brighter_than_signal(copy):
    spec = _spec(copy)
    frame = spec["captures"]["s"]["shots"][0]
    dark = spec["darks"][frame["dark"]]
    bright = np.asarray(Image.open(os.path.join(copy, frame["file"]))).astype(np.uint16)
    for f in dark["files"]:
        Image.fromarray(np.minimum(bright.astype(np.int64) + 200, 4095).astype(np.uint16)).save(os.path.join(copy, f))
    with pytest.raises(LfsimError, match=r"dark set '\w+' \(mean \d+\.\d DN\) is brighter than the signal of .*shot_00.png"):
        FolderRig(copy).capture(scene="s")


def test_schema_errors_name_the_place(copy):
    spec = _spec(copy)
    del spec["sensor"]["white_level"]
    _write_spec(copy, spec)
    with pytest.raises(LfsimError, match=r"rig.json: sensor: missing required key 'white_level'"):
        FolderRig(copy)
    spec["sensor"]["white_level"] = "4095"
    _write_spec(copy, spec)
    with pytest.raises(LfsimError, match=r"sensor.white_level: expected number"):
        FolderRig(copy)
    spec["sensor"]["white_level"] = 4095
    spec["calibration"]["scans"]["mask_00"][4]["offset"] = [1]
    _write_spec(copy, spec)
    with pytest.raises(LfsimError, match=r"calibration.scans.mask_00\[4\].offset: needs at least 2 item"):
        FolderRig(copy)


def test_not_a_rig_folder(tmp_path):
    with pytest.raises(LfsimError, match="no such rig folder"):
        FolderRig(str(tmp_path / "nope"))
    with pytest.raises(LfsimError, match=r"not a rig folder \(no rig.json\)"):
        FolderRig(str(tmp_path))
    (tmp_path / "rig.json").write_text("{oops")
    with pytest.raises(LfsimError, match="corrupt JSON"):
        FolderRig(str(tmp_path))


def test_simulate_refuses_a_non_empty_folder(good):
    before = _digest(good)
    with pytest.raises(LfsimError, match="exists; not replacing it"):
        SimulatedRig("random", PROTO, size=(12, 12)).write_folder(good)
    assert _digest(good) == before


def test_cli_never_overwrites(good, tmp_path):
    from lfsim.cli import main

    out = tmp_path / "cal.npz"
    assert main(["rig", "calibrate", good, "-o", str(out)]) == 0
    stamp = out.read_bytes()
    assert main(["rig", "calibrate", good, "-o", str(out)]) == 2
    assert out.read_bytes() == stamp
    assert main(["rig", "calibrate", good, "-o", str(out), "--force"]) == 0
    assert main(["rig", "simulate", "whatever", "-o", good]) == 2
    assert main(["rig", "check", good]) == 0
    assert main(["rig", "training", good, "-o", str(tmp_path / "train")]) == 0
    assert (tmp_path / "train" / "t.exr").exists()


def test_frames_may_be_tiff_or_exr(copy):
    from lfsim.io.exr import write_image

    spec = _spec(copy)
    ref = FolderRig(copy).capture(scene="s").images
    cal_ref = FolderRig(copy).calibrate().weights["mask_00"]
    for i, f in enumerate(spec["calibration"]["scans"]["mask_00"]):
        a = np.asarray(Image.open(os.path.join(copy, f["file"])))
        if i % 2:
            f["file"] = f["file"].replace(".png", ".tif")
            Image.fromarray(a).save(os.path.join(copy, f["file"]))
        else:
            f["file"] = f["file"].replace(".png", ".exr")
            write_image(os.path.join(copy, f["file"]), a.astype(np.float32))
    shot = spec["captures"]["s"]["shots"][0]
    a = np.asarray(Image.open(os.path.join(copy, shot["file"])))
    shot["file"] = "captures/s/shot_00.tif"
    Image.fromarray(a).save(os.path.join(copy, shot["file"]))
    _write_spec(copy, spec)
    rig = FolderRig(copy)
    np.testing.assert_array_equal(rig.capture(scene="s").images, ref)
    np.testing.assert_array_equal(rig.calibrate().weights["mask_00"], cal_ref)


def test_sixteen_bit_colour_png_is_refused(tmp_path):
    import struct
    import zlib

    from lfsim.rig.frames import read_frame_file

    raw = b"".join(b"\x00" + b"\x00" * (2 * 3 * 4) for _ in range(4))
    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)
    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 4, 4, 16, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))
    p = tmp_path / "c16.png"
    p.write_bytes(png)
    with pytest.raises(LfsimError, match="16-bit colour PNG cannot be read without loss"):
        read_frame_file(str(p))


def test_cli_capture_export_loads_as_a_capture(good, tmp_path):
    from lfsim.cli import main
    from lfsim.io import Capture

    out = tmp_path / "cap"
    assert main(["rig", "capture", good, "-o", str(out)]) == 0
    cap = Capture.load(str(out))
    ref = FolderRig(good).capture(scene="s")
    np.testing.assert_allclose(cap.images, ref.images)
    np.testing.assert_array_equal(cap.operator.weights, ref.operator.weights)
    assert cap.meta["forward_model"] == "calibrated"
    assert main(["rig", "capture", good, "-o", str(out)]) == 2


def test_cli_reconstruct_a_recorded_capture(good, tmp_path, capsys):
    pytest.importorskip("lfsim.solve")
    from lfsim.atoms import Dictionary
    from lfsim.atoms.bases import dct4
    from lfsim.cli import main
    from lfsim.io import read_lightfield

    ps = (3, 3, 5, 5)
    Dictionary(dct4(ps), ps, {"kind": "dct"}).save(str(tmp_path / "dct.npz"))
    out = tmp_path / "rec.exr"
    args = ["rig", "reconstruct", good, str(tmp_path / "dct.npz"), "-o", str(out), "--sparsity", "4", "--stride", "3"]
    assert main(args) == 0
    lf = read_lightfield(str(out))
    assert lf.shape == (5, 5, 12, 12, 1)
    assert "against the recorded ground truth" in capsys.readouterr().out
    assert main(args) == 2


def test_exposure_and_gain_scale_the_decoded_signal(copy):
    ref = FolderRig(copy).capture(scene="s").images
    spec = _spec(copy)
    shot = spec["captures"]["s"]["shots"][0]
    del shot["dark"]                     # the dark set was taken at the original settings
    shot["gain"] = 2.0
    shot["exposure"] *= 0.5
    _write_spec(copy, spec)
    got = FolderRig(copy).capture(scene="s").images
    # without the dark frames the per-pixel offsets (4 DN rms) come back; compare means
    assert abs(got.mean() / ref.mean() - 1) < 0.01


def test_dark_set_at_another_exposure_is_refused(copy):
    spec = _spec(copy)
    spec["captures"]["s"]["shots"][0]["exposure"] *= 2
    _write_spec(copy, spec)
    with pytest.raises(LfsimError, match=r"shot_00.png: taken at exposure [\d.]+, its dark set 'dark_\d+' at [\d.]+"):
        FolderRig(copy).capture(scene="s")


def test_lfsim_info_describes_a_rig_folder(good, capsys):
    """``lfsim info`` on a rig folder summarises it (it used to say "no image files")."""
    from lfsim.cli import main

    assert main(["info", str(good)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"rig folder {good}:") and "views" in out and "lfsim rig check" in out
