import numpy as np
import pytest

from lfsim.errors import LfsimError
from lfsim.colour import decode_curve, encode_curve
from lfsim.sensor import IDEAL, RawSensor, SensorModel


def test_noiseless_sensor_is_identity_below_saturation(rng):
    x = rng.random((20, 20, 3)).astype(np.float32) * 0.9
    assert np.array_equal(SensorModel().apply(x, rng), x)


def test_poisson_gaussian_statistics():
    x = np.full((400, 400), 0.25, np.float32)
    photons, read = 1000.0, 0.01
    y = SensorModel(photons=photons, read_noise=read).apply(x, np.random.default_rng(0))
    var = 0.25 / photons + read ** 2  # Poisson variance in normalised units + read noise
    assert abs(y.mean() - 0.25) < 3 * np.sqrt(var / y.size) + 1e-4
    assert abs(y.var() / var - 1) < 0.05


def test_saturation_quantisation_exposure(rng):
    x = np.linspace(0, 2, 1001, dtype=np.float32)
    y = SensorModel(bits=4).apply(x, rng)
    assert y.max() == 1.0 and len(np.unique(y)) == 16
    y2 = SensorModel(exposure=0.5).apply(x, rng)  # white level at radiance 2
    assert np.allclose(y2, x)
    assert SensorModel().saturated_fraction(x) == pytest.approx((x >= 1).mean())


def test_seeded():
    x = np.full((50, 50), 0.5, np.float32)
    s = SensorModel(photons=100, read_noise=0.02)
    assert np.array_equal(s.apply(x, np.random.default_rng(3)), s.apply(x, np.random.default_rng(3)))


@pytest.mark.parametrize("kw", [dict(exposure=0), dict(photons=-1), dict(read_noise=-0.1), dict(bits=0), dict(bits=2.5)])
def test_bad_settings(kw):
    with pytest.raises(LfsimError):
        SensorModel(**kw)


def test_bad_input(rng):
    with pytest.raises(LfsimError, match="NaN"):
        SensorModel().apply(np.array([np.nan]), rng)
    with pytest.raises(LfsimError, match="negative"):
        SensorModel().apply(np.array([-1.0]), rng)


# -- SensorModel: the statistics it promises ---------------------------------------------
def _within(measured, expected, sigma, k=5.0):
    """``measured`` lies within ``k`` standard errors of ``expected``."""
    return abs(measured - expected) <= k * sigma


def _var_se(var, n):
    """Standard error of a sample variance of n (near-Gaussian) values."""
    return var * np.sqrt(2.0 / (n - 1))


@pytest.mark.parametrize("exposure", [1.0, 0.4, 2.5])
def test_shot_noise_scales_with_exposure(exposure):
    """Radiance x at exposure e: signal s = e x, Poisson(s N) / N, back in radiance units:
    mean x, variance x / (e N) + (read / e)^2."""
    x0, photons, read = 0.3, 500.0, 0.02
    x = np.full((300, 300), x0, np.float32)
    y = SensorModel(exposure=exposure, photons=photons, read_noise=read, saturate=False).apply(
        x, np.random.default_rng(1)).astype(np.float64)
    var = x0 / (exposure * photons) + (read / exposure) ** 2
    assert _within(y.mean(), x0, np.sqrt(var / y.size))
    assert _within(y.var(), var, _var_se(var, y.size))


def test_read_noise_alone_is_gaussian_with_its_sigma():
    x = np.full((300, 300), 0.5, np.float32)
    read = 0.05
    y = SensorModel(read_noise=read).apply(x, np.random.default_rng(2)).astype(np.float64) - 0.5
    assert _within(y.mean(), 0.0, read / np.sqrt(y.size))
    assert _within(y.var(), read ** 2, _var_se(read ** 2, y.size))
    # Gaussian: about 68.3 % within one sigma, 95.4 % within two
    assert abs(np.mean(np.abs(y) < read) - 0.6827) < 0.01
    assert abs(np.mean(np.abs(y) < 2 * read) - 0.9545) < 0.01


