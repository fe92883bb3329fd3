"""Every camera design through the same generic tests, plus the physics of each family."""

import json

import numpy as np
import pytest

from lfsim.errors import LfsimError
from lfsim.optics import (CATALOGUE, Lenslet, MaskAtOffset, Stacked, design_from_dict, dottest,
                          get_design, patterns)

SHAPE = (5, 5, 26, 29)
SHAPE_NONSQUARE = (3, 5, 17, 23)  # V != U and H != W: a swapped axis cannot hide


def catalogue():
    items = dict(CATALOGUE)
    items["custom"] = get_design("custom", mask_tile=np.random.default_rng(1).uniform(0, 1, (7, 7)))
    items["custom-4x6"] = get_design("custom", mask_tile=np.random.default_rng(2).uniform(0, 1, (4, 6)))
    # get_design drops None overrides, so an untiled mask is made directly
    items["random-untiled"] = MaskAtOffset(pattern="random", tile=None)
    items["random-untiled-unaligned"] = MaskAtOffset(pattern="random", tile=None, shear=0.3, mask_pitch=0.9,
                                                     aperture_cell=1.7)
    items["random-untiled-aperture"] = MaskAtOffset(pattern="random", tile=None, shear=1.0)
    items["random-unaligned"] = get_design("random", shear=0.3, mask_pitch=0.9, aperture_cell=1.7)
    items["random-4x6"] = get_design("random", tile=(4, 6))
    # px_step 0.8: the 4x8 tile repeats every 5x10 pixels
    items["random-4x8-unaligned"] = get_design("random", tile=(4, 8), shear=0.4, mask_pitch=0.75, aperture_cell=2.2)
    items["random-aperture"] = get_design("random", shear=1.0)
    items["ura-2shots"] = get_design("ura", shots=2)
    items["random-2shots"] = get_design("random", shots=2)
    items["mura-3shots"] = get_design("mura", shots=3)
    items["coded-aperture-2shots"] = get_design("coded-aperture", shots=2)
    items["dual-layer-2shots"] = get_design("dual-layer", shots=2)
    return items


DESIGNS = catalogue()


@pytest.fixture(params=[(n, SHAPE) for n in sorted(DESIGNS)] + [(n, SHAPE_NONSQUARE) for n in sorted(DESIGNS)],
                ids=lambda p: f"{p[0]}-{p[1][0]}x{p[1][1]}", scope="module")
def built(request):
    name, shape = request.param
    d = DESIGNS[name]
    return name, d, d.build(shape)


def test_catalogue_variants_are_what_they_say():
    assert DESIGNS["random-untiled"].tile is None
    for name in ("random-untiled", "random-untiled-unaligned", "random-untiled-aperture"):
        assert DESIGNS[name].build(SHAPE).period is None, name
    assert DESIGNS["random-4x6"].build(SHAPE).period == (4, 6)
    assert DESIGNS["random-4x8-unaligned"].build(SHAPE).period == (5, 10)
    assert DESIGNS["ura"].build(SHAPE).period == (5, 7)
    assert DESIGNS["custom-4x6"].build(SHAPE).period == (4, 6)


def test_adjoint(built, rng):
    _, _, op = built
    assert dottest(op, rng, channels=1) < 1e-5
    assert dottest(op, rng, channels=3) < 1e-5


def test_linearity(built, rng):
    _, _, op = built
    x1 = rng.random(op.ishape + (3,), dtype=np.float32)
    x2 = rng.random(op.ishape + (3,), dtype=np.float32)
    a, b = 0.7, -1.3
    lhs = op.forward(a * x1 + b * x2)
    rhs = a * op.forward(x1) + b * op.forward(x2)
    assert np.allclose(lhs, rhs, atol=1e-5 * np.abs(rhs).max())


