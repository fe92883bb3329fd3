"""Calibration from simulated pinhole scans: the ideal rig reproduces the ideal operator within
the predicted scan noise; a misaligned, vignetted rig is measured well enough that its
calibrated operator reconstructs far better than the ideal one."""

import numpy as np
import pytest

from lfsim.rig import FolderRig, Prototype, Rig, SimulatedRig

NOISY = dict(full_well=20000.0, read_noise=3.0, black_level=256.0, dsnu=4.0)


def _zscores(proto, size=(24, 24)):
    rig = SimulatedRig("random", proto, size=size)
    rec = rig.record()
    cal = rec.calibrate()
    ideal = rig.ideal_operator().weights[0]
    t = rec.spec["calibration"]["scans"]["mask_00"][0]["exposure"]
    var = proto.weight_variance(ideal, t, rig.white_radiance, dark_frames=rig.dark_frames)
    return (cal.weights["mask_00"] - ideal) / np.sqrt(var), cal, ideal


def test_ideal_rig_calibration_equals_ideal_operator_within_scan_noise():
    z, cal, ideal = _zscores(Prototype.ideal(**NOISY))
    assert abs(z.mean()) < 0.05                      # unbiased (N = 14400: sd of the mean 0.008)
    assert 0.85 < (z ** 2).mean() < 1.15             # the predicted variance
    assert np.abs(z).max() < 6
    # and noiselessly, exactly (up to float rounding and the 16-bit pattern file)
    rig = SimulatedRig("random", Prototype.ideal(bits=16), size=(16, 16), dark_frames=0)
    w = rig.calibrated_operator().weights
    np.testing.assert_allclose(w, rig.ideal_operator().weights, atol=2e-5)


def test_scan_noise_test_detects_a_tenth_of_a_macropixel():
    z, _, _ = _zscores(Prototype.ideal(shift=(0.1, 0.0), blur=0.5, **NOISY))
    assert (z ** 2).mean() > 3


def test_folder_ideal_operator_is_the_designs():
    rig = SimulatedRig("random", Prototype.ideal(), size=(16, 20))
    rec = rig.record()
    np.testing.assert_allclose(rec.ideal_operator("mask_00").weights, rig.ideal_operator().weights, atol=2e-5)


def test_multi_shot_design_calibrates_each_pattern():
    from lfsim.optics import get_design

    d = get_design("random", shots=2)
    rig = SimulatedRig(d, Prototype.ideal(bits=16), size=(12, 12), dark_frames=0)
    op = rig.calibrated_operator()
    assert op.oshape[0] == 2 and op.period is None
    np.testing.assert_allclose(op.weights, d.build(rig.shape).weights, atol=2e-5)


def test_misaligned_vignetted_rig_calibrated_beats_ideal(planted, subspace, score):
    rng = np.random.default_rng(3)
    lf = planted((5, 5, 24, 24), 4, rng)
    proto = Prototype.typical()
    rec = SimulatedRig("random", proto, size=(24, 24)).record(captures={"scene": lf})
    truth = rec.truth("scene").data
    cal = score(truth, subspace(rec.capture(scene="scene", operator="calibrated"), 4))
    ideal = score(truth, subspace(rec.capture(scene="scene", operator="ideal"), 4))
    rec_al = SimulatedRig("random", proto.aligned(), size=(24, 24)).record(captures={"scene": lf})
    aligned = score(truth, subspace(rec_al.capture(scene="scene", operator="ideal"), 4))
    assert cal > ideal + 8            # measured: ~28 vs ~15 dB
    assert cal > aligned - 8          # measured: ~34.5 dB aligned
    assert aligned > cal              # the non-idealities still cost something


def test_calibrated_operator_explains_captures_within_noise():
    from lfsim.lightfield import LightField

    rng = np.random.default_rng(0)
    lf = LightField(rng.uniform(0.2, 0.8, (5, 5, 16, 16, 1)).astype(np.float32))
    rec = SimulatedRig("random", Prototype.typical(), size=(16, 16)).record(captures={"s": lf})
    truth = rec.truth("s").data
    cal, ideal = rec.capture(scene="s"), rec.capture(scene="s", operator="ideal")
    r_cal = np.linalg.norm(cal.operator.forward(truth) - cal.images) / np.linalg.norm(cal.images)
    r_ideal = np.linalg.norm(ideal.operator.forward(truth) - ideal.images) / np.linalg.norm(ideal.images)
    assert r_cal < 0.05 and r_ideal > 4 * r_cal


def test_training_scans_recover_the_light_field():
    from lfsim.lightfield import LightField

    rng = np.random.default_rng(1)
    lf = LightField(rng.uniform(0.1, 0.9, (5, 5, 12, 12, 1)).astype(np.float32))
    rig = SimulatedRig("random", Prototype.ideal(bits=16), size=(12, 12), dark_frames=0, training=[lf])
    got = rig.training_lightfields()[0]
    np.testing.assert_allclose(got.data, lf.data, atol=1e-3)
    # a vignetted prototype is flat-fielded by the plain-pinhole scans
    rig = SimulatedRig("random", Prototype.ideal(bits=16, vignetting=0.4, angular_falloff=0.3), size=(12, 12),
                       dark_frames=0, training=[lf])
    np.testing.assert_allclose(rig.training_lightfields()[0].data, lf.data, atol=2e-3)


