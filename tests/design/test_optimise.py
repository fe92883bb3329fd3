"""Mask optimisation (paper Eq. 8): gradient, projection, objective, optimum, degenerate cases."""

import numpy as np
import pytest

from lfsim.atoms.bases import dct4
from lfsim.design.coherence import coherence, coherence_dense
from lfsim.design import (CoherenceObjective, aperture_model, binarise, codes_mu, dual_layer_model,
                          load_mask, mask_model, operator_mu, optimise_aperture, optimise_codes,
                          optimise_dual_layer, optimise_mask, project_box_mean)
from lfsim.errors import LfsimError
from lfsim.optics import MaskAtOffset, get_design, patterns

PS = (3, 3, 3, 3)  # small patch (p, p, V, U) for gradient checks


def smooth_dictionary(rng, patch_shape, d):
    """A dictionary of smooth, correlated atoms (PCA-like): random low-frequency DCT mixtures,
    closer to learned light field atoms than i.i.d. Gaussian columns."""
    B = dct4(patch_shape).astype(np.float64)
    n = B.shape[0]
    decay = 1.0 / (1.0 + np.arange(n)) ** 0.7
    A = B @ (rng.standard_normal((n, d)) * decay[:, None])
    return A / np.linalg.norm(A, axis=0)


MODELS = {
    "mask": lambda: mask_model(PS, tile=4, tau=0.5),
    "mask-2shots": lambda: mask_model(PS, tile=3, tau=0.4, shots=2),
    "mask-shared-2shots": lambda: mask_model(PS, tile=5, tau=0.5, shots=2, shared=True),
    "mask-unaligned": lambda: mask_model(PS, tile=4, tau=0.5,
                                         template=MaskAtOffset(shear=0.3, mask_pitch=0.9, aperture_cell=1.7)),
    "coded-aperture-2shots": lambda: aperture_model(PS, tau=0.5, shots=2),
    "dual-layer": lambda: dual_layer_model(PS, tile=4, tau=0.5, aperture_tau=0.5),
    "dual-layer-2shots": lambda: dual_layer_model(PS, tile=3, tau=0.5, aperture_tau=0.4, shots=2),
}


@pytest.fixture(scope="module")
def D_small():
    return np.random.default_rng(7).standard_normal((int(np.prod(PS)), 40))


@pytest.mark.parametrize("name", sorted(MODELS))
def test_gradient_matches_central_differences(name, D_small, rng):
    model = MODELS[name]()
    obj = CoherenceObjective(model, D_small)
    x = model.random_codes(rng)
    J, g = obj.value_and_grad(x)
    h = 1e-6
    for b in range(len(x)):
        idx = rng.choice(x[b].size, min(8, x[b].size), replace=False)
        for i in idx:
            xp = [c.copy() for c in x]
            xm = [c.copy() for c in x]
            xp[b].flat[i] += h
            xm[b].flat[i] -= h
            fd = (obj.value(xp) - obj.value(xm)) / (2 * h)
            assert g[b].flat[i] == pytest.approx(fd, rel=1e-5, abs=1e-7 * abs(J))


@pytest.mark.parametrize("name", sorted(MODELS))
def test_objective_equals_mu_of_the_built_operator(name, D_small, rng):
    """The optimiser's parametrisation agrees with the optics: mean of coherence(patch_matrix)."""
    model = MODELS[name]()
    x = model.random_codes(rng)
    shape = model.ref_shape if model.kind != "coded-aperture" else (3, 3, 9, 9)
    op = model.operator(x, shape)
    assert codes_mu(model, D_small, x) == pytest.approx(operator_mu(op, D_small, 3, model.positions), rel=1e-6)


def test_weights_match_patch_weights_of_the_design(rng):
    model = mask_model(PS, tile=4, tau=0.5, shots=2)
    x = model.random_codes(rng)
    W = model.weights(x)
    op = model.operator(x, model.ref_shape)
    for k, (y, xx) in enumerate(model.positions):
        pw = op.patch_weights(int(y), int(xx), 3)  # (S, p, p, V, U)
        assert np.allclose(W[k].reshape(pw.shape), pw, atol=1e-7)


