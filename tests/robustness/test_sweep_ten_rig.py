"""Cases from a tenth pass over hostile input, rig side: a calibration scan with a dead region (rows,
columns or a block unlit where the set's other scans are lit), a dark set brighter than the frames
it is subtracted from, an unlit capture shot, a calibration exposure that saturates the scans, and
what another command may add to a rig folder.  Each broken folder is refused in one line naming
its file; the intact folder, and the simulated prototype at its documented extremes, still pass."""

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from lfsim.cli import main
from lfsim.errors import LfsimError
from lfsim.optics import get_design
from lfsim.rig import FolderRig, Prototype, SimulatedRig

from .conftest import assert_refused


@pytest.fixture(scope="module")
def world(tmp_path_factory, base):
    """A 16x16 px, 3-view rig of the typical prototype (black level 256) with 4 dark frames per
    exposure, a capture and a training scan set."""
    root = tmp_path_factory.mktemp("sweep10-rig")
    lf = str(base / "lf.exr")
    SimulatedRig("random", Prototype.typical(views=3), size=(16, 16), dark_frames=4).write_folder(
        str(root / "rig"), captures={"s": lf}, training={"t": lf}, checked=True)
    return root


@pytest.fixture
def rig(world, tmp_path):
    """A copy of the world's rig folder to tamper with."""
    shutil.copytree(world / "rig", tmp_path / "rig")
    return tmp_path / "rig"


def _spec(folder):
    return json.loads((folder / "rig.json").read_text())


def _edit(folder, rel, how):
    """Rewrite the 16-bit frame ``rel`` through ``how(codes (H, W) int64, black level) -> codes``."""
    path = folder / rel
    a = np.asarray(Image.open(path)).astype(np.int64)
    b = how(a, int(_spec(folder)["sensor"]["black_level"]))
    Image.fromarray(np.clip(b, 0, 65535).astype(np.uint16)).save(path)


def _black(rows=slice(None), cols=slice(None)):
    def how(a, black):
        a = a.copy()
        a[rows, cols] = black
        return a
    return how


def _sound_recordings():
    """The simulated prototype at its default and at its documented extreme settings (16x16 px, 3
    views), as in-memory recordings: the same reader as a folder."""
    P = Prototype.typical
    cases = {
        "typical": (P(views=3), "random", {}),
        "ideal": (Prototype.ideal(views=3), "random", {}),
        "vignetting+falloff": (P(views=3, vignetting=0.99, angular_falloff=0.99), "random", {}),
        "lcos gamma 20": (P(views=3, lcos_gamma=20), "random", {}),
        "lcos gamma 5": (P(views=3, lcos_gamma=5), "random", {}),
        "blur 8": (P(views=3, blur=8), "random", {}),
        "rotation": (P(views=3, rotation=5.5, scale=1.0), "random", {}),
        "read noise 200": (P(views=3, read_noise=200), "random", {}),
        "dsnu 100": (P(views=3, dsnu=100), "random", {}),
        "srgb 8-bit": (P(views=3, encoding="srgb", file_bits=8), "random", {}),
        "gamma 10 8-bit": (P(views=3, encoding="gamma", gamma=10, file_bits=8), "random", {}),
        "8-bit ADC": (P(views=3, bits=8, black_level=16, dsnu=1, read_noise=1), "random", {}),
        "binary": (P(views=3), "random-binary", {}),
        "mura": (P(views=3), "mura", {}),
        "pinhole": (P(views=3), "pinhole", {}),
        "sos": (P(views=3), "sos", {}),
        "binning 1": (P(views=3, binning=1), "random", {}),
        "calibration exposure 0.05": (P(views=3), "random", {"calibration_exposure": 0.05}),
        "calibration exposure 1.2": (P(views=3), "random", {"calibration_exposure": 1.2}),
        "one dark frame": (P(views=3), "random", {"dark_frames": 1}),
        "no dark frames": (P(views=3), "random", {"dark_frames": 0}),
    }
    return cases


@pytest.mark.parametrize("case", list(_sound_recordings()))
def test_the_simulated_prototype_passes_at_its_extremes(base, case):
    """No false alarm: every check added here holds on sound recordings, down to the extremes of
    the simulated prototype's documented options."""
    proto, design, kw = _sound_recordings()[case]
    kw = {"dark_frames": 4, **kw}
    rig = SimulatedRig(get_design(design), proto, size=(16, 16), **kw)
    rec = rig.record(captures={"s": str(base / "lf.exr")}, training={"t": str(base / "lf.exr")})
    rec.check()


