"""Hostile input caught at its root: patches larger than the sensor refused before a basis is
built or a dictionary read, an L1 weight at which every code is zero, a capture whose shot is
saturated everywhere, a mask tile at the stated bound, and an EXR light field given where a
folder of views or a capture folder is expected."""

import os
import tracemalloc

import numpy as np
import pytest

from lfsim.atoms import bases, training
from lfsim.atoms.bases import dct4
from lfsim.atoms.dictionary import Dictionary
from lfsim.errors import LfsimError
from lfsim.io import write_lightfield
from lfsim.lightfield import LightField
from lfsim.optics import get_design
from lfsim.capture import simulate_capture
from lfsim.sensor import SensorModel

from .conftest import assert_refused


def _lf(V, U, n=12, C=1, seed=0):
    return LightField(np.random.default_rng(seed).uniform(0.1, 0.9, (V, U, n, n, C)).astype(np.float32))


@pytest.fixture
def no_basis_build(monkeypatch):
    """An analytic basis built (or a dictionary's atoms read) fails the test."""
    def built(*a, **k):
        raise AssertionError("a basis was built")

    for name in ("dct4", "haar4", "pca_basis"):
        monkeypatch.setattr(training, name, built)
        monkeypatch.setattr(bases, name, built)


# -- 1. patches larger than the sensor: refused before a basis is built or a file read ---------

@pytest.mark.parametrize("basis", ["dct", "haar", "pca"])
def test_an_analytic_basis_larger_than_the_sensor_is_never_built(tmp_path, capsys, no_basis_build, basis):
    write_lightfield(str(tmp_path / "lf.exr"), _lf(5, 5, 12))
    simulate_capture(_lf(5, 5, 12), get_design("random"), SensorModel(), 0).save(str(tmp_path / "cap"))
    said = "basis: patch 13 larger than the 12x12 sensor"
    assert_refused(tmp_path, capsys, ["reconstruct", str(tmp_path / "cap"), basis, "-o", str(tmp_path / "r.exr"),
                                      "--method", "atoms", "--patch", "13"], said)
    assert_refused(tmp_path, capsys, ["evaluate", str(tmp_path / "lf.exr"), "--dictionary", basis,
                                      "--patch", "13", "--method", "atoms"], said)


def test_a_dictionary_file_larger_than_the_sensor_is_refused_from_its_header(tmp_path, capsys, monkeypatch):
    Dictionary(dct4((13, 13, 2, 2)), (13, 13, 2, 2), {"kind": "dct"}).save(str(tmp_path / "d.npz"))
    simulate_capture(_lf(2, 2, 12), get_design("random"), SensorModel(), 0).save(str(tmp_path / "cap"))
    monkeypatch.setattr(Dictionary, "__post_init__", lambda self: pytest.fail("the atoms were read"))
    assert_refused(tmp_path, capsys, ["reconstruct", str(tmp_path / "cap"), str(tmp_path / "d.npz"), "-o",
                                      str(tmp_path / "r.exr"), "--method", "atoms"],
                   "d.npz: patch 13 larger than the 12x12 sensor")


def test_the_library_resolves_with_the_same_check():
    with pytest.raises(LfsimError, match="the dct basis: patch 8 larger than the 9x7 sensor"):
        training.resolve_dictionary("dct", (8, 8, 5, 5), sensor=(7, 9))
    assert training.resolve_dictionary("dct", (7, 7, 2, 2), sensor=(7, 9)).p == 7


@pytest.mark.parametrize("basis", ["dct", "haar", "pca"])
def test_the_basis_memory_estimate_covers_the_build(basis):
    ps, N = (7, 7, 3, 3), 600
    n = int(np.prod(ps))
    X = np.random.default_rng(0).random((N, n)).astype(np.float32)
    tracemalloc.start()
    try:
        training.analytic_dictionary(basis, ps, X if basis == "pca" else None)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak <= training.basis_memory(basis, n, N if basis == "pca" else 0)


# -- 2. an L1 weight at which every code is zero ------------------------------------------------

