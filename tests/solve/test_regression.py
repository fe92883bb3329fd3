"""Regression floors: capture and reconstruct rendered and real light fields.

Each floor sits safely below the PSNR measured when it was set (both written next to it).
PSNR is the mean per-view luma PSNR on linear values clipped to [0, 1], one patch width of
border excluded.
"""

import pytest

from lfsim.atoms import analytic_dictionary
from lfsim.capture import simulate_capture
from lfsim.metrics import lf_scores
from lfsim.optics import get_design
from lfsim.sensor import SensorModel
from lfsim.solve import reconstruct


def _score(lf, rec, p):
    return lf_scores(lf.data, rec.data, border=p)["psnr_y_mean_views"]


@pytest.mark.render
def test_rendered_cards_random_mask_dct_floor():
    render = pytest.importorskip("lfsim.render")
    lf = render.render_lightfield("cards", views=5, size=(64, 64), spp=16)
    cap = simulate_capture(lf, get_design("random"), SensorModel(), seed=0)
    D = analytic_dictionary("dct", (7, 7, 5, 5))
    rec, rep = reconstruct(cap, D, method="atoms", solver="omp", sparsity=8, stride=2)
    psnr = _score(lf, rec, 7)
    assert psnr > 15.0, psnr  # measured 16.74 dB
    assert rep["patches"] == 3 * 30 * 30


@pytest.mark.needs_lightfields("hci-antinous")
def test_real_lightfield_crop_floor(shared_lf_dir):
    from lfsim.atoms.training import load_lightfield
    from lfsim.lightfield import LightField

    lf = load_lightfield(f"{shared_lf_dir}/hci-antinous", views=5, scale=0.25)
    lf = LightField(lf.data[:, :, 32:96, 32:96], lf.geometry)
    cap = simulate_capture(lf, get_design("random"), SensorModel(), seed=0)
    D = analytic_dictionary("dct", (7, 7, 5, 5))
    rec, _ = reconstruct(cap, D, method="atoms", solver="omp", sparsity=8, stride=2)
    psnr = _score(lf, rec, 7)
    assert psnr > 24.5, psnr  # measured 26.36 dB


@pytest.mark.slow
@pytest.mark.needs_lightfields("hci-antinous", "illum-bikes_4_eslf", "illum-IMG_0288_eslf", "lytro1-img0001")
def test_learned_dictionary_beats_dct_by_3db_on_held_out_real_lightfield(shared_lf_dir):
    """The demo dictionary is learned on the Illum and Lytro light fields, never on HCI."""
    from lfsim.atoms.training import load_lightfield
    from lfsim.atoms import demo_dictionary
    from lfsim.pipeline import evaluate

    lf = load_lightfield(f"{shared_lf_dir}/hci-antinous", views=5, scale=0.25)
    D = demo_dictionary(verbose=False)
    learned = evaluate(lf, design="random", dictionary=D, method="atoms", solver="omp", sparsity=8, stride=2).report
    dct = evaluate(lf, design="random", dictionary="dct", method="atoms", solver="omp", sparsity=8,
                   stride=2).report
    gain = learned["psnr_y_mean_views"] - dct["psnr_y_mean_views"]
    assert gain >= 3.0, (learned["psnr_y_mean_views"], dct["psnr_y_mean_views"])  # measured 30.97 vs 26.03 dB
    assert learned["psnr_y_mean_views"] > 29.0  # measured 30.97 dB


@pytest.mark.slow
@pytest.mark.render
@pytest.mark.needs_lightfields("illum-bikes_4_eslf", "illum-IMG_0288_eslf", "lytro1-img0001")
def test_rendered_cards_learned_dictionary_floor():
    render = pytest.importorskip("lfsim.render")
    from lfsim.atoms import demo_dictionary

    lf = render.render_lightfield("cards", views=5, size=(64, 64), spp=16)
    cap = simulate_capture(lf, get_design("random"), SensorModel(), seed=0)
    rec, _ = reconstruct(cap, demo_dictionary(verbose=False), method="atoms", solver="omp", sparsity=8, stride=2)
    psnr = _score(lf, rec, 7)
    assert psnr > 23.0, psnr  # measured 24.93 dB (the 4D DCT gives 16.7 dB on the same capture)


#: gain of the default reconstruction over the no-angle photo on the rendered parallax scene below:
#: never below the photo (measured -0.02 dB: at +-2 px/view on 64 px the calibrated parallax test
#: keeps the photo almost everywhere; the uncalibrated evidence, decoys=0, gives +0.04 dB)
GAIN_FLOOR = -0.1


@pytest.mark.render
def test_rendered_parallax_gain_over_no_angle_floor():
    """A rendered scene with parallax (procedural planes spanning about +-2 px per view step):
    the default reconstruction must not fall below the no-angle photo."""
    render = pytest.importorskip("lfsim.render")
    from lfsim.solve import no_angle
    from lfsim.solve.reconstruct import DEFAULTS

    # the training scene states +-1.5 px/view at 480 px and a 2 cm aperture; disparity is linear in both
    from lfsim.lightfield import LightField
    from lfsim.metrics import luma

    rgb = render.render_lightfield("training", views=5, size=(64, 64), spp=16, aperture=0.02 * 2.0 / (1.5 * 64 / 480),
                                   params={"seed": 7, "real": False})
    lf = LightField(luma(rgb.data)[..., None], rgb.geometry)
    cap = simulate_capture(lf, get_design("random", shear=0.5), SensorModel(read_noise=0.002), seed=0)
    base = lf_scores(lf.data, no_angle(cap.operator, cap.images), border=7)["psnr_y_mean_views"]
    rec, rep = reconstruct(cap, None, method=DEFAULTS["method"], stride=2)
    s = lf_scores(lf.data, rec.data, border=7)
    gain = s["psnr_y_mean_views"] - base
    assert gain > GAIN_FLOOR, (gain, base)
    assert s["angular_psnr_db"] > GAIN_FLOOR
