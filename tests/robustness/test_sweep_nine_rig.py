"""Cases from a ninth pass over hostile input, rig side: unlit pinhole scans among sound ones, a
saved calibration altered after it was made (scaled, exchanged, flipped), a simulated
misalignment the recorded mask.origin did not follow, a calibration exposure below what the
sensor can record, the lasso solvers' default weight, and a missing training file."""

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from lfsim.atoms.bases import dct4
from lfsim.atoms.dictionary import Dictionary
from lfsim.cli import main
from lfsim.errors import LfsimError
from lfsim.rig import FolderRig, Prototype, SimulatedRig
from lfsim.rig.calibrate import Calibration

from .conftest import assert_refused


@pytest.fixture(scope="module")
def world(tmp_path_factory, base):
    """A 16x16 px, 3-view rig of the typical prototype (black level 256) with a training scan set,
    its saved calibration, and a dictionary for 3 views."""
    root = tmp_path_factory.mktemp("sweep9-rig")
    lf = str(base / "lf.exr")
    SimulatedRig("random", Prototype.typical(views=3), size=(16, 16), dark_frames=0).write_folder(
        str(root / "rig"), captures={"s": lf}, training={"t": lf})
    assert main(["rig", "calibrate", str(root / "rig"), "-o", str(root / "cal.npz")]) == 0
    Dictionary(dct4((3, 3, 3, 3)), (3, 3, 3, 3), {"kind": "dct"}).save(str(root / "d3.npz"))
    return root


def _unlit(folder, rel):
    """Overwrite frame ``rel`` with the black level everywhere (the light off)."""
    spec = json.loads((folder / "rig.json").read_text())
    path = folder / rel
    a = np.asarray(Image.open(path))
    Image.fromarray(np.full_like(a, int(spec["sensor"]["black_level"]))).save(path)


# -- 8. an unlit scan among sound ones ----------------------------------------------------------

@pytest.mark.parametrize("rel, what", [("calibration/mask_00/pin_1_1.png", "calibration scans of pattern 'mask_00'"),
                                       ("calibration/open/pin_2_0.png", "calibration scans of pattern 'open'"),
                                       ("training/t/pin_0_2.png", "training scans 't'")])
def test_an_unlit_scan_is_refused_naming_the_frame(world, tmp_path, capsys, rel, what):
    """One unlit scan left its set's mean transmission nearly whole: rig check said ok, the
    calibrated capture lost 17 dB, and training wrote 6% black rays (meta unlit_rays 0)."""
    rig = tmp_path / "rig"
    shutil.copytree(world / "rig", rig)
    assert main(["rig", "check", str(rig)]) == 0, capsys.readouterr().err
    capsys.readouterr()
    _unlit(rig, rel)
    assert_refused(tmp_path, capsys, ["rig", "check", str(rig)], f"{what}: {rig}/{rel} (pinhole offset")
    with pytest.raises(LfsimError, match="is unlit"):
        FolderRig(str(rig)).check()


# -- 9, 17. a saved calibration altered after it was made ---------------------------------------

def _altered(world, tmp_path, how):
    z = dict(np.load(world / "cal.npz"))
    if how == "doubled":
        z["w__mask_00"] = z["w__mask_00"] * 2
    elif how == "swapped":
        z["w__mask_00"], z["w__open"] = z["w__open"], z["w__mask_00"]
    elif how == "flipped":
        z["w__mask_00"] = z["w__mask_00"][:, :, ::-1].copy()
    elif how == "flipped open":
        z["w__open"] = z["w__open"][::-1, ::-1].copy()
    path = tmp_path / "cal_x.npz"
    np.savez(path, **z)
    return path


@pytest.mark.parametrize("how, said", [
    ("doubled", "have a mean transmission of 0.8"),
    ("swapped", "the weights of pattern 'mask_00' have a mean transmission of"),
    ("flipped", "the weights of pattern 'mask_00' do not match the pattern rig.json displays"),
    ("flipped open", "the weights of pattern 'open' bring other light per view than its meta.stats"),
])
@pytest.mark.parametrize("command", ["capture", "training"])
def test_an_altered_calibration_is_refused_naming_the_file(world, tmp_path, capsys, how, said, command):
    """Doubled weights gave a capture of tau 0.815 and reconstructions at half the radiance;
    exchanged or flipped ones were written into a capture, whose reconstruction then blamed the
    capture folder."""
    cal = _altered(world, tmp_path, how)
    argv = ["rig", command, str(world / "rig"), "--calibration", str(cal), "-o", str(tmp_path / "out")]
    assert_refused(tmp_path, capsys, argv, f"{cal}: ")
    assert_refused(tmp_path, capsys, argv, said)


def test_the_saved_calibration_itself_is_accepted(world, tmp_path, capsys):
    cal = Calibration.load(str(world / "cal.npz"))
    FolderRig(str(world / "rig"), calibration=cal)
    assert main(["rig", "capture", str(world / "rig"), "--calibration", str(world / "cal.npz"),
                 "-o", str(tmp_path / "c")]) == 0, capsys.readouterr().err


# -- 15. a misalignment of whole macropixels is the mask's origin ---------------------------------