def test_five_views_and_several_shots_pass(base):
    rig = SimulatedRig(get_design("random", shots=3), Prototype.typical(), size=(20, 20), dark_frames=2)
    rig.record(captures={"s": str(base / "lf.exr")}).check()


# -- 1. a calibration scan with a dead region -----------------------------------------------------

DEAD = [
    ("calibration/mask_00/pin_1_1.png", _black(rows=slice(0, 32)), "raw rows 0-31"),
    ("calibration/open/pin_1_1.png", _black(rows=slice(20, 40)), "raw rows 20-39"),
    ("calibration/mask_00/pin_0_2.png", _black(cols=slice(8, 24)), "raw columns 8-23"),
    ("calibration/mask_00/pin_2_0.png", _black(slice(16, 40), slice(16, 40)), "raw rows 16-39, columns 16-39"),
    ("calibration/open/pin_0_0.png", _black(slice(0, 12), slice(40, 64)), "raw rows 0-11, columns 40-63"),
]


@pytest.mark.parametrize("rel, how, where", DEAD, ids=[f"{r}:{w}" for r, _, w in DEAD])
def test_a_scan_with_a_dead_region_is_refused_naming_the_frame_and_region(rig, tmp_path, capsys, rel, how, where):
    """A scan with rows (or columns, or a block) blacked out passed: its set's mean transmission
    stayed nearly whole, and the calibrated weights of the rays it lights there came out black."""
    assert main(["rig", "check", str(rig)]) == 0, capsys.readouterr().err
    capsys.readouterr()
    _edit(rig, rel, how)
    pattern = rel.split("/")[1]
    assert_refused(tmp_path, capsys, ["rig", "check", str(rig)],
                   f"calibration scans of pattern '{pattern}': {rig}/{rel} (pinhole offset")
    with pytest.raises(LfsimError, match=f"is unlit in {where} "):
        FolderRig(str(rig)).calibrate()


def test_a_wholly_unlit_scan_is_still_named_as_such(rig):
    _edit(rig, "calibration/mask_00/pin_1_2.png", _black())
    with pytest.raises(LfsimError, match=r"pin_1_2.png \(pinhole offset \[1, 2\]\) is unlit: it brings"):
        FolderRig(str(rig)).calibrate()


