"""Cases from an eighth pass over hostile input: options a method or a parser silently dropped,
a sensor that records nothing, shot and iteration counts beyond what is sane, outputs nested in
(or taking the place of) another lfsim folder, priors and calibrations off by orders of
magnitude, rig.json sensor fields without bounds, and three messages that did not name the cause."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from lfsim.cli import main
from lfsim.errors import LfsimError
from lfsim.io import Capture, read_lightfield

from .conftest import assert_refused, one_line_error


# -- 1. no-angle has no patches: --stride / --patch are refused, not ignored --------------------

@pytest.mark.parametrize("extra, named", [(["--stride", "5"], "--stride sets"), (["--patch", "5"], "--patch sets"),
                                          (["--stride", "3", "--patch", "5"], "--stride and --patch set")])
def test_no_angle_refuses_the_patch_options_it_would_ignore(base, tmp_path, capsys, extra, named):
    argv = ["reconstruct", str(base / "cap0"), "dct", "-o", str(tmp_path / "r.exr"), "--method", "no-angle", *extra]
    assert_refused(tmp_path, capsys, argv, f"{named} the patches of a reconstruction; method 'no-angle' has none")
    # with --truth the same options set the linear-MMSE baseline's patches: honoured
    assert main(argv + ["--truth", str(base / "lf.exr"), "--border", "1"]) == 0, capsys.readouterr().err


# -- 2. a sensor that records no signal ---------------------------------------------------------

@pytest.mark.parametrize("extra, said", [
    (["--bits", "1"], "1-bit quantisation leaves no signal: every pixel reads 0"),
    (["--exposure", "100"], "every pixel saturates"),
    (["--noise", "0.002", "--exposure", "1e-9"], "the read noise (0.002 of the white level) buries the signal"),
])
def test_a_capture_that_would_record_nothing_is_refused(base, tmp_path, capsys, extra, said):
    """--bits 1 quantised the whole capture to 0 without a word (its signal peaks below half a
    step); an exposure that saturates every pixel, or a read noise that buries the whole image,
    record nothing either."""
    argv = ["capture", str(base / "lf.exr"), "-o", str(tmp_path / "c"), "--design", "random", *extra]
    assert_refused(tmp_path, capsys, argv, said)


def test_a_coarse_adc_that_still_sees_the_signal_records_it(base, tmp_path, capsys):
    from lfsim.sensor import SensorModel

    assert main(["capture", str(base / "lf.exr"), "-o", str(tmp_path / "c"), "--design", "random", "--bits", "2"]) == 0
    assert len(np.unique(Capture.load(str(tmp_path / "c")).images)) > 1
    flat = np.full((4, 6, 6, 1), 0.2, np.float32)   # a uniform scene records as uniform, at any bit depth
    assert np.ptp(SensorModel(bits=1).apply(flat, np.random.default_rng(0))) == 0


# -- 3. iteration counts --------------------------------------------------------------------------

@pytest.mark.parametrize("argv, said", [
    (["learn", "{lf}", "-o", "{tmp}/d.npz", "--epochs", "2147483647"], "--epochs: must be an integer in [1, 1000]"),
    (["learn", "{lf}", "-o", "{tmp}/d.npz", "--random", "2000000000"], "--random: must be an integer in [1, 10000000]"),
    (["learn", "{lf}", "-o", "{tmp}/d.npz", "--coreset", "2000000000"], "--coreset: must be an integer in [1, 500000]"),
    (["reconstruct", "{cap}", "dct", "-o", "{tmp}/r.exr", "--solver", "fista", "--max-iter", "100000"],
     "--max-iter: must be an integer in [1, 10000]"),
    (["optimise-mask", "{dict}", "-o", "{tmp}/m.npz", "--iterations", "2147483647"],
     "--iterations: must be an integer in [1, 10000]"),
    (["optimise-mask", "{dict}", "-o", "{tmp}/m.npz", "--binary", "--swaps", "2147483647"],
     "--swaps: must be an integer in [0, 100000]"),
])
def test_iteration_counts_are_bounded_to_what_is_sane(base, tmp_path, capsys, argv, said):
    """--epochs 2147483647 ran (a sweep over the training patches each) until killed."""
    argv = [a.format(lf=base / "lf.exr", cap=base / "cap0", dict=base / "dict.npz", tmp=tmp_path) for a in argv]
    assert_refused(tmp_path, capsys, argv, said)


# -- 4. one shot bound, whatever says how many shots -------------------------------------------

@pytest.mark.parametrize("key", ["tiles", "aperture_codes"])
def test_a_mask_file_of_more_shots_than_the_bound_is_refused(base, tmp_path, capsys, key):
    codes = np.random.default_rng(0).uniform(0.2, 0.8, (80, 5, 5)).astype(np.float32)
    np.savez(tmp_path / "m80.npz", **({"tile": codes[0], "tiles": codes} if key == "tiles" else {key: codes}))
    assert_refused(tmp_path, capsys, ["capture", str(base / "lf.exr"), "-o", str(tmp_path / "c"), "--design", "custom",
                                      "--mask", str(tmp_path / "m80.npz")],
                   f"m80.npz: its '{key}' (one per shot): 80 shots, more than the 64")


def test_the_shot_bound_holds_for_designs_operators_and_capture_folders(base, tmp_path, capsys):
    from lfsim.optics import PixelwiseOperator, get_design
    from lfsim.optics.designs import MaskPerShot
    from lfsim.optics.pixelwise import MAX_SHOTS

    with pytest.raises(LfsimError, match="65 shots, more than the 64"):
        get_design("random", shots=MAX_SHOTS + 1)
    with pytest.raises(LfsimError, match="65 shots, more than the 64"):
        MaskPerShot(tiles=[[[0.5, 0.25], [0.75, 0.5]]] * (MAX_SHOTS + 1))
    with pytest.raises(LfsimError, match="65 shots, more than the 64"):
        PixelwiseOperator(np.full((MAX_SHOTS + 1, 1, 1, 2, 2), 0.5, np.float32))
    assert PixelwiseOperator(np.full((MAX_SHOTS, 1, 1, 2, 2), 0.5, np.float32)).oshape[0] == MAX_SHOTS
    # a capture folder holding 65 shots (written by hand: lfsim writes none)
    c = tmp_path / "c65"
    shutil.copytree(base / "cap0", c)
    z = dict(np.load(c / "operator.npz"))
    np.savez(c / "operator.npz", **{**z, "weights": np.repeat(z["weights"], MAX_SHOTS + 1, axis=0)})
    meta = json.loads((c / "capture.json").read_text())
    (c / "capture.json").write_text(json.dumps({**meta, "shots": MAX_SHOTS + 1, "design": None}))
    for s in range(1, MAX_SHOTS + 1):
        shutil.copy(c / "shot_00.exr", c / f"shot_{s:02d}.exr")
    assert_refused(tmp_path, capsys, ["info", str(c)], "65 shots, more than the 64")
    with pytest.raises(LfsimError, match=r"c65/operator.npz: .*65 shots, more than the 64"):
        Capture.load(str(c))


# -- 5. a single-valued option given twice ---------------------------------------------------------

@pytest.mark.parametrize("argv, option", [
    (["reconstruct", "{cap}", "dct", "-o", "{tmp}/r.exr", "--stride", "3", "--stride", "4"], "--stride"),
    (["capture", "{lf}", "-o", "{tmp}/a", "-o", "{tmp}/b", "--design", "random"], "-o/--output"),
    (["capture", "{lf}", "-o", "{tmp}/a", "--design", "random", "--force", "--force"], "--force"),
    (["rig", "simulate", "{lf}", "-o", "{tmp}/r", "--size", "12", "12", "--size", "8"], "--size"),
    (["learn", "{lf}", "-o", "{tmp}/d.npz", "--patch", "3", "--patch", "5"], "--patch"),
])
def test_a_single_valued_option_given_twice_is_refused(base, tmp_path, capsys, argv, option):
    """argparse kept the last value without a word; every lfsim parser now refuses the repeat."""
    argv = [a.format(lf=base / "lf.exr", cap=base / "cap0", tmp=tmp_path) for a in argv]
    assert_refused(tmp_path, capsys, argv, f"argument {option}: given more than once")


def test_every_single_valued_option_of_every_command_refuses_a_repeat():
    """The rule is the parser's, not each option's: every store-like action of every (sub)command
    is one that refuses a repeat; options that gather values say so (append / extend)."""
    import argparse

    from lfsim.cli import _Once, build_parser

    single = (argparse._StoreAction, argparse._StoreConstAction)
    seen = 0

    def walk(p):
        nonlocal seen
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for child in a.choices.values():
                    walk(child)
            elif a.option_strings and isinstance(a, single):
                assert isinstance(a, _Once), f"{p.prog} {a.option_strings[-1]}: a repeat would silently win"
                seen += 1

    walk(build_parser())
    assert seen > 100


def test_repeated_training_sources_add_up(base, tmp_path, capsys):
    """--train A --train B kept B only; the sources now accumulate (as --train A B does)."""
    lf = str(base / "lf.exr")
    assert main(["rig", "simulate", lf, "-o", str(tmp_path / "r"), "--size", "12", "12", "--preset", "ideal",
                 "--dark-frames", "0", "--views", "5", "--train", lf, "--train", lf]) == 0, capsys.readouterr().err
    assert len(json.loads((tmp_path / "r" / "rig.json").read_text())["training"]) == 2


# -- 6. outputs never nest in, nor take the place of, another lfsim folder -------------------------

NESTED = [
    (["rig", "training", "rig0", "-o", "cap0/t"], "lies inside the capture folder"),
    (["rig", "training", "rig0", "-o", "cap0"], "lies inside the capture folder"),
    (["rig", "training", "rig0", "-o", "rig_inf"], "is an lfsim rig folder (it holds rig.json)"),
    (["rig", "training", "rig0", "-o", "rig_inf/train"], "lies inside the rig folder"),
    (["rig", "calibrate", "rig0", "-o", "cap0/cal.npz"], "lies inside the capture folder"),
    (["rig", "calibrate", "rig0", "-o", "rig_inf/cal.npz"], "lies inside the rig folder"),
    (["capture", "lf.exr", "-o", "cap0/sub", "--design", "random"], "lies inside the capture folder"),
    (["capture", "lf.exr", "-o", "rig_inf/sub", "--design", "random"], "lies inside the rig folder"),
    (["capture", "lf.exr", "-o", "rig_inf", "--design", "random", "--force"],
     "is an lfsim rig folder (it holds rig.json), not a capture folder"),
    (["rig", "capture", "rig0", "-o", "rig_inf/c"], "lies inside the rig folder"),
    (["rig", "simulate", "lf.exr", "-o", "cap0", "--force"], "not a rig folder (no rig.json)"),
    (["reconstruct", "cap_list", "dct", "-o", "cap0/r.exr"], "lies inside the capture folder"),
]


@pytest.mark.parametrize("argv, said", NESTED, ids=[" ".join(a) for a, _ in NESTED])
def test_an_output_never_nests_in_or_takes_the_place_of_another_lfsim_folder(ws, capsys, argv, said):
    assert_refused(ws, capsys, argv, said)


def test_a_rig_folder_still_takes_the_light_fields_its_rig_json_names(ws):
    """A rig.json may name a training light field inside its folder (FORMAT.md): writing one
    there stays allowed, as does a file output outside every data folder."""
    from lfsim.io import write_lightfield

    lf = read_lightfield("lf.exr")
    write_lightfield("rig_inf/train.exr", lf)
    write_lightfield("outside/r.exr", lf)
    assert os.path.isfile("rig_inf/train.exr") and os.path.isfile("outside/r.exr")


# -- 7. learning is scale-equivariant ---------------------------------------------------------------

def test_learning_gives_the_same_dictionary_for_radiance_in_any_units(base):
    """A light field x 1e-6 failed after every epoch (its second moments below the stored floor)
    and lost its disparity prior at x 1e-3; learning now divides by the training level (a power
    of two, exact), so atoms, errors and the sheared prior do not depend on the units."""
    from lfsim.atoms.training import learn_dictionary
    from lfsim.lightfield import LightField

    lf = read_lightfield(str(base / "lf.exr"))
    kw = dict(patch=3, atoms=20, coreset_size=100, epochs=1)
    a = learn_dictionary([lf], **kw)
    b = learn_dictionary([LightField(lf.data * np.float32(1e-6))], **kw)
    assert a.meta["training_level"] == 1.0 and b.meta["training_level"] == 2.0 ** -20
    assert np.allclose(a.atoms, b.atoms, atol=1e-5)
    assert b.meta["train_error"] == pytest.approx(a.meta["train_error"], rel=1e-5)
    assert b.sheared.rho == pytest.approx(a.sheared.rho, rel=1e-5)
    assert b.sheared.meta["disparity_range"] == a.sheared.meta["disparity_range"] is not None


# -- 8. a calibration's dark scans are named ----------------------------------------------------------

def test_dark_calibration_scans_are_named_not_blamed_on_the_light_field(ws, capsys):
    """Scans of one pattern x 1e-20 passed rig check (correlation cannot see a scale); the
    calibrated operator passed 1e-20 of the light and the reconstruction was refused as an
    'implausibly large radiance' of the light field.  The scans are refused, naming their
    exposure and files."""
    from PIL import Image

    from lfsim.io.exr import write_image

    rig = ws / "rig8"
    shutil.copytree("rig0", rig)
    spec = json.loads((rig / "rig.json").read_text())
    for f in spec["calibration"]["scans"]["mask_00"]:
        a = np.asarray(Image.open(rig / f["file"]), np.float32)
        os.unlink(rig / f["file"])
        f["file"] = f["file"][:-4] + ".exr"
        write_image(str(rig / f["file"]), a[..., None] * np.float32(1e-20))   # a rig folder takes its frames
    (rig / "rig.json").write_text(json.dumps(spec))
    said = "calibration scans of pattern 'mask_00' are nearly black (mean transmission "
    for argv in (["rig", "check", "rig8"], ["rig", "calibrate", "rig8", "-o", "cal.npz"],
                 ["rig", "capture", "rig8", "-o", "rc"]):
        assert_refused(ws, capsys, argv, said)
    main(["rig", "check", "rig8"])
    err = capsys.readouterr().err
    exposure = spec["calibration"]["scans"]["mask_00"][0]["exposure"]
    assert "1e-20 of the displayed pattern's nominal 0.532" in err, err
    assert f"calibration.scans.mask_00[*].exposure in rig.json: {exposure:g}" in err, err
    assert "pin_0_0.exr and 24 more" in err and "light field" not in err, err


# -- 9. rig.json sensor fields have bounds --------------------------------------------------------------

@pytest.mark.parametrize("sensor, said", [
    ({"gamma": 1e300}, "sensor: gamma must lie in [0.1, 10]"),
    ({"gamma": 1e-300}, "sensor: gamma must lie in [0.1, 10]"),
    ({"encoding": "gamma", "gamma": 1e300}, "sensor: gamma must lie in [0.1, 10]"),
    ({"encoding": "gamma", "white_level": 1e300}, "sensor: white level must lie in (0, 4294967295]"),
])
def test_a_rig_sensor_field_beyond_its_range_is_refused_by_name(ws, capsys, sensor, said):
    """gamma 1e300 passed the schema: with a gamma encoding the scans then 'did not match the
    displayed pattern'; a white level of 1e300 made the flat field 'nearly black'."""
    rig = ws / "rig9"
    shutil.copytree("rig0", rig)
    spec = json.loads((rig / "rig.json").read_text())
    spec["sensor"].update(sensor)
    (rig / "rig.json").write_text(json.dumps(spec))
    assert_refused(ws, capsys, ["rig", "check", "rig9"], f"rig9/rig.json: {said}")