def test_shot_noise_is_poisson_in_photo_electrons():
    """At full well N the signal times N is an integer photo-electron count with mean = variance."""
    photons = 50.0
    x = np.full(200_000, 0.2, np.float32)
    y = SensorModel(photons=photons).apply(x, np.random.default_rng(3)).astype(np.float64)
    e = y * photons
    assert np.allclose(e, np.round(e), atol=1e-3)
    lam = 0.2 * photons
    assert _within(e.mean(), lam, np.sqrt(lam / e.size))
    assert _within(e.var(), lam, _var_se(lam, e.size) * 1.5)


@pytest.mark.parametrize("bits", [1, 3, 5])
def test_quantisation_rounds_to_the_nearest_of_2_to_the_bits_levels(bits):
    x = np.linspace(0, 1, 4001)
    y = SensorModel(bits=bits, saturate=False).apply(x, None).astype(np.float64)
    levels = 2 ** bits - 1
    k = y * levels
    assert np.allclose(k, np.round(k), atol=1e-5)  # on the grid k / (2^b - 1)
    assert set(np.round(k).astype(int)) == set(range(levels + 1))  # every level reached
    assert np.abs(y - x).max() <= 0.5 / levels + 1e-6  # nearest level
    assert np.all(np.diff(y) >= 0)  # monotone


def test_quantisation_levels_follow_the_exposure():
    """Levels are spaced 1 / (e (2^b - 1)) in radiance units and cover [0, 1 / e]."""
    e, bits = 0.5, 3
    x = np.linspace(0, 1 / e, 999)
    y = SensorModel(exposure=e, bits=bits).apply(x, None).astype(np.float64)
    k = y * e * (2 ** bits - 1)
    assert np.allclose(k, np.round(k), atol=1e-5)
    assert y.max() == pytest.approx(1 / e) and y.min() == 0


def test_saturation_clips_at_the_white_level():
    x = np.array([0.0, 0.5, 0.99, 1.0, 1.5, 7.0], np.float32)
    assert np.array_equal(SensorModel().apply(x, None), np.minimum(x, 1))
    assert np.array_equal(SensorModel(saturate=False).apply(x, None), x)
    e = 4.0  # white level at radiance 1 / e
    assert np.allclose(SensorModel(exposure=e).apply(x, None), np.minimum(x, 1 / e))
    # read noise cannot push a clipped signal outside [0, white]
    y = SensorModel(read_noise=0.3).apply(np.full(10_000, 0.9, np.float32), np.random.default_rng(0))
    assert y.min() >= 0 and y.max() <= 1 and (y == 1).any() and (y == 0).any()


def test_saturated_fraction_counts_pixels_at_or_above_white():
    x = np.array([0.0, 0.25, 0.5, 0.49999])
    assert SensorModel(exposure=2.0).saturated_fraction(x) == pytest.approx(0.25)  # 0.5 * 2 = white
    assert SensorModel(exposure=4.0).saturated_fraction(x) == pytest.approx(0.75)
    assert SensorModel().saturated_fraction(x) == 0


def test_ideal_means_identity():
    """``ideal`` holds exactly when the sensor passes every non-negative image unchanged."""
    x = np.linspace(0, 3, 301).astype(np.float32)
    assert IDEAL.ideal and np.array_equal(IDEAL.apply(x, np.random.default_rng(0)), x)
    for s in (SensorModel(), SensorModel(saturate=False, photons=100.0), SensorModel(saturate=False, read_noise=0.01),
              SensorModel(saturate=False, bits=8)):
        assert not s.ideal
        assert not np.array_equal(s.apply(x, np.random.default_rng(0)), x)


