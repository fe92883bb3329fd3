"""Patchwise reconstruction of captures: exactness, shortcuts, Dask, untiled operators, errors."""

import dataclasses

import numpy as np
import pytest

from lfsim.atoms import Dictionary, analytic_dictionary
from lfsim.errors import LfsimError
from lfsim.io import Capture
from lfsim.optics import PixelwiseOperator, get_design
from lfsim.solve import reconstruct
from lfsim.solve.reconstruct import Atoms


def smooth_lf(rng, V=3, H=20, W=20, C=1):
    """A light field of two shifted smooth textures (parallax), values in (0, 1)."""
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    out = np.zeros((V, V, H, W, C), np.float32)
    c = (V - 1) / 2
    for ch in range(C):
        f = rng.uniform(0.05, 0.2, 4)
        for v in range(V):
            for u in range(V):
                x = xx + 0.5 * (u - c)
                y = yy + 0.5 * (v - c)
                out[v, u, :, :, ch] = 0.5 + 0.2 * np.sin(f[0] * x + f[1] * y) + 0.2 * np.cos(f[2] * x - f[3] * y)
    return out


def capture(lf, design="random", **over):
    des = get_design(design, **{k: v for k, v in over.items() if v is not None})
    if "tile" in over and over["tile"] is None:
        des = dataclasses.replace(des, tile=None)  # an untiled mask
    op = des.build(lf.shape[:4])
    return Capture(op.forward(lf), op, {"test": True})


def test_full_rank_multishot_recovers_lightfield_exactly(rng):
    """With 9 random shots and 3x3 views each 4x4 patch matrix is square and invertible:
    an orthonormal basis and K = n atoms must give back the light field."""
    lf = smooth_lf(rng, V=3, H=12, W=12, C=3)
    cap = capture(lf, shots=9, tile=5)
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    for solver in ("omp", "ormp"):
        rec, rep = reconstruct(cap, D, method="atoms", solver=solver, sparsity=144, stride=2, flat_tol=0)
        assert np.abs(rec.data - lf).max() < 2e-3, solver
        assert rep["shots"] == 9 and rep["channels"] == 3 and rep["solved"] == rep["patches"]


def test_flat_and_dark_patches_are_closed_form(rng):
    lf = np.zeros((3, 3, 16, 16, 1), np.float32)
    lf[:, :, :, 8:] = 0.7  # left half dark, right half flat, a step between
    cap = capture(lf)
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    rec, rep = reconstruct(cap, D, method="atoms", stride=2)
    assert rep["dark"] > 0 and rep["flat"] > 0 and rep["solved"] > 0
    assert rep["dark"] + rep["flat"] + rep["solved"] == rep["patches"]
    assert np.abs(rec.data[:, :, :, :4] - 0).max() < 1e-6
    assert np.abs(rec.data[:, :, :, 12:] - 0.7).max() < 1e-5


@pytest.mark.parametrize("solver", ["omp", "lasso"])
def test_dask_tiles_give_the_in_process_result(rng, solver):
    lf = smooth_lf(rng, V=3, H=24, W=24)
    cap = capture(lf)
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    kw = dict(solver=solver, sparsity=6, lam=0.01, stride=1, tile_patches=100)
    a, ra = reconstruct(cap, D, method="atoms", **kw)
    b, rb = reconstruct(cap, D, method="atoms", scheduler="threads", **kw)
    c, _ = reconstruct(cap, D, method="atoms", scheduler="sync", **kw)
    assert ra["tiles"] > 1 and rb["scheduler"] == "threads"
    assert np.array_equal(a.data, b.data) and np.array_equal(a.data, c.data)