@pytest.mark.parametrize("misalign, moved", [("1,0", (1, 0)), ("-2.4,3.6", (-2, 4))])
def test_a_shifted_mask_records_the_origin_it_lands_on(base, tmp_path, capsys, misalign, moved):
    """--misalign 1,0 was never simulated: the optics shifted the mask, rig.json kept the nominal
    mask.origin, and the rig check refused the recording."""
    for preset in ("typical", "ideal"):
        out = tmp_path / preset
        argv = ["rig", "simulate", str(base / "lf.exr"), "-o", str(out), "--size", "16", "16", "--views", "3",
                "--preset", preset, f"--misalign={misalign}"]
        assert main(argv) == 0, capsys.readouterr().err
        proto = (Prototype.typical if preset == "typical" else Prototype.ideal)(
            views=3, shift=tuple(map(float, misalign.split(","))))
        rig = SimulatedRig("random", proto, size=(16, 16))
        origin = json.loads((out / "rig.json").read_text())["mask"]["origin"]
        assert origin == [m + d for m, d in zip(rig.lcos_origin, moved)]
        assert main(["rig", "check", str(out)]) == 0


@pytest.mark.parametrize("misalign", ["0,0,45", "0,0,0,0.5", "0,0,0,2"])
def test_a_rotation_or_scale_beyond_calibration_is_refused_up_front(base, tmp_path, capsys, misalign):
    argv = ["rig", "simulate", str(base / "lf.exr"), "-o", str(tmp_path / "r"), "--size", "16", "16", "--views", "3",
            f"--misalign={misalign}"]
    assert_refused(tmp_path, capsys, argv, "macropixels where the outer views cross it at the corners of a 16x16 px "
                                           "light field, more than the 2.5 its pinhole calibration can take")


# -- 16. the calibration exposure ---------------------------------------------------------------

@pytest.mark.parametrize("factor", ["1e-10", "1e-6", "0.01"])
def test_a_calibration_exposure_below_the_usable_is_refused_naming_the_option(base, tmp_path, capsys, factor):
    argv = ["rig", "simulate", str(base / "lf.exr"), "-o", str(tmp_path / "r"), "--size", "16", "16", "--views", "3",
            "--calibration-exposure", factor]
    assert_refused(tmp_path, capsys, argv, "argument --calibration-exposure: must be a number in [0.05,")
    with pytest.raises(LfsimError, match=r"calibration_exposure .* must lie in \[0.05, 1e\+06\]"):
        SimulatedRig("random", Prototype.ideal(views=3), size=(16, 16), calibration_exposure=float(factor))


def test_the_smallest_calibration_exposure_records_a_sound_rig(base, tmp_path, capsys):
    argv = ["rig", "simulate", str(base / "lf.exr"), "-o", str(tmp_path / "r"), "--size", "16", "16", "--views", "3",
            "--calibration-exposure", "0.05", "--train", str(base / "lf.exr")]
    assert main(argv) == 0, capsys.readouterr().err


# -- 14. the L1 solvers' default weight ---------------------------------------------------------

@pytest.mark.parametrize("solver", ["lasso", "fista"])
def test_rig_reconstruct_applies_the_solvers_default_lam(world, tmp_path, capsys, solver):
    from lfsim.solve.reconstruct import LAM, solver_lam

    assert solver_lam(solver, None) == LAM and solver_lam("omp", None) is None and solver_lam(solver, 0.1) == 0.1
    out = tmp_path / "r.exr"
    assert main(["rig", "reconstruct", str(world / "rig"), str(world / "d3.npz"), "-o", str(out),
                 "--solver", solver]) == 0, capsys.readouterr().err
    assert out.exists()


def test_rig_compare_applies_the_solvers_default_lam(world, base, capsys):
    assert main(["rig", "compare", str(base / "lf.exr"), str(world / "d3.npz"), "--size", "16", "16", "--views", "3",
                 "--solver", "lasso", "--preset", "ideal"]) == 0, capsys.readouterr().err


# -- 18a. a missing training file ---------------------------------------------------------------

@pytest.mark.parametrize("where", ["scene", "train"])
def test_a_missing_scene_file_is_named(base, tmp_path, capsys, where):
    """--train nonexist.exr said "unknown scene 'nonexist.exr'"."""
    missing = str(tmp_path / "nonexist.exr")
    scenes = [missing] if where == "scene" else [str(base / "lf.exr"), "--train", missing]
    argv = ["rig", "simulate", *scenes, "-o", str(tmp_path / "r"), "--size", "16", "16", "--views", "3"]
    assert_refused(tmp_path, capsys, argv, f"{missing}: no such light field")


@pytest.mark.parametrize("stats", ["missing", "null", "partial"])
def test_a_calibration_without_its_stats_is_refused(world, tmp_path, capsys, stats):
    """The stats check ran only where meta.stats was present: doubled weights with the stats
    removed passed, and the capture reconstructed at half the radiance (20.7 against 49.0 dB)."""
    z = dict(np.load(world / "cal.npz"))
    meta = json.loads(str(z["meta"]))
    if stats == "missing":
        meta.pop("stats")
    elif stats == "null":
        meta["stats"] = None
    else:
        meta["stats"].pop("mask_00")
    z["meta"] = np.array(json.dumps(meta))
    z["w__mask_00"] = z["w__mask_00"] * 2
    cal = tmp_path / "cal_x.npz"
    np.savez(cal, **z)
    argv = ["rig", "capture", str(world / "rig"), "--calibration", str(cal), "-o", str(tmp_path / "out")]
    assert_refused(tmp_path, capsys, argv, f"{cal}: meta.stats")
