"""Cases from a fourth pass over hostile input: capture manifests whose entries contradict the
files or the rules their writer follows, designs whose tile is not a period, sensor settings the
arithmetic cannot carry, operators of the wrong number type, dictionaries of repeated atoms and
a rig whose flat-field radiance is absurd."""

import json
import shutil

import numpy as np
import pytest

from lfsim.errors import LfsimError
from lfsim.io import Capture


def _tampered(base, tmp_path, edit):
    c = tmp_path / "c"
    shutil.copytree(base / "cap0", c)
    d = json.loads((c / "capture.json").read_text())
    edit(d)
    (c / "capture.json").write_text(json.dumps(d))
    return str(c)


@pytest.mark.parametrize("edit, match", [
    (lambda d: d.clear(), "no 'shots' or 'lf_shape' entry"),
    (lambda d: d.pop("lf_shape"), "no 'lf_shape' entry"),
    (lambda d: d.update(tau=float("nan")), "'tau'.*finite positive"),
    (lambda d: d.update(tau=0.123), "tau 0.123 does not match the operator's mean transmission"),
    (lambda d: d.update(geometry=[]), "'geometry' must be an object"),
    (lambda d: d.update(saturated_fraction=2), "'saturated_fraction' must be a fraction"),
    (lambda d: d["design"].update(tile=-1), "design does not build: .*tile must be"),
    (lambda d: d["design"].update(kind="lenslet"), "design does not build"),
])
def test_a_manifest_that_contradicts_its_writer_is_refused_by_entry(base, tmp_path, edit, match):
    with pytest.raises(LfsimError, match=match):
        Capture.load(_tampered(base, tmp_path, edit))


def test_the_untouched_manifest_still_loads(base, tmp_path):
    cap = Capture.load(_tampered(base, tmp_path, lambda d: None))
    assert abs(cap.meta["tau"] - cap.operator.tau()) < 1e-6


@pytest.mark.parametrize("tile", [-1, 0, 2.5, [3], [3, 0], "11", True])
def test_a_tile_that_is_not_a_period_is_refused(tile):
    from lfsim.optics import get_design

    with pytest.raises(LfsimError, match="tile must be None, a positive integer or two of them"):
        get_design("random").replace(tile=tile)


def test_tiles_that_are_periods_are_kept():
    from lfsim.optics import get_design

    assert get_design("random").replace(tile=[3, 4]).tile == (3, 4)
    assert get_design("random").replace(tile=7.0).tile == 7
    assert get_design("random").replace(tile=None).tile is None


def test_sensor_noise_beyond_the_sensors_range_is_refused():
    from lfsim.rig import Prototype
    from lfsim.sensor import RawSensor

    assert RawSensor(bits=12, read_noise=4095, dsnu=4095).read_noise == 4095  # the edge is a sensor
    for name in ("read_noise", "dsnu"):
        with pytest.raises(LfsimError, match=f"{name} 1e\\+308 DN exceeds the 12-bit sensor's whole range"):
            RawSensor(bits=12, **{name: 1e308})
    with pytest.raises(LfsimError, match="gamma must lie in"):
        RawSensor(encoding="gamma", gamma=1e-300)
    with pytest.raises(LfsimError, match="lcos_gamma must lie in"):
        Prototype.ideal(lcos_gamma=1e-320)


@pytest.mark.parametrize("args, name", [
    (["--read-noise", "1e308"], "read_noise"), (["--dsnu", "1e308"], "dsnu"),
    (["--lcos-gamma", "1e-320"], "--lcos-gamma"), (["--encoding", "gamma", "--gamma", "1e-300"], "--gamma"),
])
def test_rig_simulate_refuses_settings_that_record_only_noise(base, tmp_path, capsys, args, name):
    from lfsim.cli import main

    assert main(["rig", "simulate", str(base / "lf.exr"), "-o", str(tmp_path / "r"), "--size", "12", "12",
                 "--views", "3", *args]) == 2
    assert name in capsys.readouterr().err and not (tmp_path / "r").exists()


@pytest.mark.parametrize("dtype, match", [
    (np.int32, "floating-point .* got int32"),
    (np.complex128, "its values are complex128, where lfsim writes float32"),
])
def test_an_operator_of_another_number_type_is_named_by_its_type(base, tmp_path, dtype, match):
    c = tmp_path / "c"
    shutil.copytree(base / "cap0", c)
    z = dict(np.load(c / "operator.npz"))
    z["weights"] = z["weights"].astype(dtype)
    np.savez(c / "operator.npz", **z)
    with pytest.raises(LfsimError, match=match):
        Capture.load(str(c))


def test_a_dictionary_of_repeated_atoms_is_refused_and_a_basis_is_not():
    from lfsim.atoms.bases import dct4
    from lfsim.atoms.dictionary import Dictionary

    B = dct4((3, 3, 3, 3)).astype(np.float32)
    assert Dictionary(B, (3, 3, 3, 3)).d == B.shape[1]
    rng = np.random.default_rng(0)
    assert Dictionary(rng.standard_normal((81, 400)).astype(np.float32), (3, 3, 3, 3)).d == 400  # overcomplete
    one = np.repeat(B[:, 1:2], 50, 1) * np.linspace(0.5, 2.0, 50, dtype=np.float32)[None]
    with pytest.raises(LfsimError, match="only 1 of its 50 atoms point in different directions"):
        Dictionary(one, (3, 3, 3, 3))
    with pytest.raises(LfsimError, match="only 3 of its 81 atoms"):
        Dictionary(np.concatenate([B[:, :3]] * 27, 1) * rng.uniform(-2, 2, 81).astype(np.float32), (3, 3, 3, 3))
    # a learner fed repeated patches may repeat some atoms: that is kept
    assert Dictionary(np.concatenate([B[:, :20], -B[:, :20], 2 * B[:, :20], B[:, :20]], 1), (3, 3, 3, 3)).d == 80


@pytest.mark.parametrize("white, match", [
    (1e-300, "white_radiance .* must be a number in"), ("bright", "white_radiance: expected number"),
    (100.0, r"nearly black .*white_radiance 100\).*white_radiance too large"),
])
def test_a_rigs_flat_field_radiance_is_checked_and_named(base, tmp_path, white, match):
    from lfsim.rig import FolderRig

    r = tmp_path / "rig"
    shutil.copytree(base / "rig0", r)
    spec = json.loads((r / "rig.json").read_text())
    spec["calibration"]["white_radiance"] = white
    (r / "rig.json").write_text(json.dumps(spec))
    with pytest.raises(LfsimError, match=match):
        FolderRig(str(r)).calibrate()


def test_a_dictionary_member_beyond_its_header_is_refused_before_it_is_inflated(tmp_path):
    from lfsim.atoms.bases import dct4
    from lfsim.atoms.dictionary import Dictionary

    p = tmp_path / "d.npz"
    Dictionary(dct4((3, 3, 3, 3)).astype(np.float32), (3, 3, 3, 3), {"kind": "dct"}).save(str(p))
    z = dict(np.load(p))
    z["atoms"] = np.zeros((81, 20000), np.float32)  # 6.5 MB of zeros, a few KB compressed
    np.savez_compressed(p, **z)
    assert p.stat().st_size < 1e5
    with pytest.raises(LfsimError, match=r"d.npz: member 'atoms.npy' inflates to .* more than the .* dictionary file "
                                         r"of this kind may hold \(for 81 atoms of 3x3x3x3, as its header says\)"):
        Dictionary.load(str(p))
