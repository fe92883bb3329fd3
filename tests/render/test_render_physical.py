"""Physically rendered captures against the discrete model Phi applied to rendered light fields."""

import numpy as np
import pytest

from lfsim.errors import LfsimError
from lfsim.optics.designs import CATALOGUE, MaskAtOffset, get_design
from lfsim.render import render_capture, render_lightfield



def rel_rms(a, b, norm):
    """RMS of a - b relative to the RMS of ``norm``."""
    a, b, norm = (np.asarray(x, np.float64) for x in (a, b, norm))
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(norm ** 2)))

pytestmark = pytest.mark.render

SCENE = "cards"
SIZE = (40, 32)
IND = "independent"   # plain Monte Carlo: the error must fall exactly as 1 / sqrt(spp)


@pytest.fixture(scope="module")
def reference():
    """High-spp pinhole and box views (noise well below the captures' at 64 spp)."""
    pin = render_lightfield(SCENE, size=SIZE, spp=1024, sampler=IND)
    box = render_lightfield(SCENE, size=SIZE, spp=1024, sampler=IND, view_model="box")
    return pin, box


def _errors(design, ref, spp, **kw):
    """(error against Phi ref, Monte Carlo error from two seeds), relative to the prediction."""
    a = render_capture(SCENE, design, size=SIZE, spp=spp, sampler=IND, seed=1, **kw)
    b = render_capture(SCENE, design, size=SIZE, spp=spp, sampler=IND, seed=2, **kw)
    pred = a.operator.forward(ref.data)
    return rel_rms(a.images, pred, pred), rel_rms(a.images, b.images, pred) / np.sqrt(2), a


def test_aligned_capture_agrees_within_monte_carlo_error_falling_as_inverse_sqrt_spp(reference):
    d = get_design("random")
    assert d.aligned
    e4, mc4, _ = _errors(d, reference[0], 4)
    e64, mc64, _ = _errors(d, reference[0], 64)
    # unbiased: the error against Phi l is the Monte Carlo error alone
    assert 0.85 < e4 / mc4 < 1.15 and 0.85 < e64 / mc64 < 1.15
    # and it falls as 1/sqrt(spp): x4 from 4 to 64 spp
    assert 3.3 < e4 / e64 < 4.8


PHYSICAL = sorted(n for n in CATALOGUE if getattr(get_design(n), "physical", True))


def test_a_design_without_optics_is_refused_by_the_renderer(reference):
    """``ideal-per-view`` is a reference ceiling with no physical layout: rendering it is a clear error."""
    assert "ideal-per-view" not in PHYSICAL
    with pytest.raises(LfsimError, match="no physical layout"):
        _errors(get_design("ideal-per-view"), reference[0], 4)


@pytest.mark.parametrize("name", PHYSICAL)
def test_every_design_renders_physically_and_matches_its_operator(name, reference):
    """Point aperture: for every (aligned) catalogue design the capture is Phi l up to MC error."""
    d = get_design(name)
    e, mc, cap = _errors(d, reference[0], 16)
    assert cap.images.shape == (d.shots, SIZE[1], SIZE[0], 3)
    assert np.isfinite(cap.images).all() and cap.images.min() >= 0
    assert cap.operator.ishape == (5, 5, SIZE[1], SIZE[0])
    assert cap.meta["source"] == "physical"
    assert 0.8 < e / mc < 1.25, (e, mc)


@pytest.mark.parametrize("label", ["custom-tile", "untiled", "shear-0.25", "mask-on-sensor", "mask-in-aperture"])
def test_mask_geometries_match_their_operator(label, reference):
    """User tiles, an untiled mask, other integer-aligned shears, s = 0 and s = 1."""
    tile = np.random.default_rng(3).uniform(0, 1, (7, 9))
    d = {"custom-tile": get_design("custom", mask_tile=tile),
         "untiled": MaskAtOffset(pattern="random", tile=None),
         "shear-0.25": MaskAtOffset(pattern="random", shear=0.25, aperture_cell=6.0),   # view shift 2
         "mask-on-sensor": MaskAtOffset(pattern="random", shear=0.0),
         "mask-in-aperture": MaskAtOffset(pattern="random", shear=1.0)}[label]
    # s = 1: every pixel sees the same mask pixel per view, an exact lookup as well
    assert d.aligned, (d.px_step, d.view_shift)
    e, mc, cap = _errors(d, reference[0], 16)
    assert 0.8 < e / mc < 1.25, (e, mc)


@pytest.mark.parametrize("name", ["random", "mura", "coded-aperture", "dual-layer"])
def test_multi_shot_designs_render_every_shot(name, reference):
    d = get_design(name, shots=2)
    e, mc, cap = _errors(d, reference[0], 16)
    assert cap.images.shape[0] == 2 and cap.operator.oshape[0] == 2
    assert np.abs(cap.images[0] - cap.images[1]).mean() > 0.05 * cap.images.mean()   # different codes
    assert 0.8 < e / mc < 1.25, (e, mc)


