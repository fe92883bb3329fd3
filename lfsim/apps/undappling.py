"""A conventional photo from a mask-coded image ("undappling", Marwah et al. 2013, Sec. 7.1).

Step 1 - divide the mask out.  The known projection of the mask code onto the sensor is
``P_i = sum_j phi_ij`` (the sum over all views of the weights of sensor pixel ``i``; for an
open camera ``P_i = 1`` and the image is the mean of the views, the conventional photo).
In focus, ``i_i * c_i`` with ``c_i = 1 / P_i`` is the conventional photo; out of focus the views
disagree and a residual "dappling" pattern remains.  Pixels whose ``P_i`` falls below
``rel_floor`` times the mean projection carry (almost) no light: dividing there would
amplify noise without bound, so ``c_i = 0`` marks them as missing and step 2 fills them in.

Step 2 - a coupled 2D dictionary (Yang et al. 2010, 2012).  From training light fields,
pairs of 2D patches are made: the divided coded image ``(Phi l) * c`` ("dappled", its
patch mean removed) and the correction that turns it into the conventional photo
``mean_j l_j - (Phi l) * c`` ("undappled" half; the residual form, as Yang et al. predict
only the missing detail, so in-focus patches that need no correction map to ~0).  They
are stacked and a joint dictionary ``[D_dap; D_undap]`` is learned with a shared sparse
code.  A new image is undappled patch by patch: ``alpha`` = sparse code of the dappled
patch over ``D_dap`` (paper Eq. 9), estimate = dappled patch ``+ D_undap alpha``;
overlapping patches are averaged.
"""

from __future__ import annotations

import numpy as np

from ..atoms.patches import LightFieldPatches
from ..errors import LfsimError, check_array
from ..atoms import DictionaryLearner
from ..solve.baselines import REL_FLOOR, mask_projection  # noqa: F401  (re-exported)
from ..sparse.coders import sparse_code

def safe_inverse(proj, rel_floor: float = REL_FLOOR) -> tuple[np.ndarray, np.ndarray]:
    """``c = 1 / proj`` where ``proj >= rel_floor * mean(proj)``, else 0; returns (c, valid).

    ``c`` is always finite and ``c * proj`` is 1 on valid pixels and 0 elsewhere.
    """
    P = check_array(proj, "mask projection", nonneg=True)
    if not 0 <= rel_floor < 1:
        raise LfsimError(f"undappling: rel_floor must lie in [0, 1), got {rel_floor}")
    mean = float(P.mean()) if P.size else 0.0
    if mean <= 0:
        raise LfsimError("undappling: the mask blocks every pixel (projection is zero everywhere)")
    floor = max(rel_floor * mean, 1e-12 * mean)
    valid = P >= floor
    c = np.zeros(P.shape, np.float32)
    c[valid] = 1.0 / P[valid]
    return c, valid


def divide_mask(image, op, rel_floor: float = REL_FLOOR) -> np.ndarray:
    """Step 1: the coded image (S, H, W[, C]) or (H, W[, C]) times ``c``; the first shot only."""
    img = np.asarray(image, np.float32)
    if img.ndim == 4:
        img = img[0]
    if img.ndim == 2:
        img = img[..., None]
    c, _ = safe_inverse(mask_projection(op)[0], rel_floor)
    return img * c[..., None]


def _patches2d(img: np.ndarray, p: int, stride: int):
    """(H, W) -> extractor, (N, p p) patches."""
    H, W = img.shape
    ex = LightFieldPatches((1, 1, H, W), p, stride)
    return ex, ex.forward(img[None, None])