def test_folder_round_trip_matches_memory(tmp_path):
    from lfsim.lightfield import LightField

    rng = np.random.default_rng(2)
    lf = LightField(rng.uniform(0.1, 0.9, (5, 5, 12, 12, 1)).astype(np.float32))
    rig = SimulatedRig("random", Prototype.typical(), size=(12, 12))
    rec = rig.write_folder(str(tmp_path / "rig"), captures={"s": lf}, training={"t": lf})
    frig = FolderRig(str(tmp_path / "rig"))
    assert isinstance(frig, Rig) and isinstance(rig, Rig)
    np.testing.assert_array_equal(frig.capture(scene="s").images, rec.capture(scene="s").images)
    np.testing.assert_array_equal(frig.calibrate().weights["mask_00"], rec.calibrate().weights["mask_00"])
    np.testing.assert_array_equal(frig.truth("s").data, rec.truth("s").data)
    assert frig.capture(rig.design).meta["capture"] == "s"
    assert frig.calibrated_operator(rig.design).oshape == (1, 12, 12)
    assert frig.training_lightfields()[0].shape == (5, 5, 12, 12, 1)


def test_calibration_save_load(tmp_path):
    from lfsim.rig import Calibration

    rig = SimulatedRig("random", Prototype.ideal(), size=(8, 8))
    rec = rig.write_folder(str(tmp_path / "rig"))
    cal = rec.calibrate()
    cal.save(str(tmp_path / "c.npz"))
    back = Calibration.load(str(tmp_path / "c.npz"))
    np.testing.assert_array_equal(back.weights["mask_00"], cal.weights["mask_00"])
    frig = FolderRig(str(tmp_path / "rig"), calibration=str(tmp_path / "c.npz"))
    assert frig.calibrate() is not None and frig.calibrate().meta == back.meta


@pytest.mark.parametrize("encoding,file_bits", [("gamma", 16), ("srgb", 8)])
def test_developed_images_are_linearised(encoding, file_bits):
    proto = Prototype.ideal(encoding=encoding, file_bits=file_bits, bits=12 if file_bits == 16 else 8)
    rig = SimulatedRig("random", proto, size=(12, 12), dark_frames=0)
    w = rig.calibrated_operator().weights
    ideal = rig.ideal_operator().weights
    # 8-bit sRGB quantisation in the shadows limits the accuracy
    tol = 0.02 if file_bits == 8 else 2e-3
    assert np.abs(w - ideal).max() / ideal.max() < tol * 5
    assert np.abs(w - ideal).mean() / ideal.mean() < tol


def test_compare_reports_all_four_cases(planted, subspace):
    from lfsim.lightfield import LightField
    from lfsim.rig.compare import compare

    lf = planted((5, 5, 16, 16), 4, np.random.default_rng(4))
    rep = compare(lf, lambda cap: LightField(np.clip(subspace(cap, 4), 0, None)), size=(16, 16))
    assert set(rep) >= {"calibrated", "ideal", "aligned", "aligned_calibrated", "calibration", "prototype"}
    assert rep["calibrated"]["psnr_rgb"] > rep["ideal"]["psnr_rgb"] + 8
    assert rep["calibrated"]["model_residual"] < rep["ideal"]["model_residual"] / 4
    # on an aligned prototype the calibration changes nothing that matters
    assert abs(rep["aligned_calibrated"]["psnr_rgb"] - rep["aligned"]["psnr_rgb"]) < 1.5


@pytest.mark.parametrize("name", ["random", "random-binary", "mura", "ura", "sos", "pinhole", "untiled"])
def test_every_mask_design_calibrates_to_its_ideal_operator(name):
    from lfsim.optics import MaskAtOffset, get_design

    d = MaskAtOffset(pattern="random", tile=None) if name == "untiled" else get_design(name)
    rig = SimulatedRig(d, Prototype.ideal(bits=16), size=(12, 14), dark_frames=0)
    np.testing.assert_allclose(rig.calibrated_operator().weights, rig.ideal_operator().weights, atol=2e-5)


@pytest.mark.parametrize("name", ["lenslet", "coded-aperture", "dual-layer"])
def test_designs_the_lcos_prototype_cannot_emulate(name):
    from lfsim.errors import LfsimError
    from lfsim.optics import get_design

    with pytest.raises(LfsimError, match="emulates a mask at an offset"):
        SimulatedRig(name)
    with pytest.raises(LfsimError, match="not integer-aligned"):
        SimulatedRig(get_design("random", shear=0.3, mask_pitch=0.5))