def test_seeded_determinism_and_independence():
    x = np.full((64, 64), 0.4, np.float32)
    s = SensorModel(photons=200.0, read_noise=0.01)
    a = s.apply(x, np.random.default_rng(7))
    assert np.array_equal(a, s.apply(x, np.random.default_rng(7)))
    assert not np.array_equal(a, s.apply(x, np.random.default_rng(8)))
    g = np.random.default_rng(7)
    assert not np.array_equal(s.apply(x, g), s.apply(x, g))  # the generator advances
    # two noise realisations are uncorrelated
    b = s.apply(x, np.random.default_rng(8))
    assert abs(np.corrcoef(a.ravel(), b.ravel())[0, 1]) < 5 / np.sqrt(a.size)


def test_sensor_settings_limits_and_round_trip():
    for ok in (dict(bits=1), dict(bits=32), dict(read_noise=0.0), dict(exposure=1e-3), dict(photons=1.0)):
        s = SensorModel(**ok)
        assert SensorModel.from_dict(s.to_dict()) == s
    for bad in (dict(bits=33), dict(exposure=np.inf), dict(exposure=-1.0), dict(photons=0.0), dict(photons=0.5), dict(photons=np.nan),
                dict(read_noise=np.inf)):
        with pytest.raises(LfsimError):
            SensorModel(**bad)
    assert SensorModel.from_dict(None) == SensorModel() == SensorModel.from_dict({})
    assert SensorModel().apply(np.zeros((2, 3, 4)), None).dtype == np.float32


# -- RawSensor: raw DN, black level, fixed pattern, file encodings -------------------------
def test_raw_defaults_are_a_12_bit_sensor_in_16_bit_files():
    s = RawSensor()
    assert s.white_level == 4095 and s.code_max == 65535
    c = s.record(np.array([[[0.0], [0.5], [1.0], [3.0]]]), 1.0, np.random.default_rng(0))
    assert c.dtype == np.uint16 and c.ravel().tolist() == [0, 2048, 4095, 4095]


@pytest.mark.parametrize("bits,file_bits", [(4, 8), (8, 8), (10, 16)])
def test_raw_linear_levels(bits, file_bits):
    """A noiseless linear sweep takes every DN 0 .. 2^bits - 1 once, rounding to nearest."""
    s = RawSensor(bits=bits, file_bits=file_bits)
    x = np.linspace(0, 1, 5001).reshape(1, -1, 1)
    c = s.record(x, 1.0, None)
    assert c.dtype == (np.uint8 if file_bits == 8 else np.uint16)
    white = 2 ** bits - 1
    assert np.array_equal(np.unique(c), np.arange(white + 1))
    assert np.abs(c.astype(float) - x * white).max() <= 0.5 + 1e-9


def test_raw_black_level_and_exposure():
    s = RawSensor(bits=10, black_level=64)
    x = np.array([0.0, 0.25, 1.0]).reshape(1, 3, 1)
    dn = s.record(x, 1.0, None).ravel().astype(float)
    assert dn.tolist() == [64, round(64 + 0.25 * (1023 - 64)), 1023]
    # exposure multiplies the irradiance before the sensor (and clips at white)
    assert s.record(x, 2.0, None).ravel().tolist() == [64, round(64 + 0.5 * (1023 - 64)), 1023]
    assert s.record(x * 4, 0.25, None).tolist() == s.record(x, 1.0, None).tolist()


def test_raw_noise_matches_dn_variance():
    """Shot, read and quantisation noise of raw DN: measured mean and variance against
    ``black + s (white - black)`` and :meth:`RawSensor.dn_variance`."""
    s = RawSensor(bits=12, black_level=200, full_well=2000, read_noise=3.0)
    sig = 0.3
    dn = s.record(np.full((400, 400, 1), sig), 1.0, np.random.default_rng(4)).astype(np.float64)
    mean = 200 + sig * (4095 - 200)
    var = float(s.dn_variance(sig))
    assert var == pytest.approx(3.0 ** 2 + 1 / 12 + sig * (4095 - 200) ** 2 / 2000)
    assert _within(dn.mean(), mean, np.sqrt(var / dn.size))
    assert _within(dn.var(), var, _var_se(var, dn.size))
    # and with no light only read and quantisation noise remain
    dark = s.record(np.zeros((400, 400, 1)), 1.0, np.random.default_rng(5)).astype(np.float64)
    v0 = float(s.dn_variance(0.0))
    assert _within(dark.mean(), 200, np.sqrt(v0 / dark.size))
    assert _within(dark.var(), v0, _var_se(v0, dark.size))


