"""Patch extraction operators (adjoint = overlap-add) and merges."""

import numpy as np
import pytest

from lfsim.atoms import LightFieldPatches, PatchGrid, SensorPatches, coreset, merge_mean, merge_median
from lfsim.atoms.patches import overlap_add
from lfsim.atoms.coreset import StreamingCoreset
from lfsim.errors import LfsimError
from lfsim.optics import get_design


def dot_rel(a, b):
    return abs(a - b) / max(abs(a), abs(b))


@pytest.mark.parametrize("stride", [1, 2, 3, 5])
def test_lightfield_patches_adjoint(rng, stride):
    E = LightFieldPatches((3, 2, 17, 13), 5, stride)
    x = rng.standard_normal((3, 2, 17, 13, 2)).astype(np.float32)
    y = rng.standard_normal((E.grid.n_patches, E.n, 2)).astype(np.float32)
    a = float(np.vdot(E.forward(x).astype(np.float64), y))
    b = float(np.vdot(x.astype(np.float64), E.adjoint(y)))
    assert dot_rel(a, b) < 1e-5


@pytest.mark.parametrize("stride", [1, 4])
def test_sensor_patches_adjoint(rng, stride):
    E = SensorPatches((2, 15, 12), 4, stride)
    x = rng.standard_normal((2, 15, 12)).astype(np.float32)
    y = rng.standard_normal((E.grid.n_patches, E.m)).astype(np.float32)
    assert dot_rel(float(np.vdot(E.forward(x), y)), float(np.vdot(x, E.adjoint(y)))) < 1e-5


def test_patch_ordering_matches_patch_matrix(rng):
    """A sensor patch equals Phi_p times the light field patch (same orderings)."""
    op = get_design("random", shots=2).build((3, 3, 16, 16))
    lf = rng.random((3, 3, 16, 16)).astype(np.float32)
    img = op.forward(lf)
    p = 5
    Lp = LightFieldPatches((3, 3, 16, 16), p, 3)
    Sp = SensorPatches(img.shape, p, 3)
    lp, sp_ = Lp.forward(lf), Sp.forward(img)
    for i, (y, x) in enumerate(Lp.grid.positions()):
        assert np.allclose(op.patch_matrix(y, x, p) @ lp[i], sp_[i], atol=1e-5)


def test_grid_covers_every_pixel():
    g = PatchGrid(17, 13, 5, 4)
    assert g.ys[-1] == 12 and g.xs[-1] == 8
    assert (g.counts() >= 1).all()
    with pytest.raises(LfsimError, match="larger"):
        PatchGrid(4, 10, 5)
    with pytest.raises(LfsimError, match="stride"):
        PatchGrid(10, 10, 3, 0)


def _estimates(rng, lf, p, stride, noise):
    E = LightFieldPatches(lf.shape, p, stride)
    P = E.forward(lf)
    P = P + noise * rng.standard_normal(P.shape).astype(np.float32)
    nx = E.grid.shape[1]
    return E, P, (lambda i: P[i * nx:(i + 1) * nx])


@pytest.mark.parametrize("stride", [1, 2, 5])
def test_mean_merge_is_normalised_adjoint(rng, stride):
    lf = rng.random((2, 3, 14, 11)).astype(np.float32)
    E, P, dec = _estimates(rng, lf, 5, stride, 0.1)
    ref = E.adjoint(P) / E.adjoint(np.ones_like(P))
    assert np.allclose(merge_mean(dec, E.grid, 2, 3), ref, atol=1e-5)


@pytest.mark.parametrize("band,stride", [(1, 1), (3, 1), (64, 1), (3, 3), (2, 2)])
def test_median_merge_equals_dense_median(rng, band, stride):
    lf = rng.random((2, 2, 13, 10)).astype(np.float32)
    E, P, dec = _estimates(rng, lf, 4, stride, 0.3)  # stride > 1: odd and even counts
    # the definition: stack every estimate of each ray, take the median
    g = E.grid
    stacks = [[[] for _ in range(g.W)] for _ in range(g.H)]
    Pr = P.reshape(g.shape[0], g.shape[1], 4, 4, 2, 2)
    for i, y in enumerate(g.ys):
        for j, x in enumerate(g.xs):
            for dy in range(4):
                for dx in range(4):
                    stacks[y + dy][x + dx].append(Pr[i, j, dy, dx])
    ref = np.array([[np.median(np.stack(s), axis=0) for s in row] for row in stacks]).transpose(2, 3, 0, 1)
    out = merge_median(dec, g, 2, 2, band=band)
    assert np.allclose(out, ref, atol=1e-6)


def test_median_merge_rejects_outliers(rng):
    lf = rng.random((2, 2, 12, 12)).astype(np.float32)
    E, P, dec = _estimates(rng, lf, 4, 1, 0.0)
    P[5] += 100.0  # one wild patch estimate
    assert np.allclose(merge_median(dec, E.grid, 2, 2), lf, atol=1e-6)
    assert not np.allclose(merge_mean(dec, E.grid, 2, 2), lf, atol=1e-2)


def test_coreset_keeps_highest_variance(rng):
    X = rng.standard_normal((500, 20)).astype(np.float32) * rng.random((500, 1)).astype(np.float32)
    C, idx = coreset(X, 50, return_index=True)
    v = X.var(1)
    assert set(idx) == set(np.argsort(-v)[:50])
    assert (np.diff(v[idx]) <= 1e-7).all()
    s = StreamingCoreset(50)
    for i in range(0, 500, 64):
        s.add(X[i:i + 64])
    assert np.array_equal(s.result(), C)
    with pytest.raises(LfsimError):
        coreset(X, 0)


@pytest.mark.parametrize("stride", [1, 3])
def test_overlap_add_of_scattered_windows_is_the_adjoint(rng, stride):
    """overlap_add over any subset of windows, in any order, is the adjoint of their extraction."""
    lfp = LightFieldPatches((3, 2, 17, 15), 4, stride)
    x = rng.standard_normal((3, 2, 17, 15, 2)).astype(np.float32)
    allp = lfp.forward(x)  # (N, n, C)
    pos = lfp.grid.positions()
    sel = rng.permutation(len(pos))[: len(pos) // 2]
    y = rng.standard_normal((sel.size, 2, lfp.n)).astype(np.float32)
    out = np.zeros_like(x)
    overlap_add(out, y, pos[sel, 0], pos[sel, 1])
    lhs = float(np.vdot(out.astype(np.float64), x))
    rhs = float(np.vdot(y.astype(np.float64), allp[sel].transpose(0, 2, 1)))
    assert lhs == pytest.approx(rhs, rel=1e-5)