def test_the_raw_sensor_and_the_rig_reader_share_the_file_sides_bounds():
    from lfsim.sensor import MAX_GAMMA, FileCoding, RawSensor

    for bad in ({"gamma": 20.0}, {"gamma": float("nan")}, {"file_bits": 12}):
        with pytest.raises(LfsimError, match="sensor: (gamma|file_bits)"):
            RawSensor(**bad)
        with pytest.raises(LfsimError, match="sensor: (gamma|file_bits)"):
            FileCoding(4095.0, **bad)
    assert FileCoding(4095.0, gamma=MAX_GAMMA).gamma == MAX_GAMMA


# -- 10. an unknown scale_unit is named with the values it may take ------------------------------------

def test_an_unknown_scale_unit_names_the_field_and_its_values(base, tmp_path):
    """A bogus scale_unit was reported as 'contrast scales are absolute (learned by an earlier
    lfsim)'; it is refused on load, naming the field and the two units there are."""
    from lfsim.atoms import Dictionary
    from lfsim.atoms.bases import dct4
    from lfsim.atoms.sheared import capture_prior
    from lfsim.solve.baselines import view_mean

    cap = Capture.load(str(base / "cap0"))
    pr = capture_prior(view_mean(cap.operator, cap.images)[..., 0], patch=3, disparities=[-1.0, 0.0, 1.0])
    D = Dictionary(dct4((3, 3, 5, 5)), (3, 3, 5, 5), {"kind": "dct"}, sheared=pr)
    D.save(str(tmp_path / "d.npz"))
    z = dict(np.load(tmp_path / "d.npz"))
    h = json.loads(str(z["header"]))
    for unit, ok in (("furlongs", False), (7, False), ("absolute", True), ("no-angle image power", True)):
        h["sheared_prior"]["scale_unit"] = unit
        np.savez(tmp_path / "e.npz", **{**z, "header": np.array(json.dumps(h))})
        if ok:
            assert Dictionary.load(str(tmp_path / "e.npz")).sheared.meta["scale_unit"] == unit
            continue
        with pytest.raises(LfsimError, match=rf"e.npz: sheared prior: its scale_unit is '{unit}', not one lfsim "
                                             r"knows: 'no-angle image power' \(relative .*'absolute' \(an earlier"):
            Dictionary.load(str(tmp_path / "e.npz"))
    with pytest.raises(LfsimError, match="its scale_unit is 'furlongs'"):
        Dictionary(dct4((3, 3, 5, 5)), (3, 3, 5, 5), {}, sheared=pr.replace(meta={**pr.meta, "scale_unit": "furlongs"}))


