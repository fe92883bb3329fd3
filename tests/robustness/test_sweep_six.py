"""Cases from a sixth pass over hostile input: capture folders that claim to come from a rig, rig
folders whose declared design or calibration scans are not what they display, and minor ones
(an empty --pattern, a file output ending in '/', a mask file's binary claim, multi-frame images,
a data folder variable naming a file)."""

import json
import os
import shutil

import numpy as np
import pytest
from PIL import Image

from lfsim.cli import main
from lfsim.errors import LfsimError
from lfsim.io import Capture, read_lightfield
from lfsim.rig import FolderRig, Prototype, SimulatedRig

from .conftest import assert_refused, one_line_error
from .test_sweep_five_io import _manifest


def _operator(folder, weights, **entries):
    """Replace a capture folder's operator weights (its manifest's tau follows, and ``entries``)."""
    z = dict(np.load(os.path.join(folder, "operator.npz")))
    np.savez(os.path.join(folder, "operator.npz"), weights=weights, period=z["period"], name=z["name"])
    _manifest(folder, tau=float(np.mean(weights, dtype=np.float64) * weights.shape[1] * weights.shape[2]), **entries)


def _spec(folder):
    return json.loads((folder / "rig.json").read_text())


def _write_spec(folder, spec):
    (folder / "rig.json").write_text(json.dumps(spec))


@pytest.fixture(scope="module")
def typical_rig(base, tmp_path_factory):
    """A rig folder recorded through the non-ideal prototype (misaligned, blurred, vignetted)."""
    folder = tmp_path_factory.mktemp("typical-rig") / "rig"
    SimulatedRig("random", Prototype.typical(), size=(12, 12), dark_frames=0).write_folder(
        str(folder), captures={"s": read_lightfield(str(base / "lf.exr"))})
    return folder


@pytest.fixture(scope="module")
def two_shot_rig(base, tmp_path_factory):
    from lfsim.optics import get_design

    folder = tmp_path_factory.mktemp("two-shot-rig") / "rig"
    SimulatedRig(get_design("random", shots=2), Prototype.ideal(), size=(12, 12), dark_frames=0).write_folder(
        str(folder), captures={"s": read_lightfield(str(base / "lf.exr"))})
    return folder


# -- 1. a capture folder that says it came from a rig ---------------------------------------

def test_a_simulated_capture_claiming_a_rig_source_is_still_held_to_its_design(ws, capsys):
    """``source: rig`` no longer skips the design check: the operator must match the design by
    the rule a rig calibration is accepted by (correlation >= 0.3 overall and in every view)."""
    from lfsim.optics import get_design

    other = get_design("random", seed=7).build((5, 5, 12, 12)).weights
    _operator("cap0", other)
    assert_refused(ws, capsys, ["info", "cap0"], "cap0/capture.json: its design (random) does not produce the stored "
                                                 "operator")
    _manifest("cap0", source="rig")
    assert_refused(ws, capsys, ["info", "cap0"], "cap0/capture.json: its design (random) does not match the stored rig "
                                                 "operator (random): shot 0 correlates -0.01 with the design's ideal "
                                                 "weights (worst view")
    with pytest.raises(LfsimError, match=r"where a rig calibration needs >= 0.3; the manifest or the operator was "
                                         r"replaced"):
        Capture.load("cap0")


@pytest.mark.parametrize("operator", ["calibrated", "ideal"])
@pytest.mark.parametrize("which", ["rig0", "typical"])
def test_sound_rig_captures_load_with_their_design(ws, typical_rig, capsys, operator, which):
    folder = "rig0" if which == "rig0" else str(typical_rig)
    argv = ["rig", "capture", folder, "-o", "rc"] + (["--ideal"] if operator == "ideal" else [])
    assert main(argv) == 0, capsys.readouterr().err
    cap = Capture.load("rc")
    assert cap.meta["source"] == "rig" and cap.meta["design"]["kind"] == "mask"
    assert main(["info", "rc"]) == 0


def test_a_rig_capture_whose_manifest_names_another_design_is_refused(ws, capsys):
    assert main(["rig", "capture", "rig0", "-o", "rc"]) == 0
    _manifest("rc", design={"kind": "lenslet"})
    assert_refused(ws, capsys, ["info", "rc"], "rc/capture.json: its design (lenslet) does not match the stored rig "
                                               "operator (calibrated mask_00): shot 0 correlates")