@pytest.mark.parametrize("processes", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_distributed_scheduler_gives_the_in_process_result(rng, processes):
    distributed = pytest.importorskip("distributed")
    lf = smooth_lf(rng, V=3, H=24, W=24)
    cap = capture(lf)
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    kw = dict(solver="omp", sparsity=6, stride=1, tile_patches=100)
    a, _ = reconstruct(cap, D, method="atoms", **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=processes,
                                  dashboard_address=None) as cluster:
        b, rb = reconstruct(cap, D, method="atoms", scheduler=cluster.scheduler_address, **kw)
    assert rb["scheduler"] == cluster.scheduler_address and rb["tiles"] > 1
    assert np.array_equal(a.data, b.data)


def test_untiled_operator_equals_tiled_result(rng):
    lf = smooth_lf(rng, V=3, H=26, W=26)
    cap = capture(lf)
    op = cap.operator
    cap2 = Capture(cap.images, PixelwiseOperator(op.weights, None, "untiled copy"), {})
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    a, ra = reconstruct(cap, D, method="atoms", sparsity=6, stride=1)
    b, rb = reconstruct(cap2, D, method="atoms", sparsity=6, stride=1)
    assert ra["distinct_patch_matrices"] < rb["distinct_patch_matrices"] == rb["patches"]
    assert np.allclose(a.data, b.data, atol=1e-4)


def test_untiled_design_reconstructs(rng):
    lf = smooth_lf(rng, V=3, H=16, W=16)
    cap = capture(lf, tile=None)
    assert cap.operator.period is None
    rec, rep = reconstruct(cap, analytic_dictionary("dct", (6, 6, 3, 3)), method="atoms", sparsity=6, stride=2)
    # measured RMS error 0.023 (values in [0.1, 0.9])
    assert np.isfinite(rec.data).all() and np.sqrt(np.mean((rec.data - lf) ** 2)) < 0.05


def test_mean_and_median_merges_and_strides(rng):
    lf = smooth_lf(rng, V=3, H=16, W=16)
    cap = capture(lf)
    D = analytic_dictionary("dct", (6, 6, 3, 3))
    for merge in ("mean", "median"):
        for stride in (1, 3, 6):
            rec, rep = reconstruct(cap, D, method="atoms", sparsity=6, stride=stride, merge=merge)
            assert rec.data.shape == lf.shape and np.isfinite(rec.data).all()
            assert np.sqrt(np.mean((rec.data - lf) ** 2)) < 0.05  # measured about 0.02


def test_saturated_and_zero_captures_stay_finite(rng):
    lf = smooth_lf(rng, V=3, H=12, W=12)
    op = get_design("random").build(lf.shape[:4])
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    for img in (np.ones(op.oshape + (1,), np.float32), np.zeros(op.oshape + (1,), np.float32)):
        for solver in ("omp", "ormp", "lasso", "fista"):
            rec, _ = reconstruct(Capture(img, op, {}), D, method="atoms", solver=solver, lam=0.01, sparsity=5, stride=3)
            assert np.isfinite(rec.data).all()


def test_opaque_mask_region(rng):
    """A mask fully opaque over part of the sensor: patches there see nothing."""
    lf = smooth_lf(rng, V=3, H=16, W=16)
    op = capture(lf, tile=None).operator
    w = op.weights.copy()
    w[..., :6, :6] = 0
    op = PixelwiseOperator(w, None, "blocked")
    cap = Capture(op.forward(lf), op, {})
    rec, rep = reconstruct(cap, analytic_dictionary("dct", (4, 4, 3, 3)), method="atoms", sparsity=6, stride=2)
    assert np.isfinite(rec.data).all() and rep["dark"] > 0


def test_bad_input_errors(rng):
    lf = smooth_lf(rng, V=3, H=12, W=12)
    cap = capture(lf)
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    with pytest.raises(LfsimError, match="views"):
        reconstruct(cap, analytic_dictionary("dct", (4, 4, 5, 5)), method="atoms")
    with pytest.raises(LfsimError, match="unknown solver"):
        reconstruct(cap, D, method="atoms", solver="nope")
    with pytest.raises(LfsimError, match="lam"):
        reconstruct(cap, D, method="atoms", solver="lasso")
    with pytest.raises(LfsimError, match="stride"):
        reconstruct(cap, D, method="atoms", stride=0)
    with pytest.raises(LfsimError, match="merge"):
        reconstruct(cap, D, method="atoms", merge="max")
    with pytest.raises(LfsimError, match="larger"):
        reconstruct(cap, Dictionary(np.eye(13 * 13 * 9, 20, dtype=np.float32), (13, 13, 3, 3)), method="atoms")
    cap.images[0, 3, 3, 0] = np.nan  # corrupted after loading
    with pytest.raises(LfsimError, match="NaN"):
        reconstruct(cap, D, method="atoms")
    import dask

    with dask.config.set({"lfsim.scheduler-timeout": 1}), pytest.raises(LfsimError, match="scheduler"):
        reconstruct(capture(lf), D, method="atoms", scheduler="tcp://127.0.0.1:1")


def test_large_tiled_capture_per_key_batches_equal_untiled_path(rng):
    """Enough patches per key (>= 256) switch the tiled path to one GEMM batch per key."""
    lf = smooth_lf(rng, V=3, H=180, W=180)
    cap = capture(lf)
    cap2 = Capture(cap.images, PixelwiseOperator(cap.operator.weights, None, "untiled copy"), {})
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    a, ra = reconstruct(cap, D, method="atoms", sparsity=4, stride=1, merge="mean", tile_patches=10 ** 6)
    b, _ = reconstruct(cap2, D, method="atoms", sparsity=4, stride=1, merge="mean", tile_patches=10 ** 6)
    assert ra["patches"] / ra["distinct_patch_matrices"] >= 256
    assert np.allclose(a.data, b.data, atol=1e-4)


# -- non-square periods, planted truth, scale equivariance ---------------------------------
def planted_lf(rng, D, ny=5, nx=7, K=3):
    """Non-overlapping p x p patches, each exactly K-sparse in ``D`` (the DC atom, kept large
    so radiance stays positive, and K - 1 random atoms)."""
    p, V, U = D.patch_shape[0], D.patch_shape[2], D.patch_shape[3]
    A = D.atoms
    assert np.ptp(A[:, 0]) == 0  # atom 0 is the constant
    lf = np.zeros((V, U, ny * p, nx * p, 1), np.float32)
    for i in range(ny):
        for j in range(nx):
            c = np.zeros(A.shape[1])
            sup = rng.choice(np.arange(1, A.shape[1]), K - 1, replace=False)
            c[sup] = rng.choice([-1, 1], K - 1) * rng.uniform(0.1, 0.2, K - 1)
            c[0] = 6.0
            lf[:, :, i * p:(i + 1) * p, j * p:(j + 1) * p, 0] = (A @ c).reshape(p, p, V, U).transpose(2, 3, 0, 1)
    assert lf.min() > 0
    return lf


@pytest.mark.parametrize("design,over,keys", [("ura", dict(shots=2), 35), ("random", dict(tile=(4, 6), shots=2), 3)])
@pytest.mark.parametrize("solver", ["omp", "ormp"])
def test_planted_sparse_patches_are_recovered_on_non_square_tiles(rng, design, over, keys, solver):
    """5x7 URA and 4x6 random tiles: at stride p every patch is an independent K-sparse
    problem, recovered exactly, with the patch matrices shared by period key."""
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    lf = planted_lf(rng, D)
    cap = capture(lf, design, **over)
    assert cap.operator.period[0] != cap.operator.period[1]
    rec, rep = reconstruct(cap, D, method="atoms", solver=solver, sparsity=3, stride=4, flat_tol=0)
    assert rep["distinct_patch_matrices"] == keys  # positions (4i, 4j) modulo the period
    assert np.abs(rec.data - lf).max() < 1e-5
    assert rep["solve"]["residual_mean"] < 1e-5 * np.linalg.norm(cap.images[0, :4, :4])


@pytest.mark.parametrize("tile", [(4, 6)])
def test_full_rank_multishot_exact_on_a_non_square_tile(rng, tile):
    lf = smooth_lf(rng, V=3, H=12, W=12, C=1)
    cap = capture(lf, shots=9, tile=tile)
    assert cap.operator.period == tile
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    rec, rep = reconstruct(cap, D, method="atoms", solver="omp", sparsity=144, stride=2, flat_tol=0)
    assert np.abs(rec.data - lf).max() < 2e-3
    assert rep["solved"] == rep["patches"]


@pytest.mark.parametrize("design,over", [("random", dict(tile=(5, 7))), ("random", dict(tile=(4, 6)))])
def test_non_square_tiled_operator_equals_untiled_result(rng, design, over):
    """Sharing patch matrices by key (y mod Py, x mod Px) changes nothing: the untiled copy of
    the same weights, every patch matrix built on its own, gives the same light field."""
    lf = smooth_lf(rng, V=3, H=22, W=25)
    cap = capture(lf, design, **over)
    cap2 = Capture(cap.images, PixelwiseOperator(cap.operator.weights, None, "untiled copy"), {})
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    a, ra = reconstruct(cap, D, method="atoms", sparsity=5, stride=1)
    b, _ = reconstruct(cap2, D, method="atoms", sparsity=5, stride=1)
    Py, Px = cap.operator.period
    assert ra["distinct_patch_matrices"] == Py * Px
    assert np.allclose(a.data, b.data, atol=1e-4)


def _near_flat_capture(rng):
    """Half smooth texture, half a flat grey with a relative ripple of 1e-5 (below flat_tol)."""
    lf = smooth_lf(rng, V=3, H=16, W=24)
    lf[:, :, :, 12:] = 0.6 * (1 + 1e-5 * rng.standard_normal(lf[:, :, :, 12:].shape))
    return capture(lf, tile=(4, 6))


@pytest.mark.parametrize("solver", ["omp", "lasso"])
def test_reconstruction_is_scale_equivariant(rng, solver):
    """Patches are normalised before the solve and ``flat_tol``, ``tol`` and ``lam`` are
    relative: scaling the images by a scales the light field by a, keeps every count, and
    the residual statistics come back in measurement units (residual x a; the greedy
    objective, a squared residual, x a^2; the lasso's relative objective unchanged)."""
    cap = _near_flat_capture(rng)
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    kw = dict(solver=solver, sparsity=5, lam=0.01, stride=2, **({"tol": 1e-3} if solver == "omp" else {}))
    rec, rep = reconstruct(cap, D, method="atoms", **kw)
    assert rep["flat"] > 0 and rep["solved"] > 0
    for a in (100.0, 0.01):
        scaled = Capture(cap.images * a, cap.operator, {})
        rec_a, rep_a = reconstruct(scaled, D, method="atoms", **kw)
        for k in ("solved", "flat", "dark"):
            assert rep_a[k] == rep[k], (a, k)
        assert np.allclose(rec_a.data, a * rec.data, rtol=1e-3, atol=1e-5 * a)
        s, s_a = rep["solve"], rep_a["solve"]
        assert s_a["residual_mean"] == pytest.approx(a * s["residual_mean"], rel=1e-3)
        assert s["residual_mean"] > 0
        if solver == "omp":
            assert s_a["objective_mean"] == pytest.approx(a ** 2 * s["objective_mean"], rel=1e-3)
        else:
            assert s_a["objective_mean"] == pytest.approx(s["objective_mean"], rel=1e-3)


def test_residual_statistics_are_the_patch_residuals(rng):
    """With a full dictionary and a relative tol, each solved patch stops at
    ||y - A x|| <= tol ||y||: the mean residual is at most tol times the mean patch norm."""
    cap = _near_flat_capture(rng)
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    tol = 0.05
    rec, rep = reconstruct(cap, D, method="atoms", solver="omp", sparsity=16, tol=tol, stride=2, flat_tol=0)
    from lfsim.atoms.patches import SensorPatches
    Y = SensorPatches(cap.images.shape[:3], 4, 2).forward(cap.images)  # (N, m, C)
    norms = np.linalg.norm(Y[..., 0], axis=1)
    assert rep["solved"] == len(norms)
    assert 0 < rep["solve"]["residual_mean"] <= tol * norms.mean() * (1 + 1e-4)
    assert rep["solve"]["residual_mean"] > 1e-3 * tol * norms.mean()  # not divided by the norms


@pytest.mark.filterwarnings("error")
def test_blocked_pixels_with_noise_give_no_numerical_warnings(rng):
    """A patch behind an opaque mask region with (noise) signal: no division by zero."""
    lf = smooth_lf(rng, V=3, H=16, W=16)
    op = get_design("random", tile=(4, 6)).build(lf.shape[:4])
    w = op.weights.copy()
    w[..., :8, :8] = 0
    op = PixelwiseOperator(w, None, "blocked")
    img = op.forward(lf) + np.abs(rng.normal(0, 1e-3, op.oshape + (1,))).astype(np.float32)
    rec, rep = reconstruct(Capture(img, op, {}), analytic_dictionary("dct", (4, 4, 3, 3)), method="atoms", sparsity=4, stride=4)
    assert np.isfinite(rec.data).all() and rep["dark"] == 0


def test_progress_reports_plausible_tile_times(rng, capsys):
    import re
    import time

    lf = smooth_lf(rng, V=3, H=16, W=16)
    cap = capture(lf, tile=(4, 6))
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    t0 = time.perf_counter()
    rec, rep = reconstruct(cap, D, method="atoms", sparsity=4, stride=1, tile_patches=10 ** 6, progress=True)
    wall = time.perf_counter() - t0
    times = [float(t) for t in re.findall(r"in ([0-9.]+) s", capsys.readouterr().out)]
    assert times and all(0 <= t <= wall for t in times)
    assert 0 <= rep["time_solve_s"] <= wall and 0 <= rep["time_total_s"] <= wall


def test_one_atom_per_patch_is_a_valid_sparsity(rng):
    """sparsity=1 (the smallest) is accepted and picks the constant atom for a flat grey."""
    lf = np.full((3, 3, 12, 12, 1), 0.4, np.float32)
    cap = capture(lf, tile=(4, 6))
    rec, rep = reconstruct(cap, analytic_dictionary("dct", (4, 4, 3, 3)), method="atoms", sparsity=1, stride=2, flat_tol=0)
    assert rep["solved"] == rep["patches"] and np.abs(rec.data - 0.4).max() < 1e-5


def test_zero_flat_tol_still_takes_exactly_flat_patches():
    """``flat_tol=0`` keeps the closed form for patches that are exactly flat: a lenslet
    capture (weight one per ray) of a constant light field is ``y = c * Phi 1`` exactly."""
    lf = np.full((3, 3, 12, 12, 1), 0.5, np.float32)
    cap = capture(lf, "lenslet")
    rec, rep = reconstruct(cap, analytic_dictionary("dct", (4, 4, 3, 3)), method="atoms", sparsity=3, stride=2, flat_tol=0)
    assert rep["flat"] == rep["patches"] and np.array_equal(rec.data, lf)


@pytest.mark.parametrize("design,over", [("pinhole", {}), ("random", dict(transmission=0.05, tile=(4, 6)))])
def test_flat_value_does_not_depend_on_the_transmission(rng, design, over):
    """The closed-form flat value c = <Phi 1, y> / |Phi 1|^2 recovers a grey light field
    also through a mask that passes little light (|Phi 1| << 1)."""
    lf = np.full((3, 3, 12, 12, 1), 0.5, np.float32)
    cap = capture(lf, design, **over)
    assert np.linalg.norm(cap.operator.weights.sum(axis=(1, 2))[0, :4, :4]) < 1  # |Phi 1| of a patch
    rec, rep = reconstruct(cap, analytic_dictionary("dct", (4, 4, 3, 3)), method="atoms", sparsity=3, stride=2)
    assert rep["flat"] == rep["patches"]
    assert np.abs(rec.data - 0.5).max() < 1e-4


def test_settings_are_described_by_what_the_solver_takes():
    from lfsim.solve.reconstruct import describe_settings

    assert "omp K = 8" in describe_settings("atoms", 2, "omp", 8, "median", None)
    assert "lasso lam = 0.02" in describe_settings("atoms", 2, "lasso", 8, "median", 0.02)
    assert describe_settings("sheared-capture", 2) == "method sheared-capture (stride 2)"


def test_linear_methods_refuse_a_dictionary_of_other_views_and_report_without_maps():
    from lfsim.atoms.bases import dct4
    from lfsim.atoms.dictionary import Dictionary
    from lfsim.capture import simulate_capture
    from lfsim.lightfield import LightField
    from lfsim.optics import get_design
    from lfsim.sensor import SensorModel
    from lfsim.solve import reconstruct

    rng = np.random.default_rng(3)
    lf = LightField(rng.uniform(0.2, 0.8, (5, 5, 24, 24, 1)).astype(np.float32))
    cap = simulate_capture(lf, get_design("random"), SensorModel(), 0)
    D3 = Dictionary(dct4((3, 3, 3, 3)), (3, 3, 3, 3), {"kind": "dct"})
    with pytest.raises(LfsimError, match="dictionary has 3x3 views, the capture 5x5"):
        reconstruct(cap, D3, method="lmmse")
    _, rep = reconstruct(cap, None, method="sheared-capture", stride=4)
    assert "noise_sigma" in rep and "disparity" not in rep and "positions" not in rep


@pytest.mark.parametrize("solver", ["lasso", "fista"])
def test_a_residual_stop_is_refused_for_solvers_without_one(solver):
    with pytest.raises(LfsimError, match="does not apply to solver"):
        Atoms(dictionary=analytic_dictionary("dct", (4, 4, 3, 3)), solver=solver, lam=0.01, tol=1e-3)
