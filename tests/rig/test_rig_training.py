"""The real light fields of other groups load as training sources through the rig interface."""

import json
import os
import shutil

import numpy as np
import pytest

from lfsim.rig import FolderRig, Prototype, SimulatedRig


@pytest.mark.needs_lightfields("hci-antinous", "lytro1-img0001")
def test_folder_training_entry_imports_a_real_lightfield(shared_lf_dir, tmp_path):
    folder = str(tmp_path / "rig")
    SimulatedRig("random", Prototype.ideal(), size=(8, 8)).write_folder(folder)
    spec = json.load(open(os.path.join(folder, "rig.json")))
    for n in ("hci-antinous", "lytro1-img0001"):   # every path of a rig folder lies inside it
        shutil.copytree(os.path.join(shared_lf_dir, n), os.path.join(folder, "lightfields", n))
    spec["training"] = {"hci": {"lightfield": "lightfields/hci-antinous", "scale": 0.125},
                        "lytro": {"lightfield": "lightfields/lytro1-img0001", "scale": 0.25}}
    json.dump(spec, open(os.path.join(folder, "rig.json"), "w"))
    rig = FolderRig(folder)
    hci, lytro = rig.training_lightfields()
    assert hci.shape == (5, 5, 64, 64, 3) and lytro.shape == (5, 5, 64, 64, 3)
    assert 0 < hci.data.mean() < 1
    # the central 5 x 5 views of the 9 x 9 grid, as the data README says
    assert hci.geometry.source["views"] == [2, 2, 5, 5]


@pytest.mark.needs_lightfields("lytro1-img0001")
def test_real_lightfield_recorded_as_pinhole_scans(shared_lf_dir):
    src = os.path.join(shared_lf_dir, "lytro1-img0001")
    rig = SimulatedRig("random", Prototype.ideal(bits=16), size=(16, 16), dark_frames=0, training=[src])
    got = rig.training_lightfields()[0]
    truth = rig.truth(src)
    assert got.shape == truth.shape == (5, 5, 16, 16, 3)
    np.testing.assert_allclose(got.data, truth.data, atol=2e-3)
    # through a vignetted, noisy prototype: flat-fielded, within the noise
    rig = SimulatedRig("random", Prototype.typical(shift=(0.0, 0.0), rotation=0.0, scale=1.0, blur=0.0), size=(16, 16),
                       training=[src])
    got = rig.training_lightfields()[0]
    err = np.abs(got.data - truth.data)
    assert err.mean() < 0.01 and np.median(err) < 0.01


def test_an_exr_training_lightfield_takes_its_scale_and_a_bad_scale_is_named(tmp_path):
    """``scale`` applies to an EXR training light field as to an imported folder (it was ignored),
    and a scale out of range is reported as such, not as a missing ``frames`` key."""
    from lfsim.errors import LfsimError
    from lfsim.io import write_lightfield
    from lfsim.lightfield import LightField

    folder = str(tmp_path / "rig")
    SimulatedRig("random", Prototype.ideal(), size=(8, 8)).write_folder(folder)
    write_lightfield(os.path.join(folder, "t.exr"),
                     LightField(np.random.default_rng(0).uniform(0.1, 0.9, (5, 5, 16, 16, 1)).astype(np.float32)))
    spec = json.load(open(os.path.join(folder, "rig.json")))
    spec["training"] = {"t": {"lightfield": "t.exr", "scale": 0.5}}
    json.dump(spec, open(os.path.join(folder, "rig.json"), "w"))
    (lf,) = FolderRig(folder).training_lightfields()
    assert lf.shape == (5, 5, 8, 8, 1)
    spec["training"] = {"t": {"lightfield": "t.exr", "scale": 20}}
    json.dump(spec, open(os.path.join(folder, "rig.json"), "w"))
    with pytest.raises(LfsimError, match="20 is above the maximum 16") as e:
        FolderRig(folder).training_lightfields()
    assert "missing" not in str(e.value) and "required" not in str(e.value)


def test_an_exposure_the_arithmetic_cannot_carry_is_refused_by_name(tmp_path):
    """An exposure of 1e300 once decoded to zeros (and ``rig check`` said ok); 1e-300 was blamed
    on missing pinhole scans or the mask origin. The schema bounds it, naming the frame."""
    from lfsim.errors import LfsimError

    folder = str(tmp_path / "rig")
    SimulatedRig("random", Prototype.ideal(), size=(8, 8)).write_folder(folder)
    spec = json.load(open(os.path.join(folder, "rig.json")))
    name = next(iter(spec["calibration"]["scans"]))
    for exposure in (1e300, 1e-300):
        spec["calibration"]["scans"][name][0]["exposure"] = exposure
        json.dump(spec, open(os.path.join(folder, "rig.json"), "w"))
        with pytest.raises(LfsimError, match=r"scans\.%s\[0\]\.exposure: .*(above the maximum|below the minimum)" % name):
            FolderRig(folder)