def test_a_scaled_rig_operator_is_refused_by_the_calibrations_transmission_bound(ws, capsys):
    """Correlation cannot see a scale: the bound a calibration obeys (a mask passes at most all
    the light) does."""
    assert main(["rig", "capture", "rig0", "-o", "rc"]) == 0
    w = np.load("rc/operator.npz")["weights"]
    _operator("rc", w * np.float32(3))
    assert_refused(ws, capsys, ["info", "rc"], "rc/capture.json: shot 0 of the stored rig operator (calibrated "
                                               "mask_00) has a mean transmission of 1.597 (mean weight x views), "
                                               "above 1.05")
    _operator("rc", w * np.float32(1.5))   # within the bound: the measured weights' own uncertainty
    assert Capture.load("rc").operator.weights.shape == (1, 5, 5, 12, 12)


def test_a_rig_captures_shots_reordered_against_its_design_are_refused(ws, two_shot_rig, capsys):
    assert main(["rig", "capture", str(two_shot_rig), "-o", "rc"]) == 0
    assert Capture.load("rc").meta["design"]["shots"] == 2
    w = np.load("rc/operator.npz")["weights"]
    _operator("rc", np.ascontiguousarray(w[::-1]))
    assert_refused(ws, capsys, ["info", "rc"], "does not match the stored rig operator (calibrated mask_00+mask_01): "
                                               "shot 0 correlates")
    with pytest.raises(LfsimError, match=r"; it fits the design's shot 1 better \(1.00\)"):
        Capture.load("rc")


@pytest.mark.parametrize("shots", [[1], [1, 0]])
def test_a_rig_capture_not_taken_through_its_designs_patterns_records_no_design(ws, two_shot_rig, shots):
    """The declared design goes into a capture's manifest only where the capture's shots are
    that design's, so the manifest never names a design its operator does not realise."""
    rig = ws / "rig2"
    shutil.copytree(two_shot_rig, rig)
    spec = _spec(rig)
    spec["captures"]["s"]["shots"] = [spec["captures"]["s"]["shots"][k] for k in shots]
    _write_spec(rig, spec)
    cap = FolderRig(str(rig)).capture(scene="s")
    assert cap.meta["design"] is None and cap.meta["patterns"] == [f"mask_{k:02d}" for k in shots]
    cap.save("rc")
    assert Capture.load("rc").operator.weights.shape[0] == len(shots)


def test_a_huge_rig_operator_is_not_rebuilt(ws, capsys, monkeypatch):
    """The documented limit holds for rig captures too: beyond MAX_DESIGN_CHECK weights nothing
    is rebuilt or correlated (loading stays as fast as reading the file)."""
    assert main(["rig", "capture", "rig0", "-o", "rc"]) == 0
    _manifest("rc", design={"kind": "lenslet"})
    monkeypatch.setattr("lfsim.io.capture.MAX_DESIGN_CHECK", 5 * 5 * 12 * 12 - 1)
    monkeypatch.setattr("lfsim.io.capture.correlations", lambda *a: pytest.fail("correlated a huge operator"))
    assert Capture.load("rc").meta["design"] == {"kind": "lenslet"}


# -- 2. the design a rig folder declares against the patterns it displays -------------------

@pytest.mark.parametrize("change, shot, label", [({"seed": 3}, 0, "random"), ({"shots": 2}, 1, "random x2")])
def test_rig_check_refuses_a_declared_design_its_patterns_do_not_show(ws, capsys, change, shot, label):
    spec = _spec(ws / "rig0")
    spec["design"].update(change)
    _write_spec(ws / "rig0", spec)
    said = (f"rig0: no displayed pattern realises shot {shot} of rig.json's design {label!r}; the closest, pattern "
            "'mask_00' (rig0/masks/mask_00.png), differs from it by up to ")
    assert_refused(ws, capsys, ["rig", "check", "rig0"], said)
    assert_refused(ws, capsys, ["rig", "capture", "rig0", "-o", "rc"], said)
    with pytest.raises(LfsimError, match="the design or the pattern files are not what the rig displays"):
        FolderRig("rig0").capture(scene="s")


def test_a_rig_folder_that_declares_no_design_is_checked_without_one(ws, capsys):
    spec = _spec(ws / "rig0")
    del spec["design"]
    _write_spec(ws / "rig0", spec)
    assert main(["rig", "check", "rig0"]) == 0
    assert FolderRig("rig0").capture(scene="s").meta["design"] is None


