"""Patchwise reconstruction of captures: exactness, shortcuts, Dask, untiled operators, errors."""

import dataclasses

import numpy as np
import pytest

from lfsim.atoms import Dictionary, analytic_dictionary
from lfsim.errors import LfsimError
from lfsim.io import Capture
from lfsim.optics import PixelwiseOperator, get_design
from lfsim.solve import reconstruct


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
        rec, rep = reconstruct(cap, D, solver=solver, sparsity=144, stride=2, flat_tol=0)
        assert np.abs(rec.data - lf).max() < 2e-3, solver
        assert rep["shots"] == 9 and rep["channels"] == 3 and rep["solved"] == rep["patches"]


def test_flat_and_dark_patches_are_closed_form(rng):
    lf = np.zeros((3, 3, 16, 16, 1), np.float32)
    lf[:, :, :, 8:] = 0.7  # left half dark, right half flat, a step between
    cap = capture(lf)
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    rec, rep = reconstruct(cap, D, stride=2)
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
    a, ra = reconstruct(cap, D, **kw)
    b, rb = reconstruct(cap, D, scheduler="threads", **kw)
    c, _ = reconstruct(cap, D, scheduler="sync", **kw)
    assert ra["tiles"] > 1 and rb["scheduler"] == "threads"
    assert np.array_equal(a.data, b.data) and np.array_equal(a.data, c.data)


@pytest.mark.parametrize("processes", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_distributed_scheduler_gives_the_in_process_result(rng, processes):
    distributed = pytest.importorskip("distributed")
    lf = smooth_lf(rng, V=3, H=24, W=24)
    cap = capture(lf)
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    kw = dict(solver="omp", sparsity=6, stride=1, tile_patches=100)
    a, _ = reconstruct(cap, D, **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=processes,
                                  dashboard_address=None) as cluster:
        b, rb = reconstruct(cap, D, scheduler=cluster.scheduler_address, **kw)
    assert rb["scheduler"] == cluster.scheduler_address and rb["tiles"] > 1
    assert np.array_equal(a.data, b.data)


def test_untiled_operator_equals_tiled_result(rng):
    lf = smooth_lf(rng, V=3, H=26, W=26)
    cap = capture(lf)
    op = cap.operator
    cap2 = Capture(cap.images, PixelwiseOperator(op.weights, None, "untiled copy"), {})
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    a, ra = reconstruct(cap, D, sparsity=6, stride=1)
    b, rb = reconstruct(cap2, D, sparsity=6, stride=1)
    assert ra["distinct_patch_matrices"] < rb["distinct_patch_matrices"] == rb["patches"]
    assert np.allclose(a.data, b.data, atol=1e-4)


def test_untiled_design_reconstructs(rng):
    lf = smooth_lf(rng, V=3, H=16, W=16)
    cap = capture(lf, tile=None)
    assert cap.operator.period is None
    rec, rep = reconstruct(cap, analytic_dictionary("dct", (6, 6, 3, 3)), sparsity=6, stride=2)
    # measured RMS error 0.023 (values in [0.1, 0.9])
    assert np.isfinite(rec.data).all() and np.sqrt(np.mean((rec.data - lf) ** 2)) < 0.05


def test_mean_and_median_merges_and_strides(rng):
    lf = smooth_lf(rng, V=3, H=16, W=16)
    cap = capture(lf)
    D = analytic_dictionary("dct", (6, 6, 3, 3))
    for merge in ("mean", "median"):
        for stride in (1, 3, 6):
            rec, rep = reconstruct(cap, D, sparsity=6, stride=stride, merge=merge)
            assert rec.data.shape == lf.shape and np.isfinite(rec.data).all()
            assert np.sqrt(np.mean((rec.data - lf) ** 2)) < 0.05  # measured about 0.02


def test_saturated_and_zero_captures_stay_finite(rng):
    lf = smooth_lf(rng, V=3, H=12, W=12)
    op = get_design("random").build(lf.shape[:4])
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    for img in (np.ones(op.oshape + (1,), np.float32), np.zeros(op.oshape + (1,), np.float32)):
        for solver in ("omp", "ormp", "lasso", "fista"):
            rec, _ = reconstruct(Capture(img, op, {}), D, solver=solver, lam=0.01, sparsity=5, stride=3)
            assert np.isfinite(rec.data).all()


def test_opaque_mask_region(rng):
    """A mask fully opaque over part of the sensor: patches there see nothing."""
    lf = smooth_lf(rng, V=3, H=16, W=16)
    op = capture(lf, tile=None).operator
    w = op.weights.copy()
    w[..., :6, :6] = 0
    op = PixelwiseOperator(w, None, "blocked")
    cap = Capture(op.forward(lf), op, {})
    rec, rep = reconstruct(cap, analytic_dictionary("dct", (4, 4, 3, 3)), sparsity=6, stride=2)
    assert np.isfinite(rec.data).all() and rep["dark"] > 0


def test_bad_input_errors(rng):
    lf = smooth_lf(rng, V=3, H=12, W=12)
    cap = capture(lf)
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    with pytest.raises(LfsimError, match="views"):
        reconstruct(cap, analytic_dictionary("dct", (4, 4, 5, 5)))
    with pytest.raises(LfsimError, match="unknown solver"):
        reconstruct(cap, D, solver="nope")
    with pytest.raises(LfsimError, match="lam"):
        reconstruct(cap, D, solver="lasso")
    with pytest.raises(LfsimError, match="stride"):
        reconstruct(cap, D, stride=0)
    with pytest.raises(LfsimError, match="merge"):
        reconstruct(cap, D, merge="max")
    with pytest.raises(LfsimError, match="larger"):
        reconstruct(cap, Dictionary(np.eye(13 * 13 * 9, 20, dtype=np.float32), (13, 13, 3, 3)))
    cap.images[0, 3, 3, 0] = np.nan  # corrupted after loading
    with pytest.raises(LfsimError, match="NaN"):
        reconstruct(cap, D)
    import dask

    with dask.config.set({"lfsim.scheduler-timeout": 1}), pytest.raises(LfsimError, match="scheduler"):
        reconstruct(capture(lf), D, scheduler="tcp://127.0.0.1:1")


def test_large_tiled_capture_per_key_batches_equal_untiled_path(rng):
    """Enough patches per key (>= 256) switch the tiled path to one GEMM batch per key."""
    lf = smooth_lf(rng, V=3, H=180, W=180)
    cap = capture(lf)
    cap2 = Capture(cap.images, PixelwiseOperator(cap.operator.weights, None, "untiled copy"), {})
    D = analytic_dictionary("dct", (4, 4, 3, 3))
    a, ra = reconstruct(cap, D, sparsity=4, stride=1, merge="mean", tile_patches=10 ** 6)
    b, _ = reconstruct(cap2, D, sparsity=4, stride=1, merge="mean", tile_patches=10 ** 6)
    assert ra["patches"] / ra["distinct_patch_matrices"] >= 256
    assert np.allclose(a.data, b.data, atol=1e-4)
