"""Cases from a third hostile sweep: products of in-range values that overflow the shot-noise
sampler, photon counts that record nothing, settings that named an internal value, prior files
whose message named the wrong cause."""

import os

import numpy as np
import pytest

from lfsim.errors import LfsimError
from lfsim.sensor import POISSON_NORMAL, SensorModel, shot_noise


def test_shot_noise_beyond_the_poisson_sampler_is_its_normal_limit(rng):
    m = np.array([3.0, 5e7, 1e19, 1e25])
    x = np.stack([shot_noise(rng, m) for _ in range(400)])
    assert np.isfinite(x).all() and (x >= 0).all()
    big = m > POISSON_NORMAL
    assert np.allclose(x.mean(0)[big], m[big], rtol=1e-3)
    assert np.allclose(x.std(0)[big], np.sqrt(m[big]), rtol=0.2)   # Poisson's variance, sampled
    assert abs(x[:, 0].mean() - 3.0) < 0.5 and np.all(x[:, 0] == np.round(x[:, 0]))  # counts below the limit


def test_a_bright_capture_with_many_photons_does_not_overflow(rng):
    s = SensorModel(exposure=1e6, photons=1e15, saturate=False)
    out = s.apply(np.full((4, 4), 0.5, np.float32), rng)
    assert np.isfinite(out).all() and np.allclose(out, 0.5, rtol=1e-6)


def test_fewer_than_one_photon_at_full_well_is_refused(tmp_path, capsys):
    from lfsim.cli import main

    with pytest.raises(LfsimError, match="photons must lie in"):
        SensorModel(photons=0.5)
    assert main(["capture", str(tmp_path / "lf.exr"), "-o", str(tmp_path / "c"), "--photons", "1e-6"]) == 2
    assert "--photons" in capsys.readouterr().err


def test_calibration_exposure_is_bounded_by_its_own_name(tmp_path, capsys):
    from lfsim.cli import main
    from lfsim.rig.simulated import MAX_CALIBRATION_EXPOSURE, SimulatedRig

    assert main(["rig", "simulate", str(tmp_path / "lf.exr"), "-o", str(tmp_path / "r"),
                 "--calibration-exposure", "1e15"]) == 2
    assert "--calibration-exposure" in capsys.readouterr().err
    with pytest.raises(LfsimError, match="calibration_exposure"):
        SimulatedRig(calibration_exposure=MAX_CALIBRATION_EXPOSURE * 10)


def test_prior_file_messages_name_the_cause():
    from lfsim.atoms.sheared import ShearedPrior

    R = np.zeros((9, 9))
    R[4, 4] = 1.0
    with pytest.raises(LfsimError, match="log_prior contains 3 NaN"):
        ShearedPrior(R, 5, np.array([-1.0, 0.0, 1.0]), [1e-3], 0.05, np.full(3, np.nan))
    with pytest.raises(LfsimError, match="header is a JSON NoneType"):
        ShearedPrior.from_arrays({}, None)
    with pytest.raises(LfsimError, match="missing sheared_R"):
        ShearedPrior.from_arrays({}, {"patch": 5, "rho": 0.1})


def test_a_manifest_of_other_views_is_named_beside_the_operator_size(tmp_path, rng):
    import json

    from lfsim.capture import simulate_capture
    from lfsim.io import Capture
    from lfsim.lightfield import LightField
    from lfsim.optics import get_design
    from lfsim.sensor import SensorModel

    lf = LightField(rng.uniform(0.1, 0.9, (5, 5, 16, 16, 1)).astype(np.float32))
    simulate_capture(lf, get_design("random"), SensorModel(), 0).save(str(tmp_path / "c"))
    j = tmp_path / "c" / "capture.json"
    d = json.loads(j.read_text())
    d["lf_shape"] = [3, 3, 16, 16, 1]
    j.write_text(json.dumps(d))
    with pytest.raises(LfsimError, match="lf_shape .* capture.json is at fault"):
        Capture.load(str(tmp_path / "c"))


def test_force_replaces_an_npz_only_with_one_of_its_own_content(tmp_path):
    from lfsim.atoms import analytic_dictionary
    from lfsim.output import npz_content, write_npz

    p = str(tmp_path / "mine.npz")
    analytic_dictionary("dct", (3, 3, 2, 2)).save(p)
    calibration = {"w__open": np.ones((2, 2, 4, 4), np.float32), "meta": np.array("{}")}
    with pytest.raises(LfsimError, match="holds an lfsim dictionary file, not a calibration"):
        write_npz(p, calibration, force=True)
    import zipfile

    assert npz_content(zipfile.ZipFile(p).namelist()) == "dictionary"      # untouched
    analytic_dictionary("dct", (3, 3, 2, 2)).save(p, force=True)             # the same content: replaced
    q = str(tmp_path / "cal.npz")
    write_npz(q, calibration)
    write_npz(q, calibration, force=True)
    assert npz_content(zipfile.ZipFile(q).namelist()) == "calibration"


def test_a_dictionary_header_that_disagrees_with_its_atoms_is_refused(tmp_path):
    import json

    from lfsim.atoms import Dictionary, analytic_dictionary

    p = str(tmp_path / "d.npz")
    analytic_dictionary("dct", (3, 3, 2, 2)).save(p)
    z = dict(np.load(p))
    h = json.loads(str(z["header"]))
    h["atoms"] = 10 ** 9
    z["header"] = np.array(json.dumps(h))
    np.savez(str(tmp_path / "e.npz"), **z)
    with pytest.raises(LfsimError, match="header says 1000000000 atoms, the file holds 36"):
        Dictionary.load(str(tmp_path / "e.npz"))
    assert Dictionary.load(p).d == 36


def _saved_capture(tmp_path, rng):
    from lfsim.capture import simulate_capture
    from lfsim.lightfield import LightField
    from lfsim.optics import get_design
    from lfsim.sensor import SensorModel

    lf = LightField(rng.uniform(0.1, 0.9, (3, 3, 12, 12, 3)).astype(np.float32))
    simulate_capture(lf, get_design("random"), SensorModel(), 0).save(str(tmp_path / "c"))
    return tmp_path / "c"


@pytest.mark.parametrize("edit,match", [
    (lambda d: d.__setitem__("design", "x"), "'design' must be a design's settings"),
    (lambda d: d["design"].__setitem__("shear", 7), "shear must be a number in"),
])
def test_a_manifest_with_an_impossible_design_is_refused(tmp_path, rng, edit, match):
    import json

    from lfsim.io import Capture

    c = _saved_capture(tmp_path, rng)
    d = json.loads((c / "capture.json").read_text())
    edit(d)
    (c / "capture.json").write_text(json.dumps(d))
    with pytest.raises(LfsimError, match=match):
        Capture.load(str(c))


def test_a_shot_image_of_other_channels_is_named(tmp_path, rng):
    from lfsim.io import Capture, read_image, write_image

    c = _saved_capture(tmp_path, rng)
    img, meta = read_image(str(c / "shot_00.exr"))
    write_image(str(tmp_path / "one.exr"), img[..., :1], meta)  # a capture folder's files are not replaced one by one
    os.replace(tmp_path / "one.exr", c / "shot_00.exr")
    with pytest.raises(LfsimError, match="shot images have 1 channel"):
        Capture.load(str(c))