def test_dark_frame_subtraction_cancels_the_fixed_pattern_and_adds_its_noise():
    """raw - mean of N dark frames: the per-pixel dark offsets cancel; the variance is
    ``dn_variance(s, N)``; the offsets themselves have standard deviation ``dsnu``."""
    s = RawSensor(bits=12, black_level=100, dsnu=6.0, full_well=3000, read_noise=3.0, seed=3)
    shape = (200, 200, 1)
    off = s.dark_offsets(shape[:2], 1)
    assert off.shape == shape and np.array_equal(off, s.dark_offsets(shape[:2], 1))
    assert _within(off.std(), 6.0, 6.0 / np.sqrt(2 * off.size))
    assert _within(off.mean(), 0.0, 6.0 / np.sqrt(off.size))  # offsets about the black level
    small = RawSensor(dsnu=0.5).dark_offsets(shape[:2], 1)  # below one DN, still there
    assert _within(small.std(), 0.5, 0.5 / np.sqrt(2 * small.size))
    assert not np.allclose(off, RawSensor(dsnu=6.0, seed=4).dark_offsets(shape[:2], 1))
    assert not RawSensor().dark_offsets(shape[:2], 2).any()
    rng = np.random.default_rng(6)
    N, sig = 4, 0.2
    darks = np.mean([s.record(np.zeros(shape), 1.0, rng).astype(np.float64) for _ in range(N)], axis=0)
    # the dark frames carry the fixed pattern: their mean follows the offsets
    assert np.corrcoef((darks - 100).ravel(), off.ravel())[0, 1] > 0.9
    raw = s.record(np.full(shape, sig), 1.0, rng).astype(np.float64)
    diff = raw - darks
    var = float(s.dn_variance(sig, dark_frames=N))
    assert var == pytest.approx(float(s.dn_variance(sig)) + (3.0 ** 2 + 1 / 12) / N)
    assert _within(diff.mean(), sig * (4095 - 100), np.sqrt(var / diff.size))
    assert _within(diff.var(), var, _var_se(var, diff.size))


@pytest.mark.parametrize("encoding", ["gamma", "srgb"])
@pytest.mark.parametrize("file_bits", [8, 16])
def test_raw_encoded_files_decode_to_the_dn(encoding, file_bits):
    s = RawSensor(bits=10, encoding=encoding, gamma=1.8, file_bits=file_bits)
    x = np.linspace(0, 1, 1001).reshape(1, -1, 1)
    c = s.record(x, 1.0, None)
    assert c.dtype == (np.uint8 if file_bits == 8 else np.uint16)
    assert c.min() == 0 and c.max() == s.code_max and np.all(np.diff(c.astype(int).ravel()) >= 0)
    lin = decode_curve(c.astype(np.float64) / s.code_max, encoding, 1.8)
    # the code of the linear DN, to within half a file code in the encoded domain
    dn = np.round(x * 1023) / 1023
    assert np.abs(encode_curve(dn, encoding, 1.8) * s.code_max - c).max() <= 0.5 + 1e-6
    assert np.abs(lin - x).max() < (0.05 if file_bits == 8 else 0.01)


def test_raw_settings():
    RawSensor(black_level=0.5, dsnu=0.5, read_noise=0.5, full_well=0.5)  # small positive values are fine
    RawSensor(bits=8, file_bits=8, black_level=127)  # just below half the white level (127.5)
    RawSensor(bits=16, file_bits=16)
    RawSensor(bits=1, file_bits=8)
    RawSensor(encoding="gamma", gamma=0.5)  # any positive exponent
    for bad in (dict(full_well=-1.0), dict(full_well=0.0), dict(bits=8, file_bits=8, black_level=128),
                dict(bits=2, file_bits=8, black_level=1.5),  # exactly half the white level
                dict(bits=16, file_bits=8), dict(file_bits=12), dict(bits=0), dict(encoding="log"),
                dict(encoding="gamma", gamma=0.0), dict(dsnu=-1.0), dict(read_noise=np.nan), dict(black_level=-1.0)):
        with pytest.raises(LfsimError):
            RawSensor(**bad)
    RawSensor(bits=16, file_bits=8, encoding="srgb")  # developed files may have fewer bits than the ADC