# -- 11. a stated read noise: it scales with the units, or the mismatch is refused --------------------

def test_every_method_is_scale_equivariant_with_a_stated_read_noise(rng):
    """tests/robustness/test_scores.py proves equivariance for noiseless captures.  With a read
    noise stated the noise is absolute (units of the white level): images x k under an exposure
    / k (the same sensor, other units) reconstruct to k times the light field by every method;
    images x 1e-30 whose metadata still says 0.002 (a noise 1e27 times the images) are refused
    by every method that uses the noise, naming it (the linear MMSE returned zeros), and scale
    in the others."""
    from scipy.ndimage import gaussian_filter

    from lfsim.atoms import Dictionary, analytic_dictionary
    from lfsim.atoms.sheared import train_sheared_prior
    from lfsim.capture import simulate_capture
    from lfsim.lightfield import LightField
    from lfsim.optics import get_design
    from lfsim.sensor import SensorModel
    from lfsim.solve import reconstruct
    from lfsim.solve.reconstruct import RECONSTRUCTIONS

    t = gaussian_filter(rng.standard_normal((18, 22)), 1.5)
    t = np.clip(0.5 + 0.1 * t / t.std(), 0.05, None)
    lf = np.stack([np.roll(t, u - 2, 1) for u in range(5)])
    lf = np.ascontiguousarray(np.broadcast_to(lf[None, :, :, :, None], (5, 5, 18, 22, 1))[..., 2:20, :], np.float32)
    cap = simulate_capture(LightField(lf), get_design("random", shear=0.5), SensorModel(read_noise=0.002), 0)
    D = analytic_dictionary("dct", (3, 3, 5, 5))
    D = Dictionary(D.atoms, D.patch_shape, D.meta, rng.uniform(0, 1, (225, 50)).astype(np.float32) / 7)
    D.sheared = train_sheared_prior([lf[..., 0]], patch=3, fit_size=18)
    k = 1e4
    units = Capture(cap.images * np.float32(k), cap.operator,
                    {**cap.meta, "sensor": {**cap.meta["sensor"], "exposure": 1.0 / k}})
    faint = Capture(cap.images * np.float32(1e-30), cap.operator, cap.meta)
    refused = set()
    for method in RECONSTRUCTIONS:
        kw = {"sparsity": 4} if method.startswith("atoms") else {}
        a, _ = reconstruct(cap, D, method=method, stride=3, **kw)
        peak = float(np.abs(a.data).max())
        b, _ = reconstruct(units, D, method=method, stride=3, **kw)
        assert float(np.abs(b.data / k - a.data).max()) / peak < 1e-3, method
        try:
            c, _ = reconstruct(faint, D, method=method, stride=3, **kw)
        except LfsimError as e:
            assert "states a read noise of 0.002 of the white level" in str(e), (method, e)
            refused.add(method)
            continue
        assert float(np.abs(c.data / 1e-30 - a.data).max()) / peak < 1e-3, method
    assert {"lmmse", "sheared", "sheared-capture"} <= refused and "no-angle" not in refused