@pytest.mark.parametrize("solver", ["lasso", "fista"])
def test_a_lam_at_which_every_code_is_zero_is_refused_before_the_capture_is_read(tmp_path, capsys, solver):
    Dictionary(dct4((3, 3, 5, 5)), (3, 3, 5, 5), {"kind": "dct"}).save(str(tmp_path / "d.npz"))
    assert_refused(tmp_path, capsys, ["reconstruct", str(tmp_path / "absent"), str(tmp_path / "d.npz"), "-o",
                                      str(tmp_path / "r.exr"), "--method", "atoms", "--solver", solver, "--lam", "1"],
                   "lam 1 is relative to each patch's norm: from 1 on every code is zero")


def test_the_library_refuses_the_same_lam():
    from lfsim.solve.reconstruct import make_reconstructor, solver_lam

    with pytest.raises(LfsimError, match="from 1 on every code is zero"):
        make_reconstructor("atoms", Dictionary(dct4((3, 3, 2, 2)), (3, 3, 2, 2)), solver="lasso", lam=1.0)
    with pytest.raises(LfsimError, match="from 1 on every code is zero"):
        solver_lam("fista", 1.5)
    assert solver_lam("lasso", 0.999) == 0.999 and solver_lam("omp", None) is None


# -- 3. a capture whose shots are saturated everywhere -------------------------------------------

def _saturated(tmp_path, sensor, value=1.0, shots=1):
    from lfsim.io import Capture
    from lfsim.io.exr import read_image, write_image

    cap = simulate_capture(_lf(5, 5, 12), get_design("random", shots=shots), sensor, 0)
    folder = tmp_path / "cap"
    cap.save(str(folder))
    for s in range(shots):
        path = str(folder / f"shot_{s:02d}.exr")
        img, meta = read_image(path)
        write_image(str(tmp_path / "x.exr"), np.full_like(img, value), meta)
        os.replace(tmp_path / "x.exr", path)
    return Capture, str(folder)


@pytest.mark.parametrize("exposure", [1.0, 2.0])
def test_a_capture_saturated_everywhere_is_refused_on_loading(tmp_path, capsys, exposure):
    Capture, folder = _saturated(tmp_path, SensorModel(read_noise=0.002, exposure=exposure), 1.0 / exposure)
    with pytest.raises(LfsimError, match=f"every pixel reads {1 / exposure:g}, where the optics vary: the sensor "
                                         "saturates and every pixel saturated"):
        Capture.load(folder)
    Dictionary(dct4((3, 3, 5, 5)), (3, 3, 5, 5), {"kind": "dct"}).save(str(tmp_path / "d.npz"))
    assert_refused(tmp_path, capsys, ["reconstruct", folder, str(tmp_path / "d.npz"), "-o", str(tmp_path / "r.exr")],
                   "would record nothing")


def test_a_saturated_capture_is_refused_by_the_rule_the_capture_command_uses(tmp_path, monkeypatch):
    Capture, folder = _saturated(tmp_path, SensorModel())
    seen = []
    real = SensorModel.check_signal
    monkeypatch.setattr(SensorModel, "check_signal", lambda self, *a, **k: seen.append(a) or real(self, *a, **k))
    with pytest.raises(LfsimError):
        Capture.load(folder)
    assert seen


@pytest.mark.parametrize("sensor, value", [(SensorModel(saturate=False), 1.0), (SensorModel(), 0.0),
                                           (SensorModel(), 0.3), (SensorModel(), 4095.0)])
def test_a_constant_capture_is_read_where_nothing_says_it_saturated(tmp_path, sensor, value):
    """A sensor that does not clip, a black recording, one below the white level, and raw counts
    (whose white level is not known) are what they say."""
    Capture, folder = _saturated(tmp_path, sensor, value)
    assert np.all(Capture.load(folder).images == np.float32(value))


# -- 4. a mask tile at the stated bound: the .npy header is not counted against it ---------------