def test_raw_read_noise_below_one_dn_is_still_recorded():
    s = RawSensor(bits=12, black_level=100, read_noise=0.8)
    dark = s.record(np.zeros((300, 300, 1)), 1.0, np.random.default_rng(9)).astype(np.float64)
    v = float(s.dn_variance(0.0))
    assert _within(dark.var(), v, _var_se(v, dark.size), k=10)


def test_raw_default_gamma_is_2_2():
    x = np.linspace(0, 1, 257).reshape(1, -1, 1)
    c = RawSensor(bits=8, file_bits=8, encoding="gamma").record(x, 1.0, None)
    assert np.array_equal(c, RawSensor(bits=8, file_bits=8, encoding="gamma", gamma=2.2).record(x, 1.0, None))
    assert not np.array_equal(c, RawSensor(bits=8, file_bits=8, encoding="gamma", gamma=2.0).record(x, 1.0, None))


@pytest.mark.parametrize("encoding, bits, file_bits", [("linear", 12, 16), ("gamma", 12, 16), ("srgb", 12, 8)])
def test_the_raw_sensors_file_coding_inverts_what_it_records(encoding, bits, file_bits):
    """Forward (RawSensor.record) and inverse (FileCoding.decode + signal, what a rig folder's
    frames are read with) are one model: a noiseless record reads back to its signal within
    the quantisation of the ADC and the file."""
    from lfsim.sensor import RawSensor

    s = RawSensor(bits=bits, black_level=64.0, encoding=encoding, file_bits=file_bits)
    x = np.linspace(0.0, 1.0, 4096).reshape(64, 64, 1)
    codes = s.record(x, 1.0, np.random.default_rng(0))
    back = s.coding.signal(s.coding.decode(codes.astype(np.float64)), s.black_level)
    rng_dn = s.white_level - s.black_level
    # half a DN of the ADC, and for a developed file half a code through the curve's steepest
    # inverse slope (2.2 for gamma 2.2, 2.4 / 1.055 for sRGB)
    tol = 0.5 / rng_dn + (0.0 if encoding == "linear" else 0.5 * 2.3 * s.white_level / (s.code_max * rng_dn))
    inside = (x > 0.02) & (x < 0.98)
    assert np.abs(back - x)[inside].max() <= tol + 1e-12
    assert s.coding.saturated(codes) == int((x >= 1 - 0.5 / rng_dn).sum()) if encoding == "linear" else True
    # exposure and gain divide out: twice the exposure at half the signal reads the same
    c2 = s.record(x / 2, 2.0, np.random.default_rng(0))
    assert np.array_equal(c2, codes) or np.abs(c2.astype(int) - codes.astype(int)).max() <= 1


def test_a_rig_folder_reads_its_frames_with_the_sensors_own_coding(tmp_path):
    from lfsim.lightfield import LightField
    from lfsim.rig import FolderRig, Prototype, SimulatedRig

    p = Prototype.ideal(views=3, encoding="gamma", gamma=2.2, bits=12, black_level=100.0)
    lf = LightField(np.full((3, 3, 8, 8, 1), 0.4, np.float32))
    SimulatedRig("random", p, size=(8, 8), dark_frames=0).write_folder(str(tmp_path / "r"), captures={"s": lf})
    rig = FolderRig(str(tmp_path / "r"))
    c = rig.coding
    assert (c.white_level, c.black_level, c.encoding, c.gamma) == (p.white_level, 100.0, "gamma", 2.2)