def test_patch_matrix_equals_global_operator(built, rng):
    _, _, op = built
    x = rng.random(op.ishape, dtype=np.float32)
    y = op.forward(x)
    p = 7
    H, W = op.ishape[2:]
    for (py, px) in [(0, 0), (3, 5), (H - p, W - p), (H // 2 - 2, W // 2 - 1), (0, W - p), (H - p, 0)]:
        Phi = op.patch_matrix(py, px, p)
        patch = x[:, :, py:py + p, px:px + p].transpose(2, 3, 0, 1).ravel()
        got = (Phi @ patch).reshape(op.oshape[0], p, p)
        assert np.allclose(got, y[:, py:py + p, px:px + p], atol=1e-6)


def test_distinct_patch_keys_are_honest(built):
    """Patches with the same key really have the same patch matrix."""
    _, _, op = built
    p = 5
    seen = {}
    for py in range(0, op.ishape[2] - p + 1, 3):
        for px in range(0, op.ishape[3] - p + 1, 2):
            k = op.patch_key(py, px)
            w = op.patch_weights(py, px, p)
            if k in seen:  # equal up to float32 rounding (unaligned footprints are blended)
                assert np.allclose(seen[k], w, rtol=1e-5, atol=1e-6 * op.weights.max())
            seen[k] = w


def test_declared_period_is_a_period(built):
    """``w[..., y + Py, x] == w[..., y, x]`` and ``w[..., y, x + Px] == w[..., y, x]``; the
    number of distinct patch keys is the number of distinct positions modulo the period."""
    _, _, op = built
    w = op.weights
    H, W = op.ishape[2:]
    p = 4
    ny, nx = H - p + 1, W - p + 1
    if op.period is None:
        assert op.distinct_patches(p) == ny * nx
        return
    Py, Px = op.period
    assert Py >= 1 and Px >= 1
    tol = dict(rtol=1e-5, atol=1e-6 * w.max())  # float32 rounding of blended footprints
    if Py < H:
        assert np.allclose(w[..., Py:, :], w[..., :-Py, :], **tol)
    if Px < W:
        assert np.allclose(w[..., :, Px:], w[..., :, :-Px], **tol)
    assert op.distinct_patches(p) == min(Py, ny) * min(Px, nx)
    assert op.distinct_patches(p, stride=1) == op.distinct_patches(p)


def test_distinct_keys_mean_distinct_patches(built):
    """For i.i.d. random tiles, patches at different positions within a period differ: the
    keys are not coarser than the weights (and honest, see above)."""
    name, _, op = built
    if not (name.startswith("random") and "binary" not in name) and not name.startswith("custom"):
        pytest.skip("structured patterns may repeat within their period")
    if name == "random-untiled-aperture":
        pytest.skip("a mask in the aperture weights every pixel alike (conservatively declared untiled)")
    p = 4
    H, W = op.ishape[2:]
    first = {}
    for py in range(H - p + 1):
        for px in range(W - p + 1):
            first.setdefault(op.patch_key(py, px), op.patch_weights(py, px, p))
    scale = op.weights.max()
    rounded = {np.round(w / scale, 4).tobytes() for w in first.values()}  # blind to float32 rounding
    assert len(rounded) == len(first)


def test_serialisation_round_trip(built):
    name, d, op = built
    d2 = design_from_dict(json.loads(json.dumps(d.to_dict())))
    assert d2 == d
    assert np.array_equal(d2.build(op.ishape).weights, op.weights)


def test_tau_in_unit_interval(built):
    _, d, op = built
    assert 0 < op.tau() <= 1 + 1e-6
    assert 0 < d.tau() <= 1 + 1e-6


def test_dense_matrix_matches_forward(rng):
    op = get_design("random").build((3, 3, 6, 7))
    A = op.to_dense()
    x = rng.random((3, 3, 6, 7), dtype=np.float32)
    assert np.allclose(A @ x.ravel(), op.forward(x).ravel(), atol=1e-6)
    assert np.allclose(A.T @ op.forward(x).ravel(), op.adjoint(op.forward(x)).ravel(), atol=1e-5)


def test_stacked_operator(rng):
    a = get_design("random", seed=1).build(SHAPE)
    b = get_design("mura").build(SHAPE)
    st = Stacked([a, b])
    assert st.oshape == (2,) + SHAPE[2:]
    assert dottest(st, rng) < 1e-5
    assert np.array_equal(st.forward(np.ones(SHAPE))[1], b.forward(np.ones(SHAPE))[0])


# -- physics ---------------------------------------------------------------------------
def test_open_mask_is_the_conventional_photo(rng):
    x = rng.random(SHAPE + (3,), dtype=np.float32)
    for shear in (0.0, 0.3, 0.5, 1.0):
        op = get_design("open", shear=shear).build(SHAPE)
        assert np.allclose(op.forward(x)[0], x.mean(axis=(0, 1)), atol=1e-6)
        assert abs(op.tau() - 1) < 1e-6


def test_mask_on_sensor_weights_all_views_equally():
    op = get_design("random", shear=0.0).build(SHAPE)
    w = op.weights[0]
    assert np.allclose(w, w[:1, :1], atol=0)  # every view has the pixel's weight
    assert w.std() > 0  # but pixels differ


def test_mask_in_aperture_weights_all_pixels_equally():
    op = get_design("random", shear=1.0, mask_pitch=1.0).build(SHAPE)
    w = op.weights[0]
    assert np.allclose(w, w[:, :, :1, :1], atol=0)  # same per-view weights at every pixel
    assert w[:, :, 0, 0].std() > 0  # views differ: a coded aperture


def test_aligned_mask_is_a_lookup_of_the_tile():
    d = get_design("random", tile=7)
    assert d.aligned
    op = d.build(SHAPE)
    tile = d.mask_tile(0)
    V, U = SHAPE[:2]
    for v, u, y, x in [(0, 0, 0, 0), (4, 1, 10, 3), (2, 2, 25, 28)]:
        expect = tile[(y + (v - 2)) % 7, (x + (u - 2)) % 7] / (V * U)
        assert op.weights[0, v, u, y, x] == pytest.approx(expect, rel=1e-6)


def test_unaligned_mask_blends_neighbours_and_keeps_mean():
    d = get_design("random", shear=0.4, mask_pitch=0.75, aperture_cell=2.2)
    assert not d.aligned
    op = d.build((5, 5, 66, 66))
    tile = d.mask_tile(0)
    # footprint averaging preserves the mean transmission over whole periods
    assert op.tau() == pytest.approx(tile.mean(), abs=0.02)
    assert 0 <= op.weights.min() and op.weights.max() * 25 <= 1 + 1e-6


def test_coded_aperture_constant_over_pixels_and_shots_differ():
    op = get_design("coded-aperture", shots=3).build(SHAPE)
    w = op.weights
    assert np.allclose(w, w[..., :1, :1])
    assert not np.allclose(w[0], w[1])


def test_lenslet_capture_is_a_pure_reindexing(rng):
    V = U = 5
    low = rng.random((V, U, 6, 7, 3), dtype=np.float32)
    lf = np.repeat(np.repeat(low, V, axis=2), U, axis=3)  # constant over each lenslet
    op = Lenslet().build(lf.shape)
    img = op.forward(lf)[0]
    assert img.shape == (6 * V, 7 * U, 3)
    back = Lenslet.decode(img, V, U)
    assert np.array_equal(back, low)  # no information lost
    # every ray lands on exactly one pixel with weight one: all light arrives
    assert np.array_equal(op.weights.sum(axis=(0, 1, 2)), np.ones((6 * V, 7 * U)))
    assert op.tau() == pytest.approx(1.0)


def test_dual_layer_is_aperture_times_mask():
    d = get_design("dual-layer")
    op = d.build(SHAPE)
    M, _ = d.sheared_masks(SHAPE)
    a = d.aperture().code(5, 5, 0)
    assert np.allclose(op.weights[0] * 25, M * a[:, :, None, None])
    assert op.tau() < 0.35


# -- patterns --------------------------------------------------------------------------
def test_pattern_generators(rng):
    t = patterns.random_binary(11, 0.3, rng)
    assert set(np.unique(t)) <= {0, 1} and t.sum() == round(0.3 * 121)
    u = patterns.random_uniform((64, 64), 0.25, rng)
    assert abs(u.mean() - 0.25) < 0.02 and u.min() >= 0 and u.max() <= 1
    m = patterns.mura(13)
    assert m.shape == (13, 13) and abs(m.mean() - 0.5) < 0.1
    ura = patterns.ura(5)
    assert ura.shape == (5, 7)
    assert patterns.pinhole(5).sum() == 1
    s = patterns.sum_of_sinusoids(11)
    assert s.min() == pytest.approx(0) and s.max() == pytest.approx(1)


def test_mura_autocorrelation_is_a_delta():
    """A MURA tile's periodic cross-correlation with its decoding pattern is a delta."""
    p = 11
    a = patterns.mura(p)
    g = 2 * a - 1
    g[0, 0] = 1
    corr = np.real(np.fft.ifft2(np.fft.fft2(a) * np.conj(np.fft.fft2(g))))
    off = corr.copy()
    off[0, 0] = 0
    assert corr[0, 0] > 10 * np.abs(off).max()


# -- bad input -------------------------------------------------------------------------
@pytest.mark.parametrize("kw,msg", [
    (dict(shear=1.5), "shear"),
    (dict(transmission=0.0), "tau"),
    (dict(transmission=1.2), "tau"),
    (dict(shots=0), "shots"),
    (dict(mask_pitch=-1.0), "mask_pitch"),
    (dict(mask_pitch=0.0), "mask_pitch"),
    (dict(aperture_cell=0.0), "aperture_cell"),
    (dict(aperture_cell=-2.0), "aperture_cell"),
])
def test_bad_design_parameters(kw, msg):
    with pytest.raises(LfsimError, match=msg):
        get_design("random", **kw)


def test_bad_inputs():
    with pytest.raises(LfsimError, match="unknown design"):
        get_design("nonsense")
    with pytest.raises(LfsimError, match="needs a mask tile"):
        get_design("optimised")
    with pytest.raises(LfsimError, match="must lie in"):
        get_design("custom", mask_tile=np.full((3, 3), 1.5))
    with pytest.raises(LfsimError, match="prime"):
        patterns.mura(12)
    op = get_design("random").build(SHAPE)
    with pytest.raises(LfsimError, match="shape"):
        op.forward(np.zeros((5, 5, 26)))
    with pytest.raises(LfsimError, match="shape"):
        op.adjoint(np.zeros((2, 26, 29)))
    with pytest.raises(LfsimError, match="larger than"):
        op.patch_matrix(0, 0, 40)
    with pytest.raises(LfsimError, match="leaves"):
        op.patch_matrix(25, 0, 7)
    with pytest.raises(LfsimError, match="shape"):
        get_design("random").build((5, 5, 10))


def test_alignment_flag():
    assert get_design("random", shear=0.5).aligned
    assert get_design("random", shear=1.0, mask_pitch=1.0).aligned  # point footprint, whole-pixel view shifts
    assert get_design("random", shear=0.0).aligned
    assert not get_design("random", shear=0.5, mask_pitch=0.7).aligned


def test_lenslet_decode_of_a_single_lenslet_row(rng):
    img = rng.random((3, 5 * 4)).astype(np.float32)  # one row of four 3x5 lenslets, 3x5 views
    low = Lenslet.decode(img, 3, 5)
    assert low.shape == (3, 5, 1, 4)
    assert low[2, 4, 0, 1] == img[0, 5]  # the lenslet inverts: offset (0, 0) is view (V-1, U-1)
    with pytest.raises(LfsimError, match="lenslet"):
        Lenslet.decode(img[:2], 3, 5)


@pytest.mark.parametrize("name,shots", [("mura", 3), ("ura", 2), ("sos", 2)])
def test_structured_shots_are_distinct_cyclic_shifts(name, shots):
    """Each further shot of a structured pattern is its tile cyclically shifted: the same
    pattern (so the same transmission), never the same as another shot."""
    d = get_design(name, shots=shots)
    tiles = [d.mask_tile(k) for k in range(shots)]
    Ty, Tx = tiles[0].shape
    for k, t in enumerate(tiles[1:], 1):
        shifts = [(a, b) for a in range(Ty) for b in range(Tx) if np.array_equal(np.roll(tiles[0], (a, b), (0, 1)), t)]
        assert shifts and (0, 0) not in shifts, (name, k)
    for i in range(shots):
        for j in range(i):
            assert not np.array_equal(tiles[i], tiles[j])
    op = d.build(SHAPE)
    assert all(not np.allclose(op.weights[i], op.weights[0]) for i in range(1, shots))
    assert np.allclose(op.weights.sum(axis=(1, 2)).mean(axis=(1, 2)), op.tau(), rtol=0.05)


def test_structured_multi_shot_tiles_are_the_first_shifted_by_a_share_of_the_period():
    d = get_design("mura", shots=3)
    t0 = np.asarray(d.mask_tile(0))
    T = t0.shape[0]
    for k in (1, 2):
        assert np.array_equal(np.asarray(d.mask_tile(k)), np.roll(t0, (k * (T // 3), k * (T // 3)), axis=(0, 1)))
    assert d.label() == "mura x3" and get_design("mura").label() == "mura"


def test_transmission_is_refused_beyond_the_memory_available(monkeypatch):
    monkeypatch.setattr("lfsim.errors.available_memory", lambda: 2**30)
    d = get_design("random")
    assert 0.4 < d.tau(views=5) < 0.6
    with pytest.raises(LfsimError, match="needs about"):
        d.tau(views=64)


def test_ideal_per_view_codes_each_view_independently():
    """The reference ceiling: no view's code is a shift of another's (a mask at an offset's are),
    each shot has its own codes, the mean transmission is the one asked for, and it has no
    physical layout to render."""
    from lfsim.errors import LfsimError

    d = get_design("ideal-per-view", shots=2)
    w = d.build((3, 3, 22, 22)).weights * 9          # (S, V, U, H, W) codes in [0, 1]
    a, b = w[0, 0, 0], w[0, 1, 1]
    best = max(np.corrcoef(a.ravel(), np.roll(b, (dy, dx), (0, 1)).ravel())[0, 1]
               for dy in range(-3, 4) for dx in range(-3, 4))
    assert best < 0.5                                  # no shift of one view's code gives another's
    m = get_design("random").build((3, 3, 22, 22)).weights[0] * 9
    assert np.allclose(m[0, 0, :, 1:], m[0, 1, :, :-1])  # a mask at s = 0.5: the views' codes are shifts
    assert not np.allclose(w[0], w[1])
    assert abs(w.mean() - 0.5) < 0.05
    with pytest.raises(LfsimError, match="no physical layout"):
        d.physical_layout({"aperture": 0.02, "views": 3, "footprint": 1e-4, "focus": 1.0})