def test_projection_is_exact_and_optimal(rng):
    from scipy.optimize import minimize

    for _ in range(300):
        n = int(rng.integers(1, 60))
        tau = float(rng.uniform(1e-3, 1.0))
        f = rng.normal(rng.uniform(-1, 1), rng.uniform(0.01, 2), n)
        y = project_box_mean(f, tau)
        assert y.min() >= 0.0 and y.max() <= 1.0 and y.mean() >= tau
    # feasible points are fixed; clipping suffices when the clipped mean is high enough
    z = rng.uniform(0.6, 1.0, 30)
    assert np.array_equal(project_box_mean(z, 0.5), z)
    # optimality against a general constrained solver
    f = rng.normal(0.1, 0.6, 25)
    tau = 0.55
    y = project_box_mean(f, tau)
    ref = minimize(lambda v: ((v - f) ** 2).sum(), np.full(25, 0.7), jac=lambda v: 2 * (v - f),
                   bounds=[(0, 1)] * 25, constraints=[{"type": "ineq", "fun": lambda v: v.mean() - tau}],
                   method="SLSQP", options={"ftol": 1e-15, "maxiter": 500})
    assert np.abs(ref.x - y).max() < 1e-6
    assert ((y - f) ** 2).sum() <= ((ref.x - f) ** 2).sum() + 1e-12


def test_constraints_hold_after_every_step(D_small):
    model = mask_model(PS, tile=4, tau=0.6, shots=2)
    obj = CoherenceObjective(model, D_small)
    seen = []
    orig = obj.value

    def spy(codes):
        for c, b in zip(codes, model.blocks):
            seen.append(bool(c.min() >= 0.0 and c.max() <= 1.0 and c.mean() >= b.tau))
        return orig(codes)

    obj.value = spy
    from lfsim.design import optimise as search

    x0 = [np.random.default_rng(1).normal(0.5, 1.0, b.shape) for b in model.blocks]  # infeasible start
    x, J, hist = search._spg(obj, x0, 40, 0.0, None, None, 0.0)
    assert len(seen) > 20 and all(seen)
    assert all(h1["value"] <= h0["value"] + 1e-12 for h0, h1 in zip(hist, hist[1:]))  # monotone
    for c, b in zip(x, model.blocks):
        assert c.min() >= 0.0 and c.max() <= 1.0 and c.mean() >= b.tau


def test_optimised_mask_beats_twenty_random_masks_of_the_same_tau():
    ps = (5, 5, 3, 3)
    D = smooth_dictionary(np.random.default_rng(3), ps, 450)
    tau = 0.5
    res = optimise_mask(D, ps, tau=tau, tile=5, restarts=2, seed=0, max_iter=150)
    assert res.tile.mean() >= tau and res.tile.min() >= 0 and res.tile.max() <= 1
    model = res.model
    # random masks of the same tau: i.i.d. uniform tiles made feasible (mean >= tau) by the
    # projection, and binary tiles with the fewest open pixels that reach tau
    rand = [codes_mu(model, D, [project_box_mean(get_design("random", tile=5, seed=s, transmission=tau)
                                                 .mask_tile(0), tau)]) for s in range(20)]
    k = int(np.ceil(tau * 25))
    binr = [codes_mu(model, D, [patterns.random_binary(5, k / 25, np.random.default_rng(s))]) for s in range(20)]
    assert res.mu < min(rand) and res.mu < min(binr)
    assert res.mu < res.value_initial
    # the saved mask works with the catalogue's 'optimised' design and reproduces mu
    op = get_design("optimised", mask_tile=res.tile).build(model.ref_shape)
    assert operator_mu(op, D, 5, model.positions) == pytest.approx(res.mu, rel=1e-5)


