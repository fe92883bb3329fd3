import numpy as np
import pytest

from lfsim.errors import LfsimError
from lfsim.sensor import SensorModel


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
