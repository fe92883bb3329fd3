"""Cases from a fifth pass over hostile input: rig folders whose dark frames, scan files,
calibrations or simulation settings must be refused."""

import json
import shutil

import numpy as np
import pytest
from PIL import Image

from lfsim.errors import LfsimError
from lfsim.rig import Calibration, FolderRig, Prototype, SimulatedRig

from .conftest import assert_refused, one_line_error


@pytest.fixture(scope="module")
def dark_rig(base, tmp_path_factory):
    """A rig folder with dark sets (the base rig has none), and a capture."""
    from lfsim.io import read_lightfield

    folder = tmp_path_factory.mktemp("dark-rig") / "rig"
    SimulatedRig("random", Prototype.typical(), size=(12, 12)).write_folder(
        str(folder), captures={"s": read_lightfield(str(base / "lf.exr"))})
    return folder


@pytest.fixture
def rig(dark_rig, tmp_path):
    dst = tmp_path / "rig"
    shutil.copytree(dark_rig, dst)
    return dst


def _spec(folder):
    return json.loads((folder / "rig.json").read_text())


def _write_spec(folder, spec):
    (folder / "rig.json").write_text(json.dumps(spec))


def _codes(path):
    return np.asarray(Image.open(path)).astype(np.int64)


def _save(path, codes):
    Image.fromarray(np.clip(codes, 0, 4095).astype(np.uint16)).save(path)


# -- dark frames and scan files ------------------------------------------------------------

def test_a_dark_frame_at_the_white_level_is_refused_by_its_file(rig, capsys):
    from lfsim.cli import main

    spec = _spec(rig)
    dset = spec["calibration"]["scans"]["mask_00"][0]["dark"]
    f = spec["darks"][dset]["files"][0]
    _save(rig / f, np.full_like(_codes(rig / f), 4095))
    assert main(["rig", "check", str(rig)]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err), err
    assert f"dark set '{dset}' (mean " in err and f"brightest dark frame {rig}/{f}, mean 4095.0 DN" in err, err


def test_one_lit_frame_of_a_dark_set_is_refused_though_the_sets_mean_is_darker(rig):
    spec = _spec(rig)
    shot = spec["captures"]["s"]["shots"][0]
    files = spec["darks"][shot["dark"]]["files"]
    assert len(files) > 1
    _save(rig / files[-1], _codes(rig / shot["file"]) + 100)   # lens cap off for one frame
    with pytest.raises(LfsimError, match=rf"a frame of dark set '{shot['dark']}' is brighter than the signal of "
                                         rf".*shot_00.png .*brightest dark frame .*{files[-1]}, mean [\d.]+ DN\): dark "
                                         r"frames taken with light"):
        FolderRig(str(rig)).capture(scene="s")


@pytest.mark.parametrize("alias", [lambda f: f, lambda f: "./" + f, lambda f: f.replace("/", "//", 1)])
def test_two_scan_offsets_naming_one_file_are_refused(rig, alias):
    spec = _spec(rig)
    scans = spec["calibration"]["scans"]["mask_00"]
    scans[0]["file"] = alias(scans[1]["file"])
    _write_spec(rig, spec)
    with pytest.raises(LfsimError, match=r"calibration.scans.mask_00\[0\] and calibration.scans.mask_00\[1\] name the "
                                         r"same file .*: each entry is a frame of its own"):
        FolderRig(str(rig))


@pytest.mark.parametrize("where", ["darks", "training"])
def test_any_frame_list_naming_one_file_twice_is_refused(base, rig, tmp_path, where):
    if where == "darks":
        spec = _spec(rig)
        name, d = next(iter(spec["darks"].items()))
        d["files"][2] = d["files"][0]
        match, folder = rf"darks.{name}.files\[0\] and darks.{name}.files\[2\] name the same file", rig
    else:
        folder = tmp_path / "rig0"
        shutil.copytree(base / "rig0", folder)
        spec = _spec(folder)
        spec["training"]["t"]["frames"][4]["file"] = spec["training"]["t"]["frames"][3]["file"]
        match = r"training.t.frames\[3\] and training.t.frames\[4\] name the same file"
    _write_spec(folder, spec)
    with pytest.raises(LfsimError, match=match):
        FolderRig(str(folder))


# -- calibrations --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def saved(base, tmp_path_factory):
    path = tmp_path_factory.mktemp("cal") / "cal.npz"
    FolderRig(str(base / "rig0")).calibrate().save(str(path))
    return path