def test_a_mask_tile_of_the_stated_largest_size_is_read(tmp_path):
    from lfsim.design.maskfile import load_mask

    np.savez_compressed(tmp_path / "m.npz", tile=np.full((4096, 4096), 0.5, np.float32))
    assert load_mask(str(tmp_path / "m.npz"))["tile"].shape == (4096, 4096)
    np.savez_compressed(tmp_path / "over.npz", tile=np.full((4096, 4097), 0.5, np.float32))
    with pytest.raises(LfsimError, match="member 'tile.npy' inflates to .* more than the 64 MiB a mask file"):
        load_mask(str(tmp_path / "over.npz"))


def test_the_bound_is_on_the_array_not_its_header(tmp_path):
    from lfsim.data import check_npz_sizes

    np.savez(tmp_path / "a.npz", a=np.zeros(1000, np.float32))
    check_npz_sizes(str(tmp_path / "a.npz"), "test", {"a": 4000})
    with pytest.raises(LfsimError, match="member 'a.npy'"):
        check_npz_sizes(str(tmp_path / "a.npz"), "test", {"a": 3999})


# -- 5. a folder of EXR light fields given where a folder of views is read -----------------------

def test_a_folder_of_exr_light_fields_is_named_for_what_it_holds(tmp_path, capsys):
    d = tmp_path / "exrs"
    d.mkdir()
    write_lightfield(str(d / "a.exr"), _lf(3, 3, 8))
    write_lightfield(str(d / "b.exr"), _lf(3, 3, 8))
    said = f"{d}: a folder of EXR light fields (a.exr, b.exr), not of view images; give the .exr file itself"
    assert_refused(tmp_path, capsys, ["info", str(d)], said)
    assert_refused(tmp_path, capsys, ["import", str(d), "-o", str(tmp_path / "o.exr")], said)
    assert_refused(tmp_path, capsys, ["evaluate", str(d), "--dictionary", "dct", "--patch", "3"], said)


def test_a_folder_of_views_beside_an_exr_light_field_still_imports(tmp_path):
    from PIL import Image
    from lfsim.io import load_lightfield

    d = tmp_path / "views"
    d.mkdir()
    rng = np.random.default_rng(0)
    for v in range(3):
        for u in range(3):
            Image.fromarray(rng.integers(0, 255, (8, 8, 3), np.uint8)).save(d / f"view_{v}_{u}.png")
    write_lightfield(str(d / "a.exr"), _lf(3, 3, 8))
    assert load_lightfield(str(d)).shape[:2] == (3, 3)


# -- 6. a light field EXR given as a capture folder ----------------------------------------------

def test_a_light_field_given_as_a_capture_is_named_for_what_it_is(tmp_path, capsys):
    write_lightfield(str(tmp_path / "lf.exr"), _lf(5, 5, 12))
    Dictionary(dct4((3, 3, 5, 5)), (3, 3, 5, 5), {"kind": "dct"}).save(str(tmp_path / "d.npz"))
    lf = str(tmp_path / "lf.exr")
    assert_refused(tmp_path, capsys, ["reconstruct", lf, str(tmp_path / "d.npz"), "-o", str(tmp_path / "r.exr")],
                   f"{lf}: a light field EXR, not a capture folder; make a capture of it with lfsim capture")
    (tmp_path / "notes.txt").write_text("x\\n")
    assert_refused(tmp_path, capsys, ["reconstruct", str(tmp_path / "notes.txt"), str(tmp_path / "d.npz"), "-o",
                                      str(tmp_path / "r.exr")], "notes.txt: a file, not a capture folder")


def test_the_read_back_rule_of_the_sensor():
    flat = np.full((1, 4, 4, 1), 0.5, np.float32)
    with pytest.raises(LfsimError, match="every pixel saturated"):
        SensorModel().check_signal(None, flat)              # a clipping sensor, units not known: any one value
    with pytest.raises(LfsimError, match="3-bit sensor clipped or rounded"):
        SensorModel(bits=3, saturate=False).check_signal(None, flat)
    SensorModel().check_signal(None, flat, white=1.0)      # below the white level: a measurement
    with pytest.raises(LfsimError, match="every pixel saturated"):
        SensorModel(exposure=2.0).check_signal(None, flat, white=0.5)
    SensorModel(saturate=False).check_signal(None, flat)   # a sensor that does not clip
    SensorModel().check_signal(None, flat * 0)             # black
