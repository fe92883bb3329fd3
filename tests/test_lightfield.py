import numpy as np
import pytest

from lfsim import LightField
from lfsim.errors import LfsimError


def layered(d, V=5, H=24, W=30, seed=0):
    """A Lambertian plane at disparity d (HCI sign convention): view(x) = centre(x + d (u - cu))."""
    rng = np.random.default_rng(seed)
    big = rng.random((H + 40, W + 40, 1)).astype(np.float32)
    data = np.zeros((V, V, H, W, 1), np.float32)
    c = (V - 1) // 2
    for v in range(V):
        for u in range(V):
            oy, ox = 20 + d * (v - c), 20 + d * (u - c)
            data[v, u] = big[oy:oy + H, ox:ox + W]
    return data


def test_shapes_and_views():
    lf = LightField(np.random.rand(5, 5, 8, 9, 3))
    assert lf.shape == (5, 5, 8, 9, 3)
    assert lf.view_grid().shape == (40, 45, 3)
    assert lf.epi(row=3).shape == (5, 9, 3)
    assert lf.epi(col=2).shape == (5, 8, 3)
    assert np.array_equal(lf.centre_view(), lf.data[2, 2])
    assert LightField(np.ones((5, 5, 4, 4))).C == 1


def test_refocus_aligns_a_plane_at_its_disparity():
    data = layered(2)
    lf = LightField(data)
    sharp = lf.refocus(2.0)
    c = data[2, 2]
    inner = (slice(10, -10), slice(10, -10))
    assert np.allclose(sharp[inner], c[inner], atol=1e-5)
    blurred = lf.refocus(0.0)
    assert np.abs(blurred[inner] - c[inner]).mean() > 0.05
    assert np.allclose(lf.photo(), data.mean(axis=(0, 1)))


def test_epi_slope_is_the_disparity():
    data = layered(1, H=10, W=60)
    lf = LightField(data)
    epi = lf.epi(row=5)[..., 0]  # (U, W)
    # view u+1 equals view u shifted left by one pixel
    assert np.allclose(epi[3, :-1], epi[2, 1:])


@pytest.mark.parametrize("bad,msg", [
    (np.zeros((5, 5, 4)), "dimensions"),
    (np.zeros((5, 5, 4, 4, 2)), "channels"),
    (np.full((2, 2, 3, 3), np.nan), "NaN"),
    (np.full((2, 2, 3, 3), np.inf), "Inf"),
    (-np.ones((2, 2, 3, 3)), "negative"),
])
def test_bad_light_fields(bad, msg):
    with pytest.raises(LfsimError, match=msg):
        LightField(bad)


def test_bad_requests():
    lf = LightField(np.ones((3, 3, 4, 4)))
    with pytest.raises(LfsimError):
        lf.view(3, 0)
    with pytest.raises(LfsimError):
        lf.crop_views(5)
    with pytest.raises(LfsimError):
        lf.epi()
    with pytest.raises(LfsimError):
        lf.refocus(float("nan"))


def test_resample_keeps_the_mean_and_scales_disparity(rng):
    from lfsim.lightfield import LightField

    a = rng.uniform(0, 1, (3, 3, 32, 40, 1)).astype(np.float32)
    lf = LightField(a)
    half = lf.resample(0.5)
    assert half.shape == (3, 3, 16, 20, 1)
    assert np.isclose(half.data.mean(), a.mean(), atol=1e-5)
    assert half.geometry.source["resampled"] == 0.5
    with pytest.raises(LfsimError, match="scale"):
        lf.resample(0)