@pytest.mark.parametrize("pattern, factor, match", [
    ("mask_00", 1e30, r"pattern 'mask_00' has a mean transmission of \d\.\d+e\+29 .*above 1.05: a mask passes at most"),
    ("open", 1.2, r"pattern 'open' has a mean transmission of 1\.2\d* .*above 1.05"),
    ("open", np.nan, r"NaN/Inf"),
    ("mask_00", -1.0, r"negative"),
])
def test_a_calibration_passing_more_than_all_the_light_is_refused(ws, saved, capsys, pattern, factor, match):
    z = dict(np.load(saved))
    z[f"w__{pattern}"] = z[f"w__{pattern}"] * np.float32(factor)
    np.savez(ws / "bad.npz", **z)
    with pytest.raises(LfsimError, match=r"bad.npz.*" + match):
        Calibration.load(str(ws / "bad.npz"))
    assert_refused(ws, capsys, ["rig", "capture", "rig0", "-o", "c", "--calibration", "bad.npz"], "bad.npz")
    assert_refused(ws, capsys, ["rig", "reconstruct", "rig0", "dict.npz", "-o", "r.exr", "--calibration", "bad.npz",
                                "--stride", "3"], "bad.npz")


def test_a_calibration_within_the_tolerance_still_loads(ws, saved):
    z = dict(np.load(saved))
    z["w__open"] = z["w__open"] * np.float32(1.01)
    np.savez(ws / "ok.npz", **z)
    assert set(Calibration.load(str(ws / "ok.npz")).patterns) == {"mask_00", "open"}
    assert FolderRig("rig0", calibration="ok.npz").capture(scene="s").images.shape == (1, 12, 12, 1)


def test_a_folder_whose_white_target_is_understated_does_not_calibrate(base, tmp_path):
    r = tmp_path / "rig"
    shutil.copytree(base / "rig0", r)
    spec = _spec(r)
    spec["calibration"]["white_radiance"] = 0.5
    _write_spec(r, spec)
    with pytest.raises(LfsimError, match=r"rig: calibration: pattern '\w+' has a mean transmission of [\d.]+ .*"
                                         r"white_radiance too small"):
        FolderRig(str(r)).calibrate()


# -- simulation settings -------------------------------------------------------------------

def _simulate(base, tmp_path, capsys, *args):
    from lfsim.cli import main

    out = tmp_path / "r"
    rc = main(["rig", "simulate", str(base / "lf.exr"), "-o", str(out), *args])
    return rc, capsys.readouterr().err, out


@pytest.mark.parametrize("well", ["1e-300", "0.5"])
def test_simulate_refuses_a_full_well_below_one_electron(base, tmp_path, capsys, well):
    rc, err, out = _simulate(base, tmp_path, capsys, "--size", "4", "--views", "3", "--full-well", well)
    assert rc == 2 and one_line_error(err) and "full_well must be at least 1 electron" in err, err
    assert not out.exists()
    with pytest.raises(LfsimError, match="full_well must be at least 1 electron"):
        Prototype.typical(full_well=float(well))
    assert Prototype.typical(full_well=1.0).full_well == 1.0 and Prototype.typical(full_well=None).full_well is None


@pytest.mark.parametrize("args, smallest", [
    (["--size", "1"], "2x2"), (["--size", "3", "--design", "pinhole"], "5x5"),
])
def test_simulate_refuses_a_size_too_small_for_its_calibration_and_states_the_smallest(base, tmp_path, capsys,
                                                                                       args, smallest):
    rc, err, out = _simulate(base, tmp_path, capsys, *args)
    assert rc == 2 and one_line_error(err), err
    assert "too small for the calibration it records" in err and f"every view sees two is {smallest}" in err, err
    assert not out.exists()
    n = int(smallest[0])
    rc, err, out = _simulate(base, tmp_path, capsys, "--size", str(n), *args[2:], "--preset", "ideal")
    assert rc == 0, err


@pytest.mark.parametrize("args, match", [
    (["--full-well", "1"], "frames saturated"),
    (["--calibration-exposure", "3"], "frames saturated"),
    (["--views", "5", "--size", "2", "1"], "do not match the displayed pattern"),
])
def test_simulate_writes_no_folder_its_own_check_refuses(base, tmp_path, capsys, args, match):
    sizes = [] if "--views" in args else ["--views", "3", "--size", "6"]   # each option once (a repeat is refused)
    rc, err, out = _simulate(base, tmp_path, capsys, *sizes, *args)
    assert rc == 2 and one_line_error(err), err
    assert "not written, its recording fails the rig check: " in err and match in err, err
    assert not out.exists()


def test_what_simulate_writes_its_check_accepts(base, tmp_path, capsys):
    from lfsim.cli import main

    rc, err, out = _simulate(base, tmp_path, capsys, "--views", "3", "--size", "6", "--train", str(base / "lf.exr"))
    assert rc == 0, err
    assert main(["rig", "check", str(out)]) == 0 and capsys.readouterr().out.endswith("ok\n")