def test_binarise_reports_mu_before_and_after():
    ps = (5, 5, 3, 3)
    D = smooth_dictionary(np.random.default_rng(4), ps, 300)
    res = optimise_mask(D, ps, tau=0.5, tile=5, max_iter=60, binary=True, swaps=40)
    t = res.tile
    assert set(np.unique(t)) <= {0.0, 1.0} and t.mean() >= 0.5
    assert res.binary and "binarised" in res.note
    assert res.mu == pytest.approx(codes_mu(res.model, D, [t]), rel=1e-9)
    cont = optimise_mask(D, ps, tau=0.5, tile=5, max_iter=60)  # same seed: the continuous solution
    assert res.value_continuous == pytest.approx(cont.mu, rel=1e-12)
    assert f"{res.value_continuous:.5f}" in res.note and f"{res.mu:.5f}" in res.note
    obj = CoherenceObjective(res.model, D)
    _, mu_thr, mu_swp = binarise(obj, [res.model.random_codes(np.random.default_rng(0))[0]], swaps=30)
    assert mu_swp <= mu_thr


def test_aperture_and_dual_layer_optimisation_lower_mu():
    ps = (3, 3, 3, 3)
    D = smooth_dictionary(np.random.default_rng(5), ps, 120)
    ca = optimise_aperture(D, ps, tau=0.5, shots=2, max_iter=60)
    assert ca.mu < ca.value_initial
    assert all(c.mean() >= 0.5 and c.min() >= 0 and c.max() <= 1 for c in ca.codes.values())
    op = ca.operator((3, 3, 8, 8))
    assert op.oshape[0] == 2 and operator_mu(op, D, 3, [(0, 0)]) == pytest.approx(ca.mu, rel=1e-5)
    dl = optimise_dual_layer(D, ps, tau=0.5, aperture_tau=0.5, tile=4, max_iter=60)
    assert dl.mu < dl.value_initial and set(dl.codes) == {"tile", "aperture"}
    assert dl.operator(dl.model.ref_shape).tau() < 0.5


def test_fast_and_dense_mu_agree_on_optimised_codes():
    ps = (3, 3, 3, 3)
    D = smooth_dictionary(np.random.default_rng(6), ps, 60)
    res = optimise_mask(D, ps, tau=0.5, tile=3, max_iter=30)
    op = res.operator(res.model.ref_shape)
    Phi = op.patch_matrix(1, 2, 3)
    assert coherence(Phi, D) == pytest.approx(coherence_dense(Phi, D), rel=1e-9)


def test_tau_one_reports_the_open_mask(D_small):
    res = optimise_mask(D_small, PS, tau=1.0, tile=4)
    assert np.all(res.tile == 1.0)
    assert "open mask" in res.note and f"{res.mu:.4f}" in res.note
    open_op = get_design("open").build((3, 3, 6, 6))
    assert res.mu == pytest.approx(operator_mu(open_op, D_small, 3, [(0, 0)]), rel=1e-6)


@pytest.mark.parametrize("tau,match", [(1.2, "infeasible.*cannot exceed 1"), (0.0, "infeasible"),
                                       (-0.3, "infeasible"), (float("nan"), "finite")])
def test_infeasible_tau_is_refused(D_small, tau, match):
    with pytest.raises(LfsimError, match=match):
        optimise_mask(D_small, PS, tau=tau, tile=4)
    with pytest.raises(LfsimError, match=match):
        project_box_mean(np.zeros(4), tau)


def test_zero_norm_projected_columns():
    # angular-only atoms (zero mean over the views at every pixel) vanish under an open
    # mask; a zero atom vanishes under every mask
    D = dct4(PS).astype(np.float64)
    with pytest.raises(LfsimError, match="zero norm"):
        optimise_mask(D, PS, tau=1.0, tile=3)
    res = optimise_mask(D, PS, tau=1.0, tile=3, zero_columns="drop")
    assert res.mu < 1e-5  # the surviving spatial DCT atoms stay orthonormal
    Dz = np.random.default_rng(0).standard_normal((81, 10))
    Dz[:, 3] = 0
    with pytest.raises(LfsimError, match="all-zero atoms"):
        optimise_mask(Dz, PS, tau=0.5, tile=3)
    res = optimise_mask(Dz, PS, tau=0.5, tile=3, zero_columns="drop", max_iter=10)
    assert np.isfinite(res.mu)


def test_bad_dictionary_shape_is_refused():
    with pytest.raises(LfsimError, match="atoms of length 81"):
        optimise_mask(np.ones((80, 5)), PS, tau=0.5, tile=3)