def test_a_dimmer_but_lit_region_is_not_a_dead_one(rig):
    """A scan dimmed to a third over some rows (a flicker of the white target) still brings light
    there: the calibration measures it, it is no dead region."""
    _edit(rig, "calibration/open/pin_1_1.png", lambda a, black: np.where(
        np.arange(a.shape[0])[:, None] < 32, black + (a - black) // 3, a))
    FolderRig(str(rig)).calibrate()


# -- 2. a dark set brighter than the frames it is subtracted from --------------------------------

def _dark_of(spec, kind, name):
    frames = spec["calibration"]["scans"][name] if kind == "scans" else spec["captures"][name]["shots"]
    return frames[0]["dark"]


@pytest.mark.parametrize("by", [500, 150])
def test_a_dark_set_offset_over_the_dark_level_is_refused_naming_its_frame(rig, tmp_path, capsys, by):
    """Dark frames 500 DN over the sensor's dark level passed the rig check (each frame's mean was
    still above them) and the calibrated weights of mask_00 came out 32 % off."""
    spec = _spec(rig)
    dset = _dark_of(spec, "scans", "mask_00")
    files = spec["darks"][dset]["files"]
    for f in files:
        _edit(rig, f, lambda a, black: a + by)
    assert_refused(tmp_path, capsys, ["rig", "check", str(rig)], f"dark set '{dset}' (mean ")
    with pytest.raises(LfsimError, match=rf"dark set '{dset}' \(mean [\d.]+ DN\) is brighter than the signal of "
                                         rf".*calibration/mask_00/pin_\d_\d.png in \d+% of its pixels .*brightest "
                                         rf"dark frame {rig}/darks/{dset}/frame_\d\d.png"):
        FolderRig(str(rig)).calibrate()


@pytest.mark.parametrize("by, said", [(600, "dark set '{}' (mean "), (300, "a frame of dark set '{}' is brighter")])
def test_one_dark_frame_offset_is_refused_naming_that_frame(rig, by, said):
    """One frame of four 600 DN over the dark level takes the set's mean 150 DN over it, and the
    set is refused; at 300 DN the set's mean (75 DN over) takes too few of a scan's pixels below
    it, the frame itself takes many."""
    spec = _spec(rig)
    dset = _dark_of(spec, "scans", "mask_00")
    bad = spec["darks"][dset]["files"][2]
    _edit(rig, bad, lambda a, black: a + by)
    with pytest.raises(LfsimError, match=rf"brightest dark frame {rig}/{bad}, mean") as e:
        FolderRig(str(rig)).calibrate()
    assert said.format(dset) in str(e.value)


def test_a_dark_set_at_the_black_level_itself_is_no_false_alarm(rig):
    """A dark set of constant frames at the black level (no noise to go by) is what rig.json's
    black level says: accepted."""
    spec = _spec(rig)
    for d in spec["darks"].values():
        for f in d["files"]:
            _edit(rig, f, lambda a, black: np.full_like(a, black))
    FolderRig(str(rig)).check()


# -- 3. an unlit capture shot ---------------------------------------------------------------------

@pytest.mark.parametrize("how", ["black level", "a trace of light"])
def test_an_unlit_capture_shot_is_refused_naming_the_shot(rig, tmp_path, capsys, how):
    """An unlit shot passed the rig check; only the reconstruction complained later, of "negative
    values"."""
    shot = _spec(rig)["captures"]["s"]["shots"][0]["file"]
    rng = np.random.default_rng(1)
    _edit(rig, shot, (lambda a, black: np.full_like(a, black)) if how == "black level" else
          (lambda a, black: black + rng.poisson(20, a.shape)))
    assert_refused(tmp_path, capsys, ["rig", "check", str(rig)], f"capture 's': {rig}/{shot} is unlit")
    assert_refused(tmp_path, capsys, ["rig", "capture", str(rig), "-o", str(tmp_path / "c")], f"{rig}/{shot} is unlit")


def test_a_shot_below_the_black_level_is_named_not_its_dark_set(rig):
    shot = _spec(rig)["captures"]["s"]["shots"][0]["file"]
    _edit(rig, shot, lambda a, black: np.zeros_like(a))
    with pytest.raises(LfsimError, match=rf"{rig}/{shot}: mean 0.0 DN lies below the black level 256"):
        FolderRig(str(rig)).capture(scene="s")


# -- 4. a calibration exposure that saturates the scans ----------------------------------------

@pytest.mark.parametrize("factor", ["1.3", "20", "1e6"])
def test_a_saturating_calibration_exposure_is_refused_before_recording(base, tmp_path, capsys, monkeypatch, factor):
    """--calibration-exposure 20 ran the whole simulation and was then refused as saturated scans
    to "recapture with a shorter exposure"."""
    def record(*a, **k):
        raise AssertionError("recorded a prototype its calibration exposure saturates")

    monkeypatch.setattr(SimulatedRig, "record", record)
    argv = ["rig", "simulate", str(base / "lf.exr"), "-o", str(tmp_path / "r"), "--size", "16", "16", "--views", "3",
            "--calibration-exposure", factor]
    assert_refused(tmp_path, capsys, argv, f"calibration_exposure {float(factor):g} ")
    assert_refused(tmp_path, capsys, argv, "use a calibration exposure of at most 1.25")
    assert not (tmp_path / "r").exists()


# -- 5. what another command may add to a rig folder ----------------------------------------------

def test_a_rig_folder_takes_a_light_field_but_no_other_output(world, base, tmp_path, capsys):
    """The documented rule: a rig folder is the camera's data; a light field (what rig.json can name,
    e.g. a training light field lfsim import writes there) may be added to it, any other output (a
    dictionary, a calibration, a capture folder) is refused naming the folder."""
    rig = tmp_path / "rig"
    shutil.copytree(world / "rig", rig)
    views = tmp_path / "views"
    views.mkdir()
    for name in ("learn", "calibrate"):
        argv = (["learn", str(base / "lf.exr"), "-o", str(rig / "d.npz"), "--patch", "3", "--atoms", "20"]
                if name == "learn" else ["rig", "calibrate", str(world / "rig"), "-o", str(rig / "cal.npz")])
        assert_refused(tmp_path, capsys, argv, f"lies inside the rig folder {rig} (it holds rig.json)")
    assert main(["rig", "training", str(world / "rig"), "-o", str(rig / "train" / "lf")]) == 2
    assert f"lies inside the rig folder {rig}" in capsys.readouterr().err
    from lfsim.io import read_lightfield, write_lightfield

    write_lightfield(str(rig / "training_lf.exr"), read_lightfield(str(base / "lf.exr")))
    FolderRig(str(rig)).check()   # an added file rig.json does not name is not read
