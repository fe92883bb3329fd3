"""Periods, patch keys and patch bounds of pixelwise operators; stacking keeps the period;
untiled masks; the geometry a design reports."""

import numpy as np
import pytest

from lfsim.errors import LfsimError
from lfsim.optics import MaskAtOffset, PixelwiseOperator, get_design


def tiled(rng, period, shape=(2, 3, 24, 30), shots=1):
    """A pixelwise operator whose weights repeat with exactly ``period`` (i.i.d. tile)."""
    Py, Px = period
    V, U, H, W = shape
    tile = rng.uniform(0.1, 1.0, (shots, V, U, Py, Px)) / (V * U)
    w = np.tile(tile, (1, 1, 1, H // Py + 1, W // Px + 1))[..., :H, :W]
    return PixelwiseOperator(w, period, f"tile {Py}x{Px}")


def is_period(w, py, px):
    H, W = w.shape[-2:]
    return (py >= H or np.array_equal(w[..., py:, :], w[..., :-py, :])) and \
        (px >= W or np.array_equal(w[..., :, px:], w[..., :, :-px]))


def test_stack_period_is_the_lcm_per_axis(rng):
    a = tiled(rng, (2, 3))
    b = tiled(rng, (3, 2))
    st = a.stack(b)
    assert st.period == (6, 6)
    assert is_period(st.weights, 6, 6)
    c = tiled(rng, (4, 5))
    st2 = a.stack(c)
    assert st2.period == (4, 15)
    assert is_period(st2.weights, 4, 15)
    # minimal: no smaller shift along either axis repeats the stacked weights
    assert not is_period(st2.weights, 2, 15) and not is_period(st2.weights, 4, 5)
    assert not is_period(st2.weights, 4, 3)


def test_stack_keeps_the_period_of_equal_shots(rng):
    a, b = tiled(rng, (5, 7)), tiled(rng, (5, 7))
    st = a.stack(b)
    assert st.period == (5, 7) and st.oshape[0] == 2
    assert np.array_equal(st.weights[:1], a.weights) and np.array_equal(st.weights[1:], b.weights)
    assert st.distinct_patches(4) == 35
    # a tiled shot stacked with an untiled one is untiled
    u = PixelwiseOperator(a.weights, None, "untiled")
    assert a.stack(u).period is None and u.stack(a).period is None


def test_multishot_designs_keep_non_square_periods():
    for d, per in ((get_design("ura", shots=2), (5, 7)), (get_design("random", tile=(4, 6), shots=3), (4, 6)),
                   (get_design("random", tile=(4, 6)).replace(shots=2), (4, 6))):
        op = d.build((3, 3, 24, 30))
        assert op.period == per and op.oshape[0] == d.shots
        assert is_period(op.weights, *per)
    # two designs of different periods stacked: lcm per axis
    op = get_design("ura").build((3, 3, 40, 84)).stack(get_design("random", tile=(4, 6)).build((3, 3, 40, 84)))
    assert op.period == (20, 42) and is_period(op.weights, 20, 42)
    # a period that does not repeat within the sensor is no period
    op = get_design("ura").build((3, 3, 24, 30)).stack(get_design("random", tile=(4, 6)).build((3, 3, 24, 30)))
    assert op.period is None
    assert get_design("random").build((3, 3, 8, 8)).period is None


def test_patch_keys_of_a_non_square_period(rng):
    op = tiled(rng, (5, 7), shape=(2, 3, 30, 40))
    p = 4
    assert op.patch_key(5, 0) == op.patch_key(0, 0) == op.patch_key(0, 7) == op.patch_key(10, 14)
    assert op.patch_key(0, 5) != op.patch_key(0, 0) and op.patch_key(7, 0) != op.patch_key(0, 0)
    assert len({op.patch_key(y, x) for y in range(5) for x in range(7)}) == 35
    # equal keys <=> equal patch matrices, over all positions
    for y in range(0, 30 - p + 1, 3):
        for x in range(0, 40 - p + 1, 2):
            same = np.array_equal(op.patch_matrix(y, x, p), op.patch_matrix(y % 5, x % 7, p))
            assert same
            assert (op.patch_key(y, x) == op.patch_key(1, 2)) == \
                np.array_equal(op.patch_matrix(y, x, p), op.patch_matrix(1, 2, p))


def test_distinct_patches_counts_distinct_patch_matrices(rng):
    """``distinct_patches`` equals a brute-force count of distinct patch matrices."""
    for period, shape in (((5, 7), (2, 3, 20, 24)), ((3, 2), (1, 2, 9, 13)), (None, (1, 2, 9, 11))):
        op = tiled(rng, period or (9, 11), shape)
        if period is None:
            op = PixelwiseOperator(op.weights, None)
        H, W = shape[2:]
        for p in (1, 3, 4):
            for stride in (1, 2, 3):
                brute = {op.patch_weights(y, x, p).tobytes()
                         for y in range(0, H - p + 1, stride) for x in range(0, W - p + 1, stride)}
                assert op.distinct_patches(p, stride) == len(brute), (period, p, stride)
        assert op.distinct_patches(3) == op.distinct_patches(3, 1)


def test_patch_bounds(rng):
    op = tiled(rng, (2, 3), shape=(1, 2, 10, 12))
    H, W = 10, 12
    for p in (1, 4, 10):
        op.patch_matrix(H - p, W - p, p)  # the last position fits
        op.patch_matrix(0, 0, p)
    for args in ((0, 0, 0), (0, 0, -1), (0, 0, 11)):
        with pytest.raises(LfsimError, match="larger than"):
            op.patch_matrix(*args)
    for y, x, p in ((H - 3, 0, 4), (0, W - 3, 4), (-1, 0, 4), (0, -1, 4), (H - 3, W - 3, 4)):
        with pytest.raises(LfsimError, match="leaves"):
            op.patch_weights(y, x, p)


def test_patch_matrix_with_non_square_views(rng):
    """V != U: the patch matrix is (S p p) x (p p V U), and applies the global operator."""
    op = tiled(rng, (2, 3), shape=(2, 5, 8, 9), shots=2)
    p = 3
    A = op.patch_matrix(2, 4, p)
    assert A.shape == (2 * p * p, p * p * 10)
    x = rng.random((2, 5, 8, 9)).astype(np.float32)
    got = (A @ x[:, :, 2:5, 4:7].transpose(2, 3, 0, 1).ravel()).reshape(2, p, p)
    assert np.allclose(got, op.forward(x)[:, 2:5, 4:7], atol=1e-6)


def test_open_weights_have_unit_tau_and_bad_weights_are_rejected():
    V, U = 2, 3
    op = PixelwiseOperator(np.full((1, V, U, 4, 5), 1 / (V * U)), (1, 1))
    assert op.tau() == pytest.approx(1.0)
    assert op.distinct_patches(2) == 1
    for w, msg in ((np.full((1, 2, 3, 4), 0.1), "shape"), (np.full((1, 1, 1, 2, 2), np.nan), "NaN"),
                   (np.full((1, 1, 1, 2, 2), -0.1), ">= 0")):
        with pytest.raises(LfsimError, match=msg):
            PixelwiseOperator(w)
    a = PixelwiseOperator(np.ones((1, 1, 1, 4, 4)), (1, 1))
    with pytest.raises(LfsimError, match="stack"):
        a.stack(PixelwiseOperator(np.ones((1, 1, 1, 4, 5)), (1, 1)))


# -- designs -----------------------------------------------------------------------------
SHAPE = (5, 5, 26, 29)


def test_untiled_mask_covers_every_footprint():
    """An untiled mask is one pattern as large as the footprints need: every ray of every
    pixel falls on it, its weights do not repeat, and no mask row or column is unused."""
    for kw in (dict(), dict(shear=0.3, mask_pitch=0.9, aperture_cell=1.7), dict(shear=1.0), dict(shear=0.0)):
        d = MaskAtOffset(pattern="random", tile=None, **kw)
        op = d.build(SHAPE)
        assert op.period is None
        M, per = d.sheared_masks(SHAPE)
        assert per is None and M.min() >= 0 and M.max() <= 1
        mask = d.mask_tile(0, SHAPE)
        assert op.tau() == pytest.approx(M.mean(), rel=1e-5) and 0.3 < op.tau() < 0.7
        # mean weight over the views and pixels equals the mask mean over the covered area
        # within the spread of a random mask (no footprint reads outside it)
        assert abs(M.mean() - mask.mean()) < 0.1
        with pytest.raises(LfsimError, match="shape"):
            d.mask_tile(0)


def test_untiled_point_footprints_read_the_mask_at_the_view_offsets():
    """Mask in the aperture (s = 1), untiled: every pixel sees view (v, u) through the same
    mask pixel, ``mask[v - cv + o, u - cu + o]`` for the offset o that makes indices >= 0."""
    d = MaskAtOffset(pattern="random", tile=None, shear=1.0)
    op = d.build(SHAPE)
    mask = d.mask_tile(0, SHAPE)
    w = op.weights[0] * 25
    assert np.allclose(w, w[:, :, :1, :1])
    assert mask.shape == (5, 5)  # one mask pixel per view, none spare
    assert np.allclose(w[:, :, 0, 0], mask, atol=1e-6)


def test_tiled_aperture_mask_has_unit_period():
    d = get_design("random", shear=1.0)
    op = d.build(SHAPE)
    assert op.period == (1, 1)
    assert op.distinct_patches(5) == 1 and op.patch_key(3, 7) == op.patch_key(0, 0)


def test_pinhole_spacing_matches_the_views():
    """The catalogue pinhole array has one pinhole per 5 x 5 pixels: with 5 x 5 views every
    pixel records exactly one ray and every view is recorded on 1/25 of the pixels."""
    op = get_design("pinhole").build(SHAPE)
    w = op.weights[0] > 0
    assert np.array_equal(w.sum(axis=(0, 1)), np.ones(SHAPE[2:]))
    for v in range(5):
        for u in range(5):
            assert w[v, u].mean() == pytest.approx(1 / 25, abs=0.01)


@pytest.mark.parametrize("kw", [dict(), dict(shear=0.3), dict(shear=0.4, mask_pitch=0.75, aperture_cell=2.2),
                                dict(shear=1.0), dict(shear=0.0)])
def test_physical_layout_is_consistent(kw):
    """Similar triangles and the mask shear, in metres: ``p / d_a = footprint / focus``,
    ``d_l = s d_a``, one pixel step moves the footprint by ``(1 - s) p``, one view step by
    ``s delta``; the aperture cell is ``delta`` in units of the pixel pitch."""
    cam = dict(aperture=0.01, views=5, footprint=2e-4, focus=1.5)
    d = get_design("random", **kw)
    L = d.physical_layout(cam)
    delta = cam["aperture"] / cam["views"]
    s = L["shear"]
    assert L["aperture_cell_m"] == pytest.approx(delta)
    assert L["pixel_pitch_m"] / L["d_a_m"] == pytest.approx(cam["footprint"] / cam["focus"])
    assert L["d_l_m"] == pytest.approx(s * L["d_a_m"])
    assert L["mask_pitch_m"] == pytest.approx(d.q * L["pixel_pitch_m"])
    assert L["px_step"] * L["mask_pitch_m"] == pytest.approx((1 - s) * L["pixel_pitch_m"])
    assert L["view_shift"] * L["mask_pitch_m"] == pytest.approx(s * delta)
    assert L["px_step"] == pytest.approx(d.px_step) and L["view_shift"] == pytest.approx(d.view_shift)
    if s == 0:
        assert L["pixel_pitch_m"] == pytest.approx(cam["footprint"])


def test_physical_layout_of_a_design_without_mask():
    cam = dict(aperture=0.01, views=5, footprint=2e-4, focus=1.5)
    L = get_design("lenslet").physical_layout(cam)
    assert L["pixel_pitch_m"] == cam["footprint"] and L["d_a_m"] == cam["focus"]
    assert L["aperture_cell_m"] == pytest.approx(0.002)


def test_design_tau_is_the_mean_over_whole_periods():
    for name in ("random", "ura", "mura", "pinhole", "coded-lenslet"):
        d = get_design(name)
        Py, Px = d.build((5, 5, 60, 60)).period
        op = d.build((5, 5, 3 * Py, 3 * Px))  # three whole periods
        assert d.tau() == pytest.approx(op.tau(), rel=1e-4), name
    assert get_design("pinhole").tau() == pytest.approx(1 / 25, rel=1e-6)  # one ray in 25 arrives
