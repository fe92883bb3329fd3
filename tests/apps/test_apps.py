"""Applications: compression (Eq. 10), denoising, undappling (Sec. 7)."""

import numpy as np
import pytest

from lfsim.apps import compression, denoising, undappling
from lfsim.atoms.bases import dct4
from lfsim.metrics import psnr
from lfsim.optics import get_design


def layered_lf(rng, V=3, H=24, W=24, layers=3):
    """A synthetic Lambertian light field: textured planes at different disparities."""
    lf = np.zeros((V, V, H, W), np.float32)
    c = (V - 1) / 2
    yy, xx = np.mgrid[0:H, 0:W]
    for k in range(layers):
        d = (k - 1) * 0.7
        fx, fy, ph = rng.uniform(0.15, 0.6, 3)
        for v in range(V):
            for u in range(V):
                x = xx + d * (u - c)
                y = yy + d * (v - c)
                tex = 0.5 + 0.4 * np.sin(fx * x + ph) * np.cos(fy * y)
                m = (x > k * W / 4) & (x < W - k * W / 5)
                lf[v, u][m] = tex[m]
    return lf


def test_compression_keeps_kappa_and_psnr_rises(rng):
    lf = layered_lf(rng)
    p = 4
    D = dct4((p, p, 3, 3))
    prev = -np.inf
    for kappa in (1, 4, 16, 64):
        comp = compression.compress(lf, D, patch=p, kappa=kappa)
        per_patch = np.diff(comp.codes[0].indptr)
        assert per_patch.max() <= kappa
        rec = compression.decompress(comp, D)[..., 0]
        q = psnr(lf, rec)
        assert q > prev + 0.5
        prev = q
        expect = comp.coefficients * (16 + int(np.ceil(np.log2(D.shape[1])))) / lf.size
        assert comp.bits_per_ray == pytest.approx(expect)
    # all coefficients of an orthonormal basis: lossless up to float16 quantisation
    full = compression.compress(lf, D, patch=p, kappa=D.shape[1], value_bits=32)
    assert psnr(lf, compression.decompress(full, D)[..., 0]) > 60


def test_compression_rejects_wrong_dictionary(rng):
    from lfsim.errors import LfsimError

    with pytest.raises(LfsimError, match="dictionary rows"):
        compression.compress(layered_lf(rng), dct4((3, 3, 3, 3)), patch=4, kappa=2)


def test_denoising_improves_psnr(rng):
    lf = layered_lf(rng, V=3, H=20, W=20)
    sigma = 0.08
    noisy = denoising.add_noise(lf, sigma, rng)
    p = 4
    out, info = denoising.denoise_lightfield(noisy, dct4((p, p, 3, 3)), sigma, patch=p, stride=2)
    assert psnr(lf, out) > psnr(lf, noisy) + 4
    assert info["atoms_per_patch"] >= 1 and info["atoms_per_patch"] < p * p * 9 / 4
    out2, _ = denoising.denoise_views_2d(noisy, dct4((p, p, 1, 1)), sigma, patch=p, stride=2)
    assert psnr(lf, out2) > psnr(lf, noisy)
    # the 4D prior uses the redundancy between views: it beats per-view denoising
    assert psnr(lf, out) > psnr(lf, out2)


def test_safe_inverse_where_projection_is_small():
    P = np.array([[0.5, 0.25, 0.0], [1e-9, 0.02, 0.4]], np.float32)
    c, valid = undappling.safe_inverse(P, rel_floor=0.1)
    assert np.isfinite(c).all()
    floor = 0.1 * P.mean()
    np.testing.assert_array_equal(valid, P >= floor)
    np.testing.assert_allclose((c * P)[valid], 1.0, rtol=1e-6)
    assert (c[~valid] == 0).all()
    assert c.max() <= 1 / floor
    with pytest.raises(Exception, match="blocks every pixel"):
        undappling.safe_inverse(np.zeros((2, 2)))


def test_divide_mask_recovers_in_focus_photo(rng):
    # a light field whose views agree (everything on the focal plane): dividing the mask's
    # projection out gives the conventional photo exactly
    img = rng.uniform(0.1, 0.9, (16, 16)).astype(np.float32)
    lf = np.broadcast_to(img, (5, 5, 16, 16))[..., None].copy()
    design = get_design("random", tile=7)
    op = design.build(lf.shape)
    coded = op.forward(lf)
    photo = undappling.divide_mask(coded, op)
    _, valid = undappling.safe_inverse(undappling.mask_projection(op)[0])
    np.testing.assert_allclose(photo[..., 0][valid], img[valid], rtol=1e-4)


def off_focus_lf(rng, H=28):
    """Three textured layers at disparities -1.5, 0 and +1.5 px per view step (5x5 views)."""
    V, c = 5, 2
    lf = np.zeros((V, V, H, H), np.float32)
    yy, xx = np.mgrid[0:H, 0:H]
    for k, d in enumerate((-1.5, 0.0, 1.5)):
        fx, fy, ph = rng.uniform(0.3, 0.9, 3)
        for v in range(V):
            for u in range(V):
                x, y = xx + d * (u - c), yy + d * (v - c)
                tex = 0.5 + 0.4 * np.sin(fx * x + ph) * np.cos(fy * y)
                m = (x > k * H / 4) & (x < H - k * H / 6)
                lf[v, u][m] = tex[m]
    return lf[..., None]


def test_coupled_dictionary_reduces_dappling():
    # off-focus layers: dividing the mask out leaves a pattern the coupled dictionary removes
    rng = np.random.default_rng(1)
    design = get_design("random", tile=7)
    Xd, Xu = undappling.training_pairs([off_focus_lf(rng) for _ in range(3)], design, patch=5, max_pairs=2500, rng=rng)
    cd = undappling.CoupledDictionary(patch=5, n_atoms=60, sparsity=4).fit(Xd, Xu)
    assert cd.D_dap_.shape == (25, 60) and cd.D_undap_.shape == (25, 60)
    test = off_focus_lf(np.random.default_rng(9))
    op = design.build(test.shape)
    coded = op.forward(test)
    truth = test.mean(axis=(0, 1))[..., 0]
    step1 = undappling.undapple(coded, op)[..., 0]
    step2 = undappling.undapple(coded, op, cd, stride=1)[..., 0]
    assert psnr(truth, step2) > psnr(truth, step1) + 1.5
    # round trip through arrays (the study caches coupled dictionaries this way)
    cd2 = undappling.CoupledDictionary.from_arrays(cd.to_arrays())
    np.testing.assert_array_equal(cd2.transform_image(step1, 2), cd.transform_image(step1, 2))