def test_a_pattern_file_replaced_under_its_declared_design_is_refused(ws, capsys):
    p = ws / "rig0" / "masks" / "mask_00.png"
    codes = np.asarray(Image.open(p))
    Image.fromarray(np.ascontiguousarray(codes[::-1])).save(p)   # another pattern on the LCoS
    assert main(["rig", "check", "rig0"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "no displayed pattern realises shot 0 of rig.json's design 'random'" in err, err


# -- 3. calibration scans whose content belongs to another offset ---------------------------

def _exchange_files(folder, a, b):
    pa, pb = folder / a, folder / b
    data = pa.read_bytes()
    pa.write_bytes(pb.read_bytes())
    pb.write_bytes(data)


@pytest.mark.parametrize("which", ["rig0", "typical"])
@pytest.mark.parametrize("pair", [(0, 1), (3, 17)])
def test_rig_check_refuses_scan_files_exchanged_between_offsets(ws, typical_rig, capsys, which, pair):
    rig = ws / "rigx"
    shutil.copytree(ws / "rig0" if which == "rig0" else typical_rig, rig)
    frames = _spec(rig)["calibration"]["scans"]["mask_00"]
    fa, fb = (frames[i] for i in pair)
    _exchange_files(rig, fa["file"], fb["file"])
    assert main(["rig", "check", "rigx"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err), err
    named = {f"rigx/{fa['file']} (pinhole offset {fa['offset']}) fits offset {fb['offset']}, and rigx/{fb['file']} "
             f"(offset {fb['offset']}) fits offset {fa['offset']}: exchanged",
             f"rigx/{fb['file']} (pinhole offset {fb['offset']}) fits offset {fa['offset']}, and rigx/{fa['file']} "
             f"(offset {fa['offset']}) fits offset {fb['offset']}: exchanged"}
    assert any(n in err for n in named) and "scan files swapped, or their offsets in rig.json?" in err, err
    with pytest.raises(LfsimError, match="exchanged"):
        FolderRig(str(rig)).calibrate()


def test_rig_check_refuses_offsets_exchanged_in_rig_json(ws, typical_rig, capsys):
    """The earlier probe's case: two scans labelled with each other's offsets (the overall
    correlation with the pattern stayed at 0.90, above what a calibration needs)."""
    rig = ws / "rigx"
    shutil.copytree(typical_rig, rig)
    spec = _spec(rig)
    frames = spec["calibration"]["scans"]["mask_00"]
    frames[0]["offset"], frames[1]["offset"] = frames[1]["offset"], frames[0]["offset"]
    _write_spec(rig, spec)
    assert_refused(ws, capsys, ["rig", "check", "rigx"], "calibration scans of pattern 'mask_00': rigx/")


@pytest.mark.parametrize("kw", [{}, {"blur": 4.0}, {"shift": (0.5, -0.5)}, {"rotation": 2.0, "scale": 1.03},
                                {"vignetting": 0.8, "angular_falloff": 0.8}])
@pytest.mark.parametrize("design, views, size", [("random", 5, 12), ("mura", 3, 6), ("sos", 5, 9)])
def test_sound_recordings_are_not_taken_for_exchanged_scans(design, views, size, kw):
    rec = SimulatedRig(design, Prototype.typical(views=views, **kw), size=(size, size), dark_frames=0).record()
    cal = rec.calibrate()
    assert cal.meta["stats"]["mask_00"]["correlation_with_nominal"] >= 0.3


# -- 4. minor ones ---------------------------------------------------------------------------

def _views_folder(folder, ext=".png", frames=1):
    os.makedirs(folder, exist_ok=True)
    imgs = [Image.fromarray(np.full((4, 4), 40 * (i + 1), np.uint8)) for i in range(frames)]
    for v in range(2):
        for u in range(2):
            imgs[0].save(os.path.join(folder, f"img_{v}_{u}{ext}"), save_all=frames > 1, append_images=imgs[1:])
    return str(folder)


@pytest.mark.parametrize("command", ["import", "info"])
def test_an_empty_pattern_is_refused_not_taken_as_none(tmp_path, capsys, command):
    d = _views_folder(tmp_path / "views")
    out = tmp_path / "x.exr"
    argv = [command, d, "--pattern", ""] + (["-o", str(out)] if command == "import" else [])
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "pattern '' is empty; give the views' file names with their index fields" in err
    assert not out.exists()
    assert main([command, d] + (["-o", str(out)] if command == "import" else [])) == 0


@pytest.mark.parametrize("suffix", ["/", "/."])
def test_a_file_output_ending_in_a_slash_is_refused(tmp_path, capsys, suffix):
    from lfsim.output import check

    d = _views_folder(tmp_path / "views")
    out = str(tmp_path / "x.exr")
    assert main(["import", d, "-o", out + suffix]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and f"x.exr{suffix}: a trailing '/' names a folder, but an EXR file is written here" \
        in err, err
    assert not os.path.lexists(out)
    assert main(["designs", "--json", str(tmp_path / "d.json") + "/"]) == 2
    assert "but a JSON file is written here" in capsys.readouterr().err
    assert not os.path.lexists(tmp_path / "d.json")
    assert check(str(tmp_path / "cap") + "/", folder="capture.json")   # a folder output may say it is one


def test_a_mask_file_claiming_binary_codes_must_hold_only_0_and_1(ws, capsys):
    from lfsim.design.maskfile import load_mask

    tile = np.random.default_rng(0).uniform(0.1, 0.9, (7, 7)).astype(np.float32)
    tile[0, :3] = [0, 1, 1]
    np.savez("bin.npz", tile=tile, binary=np.bool_(True))
    with pytest.raises(LfsimError, match=r"bin.npz: its 'binary' entry says the codes are binary, but 46 of 49 code "
                                         r"values are neither 0 nor 1"):
        load_mask("bin.npz")
    assert_refused(ws, capsys, ["capture", "lf.exr", "-o", "c", "--design", "optimised", "--mask", "bin.npz"],
                   "46 of 49 code values are neither 0 nor 1")
    np.savez("meta.npz", tile=tile, meta=np.array(json.dumps({"binary": True})))
    with pytest.raises(LfsimError, match="its meta says the codes are binary, but 46 of 49"):
        load_mask("meta.npz")
    np.savez("odd.npz", tile=tile, binary=np.array([1, 0]))
    with pytest.raises(LfsimError, match="its 'binary' entry must be one boolean"):
        load_mask("odd.npz")
    np.savez("cont.npz", tile=tile, binary=np.bool_(False))
    assert load_mask("cont.npz")["tile"].shape == (7, 7)
    np.savez("ok.npz", tile=(tile > 0.5).astype(np.float32), binary=np.bool_(True),
             meta=np.array(json.dumps({"binary": True})))
    assert set(np.unique(load_mask("ok.npz")["tile"])) <= {0.0, 1.0}


@pytest.mark.parametrize("ext, kind", [(".tif", "TIFF"), (".png", "PNG")])
def test_a_multi_frame_image_is_refused_naming_its_frame_count(tmp_path, capsys, ext, kind):
    from lfsim.rig.frames import read_frame_file

    d = _views_folder(tmp_path / "views", ext, frames=3)
    first = os.path.join(d, f"img_0_0{ext}")
    assert Image.open(first).n_frames == 3
    assert main(["import", d, "-o", str(tmp_path / "x.exr")]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and f"img_0_0{ext}: holds 3 frames (a multi-frame {kind}); an image file is one " \
        "view or one sensor frame" in err, err
    with pytest.raises(LfsimError, match=rf"holds 3 frames \(a multi-frame {kind}\)"):
        read_frame_file(first)
    one = _views_folder(tmp_path / "one", ext)
    assert read_frame_file(os.path.join(one, f"img_0_0{ext}"))[0].shape == (4, 4, 1)
    assert main(["import", one, "-o", str(tmp_path / "y.exr")]) == 0


def test_a_multi_frame_scan_in_a_rig_folder_is_refused(ws, capsys):
    spec = _spec(ws / "rig0")
    rel = spec["calibration"]["scans"]["mask_00"][0]["file"]
    frame = Image.open(ws / "rig0" / rel)
    frame.save(ws / "rig0" / rel, save_all=True, append_images=[frame.copy()])
    assert_refused(ws, capsys, ["rig", "check", "rig0"], f"rig0/{rel}: holds 2 frames (a multi-frame PNG)")


def test_a_data_folder_variable_naming_a_file_is_refused(tmp_path, monkeypatch, capsys):
    from lfsim.data import available, shared_lightfields_dir

    f = tmp_path / "lightfields.txt"
    f.write_text("not a folder\n")
    monkeypatch.setenv("LFSIM_SHARED_LIGHTFIELDS", str(f))
    said = f"LFSIM_SHARED_LIGHTFIELDS={f} names a file, not a folder"
    for call in (shared_lightfields_dir, available):
        with pytest.raises(LfsimError, match=said):
            call()
    assert main(["data"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and said in err, err
    monkeypatch.setenv("LFSIM_SHARED_LIGHTFIELDS", str(tmp_path / "nothing-here"))   # nothing there: no data
    assert shared_lightfields_dir() is None and main(["data"]) == 0
    assert "names no folder" in capsys.readouterr().out
    monkeypatch.setenv("LFSIM_SHARED_LIGHTFIELDS", str(tmp_path))
    assert shared_lightfields_dir() == tmp_path