# -- 12. messages that named the wrong thing, and libraries' stray lines --------------------------------

def test_a_data_folder_variable_naming_a_device_says_so_once(monkeypatch, capsys):
    monkeypatch.setenv("LFSIM_SHARED_LIGHTFIELDS", os.devnull)
    assert main(["data"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "names a special file (a device, pipe or socket), not a folder;" in err, err
    assert "not a folder, not a folder" not in err


def test_gif_views_are_named_as_a_format_lfsim_does_not_read(tmp_path, capsys, monkeypatch):
    """``lfsim info`` on a folder of GIF views said "no image files"; on one GIF, "Unable to open"."""
    from PIL import Image

    (tmp_path / "gifs").mkdir()
    for k in range(4):
        Image.fromarray(np.full((8, 8), 40 * k, np.uint8)).save(tmp_path / "gifs" / f"view_{k:02d}.gif")
    (tmp_path / "empty").mkdir()
    monkeypatch.chdir(tmp_path)
    for argv, said in ((["info", "gifs"], "gifs: no view images lfsim reads: it holds 4 .gif file(s) (view_00.gif ...), "
                                          "a format lfsim does not read as views"),
                       (["import", "gifs", "-o", "x.exr"], "it holds 4 .gif file(s)"),
                       (["import", "gifs", "-o", "x.exr", "--pattern", "view_{k:02d}.gif"],
                        ".gif files are not a format lfsim reads as views"),
                       (["info", "gifs/view_00.gif"], "view_00.gif: a GIF image, not an OpenEXR file"),
                       (["capture", "gifs/view_00.gif", "-o", "c", "--design", "random"], "a GIF image, not an OpenEXR"),
                       (["info", "empty"], "empty: no view images: it holds no files")):
        assert_refused(tmp_path, capsys, argv, said)


def test_an_openmp_variable_the_runtime_rejects_is_refused_before_any_work(base, tmp_path, capsys, monkeypatch):
    """OMP_NUM_THREADS=abc made libgomp print 'Invalid value for environment variable' in the
    middle of a reconstruction (and ignore it); the runtime's verdict is now one line, up front."""
    import ctypes.util

    if ctypes.util.find_library("gomp") is None:
        pytest.skip("no OpenMP runtime (libgomp) here")
    monkeypatch.setenv("OMP_NUM_THREADS", "abc")
    assert_refused(tmp_path, capsys, ["info", str(base / "cap0")],
                   "OMP_NUM_THREADS='abc': the OpenMP runtime rejects this value")
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    assert main(["info", str(base / "cap0")]) == 0


def test_drjit_prints_nothing_of_its_own_when_its_llvm_is_unusable(tmp_path):
    """With DRJIT_LIBLLVM_PATH naming no library drjit printed 'jit_find_library(): Unable to load'
    and 'jitc_llvm_init(): LLVM API initialization failed' on stderr beside lfsim's own warning."""
    env = {**os.environ, "DRJIT_LIBLLVM_PATH": str(tmp_path)}
    r = subprocess.run([sys.executable, "-c", "import lfsim.render.setup, drjit; print('loaded')"],
                       capture_output=True, text=True, timeout=120, env=env, cwd=str(tmp_path))
    assert r.returncode == 0 and "loaded" in r.stdout, r.stderr
    assert "jit_find_library" not in r.stderr and "jitc_llvm_init" not in r.stderr, r.stderr