def test_lenslet_footprint_option_integrates_the_whole_lenslet(reference):
    """With the physical lenslet footprint each pixel averages its lenslet's V x U pixel
    block of its view: the view mosaic of a box-filtered light field."""
    cap = render_capture(SCENE, "lenslet", size=SIZE, spp=64, lenslet_footprint="lenslet")
    pin = reference[0].data
    V, U, H, W, C = pin.shape
    ys, xs = np.arange(H), np.arange(W)
    # block means of each view over lenslets (edges: partial blocks)
    pred = np.zeros((H, W, C))
    for y in ys:
        for x in xs:
            by, bx = (y // V) * V, (x // U) * U
            pred[y, x] = pin[V - 1 - y % V, U - 1 - x % U, by:by + V, bx:bx + U].mean(axis=(0, 1))
    err = rel_rms(cap.images[0], pred, pred)
    naive = rel_rms(cap.images[0], cap.operator.forward(pin)[0], pred)
    assert err < 0.5 * naive


def test_open_mask_renders_the_conventional_photo(reference):
    """Open mask and open aperture: the capture is the full-aperture photo (mean of box views)."""
    cap = render_capture(SCENE, "open", size=SIZE, spp=256, aperture_model="open")
    photo = reference[1].photo()
    err = rel_rms(cap.images[0], photo, photo)
    cap2 = render_capture(SCENE, "open", size=SIZE, spp=256, aperture_model="open", seed=7)
    mc = rel_rms(cap.images[0], cap2.images[0], photo) / np.sqrt(2)
    assert err < 1.5 * mc + 2e-3
    assert abs(cap.images.mean() / photo.mean() - 1) < 0.01


def _model_error(design, ref, extra_ref, spp, aperture_model, size):
    """(residual, Monte Carlo error of the capture, noise of Phi ref, model error estimate)."""
    a = render_capture(SCENE, design, size=size, spp=spp, aperture_model=aperture_model, seed=1)
    b = render_capture(SCENE, design, size=size, spp=spp, aperture_model=aperture_model, seed=2)
    pred = a.operator.forward(ref.data)
    res = rel_rms(a.images, pred, pred)
    mc = rel_rms(a.images, b.images, pred) / np.sqrt(2)
    refn = rel_rms(pred, a.operator.forward(extra_ref.data), pred) / np.sqrt(2)
    return res, mc, refn, float(np.sqrt(max(res ** 2 - mc ** 2 - refn ** 2, 0.0)))


def test_open_aperture_model_error_is_measured():
    """The discrete model assumes point views; with the whole aperture open the mask moves
    across each aperture cell and a model error of a few per cent remains: measured here.
    900 spp = a 30 x 30 stratified grid, 6 x 6 samples in every aperture cell."""
    size = (64, 48)
    box = render_lightfield(SCENE, size=size, spp=256, view_model="box")
    box2 = render_lightfield(SCENE, size=size, spp=256, view_model="box", seed=3)
    res, mc, refn, model = _model_error(get_design("random"), box, box2, 900, "open", size)
    print(f"open aperture, random mask: residual {res:.4f}, Monte Carlo {mc:.4f}, reference {refn:.4f}, "
          f"model error {model:.4f}")
    # thousands of pixels: RMS estimates are good to ~2 %, so a 20 % excess is model error, not noise
    assert res > 1.2 * np.hypot(mc, refn)
    assert 0.005 < model < 0.1


@pytest.mark.slow
def test_model_error_table():
    """Residual model error of the discrete model, per geometry (printed; run with -s)."""
    size = (96, 64)
    pin = render_lightfield(SCENE, size=size, spp=1024)
    pin2 = render_lightfield(SCENE, size=size, spp=1024, seed=5)
    box = render_lightfield(SCENE, size=size, spp=1024, view_model="box")
    box2 = render_lightfield(SCENE, size=size, spp=1024, view_model="box", seed=5)
    cases = {"aligned, points": (get_design("random"), pin, pin2, "points"),
             "mask pitch 0.7, points": (MaskAtOffset(pattern="random", tile=11, mask_pitch=0.7), pin, pin2, "points"),
             "aligned random, open": (get_design("random"), box, box2, "open"),
             "aligned mura, open": (get_design("mura"), box, box2, "open")}
    out = {}
    for label, (d, ref, ref2, ap) in cases.items():
        out[label] = _model_error(d, ref, ref2, 3600, ap, size)
        print(f"{label:24s} residual {out[label][0]:.4f} MC {out[label][1]:.4f} model {out[label][3]:.4f}")
    assert out["aligned, points"][3] < 0.5 * out["aligned, points"][1]      # exact: nothing but noise
    assert out["mask pitch 0.7, points"][0] > 1.1 * out["mask pitch 0.7, points"][1]
    assert out["aligned random, open"][3] > 0.01 and out["aligned mura, open"][3] > 0.01