def training_pairs(lightfields, design, patch: int, rel_floor: float = REL_FLOOR, max_pairs: int = 20000,
                   rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(dappled, undappled) patch pairs (N, p p) each, from light fields (V, U, H, W[, C]) and a design.

    Every channel is a separate training image.  The dappled half has its patch mean
    removed; the undappled half is the correction ``photo - dappled``.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    dap, und = [], []
    for lf in lightfields:
        a = np.asarray(getattr(lf, "data", lf), np.float32)
        if a.ndim == 4:
            a = a[..., None]
        op = design.build(a.shape[:4])
        coded = op.forward(a)  # (S, H, W, C)
        d = divide_mask(coded, op, rel_floor)
        u = a.mean(axis=(0, 1))
        for ch in range(a.shape[-1]):
            _, Pd = _patches2d(d[..., ch], patch, 1)
            _, Pu = _patches2d(u[..., ch], patch, 1)
            dap.append(Pd - Pd.mean(1, keepdims=True))
            und.append(Pu - Pd)
    Xd = np.concatenate(dap)
    Xu = np.concatenate(und)
    if len(Xd) > max_pairs:
        # keep the most informative pairs (highest variance of the target), as a coreset does
        var = Xu.var(1) + Xd.var(1)
        keep = np.argsort(var)[::-1][: max_pairs // 2]
        rest = np.setdiff1d(np.arange(len(Xd)), keep)
        keep = np.concatenate([keep, rng.choice(rest, max_pairs - len(keep), replace=False)])
        Xd, Xu = Xd[keep], Xu[keep]
    return Xd.astype(np.float32), Xu.astype(np.float32)


class CoupledDictionary:
    """A joint dictionary ``[D_dap; D_undap]`` over 2D patches of size ``patch``.

    Parameters
    ----------
    patch : int
    n_atoms : int
    sparsity : int
        Atoms per patch when coding (training and undappling).
    learner : callable or None
        ``learner(X (N, 2 p p), n_atoms, sparsity, seed) -> D (2 p p, n_atoms)``; by default
        :class:`lfsim.atoms.DictionaryLearner`.
    """

    def __init__(self, patch: int = 8, n_atoms: int = 256, sparsity: int = 6, random_state: int = 0,
                 learner=None):
        self.patch = patch
        self.n_atoms = n_atoms
        self.sparsity = sparsity
        self.random_state = random_state
        self.learner = learner

    def fit(self, Xd: np.ndarray, Xu: np.ndarray) -> "CoupledDictionary":
        Xd = check_array(Xd, "dappled patches", 2)
        Xu = check_array(Xu, "undappled patches", 2)
        n = self.patch * self.patch
        if Xd.shape != Xu.shape or Xd.shape[1] != n:
            raise LfsimError(f"coupled dictionary: pairs must both be (N, {n}), got {Xd.shape} and {Xu.shape}")
        # balance the halves' energy so the joint code fits the (small) correction as well
        # as the dappled patch; the scale is undone on D_undap
        w = float(np.linalg.norm(Xd) / max(np.linalg.norm(Xu), 1e-30))
        Z = np.concatenate([Xd, Xu * w], axis=1)
        learn = self.learner or _default_learner
        D = np.asarray(learn(Z, int(self.n_atoms), int(self.sparsity), int(self.random_state)), np.float32)
        if D.shape != (2 * n, self.n_atoms):
            raise LfsimError(f"coupled dictionary: learner returned {D.shape}, expected {(2 * n, self.n_atoms)}")
        self.balance_ = w
        self.D_dap_ = np.ascontiguousarray(D[:n])
        self.D_undap_ = np.ascontiguousarray(D[n:] / w)
        return self

    def transform_image(self, dappled: np.ndarray, stride: int = 2) -> np.ndarray:
        """Undapple one (H, W) image: code over D_dap, synthesise with D_undap, average overlaps."""

        if not hasattr(self, "D_dap_"):
            raise LfsimError("coupled dictionary: call fit() first")
        img = check_array(dappled, "dappled image", 2)
        ex, P = _patches2d(img, self.patch, stride)
        m = P.mean(1, keepdims=True)
        res = sparse_code(self.D_dap_, (P - m).astype(np.float32), method="omp", sparsity=int(self.sparsity))
        est = np.asarray(res.codes @ self.D_undap_.T, np.float32) + P
        ones = ex.adjoint(np.ones_like(est))
        return (ex.adjoint(est) / ones)[0, 0]

    def to_arrays(self) -> dict:
        return {"D_dap": self.D_dap_, "D_undap": self.D_undap_, "patch": self.patch, "sparsity": self.sparsity}

    @classmethod
    def from_arrays(cls, z) -> "CoupledDictionary":
        D_dap = np.asarray(z["D_dap"], np.float32)
        obj = cls(int(z["patch"]), D_dap.shape[1], int(z["sparsity"]))
        obj.D_dap_ = D_dap
        obj.D_undap_ = np.asarray(z["D_undap"], np.float32)
        return obj


def _default_learner(Z, n_atoms, sparsity, seed):
    return DictionaryLearner(n_atoms=n_atoms, sparsity=sparsity, n_iter=8, random_state=seed).fit(Z).atoms_


def undapple(image, op, coupled: CoupledDictionary | None = None, rel_floor: float = REL_FLOOR,
             stride: int = 2) -> np.ndarray:
    """Conventional photo (H, W, C) from a coded image: step 1, then step 2 when ``coupled`` is given."""
    d = divide_mask(image, op, rel_floor)
    if coupled is None:
        return d
    return np.stack([coupled.transform_image(d[..., c], stride) for c in range(d.shape[-1])], -1)
