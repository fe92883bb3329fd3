"""The task-driven objective: exact training-set ridge error, its gradient, its optimisation."""

import numpy as np
import pytest

from lfsim.design import aperture_model, codes_mu, dual_layer_model, mask_model
from lfsim.design.task import RidgeTaskObjective, optimise_task, ridge_reconstruct
from lfsim.errors import LfsimError

PS = (3, 3, 3, 3)


@pytest.fixture(scope="module")
def X():
    rng = np.random.default_rng(2)
    return np.abs(rng.standard_normal((400, 81)) @ rng.standard_normal((81, 81))) * 0.05


MODELS = {
    "mask": lambda: mask_model(PS, tile=4, tau=0.5),
    "mask-2shots": lambda: mask_model(PS, tile=3, tau=0.5, shots=2),
    "dual-layer-2shots": lambda: dual_layer_model(PS, tile=3, tau=0.5, shots=2),
    "coded-aperture": lambda: aperture_model(PS, tau=0.5),
}


@pytest.mark.parametrize("name", sorted(MODELS))
def test_task_gradient_matches_central_differences(name, X, rng):
    model = MODELS[name]()
    obj = RidgeTaskObjective(model, X, sigma=0.02)
    x = model.random_codes(rng)
    E, g = obj.value_and_grad(x)
    h = 1e-6
    for b in range(len(x)):
        for i in rng.choice(x[b].size, min(6, x[b].size), replace=False):
            xp = [c.copy() for c in x]
            xm = [c.copy() for c in x]
            xp[b].flat[i] += h
            xm[b].flat[i] -= h
            fd = (obj.value(xp) - obj.value(xm)) / (2 * h)
            assert g[b].flat[i] == pytest.approx(fd, rel=2e-5, abs=1e-9 * abs(E))


def test_objective_is_the_exact_training_error_of_the_ridge_estimate(X, rng):
    """E = mean squared error on noiseless training patches + the noise's share, exactly."""
    model = mask_model(PS, tile=4, tau=0.5)
    sigma = 0.03
    obj = RidgeTaskObjective(model, X, sigma=sigma)
    x = model.random_codes(rng)
    op = model.operator(x, model.ref_shape)
    per = obj.per_position(x)
    for k in (0, 5, 11):
        y0, x0 = model.positions[k]
        A = op.patch_matrix(int(y0), int(x0), 3).astype(np.float64)
        Xh = ridge_reconstruct(A, X @ A.T, X, sigma=sigma)
        Sig = X.T @ X / len(X)
        H = Sig @ A.T @ np.linalg.inv(A @ Sig @ A.T + sigma ** 2 * np.eye(A.shape[0]))
        expected = ((X - Xh) ** 2).sum(1).mean() / 81 + sigma ** 2 * (H ** 2).sum() / 81
        assert per[k] == pytest.approx(expected, rel=1e-4)


def test_task_optimisation_lowers_training_error_and_keeps_constraints(X):
    model = mask_model(PS, tile=4, tau=0.5)
    res = optimise_task(model, X, sigma=0.02, restarts=2, max_iter=60)
    assert res.value < res.value_initial
    t = res.tile
    assert t.min() >= 0 and t.max() <= 1 and t.mean() >= 0.5
    obj = RidgeTaskObjective(model, X, sigma=0.02)
    rand = [obj.value(model.random_codes(np.random.default_rng([s, 77]))) for s in range(20)]
    assert res.value < min(rand)
    assert res.objective == "task-mse" and res.summary()["objective"] == "task-mse"
    with pytest.raises(LfsimError, match="not mu"):
        res.mu  # the value is a mean squared error, not a coherence
    assert np.isfinite(codes_mu(model, np.random.default_rng(0).standard_normal((81, 30)), [t]))


def test_task_objective_input_checks(X):
    model = mask_model(PS, tile=3, tau=0.5)
    with pytest.raises(LfsimError, match="entries"):
        RidgeTaskObjective(model, np.ones((10, 80)))
    with pytest.raises(LfsimError, match="all zero"):
        RidgeTaskObjective(model, np.zeros((10, 81)))
    with pytest.raises(LfsimError, match="sigma"):
        RidgeTaskObjective(model, X, sigma=-1)