def test_restarts_are_seeded_and_best_is_kept(D_small):
    a = optimise_mask(D_small, PS, tau=0.5, tile=3, restarts=3, seed=11, max_iter=15)
    b = optimise_mask(D_small, PS, tau=0.5, tile=3, restarts=3, seed=11, max_iter=15)
    assert np.array_equal(a.tile, b.tile) and a.mu == b.mu
    assert len(a.restarts) == 3 and a.mu == pytest.approx(min(r["value"] for r in a.restarts))


def test_mask_file_round_trip(tmp_path, D_small):
    res = optimise_mask(D_small, PS, tau=0.5, tile=4, shots=2, max_iter=10, provenance={"dictionary": "x.npz"})
    path = tmp_path / "mask.npz"
    res.save(str(path))
    z = np.load(path)
    assert z["tile"].shape == (4, 4) and z["tiles"].shape == (2, 4, 4)
    assert float(z["value"]) == pytest.approx(res.mu) and str(z["objective"]) == "mu" and float(z["tau"]) == 0.5
    assert z["history"].shape[1] == 4 and z["history"].shape[0] == len(res.history)
    m = load_mask(str(path))
    assert m["meta"]["provenance"]["dictionary"] == "x.npz" and m["meta"]["patch"] == [3, 3, 3, 3]
    d = get_design("optimised", mask_tile=z["tile"])
    assert np.allclose(d.mask_tile(0), z["tile"])
    with pytest.raises(LfsimError, match="no such mask"):
        load_mask(str(tmp_path / "none.npz"))


def test_optimise_codes_needs_a_restart(D_small):
    with pytest.raises(LfsimError, match="restarts"):
        optimise_codes(mask_model(PS, tile=3, tau=0.5), D_small, restarts=0)


def test_projection_with_an_upper_bound_fixes_the_transmission(rng):
    for _ in range(200):
        n = int(rng.integers(2, 50))
        tau = float(rng.uniform(0.05, 0.95))
        tmax = float(rng.uniform(tau, 1.0)) if rng.random() < 0.5 else tau
        y = project_box_mean(rng.normal(rng.uniform(-1, 2), 1.0, n), tau, tmax)
        assert y.min() >= 0 and y.max() <= 1 and y.mean() >= tau and y.mean() <= tmax + 1e-12
    with pytest.raises(LfsimError, match="tau_max"):
        project_box_mean(np.zeros(3), 0.5, 0.4)
    # a bright mask is shifted down to exactly the fixed transmission
    y = project_box_mean(np.full(10, 0.9), 0.5, 0.5)
    assert np.allclose(y, 0.5)


def test_binarisation_refuses_an_unreachable_fixed_transmission():
    D = np.random.default_rng(0).standard_normal((81, 20))
    model = mask_model(PS, tile=3, tau=(0.5, 0.5))  # 9 pixels: no binary mean of exactly 0.5
    with pytest.raises(LfsimError, match="no binary tile"):
        optimise_codes(model, D, max_iter=5, binary=True)


def test_search_settings_are_checked_when_made_and_foreign_names_refused(D_small):
    from lfsim.design import SearchSettings

    for bad in ({"restarts": 0}, {"max_iter": -1}, {"swaps": 1.5}, {"rel_tol": float("nan")},
                {"time_limit": 0}, {"zero_columns": "keep"}):
        with pytest.raises(LfsimError, match=next(iter(bad))):
            SearchSettings(**bad)
    with pytest.raises(LfsimError, match="unknown setting.*tol"):
        optimise_codes(mask_model(PS, tile=3, tau=0.5), D_small, tol=1e-3)
    # settings and overrides compose: the override wins, the rest is kept
    st = SearchSettings(restarts=2, max_iter=3)
    assert SearchSettings.of(st, {"max_iter": 4}) == SearchSettings(restarts=2, max_iter=4)
    a = optimise_codes(mask_model(PS, tile=3, tau=0.5), D_small, st)
    b = optimise_codes(mask_model(PS, tile=3, tau=0.5), D_small, restarts=2, max_iter=3)
    assert a.mu == b.mu and len(a.restarts) == 2
