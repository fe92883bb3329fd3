"""The disparity-aware reconstruction: planted parallax comes back, no parallax is not invented,
the prior round-trips through a dictionary file, and bad input is named."""

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter
from scipy.ndimage import shift as nd_shift

from lfsim.atoms import Dictionary
from lfsim.atoms.bases import dct4
from lfsim.atoms.sheared import (ShearedPrior, autocovariance, capture_prior, fit_disparities, lambertian_fit,
                                 sheared_covariance, train_sheared_prior)
from lfsim.capture import simulate_capture
from lfsim.errors import LfsimError
from lfsim.lightfield import LightField
from lfsim.metrics import lf_scores
from lfsim.optics import get_design
from lfsim.sensor import SensorModel
from lfsim.solve import no_angle, reconstruct
from lfsim.solve.baselines import view_mean
from lfsim.solve.sheared import reconstruct_sheared

DISP = np.arange(-2, 2.01, 0.5)


def _texture(rng, n, smooth=1.2):
    t = gaussian_filter(rng.standard_normal((n, n)), smooth)
    return 0.5 + 0.15 * t / t.std()


def lambertian(rng, delta, n=44, V=5, smooth=1.2):
    """A fronto-parallel texture at disparity ``delta`` px per view step (exact shifts)."""
    c = _texture(rng, n + 24, smooth)
    lf = np.empty((V, V, n, n, 1), np.float32)
    for v in range(V):
        for u in range(V):
            s = nd_shift(c, (-delta * (v - V // 2), -delta * (u - V // 2)), order=3, mode="wrap")
            lf[v, u, :, :, 0] = s[12:12 + n, 12:12 + n]
    return np.clip(lf, 0, 1)


def _capture(lf, shots=1):
    return simulate_capture(LightField(lf), get_design("random", shear=0.5, shots=shots), SensorModel(read_noise=0.002), 0)


def test_sheared_covariance_is_symmetric_psd_and_shears(rng):
    R = autocovariance(_texture(rng, 64), 14, 7.0)
    S0 = sheared_covariance(R, 5, 3, 3, 0.0)
    S1 = sheared_covariance(R, 5, 3, 3, 1.0)
    for S in (S0, S1):
        assert np.allclose(S, S.T)
        assert np.linalg.eigvalsh(S).min() > -1e-6 * np.abs(S).max()
    # at disparity 0 every view sees the same texture: equal pixels of two views are fully correlated
    i = np.ravel_multi_index((2, 2, 0, 0), (5, 5, 3, 3))
    j = np.ravel_multi_index((2, 2, 2, 2), (5, 5, 3, 3))
    assert S0[i, j] == pytest.approx(S0[i, i])
    # at disparity 1 view j at pixel x sees c(x + r_j): view (2, 2) (r = +1) at pixel (0, 0)
    # sees what view (0, 0) (r = -1) sees at pixel (2, 2)
    k = np.ravel_multi_index((2, 2, 0, 0), (5, 5, 3, 3))
    assert S1[np.ravel_multi_index((0, 0, 2, 2), (5, 5, 3, 3)), k] == pytest.approx(S1[k, k], rel=1e-6)


@pytest.mark.parametrize("delta", [1.0, -1.5])
def test_planted_parallax_is_recovered(delta, rng):
    gt = lambertian(rng, delta)
    cap = _capture(gt)
    pr = capture_prior(view_mean(cap.operator, cap.images)[..., 0], patch=5, disparities=DISP)
    rec, info = reconstruct_sheared(cap, pr, stride=2)
    base = lf_scores(gt, no_angle(cap.operator, cap.images), 5)
    s = lf_scores(gt, rec, 5)
    assert s["psnr_y_mean_views"] > base["psnr_y_mean_views"] + 3.0
    assert s["angular_psnr_db"] > 3.0 and s["angular_correlation"] > 0.8
    assert np.median(info["disparity"]) == pytest.approx(delta, abs=0.5)
    assert np.sign(np.median(info["disparity"])) == np.sign(delta)


def _plane(delta, smooth, n=56, V=5, seed=0):
    """A fronto-parallel Gaussian-noise texture at disparity ``delta`` px per view step, each
    view an exact (Fourier) shift of one periodic texture."""
    r = np.random.default_rng(seed)
    t = gaussian_filter(r.standard_normal((n, n)), smooth, mode="wrap")
    t = np.clip(0.5 + 0.12 * t / t.std(), 0.02, None)
    k = np.fft.fftfreq(n)
    T = np.fft.fft2(t)
    lf = np.empty((V, V, n, n, 1), np.float32)
    for v in range(V):
        for u in range(V):
            ph = np.exp(2j * np.pi * delta * ((v - V // 2) * k[:, None] + (u - V // 2) * k[None, :]))
            lf[v, u, :, :, 0] = np.real(np.fft.ifft2(T * ph))
    return lf


def _plane_case(delta, smooth, design="random", noise=0.002):
    gt = _plane(delta, smooth)
    cap = simulate_capture(LightField(gt), get_design(design, shear=0.5), SensorModel(read_noise=noise), 0)
    rec, info = reconstruct_sheared(cap, None)
    photo = min(lf_scores(gt, no_angle(cap.operator, cap.images), 7)["psnr_y_mean_views"], 60.0)
    got = min(lf_scores(gt, rec, 7)["psnr_y_mean_views"], 60.0)  # above 60 dB both are exact
    sel = info["p_parallax"] > 0.5
    d = np.median(info["disparity"][sel]) if sel.any() else 0.0
    return got, photo, d, sel.mean(), info


@pytest.mark.parametrize("smooth", [1.0, 4.0])
def test_a_plane_without_parallax_stays_the_photo(smooth):
    """At the focal plane the decoy-calibrated test keeps the photo's hypothesis: the result is
    the photo, whatever the texture (the uncalibrated evidence invents parallax here)."""
    got, photo, d, frac, info = _plane_case(0.0, smooth)
    assert got >= photo - 0.1 and frac < 0.02
    assert abs(np.median(info["disparity"])) < 0.05


@pytest.mark.parametrize("delta,smooth", [(0.5, 1.0), (-1.0, 1.0), (-0.5, 4.0), (1.0, 4.0)])
def test_a_plane_with_parallax_is_found(delta, smooth):
    got, photo, d, frac, _ = _plane_case(delta, smooth)
    assert frac > 0.5, "the test found no parallax"
    assert d == pytest.approx(delta, abs=0.125)  # within one class of the grid (its step near +-0.5)
    assert got > photo + 3.0


@pytest.mark.slow
@pytest.mark.parametrize("noise", [0.0, 0.002])
@pytest.mark.parametrize("design", ["random", "random-binary", "mura"])
@pytest.mark.parametrize("smooth", [1.0, 4.0])
def test_planted_planes_every_mask_and_noise(design, smooth, noise):
    """The planted-plane grid: never below the photo at disparity 0, found with a gain of
    3 dB at 0.5 and 1 px/view (2 px/view on fine texture is not reliably found: see README)."""
    got, photo, d, frac, _ = _plane_case(0.0, smooth, design, noise)
    assert got >= photo - 0.1
    for delta in (0.5, -0.5, 1.0, -1.0):
        got, photo, d, frac, _ = _plane_case(delta, smooth, design, noise)
        assert got > photo + 3.0, (delta, got, photo)
        assert d == pytest.approx(delta, abs=0.125), (delta, d)  # within one class of the grid


def test_without_the_test_the_evidence_invents_parallax():
    """What the calibration protects against: with no decoys (``decoys=0``) the uncalibrated
    evidence of a sharp, high-contrast texture at the focal plane prefers some parallax."""
    r = np.random.default_rng(3)
    t = np.clip(0.05 + (r.random((56, 56)) < 0.08) * 0.8, 0, 1)  # sparse bright dots: not Gaussian
    gt = np.broadcast_to(t[None, None, :, :, None], (5, 5, 56, 56, 1)).astype(np.float32)
    cap = simulate_capture(LightField(gt), get_design("random", shear=0.5), SensorModel(read_noise=0.002), 0)
    photo = lf_scores(gt, no_angle(cap.operator, cap.images), 7)["psnr_y_mean_views"]
    rec, _ = reconstruct_sheared(cap, None)
    rec0, _ = reconstruct_sheared(cap, None, decoys=0)
    assert lf_scores(gt, rec, 7)["psnr_y_mean_views"] >= photo - 0.1
    assert lf_scores(gt, rec0, 7)["psnr_y_mean_views"] < lf_scores(gt, rec, 7)["psnr_y_mean_views"] - 1.0


def test_the_result_explains_the_coded_image(rng):
    gt = lambertian(rng, 1.0)
    cap = _capture(gt)
    pr = capture_prior(view_mean(cap.operator, cap.images)[..., 0], patch=5, disparities=DISP)
    rec, _ = reconstruct_sheared(cap, pr, stride=2, clip=False)
    r = cap.images - cap.operator.forward(rec)
    assert np.abs(r).max() < 1e-4


def test_two_shots_and_colour(rng):
    a, b = lambertian(rng, 1.0), lambertian(rng, 1.0)
    gt = np.concatenate([a, b, 0.5 * (a + b)], axis=-1)
    cap = _capture(gt, shots=2)
    pr = capture_prior(view_mean(cap.operator, cap.images)[..., 0], patch=5, disparities=np.array([-1.0, 0, 1.0]))
    rec, _ = reconstruct_sheared(cap, pr, stride=3)
    assert rec.shape == gt.shape
    base = lf_scores(gt, no_angle(cap.operator, cap.images), 5)["psnr_y_mean_views"]
    assert lf_scores(gt, rec, 5)["psnr_y_mean_views"] > base + 2


@pytest.mark.parametrize("kept", [0, 1, None])
def test_eigenvectors_kept_for_some_classes_give_the_same_estimate(kept, rng, monkeypatch):
    """Pass 2 reuses pass 1's eigenvectors for the classes the cache holds (none, the one of
    largest evidence, all) and recomputes the others: the estimate is the same to float32
    rounding (the kept vectors are float32, recomputed ones float64)."""
    import lfsim.solve.sheared as sh

    cap = _capture(lambertian(rng, 1.0), shots=2)
    ref, _ = reconstruct_sheared(cap, None, stride=3)
    if kept is not None:
        K = len({cap.operator.patch_key(y, x) for y in range(0, 44 - 6, 3) for x in range(0, 44 - 6, 3)})
        m = 2 * 7 * 7
        monkeypatch.setattr(sh, "CACHE_BYTES", kept * K * m * (m * 4 + 8))
    rec, _ = reconstruct_sheared(cap, None, stride=3)
    np.testing.assert_allclose(rec, ref, rtol=0, atol=1e-4 * float(np.abs(ref).max()))


def test_trained_prior_learns_the_disparity_and_round_trips(rng, tmp_path):
    train = [lambertian(rng, 1.0), lambertian(rng, 1.0)]
    pr = train_sheared_prior(train, patch=5, disparities=DISP)
    lo, hi = pr.meta["disparity_range"]
    assert lo <= 1.0 <= hi
    assert int(np.argmax(pr.log_prior)) == int(np.argmin(np.abs(DISP - 1.0)))
    fit = lambertian_fit(train[0], DISP, 5)
    assert np.median(fit["disparity"]) == pytest.approx(1.0)
    D = Dictionary(dct4((5, 5, 5, 5)), (5, 5, 5, 5), {"kind": "dct"}, None, pr)
    D.save(str(tmp_path / "d.npz"))
    E = Dictionary.load(str(tmp_path / "d.npz"))
    assert np.array_equal(E.sheared.R, pr.R) and np.array_equal(E.sheared.log_prior, pr.log_prior)
    assert E.sheared.rho == pr.rho and E.sheared.patch == 5
    cap = _capture(lambertian(rng, 1.0))
    a, _ = reconstruct(cap, D, method="sheared", stride=3)
    b, _ = reconstruct(cap, E, method="sheared", stride=3)
    assert np.array_equal(a.data, b.data)


def test_methods_and_bad_input(rng):
    gt = lambertian(rng, 0.5, n=24)
    cap = _capture(gt)
    D = Dictionary(dct4((5, 5, 5, 5)), (5, 5, 5, 5), {"kind": "dct"})
    with pytest.raises(LfsimError, match="unknown method"):
        reconstruct(cap, D, method="magic")
    with pytest.raises(LfsimError, match="sheared prior"):
        reconstruct(cap, D, method="sheared")
    with pytest.raises(LfsimError, match="takes no option"):
        reconstruct(cap, D, method="sheared-capture", bogus=1)
    lf, rep = reconstruct(cap, D, method="no-angle", stride=2)
    assert rep["method"] == "no-angle" and np.allclose(lf.data, no_angle(cap.operator, cap.images))
    with pytest.raises(LfsimError, match="mode"):
        reconstruct_sheared(cap, None, mode="best")
    with pytest.raises(LfsimError, match="too small"):
        fit_disparities(DISP, 7, 5, 8)
    with pytest.raises(LfsimError, match="R must be square"):
        ShearedPrior(np.ones((4, 4)), 5, DISP, [1e-3], 0.05)
    with pytest.raises(LfsimError, match="no texture"):
        autocovariance(np.ones((40, 40)), 5, 3.0)


def test_unclipped_atoms_reconstruction_may_undershoot(rng):
    from lfsim.atoms import analytic_dictionary
    from lfsim.io import Capture

    lf = rng.uniform(0, 0.05, (3, 3, 12, 12, 1)).astype(np.float32)
    op = get_design("random").build(lf.shape[:4])
    r, _ = reconstruct(Capture(op.forward(lf), op, {}), analytic_dictionary("dct", (4, 4, 3, 3)), method="atoms", sparsity=4,
                       clip=False)
    c, _ = reconstruct(Capture(op.forward(lf), op, {}), analytic_dictionary("dct", (4, 4, 3, 3)), method="atoms", sparsity=4)
    assert r.data.min() < 0 <= c.data.min()
    assert np.array_equal(np.maximum(r.data, 0), c.data)


def _reference_sheared(cap, prior, stride, noise):
    """The model written out per window, densely, in float64: evidence of every (disparity,
    scale) class from the projected Gaussian, the posterior over them, and the posterior-mean
    estimate with the window mean fitted by least squares, merged by the mean (no test, no
    pooling, no hold-to-data)."""
    op = cap.operator
    im = np.asarray(cap.images, np.float64)
    S, H, W, C = im.shape
    V, U = op.ishape[:2]
    p = prior.patch
    n = p * p * V * U
    tau = noise ** 2 + (1e-3 * np.sqrt(np.mean(im ** 2))) ** 2 + 1e-30
    scales = prior.scales * np.mean(view_mean(op, cap.images).astype(np.float64) ** 2)  # relative to the photo's power
    Sig = [sheared_covariance(prior.R, p, V, U, d) + prior.rho * np.eye(n) for d in prior.disparities]
    ys, xs = np.arange(0, H - p + 1, stride), np.arange(0, W - p + 1, stride)
    acc = np.zeros((V, U, H, W, C))
    cnt = np.zeros((H, W))
    for y in ys:
        for x in xs:
            Phi = op.patch_matrix(int(y), int(x), p).astype(np.float64)
            q = Phi.sum(1) / np.linalg.norm(Phi.sum(1))
            B = np.linalg.svd(np.eye(len(q)) - np.outer(q, q))[0][:, :len(q) - 1]  # basis of q's complement
            yw = im[:, y:y + p, x:x + p].reshape(-1, C)  # (m, C), rows (s, py, px)
            logw, est = [], []
            for Sd in Sig:
                A = B.T @ Phi @ Sd @ Phi.T @ B
                for s2 in scales:
                    Cm = s2 * A + tau * np.eye(len(A))
                    yb = B.T @ yw
                    sol = np.linalg.solve(Cm, yb)
                    logw.append(-0.5 * ((yb * sol).sum(0) + np.linalg.slogdet(Cm)[1]))  # (C,)
                    est.append(s2 * Sd @ Phi.T @ B @ sol)  # (n, C)
            logw = np.array(logw).reshape(len(Sig), len(scales), C)
            ev = np.logaddexp.reduce(logw, axis=1)  # (nD, C)
            lpd = ev.sum(1) - np.logaddexp.reduce(ev.sum(1))  # one disparity for all channels
            w = np.exp(lpd[:, None, None] + logw - ev[:, None, :])  # p(delta) p(s | delta, channel)
            f = np.einsum("dsc,dsnc->nc", w, np.array(est).reshape(len(Sig), len(scales), n, C))
            M = Phi.sum(1)
            mu = M @ (yw - Phi @ f) / (M @ M)
            acc[:, :, y:y + p, x:x + p] += (f + mu).reshape(p, p, V, U, C).transpose(2, 3, 0, 1, 4)
            cnt[y:y + p, x:x + p] += 1
    return acc / cnt[None, None, :, :, None]


@pytest.mark.parametrize("shots", [1, 2])
def test_fast_path_equals_the_model_written_out(shots, rng):
    """The batched, float32, class-skipping evidence and estimate equal the dense per-window
    float64 reference of the same model."""
    gt = lambertian(rng, 0.75, n=20, V=3)
    cap = simulate_capture(LightField(gt), get_design("random", shear=0.5, shots=shots), SensorModel(read_noise=0.01), 0)
    pr = capture_prior(view_mean(cap.operator, cap.images)[..., 0], patch=5, views=3, disparities=np.arange(-1, 1.01, 0.5),
                       scales=np.geomspace(1e-4, 0.1, 5))
    pr = pr.replace(meta={**pr.meta, "blurred": False})
    ref = _reference_sheared(cap, pr, 3, 0.01)
    for precision in ("double", "single"):
        rec, info = reconstruct_sheared(cap, pr, stride=3, adapt=0, still=0, pool=0, noise=0.01, hold_mean=False,
                                        clip=False, min_weight=0.0, precision=precision)
        tol = 3e-7 if precision == "double" else 2e-4  # 'double' still returns float32 (a few ulp)
        assert np.abs(rec - ref).max() < tol * np.abs(ref).max(), precision


@pytest.mark.parametrize("noise", [0.0, 0.002])
def test_single_precision_matches_double_on_stiff_cases(noise, rng):
    """Noiseless capture (the evidence is as sharp as the noise floor allows), a high-contrast
    texture with a near-black region and a scale grid down to 1e-8: single precision changes
    the result by less than 0.01 dB."""
    gt = lambertian(rng, 1.0, n=40, smooth=0.6)
    gt[:, :, :12, :12] *= 1e-3
    cap = simulate_capture(LightField(gt), get_design("random", shear=0.5), SensorModel(read_noise=noise), 0)
    pr = capture_prior(view_mean(cap.operator, cap.images)[..., 0], patch=5, disparities=DISP,
                       scales=np.geomspace(1e-8, 0.1, 16))
    a, _ = reconstruct_sheared(cap, pr, precision="double")
    b, _ = reconstruct_sheared(cap, pr, precision="single")
    pa = lf_scores(gt, a, 5)["psnr_y_mean_views"]
    pb = lf_scores(gt, b, 5)["psnr_y_mean_views"]
    assert abs(pa - pb) < 0.01
    with pytest.raises(LfsimError, match="precision"):
        reconstruct_sheared(cap, pr, precision="half")


@pytest.mark.parametrize("scheduler", ["threads", "sync", pytest.param("processes", marks=pytest.mark.slow), "distributed"])
def test_dask_gives_the_in_process_result(scheduler, rng):
    """The classes' passes as Dask tasks: the same bits as in this process."""
    gt = lambertian(rng, 1.0, n=24, V=3)
    cap = simulate_capture(LightField(gt), get_design("random", shear=0.5), SensorModel(read_noise=0.002), 0)
    a, ra = reconstruct(cap, None, method="sheared-capture", stride=2)
    if scheduler == "distributed":
        distributed = pytest.importorskip("distributed")
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                      dashboard_address=None) as cluster:
            b, _ = reconstruct(cap, None, method="sheared-capture", stride=2, scheduler=cluster.scheduler_address)
    else:
        b, _ = reconstruct(cap, None, method="sheared-capture", stride=2, scheduler=scheduler)
    assert np.array_equal(a.data, b.data)


def test_training_moments_class_is_opt_in_and_checked(rng):
    """moments=True adds the dictionary's training moments as a class (its weight reported);
    without stored moments it is refused, and a wrong-size matrix is named."""
    gt = lambertian(rng, 1.0, n=24, V=3)
    cap = simulate_capture(LightField(gt), get_design("random", shear=0.5), SensorModel(read_noise=0.002), 0)
    from lfsim.atoms.training import patch_moments

    D = Dictionary(dct4((7, 7, 3, 3)), (7, 7, 3, 3), {"kind": "dct"}, patch_moments([LightField(gt)], 7, 2000, 0))
    a, ra = reconstruct(cap, D, method="sheared-capture", stride=2)
    b, rb = reconstruct(cap, D, method="sheared-capture", stride=2, moments=True)
    assert ra["p_trained"] is None and 0.0 <= rb["p_trained"] <= 1.0 and rb["classes"][0] == ra["classes"][0] + 1
    with pytest.raises(LfsimError, match="training moments"):
        reconstruct(cap, Dictionary(dct4((7, 7, 3, 3)), (7, 7, 3, 3), {"kind": "dct"}), method="sheared-capture",
                    moments=True)
    with pytest.raises(LfsimError, match="training moments must be"):
        reconstruct_sheared(cap, None, moments=np.eye(10))


@pytest.mark.parametrize("shots", [1, 2])
def test_stationary_patch_products_equal_the_general_ones(shots, rng):
    """For a tiled mask, A = Phi_k Sigma Phi_k^T of a sheared class from the lag products of one
    period equals the per-key product of the general path."""
    from lfsim.atoms.patches import PatchGrid
    from lfsim.solve.sheared import _Windows

    lf = LightField(rng.random((5, 5, 30, 30, 1)).astype(np.float32))
    cap = simulate_capture(lf, get_design("random", shear=0.5, shots=shots), SensorModel(read_noise=0.002), 0)
    pr = capture_prior(view_mean(cap.operator, cap.images)[..., 0], views=5)
    w = _Windows(cap.operator, np.asarray(cap.images, np.float32), PatchGrid(30, 30, 7, 2), np.float64)
    assert w.codes is not None
    Sd = sheared_covariance(pr.R, 7, 5, 5, -0.75, True)
    k = np.arange(w.K)
    _, A = w.cov_mats(Sd, k)
    assert np.abs(w.stationary_A(Sd, k) - A).max() < 1e-12 * np.abs(A).max()


@pytest.mark.parametrize("shots", [1, 3])
def test_a_decoys_projection_from_its_pixels_equals_the_recoded_item(shots, rng):
    """A decoy is a no-angle window w re-coded by a key's Phi_k 1; its coefficients on Pi U
    through the P x m basis E^T diag(Phi_k 1) Pi U equal those of the m-long item Pi (Phi_k 1 w)."""
    from lfsim.atoms.patches import PatchGrid
    from lfsim.solve.sheared import _decoy_keys, _decoy_plan, _Windows

    lf = LightField(rng.random((5, 5, 30, 30, 3)).astype(np.float32))
    cap = simulate_capture(lf, get_design("random", shear=0.5, shots=shots), SensorModel(read_noise=0.002), 0)
    im = np.asarray(cap.images, np.float32)
    w = _Windows(cap.operator, im, PatchGrid(30, 30, 7, 2), np.float64)
    plan = _decoy_plan(4, _decoy_keys(4, w.grid, w.key_of, w.ukeys, cap.operator.period), w.key_of)
    w.add_decoys(view_mean(cap.operator, im), plan)
    pr = capture_prior(view_mean(cap.operator, cap.images)[..., 0], views=5)
    kidx = np.arange(w.K)
    lam, PU = w.eig(w.cov_mats(sheared_covariance(pr.R, 7, 5, 5, 0.5, True), kidx)[1], kidx)
    jdx = np.full((w.K, 2), -1)
    for k in range(w.K):  # two decoys of each key
        j = np.flatnonzero(w.dec_key == k)[:2]
        jdx[k, :j.size] = j
    got = np.matmul(w.decoy_windows(jdx).reshape(w.K, -1, w.P), w.decoy_basis(PU, kidx))
    item = w.decoy_windows(jdx)[:, :, :, None, :] * w.Mk.reshape(w.K, 1, 1, w.S, w.P)  # Phi_k 1 w, (K, 2, C, S, P)
    item = item.reshape(w.K, -1, w.m)
    q = w.q[:, None, :]
    item = item - (item * q).sum(-1, keepdims=True) * q  # Pi y
    want = np.matmul(item, PU)
    assert (jdx >= 0).sum() > w.K  # decoys were planted
    assert np.abs(got - want).max() < 1e-10 * np.abs(want).max()


def test_the_residual_level_follows_the_captures_evidence():
    """A Lambertian plane is explained with the least per-ray residual of the grid; the same
    plane with independent per-ray variation needs more (the evidence, not a fixed rho)."""
    from lfsim.solve.sheared import RHO_GRID

    gt = _plane(0.5, 4.0)
    rng = np.random.default_rng(3)
    rough = np.clip(gt + 0.5 * 0.12 * rng.standard_normal(gt.shape).astype(np.float32), 0.02, None)
    chosen = []
    for lf in (gt, rough):
        cap = simulate_capture(LightField(lf), get_design("random", shear=0.5), SensorModel(read_noise=0.002), 0)
        _, info = reconstruct_sheared(cap, None)
        pr = info["prior"]
        assert pr["rho_from"] == "evidence" and set(pr["rho_log_evidence"]) == set(RHO_GRID)
        assert pr["rho"] == max(pr["rho_log_evidence"], key=pr["rho_log_evidence"].get)
        chosen.append(pr["rho"])
    assert chosen[0] == min(RHO_GRID) and chosen[1] > chosen[0], chosen
    _, info = reconstruct_sheared(cap, None, rho=0.07)
    assert info["prior"]["rho"] == 0.07 and info["prior"]["rho_from"] == "stated"
    with pytest.raises(LfsimError, match="rho must be a number in"):
        reconstruct_sheared(cap, None, rho=0.0)
    with pytest.raises(LfsimError, match="a trained prior brings its own"):  # never silently ignored
        reconstruct_sheared(cap, capture_prior(no_angle(cap.operator, cap.images)[2, 2, ..., 0]), rho=0.07)
