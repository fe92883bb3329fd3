"""Views share the focal plane; off focus, the disparity is the thin-lens prediction."""

import numpy as np
import pytest

from lfsim.render import camera, disparity, get_scene, render_lightfield

pytestmark = pytest.mark.render

SIZE = (64, 64)
APERTURE = 0.1
PERIOD = 240.0   # texels of 2048 on a plane 3 F tan(fov / 2) wide: 1.5 W PERIOD / 2048 px in the image


def view_shifts(lf, border=6):
    """Per-view shift (dx, dy) in pixels of each view against the centre view, from the phase
    of the plane's two sinusoids (fitted by linear least squares at their known frequency)."""
    V, U, H, W, _ = lf.shape
    px = 1.5 * W * PERIOD / 2048
    py = 1.5 * W * PERIOD * 1.25 / 2048
    y, x = np.mgrid[0:H, 0:W] + 0.5
    kx, ky = 2 * np.pi / px, 2 * np.pi / py
    sl = (slice(border, H - border), slice(border, W - border))
    A = np.stack([np.ones_like(x), np.cos(kx * x), np.sin(kx * x), np.cos(ky * y), np.sin(ky * y)], -1)[sl]
    A = A.reshape(-1, 5)
    theta = np.zeros((V, U, 2))
    for v in range(V):
        for u in range(U):
            c, *_ = np.linalg.lstsq(A, lf.data[v, u, ..., 0][sl].ravel(), rcond=None)
            theta[v, u] = np.arctan2(c[2], c[1]), np.arctan2(c[4], c[3])
    cv, cu = (V - 1) // 2, (U - 1) // 2
    # a cos(kx) + b sin(kx) = R cos(k x - theta); view = centre(x + d du) => theta_u = theta_c - k d du
    dth = np.angle(np.exp(1j * (theta - theta[cv, cu])))
    return -dth[..., 0] / kx, -dth[..., 1] / ky


def _render(z):
    return render_lightfield("plane", size=SIZE, spp=16, aperture=APERTURE, params={"distance": z, "period": PERIOD})


def test_views_agree_on_the_focal_plane():
    lf = _render(1.0)
    dx, dy = view_shifts(lf)
    assert np.abs(dx).max() < 0.05 and np.abs(dy).max() < 0.05


@pytest.mark.parametrize("z", [0.8, 1.5])
def test_off_focus_disparity_matches_thin_lens(z):
    cam = camera(get_scene("plane"), size=SIZE, aperture=APERTURE)
    d = float(disparity(cam, z))
    assert abs(d) > 0.5   # a real test: the views are shifted by up to 2 d
    lf = _render(z)
    dx, dy = view_shifts(lf)
    steps = np.arange(5) - 2
    # HCI convention: view[v, u](x, y) = centre(x + d (u - cu), y + d (v - cv))
    assert np.abs(dx - d * steps[None, :]).max() < 0.05
    assert np.abs(dy - d * steps[:, None]).max() < 0.05


def test_box_views_share_the_pinhole_views_disparity():
    z = 0.8
    cam = camera(get_scene("plane"), size=SIZE, aperture=APERTURE)
    lf = render_lightfield("plane", size=SIZE, spp=16, aperture=APERTURE, view_model="box",
                           params={"distance": z, "period": PERIOD})
    dx, _ = view_shifts(lf)
    assert np.abs(dx[2] - float(disparity(cam, z)) * (np.arange(5) - 2)).max() < 0.05


def test_centre_view_equals_mitsubas_own_perspective_camera():
    """A 1 x 1 light field is a pinhole camera: it must match Mitsuba's built-in perspective
    sensor with the same field of view, pose and film (independent ray generation)."""
    import mitsuba as mi

    from lfsim.render import core

    size, spp = (48, 32), 256
    lf = render_lightfield("cards", views=1, size=size, spp=spp)
    sc = get_scene("cards")
    cam = camera(sc, size=size)
    d = {"type": "scene", "integrator": {"type": "path", "max_depth": 1},
         "sensor": {"type": "perspective", "fov": cam["fov"], "fov_axis": "x", "to_world": core._to_world(),
                    "film": core._film(size[0], size[1], False),
                    "sampler": {"type": "stratified", "sample_count": spp}}}
    d.update(sc.build(sc.params(), 0))
    scene = mi.load_dict(d)
    ref = np.array(mi.render(scene, spp=spp), np.float64)
    ref2 = np.array(mi.render(scene, spp=spp, seed=5), np.float64)
    ours = lf.data[0, 0].astype(np.float64)
    rms = np.sqrt(np.mean(ref ** 2))
    mc = np.sqrt(np.mean((ref - ref2) ** 2)) / rms
    # same sampler seed: the same rays up to float rounding, far below the Monte Carlo error
    # (a shift of 0.01 px would already show at ~1e-3)
    assert np.sqrt(np.mean((ours - ref) ** 2)) / rms < 1e-4
    assert mc > 2e-3   # the scene has detail: a different sample set differs visibly
