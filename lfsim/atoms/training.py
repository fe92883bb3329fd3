"""Training patches from light fields, and the cached demo dictionary.

Patches are drawn at random positions (and colour channels: each channel is one
monochrome training light field), then reduced to a coreset of the highest-variance
patches.  Values are linear radiance, as everywhere in lfsim.
"""

from __future__ import annotations

import os
import time

import numpy as np

from ..data import cache_dir  # noqa: F401
from ..errors import LfsimError, check_memory, require
from ..io import load_lightfield  # noqa: F401  (re-exported for the studies)
from ..metrics import luma
from ..data import shared_lightfield
from .bases import ANALYTIC, dct4, haar4, pca_basis
from .coreset import StreamingCoreset, coreset
from .dictionary import Dictionary, check_fits
from .learn import DictionaryLearner
from .sheared import train_sheared_prior


def random_patches(data: np.ndarray, p: int, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` random 4D patches (count, p*p*V*U) of a light field (V, U, H, W, C).

    Each patch comes from one random position and one random colour channel.
    """
    a = np.asarray(data, np.float32)
    if a.ndim == 4:
        a = a[..., None]
    V, U, H, W, C = a.shape
    if p > min(H, W):
        raise LfsimError(f"training: patch {p} larger than the {W}x{H} light field")
    ys = rng.integers(0, H - p + 1, count)
    xs = rng.integers(0, W - p + 1, count)
    cs = rng.integers(0, C, count)
    ar = np.arange(p)
    t = a[:, :, ys[:, None, None] + ar[None, :, None], xs[:, None, None] + ar[None, None, :], cs[:, None, None]]
    # adjacent advanced indices stay in place: t is (V, U, count, p, p)
    return np.ascontiguousarray(t.transpose(2, 3, 4, 0, 1)).reshape(count, -1)


def patch_positions(lightfields, p: int) -> int:
    """How many distinct ``p x p`` patches (positions times colour channels) the light fields hold."""
    n = 0
    for lf in lightfields:
        shape = np.shape(getattr(lf, "data", lf))
        H, W, C = shape[2], shape[3], (shape[4] if len(shape) == 5 else 1)
        n += max(H - p + 1, 0) * max(W - p + 1, 0) * C
    return n


def all_patches(lightfields, p: int) -> np.ndarray:
    """Every 4D patch (N, p*p*V*U) of the light fields: each position and colour channel once,
    in the row layout of :func:`random_patches`."""
    out = []
    for lf in lightfields:
        a = np.asarray(getattr(lf, "data", lf), np.float32)
        if a.ndim == 4:
            a = a[..., None]
        w = np.lib.stride_tricks.sliding_window_view(a, (p, p), axis=(2, 3))  # (V, U, H', W', C, p, p)
        out.append(np.ascontiguousarray(w.transpose(2, 3, 4, 5, 6, 0, 1)).reshape(-1, p * p * a.shape[0] * a.shape[1]))
    return np.concatenate(out)


def moments_factor(X: np.ndarray, energy: float = 0.9999, max_rank: int = 512) -> np.ndarray:
    """A factor ``F`` (n, r) of the second moments ``X^T X / N`` of patches ``X`` (N, n):
    the leading eigenvectors scaled by the square roots of their eigenvalues, enough of them
    to hold ``energy`` of the trace (at most ``max_rank``)."""
    X = np.asarray(X, np.float64)
    if X.ndim != 2 or X.shape[0] < 1:
        raise LfsimError(f"moments: expected patches (N, n), got shape {X.shape}")
    S = X.T @ X / X.shape[0]
    w, U = np.linalg.eigh(S)
    w, U = np.clip(w[::-1], 0, None), U[:, ::-1]
    c = np.cumsum(w) / max(w.sum(), 1e-30)
    r = int(min(max_rank, max(1, np.searchsorted(c, energy) + 1), len(w)))
    return (U[:, :r] * np.sqrt(w[:r])).astype(np.float32)


def patch_moments(lightfields, p: int, count: int = 50_000, seed: int = 0, **kw) -> np.ndarray:
    """:func:`moments_factor` of ``count`` random (not coreset) patches of ``lightfields``."""
    rng = np.random.default_rng([int(seed), 7])
    lfs = [getattr(lf, "data", lf) for lf in lightfields]
    per = [count // len(lfs) + (1 if i < count % len(lfs) else 0) for i in range(len(lfs))]
    X = np.concatenate([random_patches(a, p, k, rng) for a, k in zip(lfs, per) if k > 0])
    return moments_factor(X, **kw)


def training_patches(lightfields, p: int, n_random: int, n_coreset: int | None, rng: np.random.Generator):
    """Random patches from several light fields (equal share each), reduced to a coreset."""
    lfs = list(lightfields)
    if not lfs:
        raise LfsimError("training: no light fields given")
    per = [n_random // len(lfs) + (1 if i < n_random % len(lfs) else 0) for i in range(len(lfs))]
    if n_coreset is None or n_coreset >= n_random:
        return np.concatenate([random_patches(getattr(lf, "data", lf), p, k, rng) for lf, k in zip(lfs, per)])

    cs = StreamingCoreset(n_coreset)
    chunk = 20000
    for lf, k in zip(lfs, per):
        for s in range(0, k, chunk):
            cs.add(random_patches(getattr(lf, "data", lf), p, min(chunk, k - s), rng))
    return cs.result()


#: training and held-out sources of the demo dictionary (shared real light fields)
DEMO_TRAIN = ("illum-bikes_4_eslf", "illum-IMG_0288_eslf", "lytro1-img0001")
DEMO_SETTINGS = {"patch": 7, "views": 5, "atoms": 1225, "sparsity": 8, "random": 200_000, "coreset": 16_000,
                 "epochs": 4, "seed": 0}


def _check_settings(lfs, patch, atoms, coreset, n_random, sparsity, epochs) -> int:
    """Every setting against the data and a memory estimate, before the first patch is drawn;
    returns the number of distinct patches the light fields hold (:func:`patch_positions`)."""
    for name, v in (("patch", patch), ("atoms", atoms), ("coreset", coreset), ("random patches", n_random),
                    ("sparsity", sparsity), ("epochs", epochs)):
        require(isinstance(v, (int, np.integer)) and v >= 1, f"training: {name} must be a positive integer, got {v!r}")
    V, U = lfs[0].shape[:2]
    require(V * U >= 2, f"training: a {V}x{U}-view light field has no angular dimension; give at least 2 views")
    require(coreset <= n_random, f"training: the coreset ({coreset}) cannot be larger than the random patches it "
                                 f"is drawn from ({n_random}); raise --random or lower --coreset")
    side = min(min(np.shape(getattr(lf, "data", lf))[2:4]) for lf in lfs)
    require(patch <= side, f"training: {patch} px patches do not fit the smallest training light field ({side} px)")
    n = patch * patch * V * U
    require(sparsity <= min(atoms, n), f"training: sparsity {sparsity} exceeds the atoms ({atoms}) or the "
                                       f"patch dimension ({n}); it must be at most {min(atoms, n)}")
    kept = min(coreset, n_random)
    require(atoms <= kept, f"training: {atoms} atoms from {kept} training patches; an atom needs patches to be "
                           f"learned from (raise --coreset/--random or lower --atoms)")
    positions = patch_positions(lfs, patch)
    check_memory(4.0 * n * (min(kept, positions) + min(n_random, 20000) + 3 * atoms) + 8.0 * atoms * atoms,
                 f"learning {atoms} atoms of {patch}x{patch}x{V}x{U} from {min(kept, positions)} patches")
    require(atoms <= positions, f"training: {atoms} atoms from {positions} training patches (every {patch} px patch "
                                f"the training light fields hold); an atom needs patches to be learned from "
                                f"(lower --atoms, or give more or larger light fields)")
    return positions


def check_texture(lfs, names, purpose: str = "to learn atoms from") -> None:
    """Refuse light fields none of which varies (beyond float32 rounding of its level): there is
    nothing ``purpose`` (training: every epoch would run first; a held-out error: relative to
    nothing)."""
    def textured(a) -> bool:
        a = np.asarray(getattr(a, "data", a), np.float32)
        level = float(np.max(np.abs(a), initial=0.0))
        return level > 0 and float(np.max(a) - np.min(a)) > 1e-6 * level

    flat = [n for lf, n in zip(lfs, names) if not textured(lf)]
    if flat and len(flat) == len(lfs):
        raise LfsimError(f"{'the light field' if len(lfs) == 1 else 'every light field'} ({flat[0]}"
                         f"{' ...' if len(flat) > 1 else ''}) is constant: there is nothing {purpose}")


def training_level(lightfields) -> float:
    """The training light fields' peak radiance rounded to a power of two: :func:`learn_dictionary`
    divides them by it, so that it learns the same dictionary from radiance in any units.

    Everything a dictionary file holds is used relative to the capture it serves: the atoms are
    unit vectors, the linear MMSE scales the second moments to the capture's level
    (:func:`lfsim.solve.lmmse.capture_scale`) and the sheared reconstruction its prior.  Only
    the fits' own constants are absolute (the stored moments must exceed 1e-12 per ray, the
    sheared prior's per-window fits skip windows of variance below 1e-5), so a light field of
    raw counts, or one of values x 1e-6, would otherwise fail (or lose its disparity prior)
    after every epoch had run.  A power of two scales exactly: light fields whose peak is
    already about 1 (in [2^-0.5, 2^0.5)) are learned from as they are, bit for bit."""
    peak = max(float(np.max(np.abs(np.asarray(getattr(lf, "data", lf), np.float32)), initial=0.0))
               for lf in lightfields)
    if not (np.isfinite(peak) and peak > 0):
        return 1.0
    return float(2.0 ** round(np.log2(peak)))


def learn_dictionary(sources, patch: int = 11, views: int = 5, atoms: int = 5000, coreset_size: int = 50_000,
                     random_count: int | None = None, sparsity: int = 8, epochs: int = 10, seed: int = 0,
                     verbose: int = 0, scale: float | None = None, init: str = "dct",
                     sheared: bool = True) -> Dictionary:
    """Learn a :class:`Dictionary` from light field files/folders (or LightField objects):
    the atoms, the training patches' second moments (the linear-MMSE baseline's prior) and,
    with ``sheared``, the disparity-aware prior (:func:`lfsim.atoms.sheared.train_sheared_prior`,
    on the luma of the training light fields, same patch size)."""
    if sheared and not (int(patch) == patch and patch >= 2):  # before any work: the epochs are the slow part
        raise LfsimError(f"training: patch {patch} is too small for the sheared prior the dictionary file carries "
                         f"(it needs at least 2 px); use a larger --patch")
    rng = np.random.default_rng(seed)
    lfs, names = [], []
    for s in sources:
        if isinstance(s, (str, os.PathLike)):
            lfs.append(load_lightfield(str(s), views=views, scale=scale))
            names.append(os.path.abspath(str(s)))
        else:
            lfs.append(s)
            names.append(str(getattr(s, "geometry", None) and s.geometry.source or "array"))
    V, U = lfs[0].shape[:2]
    for lf in lfs:
        if lf.shape[:2] != (V, U):
            raise LfsimError(f"training: light fields have different view grids {lf.shape[:2]} and {(V, U)}")
    check_texture(lfs, names)
    nr = random_count if random_count is not None else 20 * coreset_size
    positions = _check_settings(lfs, patch, atoms, coreset_size, nr, sparsity, epochs)
    level = training_level(lfs)
    if level != 1.0:  # learn on light fields of unit peak (exact: a power of two), see training_level
        lfs = [np.asarray(getattr(lf, "data", lf), np.float32) * np.float32(1.0 / level) for lf in lfs]
    t0 = time.perf_counter()
    if coreset_size >= positions:
        # random draws (with replacement) could only repeat patches: the coreset is every patch, once each
        if verbose:
            print(f"note: the coreset ({coreset_size}) is not smaller than the {positions} patch positions of the "
                  f"training light field(s) ({patch} px patches); training on all {positions} of them "
                  f"(lower --coreset, or give more or larger light fields)", flush=True)
        X = coreset(all_patches(lfs, patch), positions)
        source = f"all {positions} positions"
    else:
        X = training_patches(lfs, patch, nr, coreset_size, rng)
        source = f"coreset of {nr} random"
    if verbose:
        print(f"training set: {len(X)} patches of {patch}x{patch}x{V}x{U} ({source}) "
              f"in {time.perf_counter() - t0:.1f} s", flush=True)

    # start from the 4D DCT (plus training patches beyond n atoms): the sweeps only improve on it
    est = DictionaryLearner(n_atoms=atoms, sparsity=sparsity, n_iter=epochs, random_state=seed,
                            init=dct4((patch, patch, V, U)) if init == "dct" else None, verbose=verbose).fit(X)
    meta = {"kind": "learned", "sources": names,
            "learner": {"algorithm": "approximate K-SVD + batched OMP", "init": init, "sparsity": sparsity, "epochs": epochs,
                        "random_patches": nr if coreset_size < positions else 0, "coreset": len(X), "seed": seed},
            "train_error": est.error_[-1] if est.error_ else None, "learn_time_s": time.perf_counter() - t0,
            "scales": [scale if scale is not None else 1.0], "moments": "random patches", "training_level": level}
    sh = None
    if sheared and min(min(lf.shape[2:4]) for lf in lfs) < 2 * (patch + 1) + 1:
        if verbose:
            print("sheared prior: training light fields too small for it; not learned", flush=True)
    elif sheared:
        t1 = time.perf_counter()
        sh = train_sheared_prior([_luma(lf) for lf in lfs], patch=patch, seed=seed, sources=names)
        if verbose:
            print(f"sheared prior: rho {sh.rho:.4f}, disparity range {sh.meta['disparity_range']} px per view, "
                  f"in {time.perf_counter() - t1:.1f} s", flush=True)
    return Dictionary(est.atoms_, (patch, patch, V, U), meta, patch_moments(lfs, patch, 50_000, seed), sh)


def _luma(lf) -> np.ndarray:
    a = np.asarray(getattr(lf, "data", lf), np.float32)
    return luma(a)[..., None] if a.ndim == 5 else a


def demo_dictionary(verbose: bool = True, refresh: bool = False) -> Dictionary:
    """The demo dictionary (7x7x5x5 atoms learned from the shared real light fields).

    Learned on the first call (about a minute on 2 cores) and cached under
    :func:`cache_dir`; later calls load the cached file.  The HCI scene is not a training
    source, so demos and tests can evaluate on it.
    """

    s = DEMO_SETTINGS
    tag = "demo-v2-dctinit-{patch}x{patch}x{views}x{views}-{atoms}-k{sparsity}-r{random}-c{coreset}-e{epochs}-s{seed}".format(**s)
    path = os.path.join(cache_dir(), "dictionaries", tag + ".npz")
    if os.path.isfile(path) and not refresh:
        return Dictionary.load(path)
    srcs = [str(shared_lightfield(n)) for n in DEMO_TRAIN]
    if verbose:
        print(f"learning the demo dictionary ({s['atoms']} atoms of {s['patch']}x{s['patch']}x{s['views']}x{s['views']}) "
              f"from {', '.join(DEMO_TRAIN)}; cached at {path}", flush=True)
    D = learn_dictionary(srcs, patch=s["patch"], views=s["views"], atoms=s["atoms"], coreset_size=s["coreset"],
                         random_count=s["random"], sparsity=s["sparsity"], epochs=s["epochs"], seed=s["seed"],
                         verbose=int(verbose))
    D.save(path, force=True)  # the cache's own file (refresh re-writes it)
    return D


def basis_memory(name: str, n: int, training: int = 0) -> float:
    """Bytes an analytic basis of ``n``-dimensional patches takes to build, at its peak, with a
    margin over what was measured: ``dct``/``haar``: the float64 Kronecker product and its
    float32 copy (16 n^2), then the dictionary's float64 norms beside the float32 atoms (20 n^2);
    ``pca``: the float64 second moments, their eigenvectors and the signed copy (32 n^2), and
    the ``training`` patches (float32, with their float64 copy)."""
    n = float(n)
    if name == "pca":
        return 36.0 * n * n + 12.0 * training * n
    return 24.0 * n * n


def analytic_dictionary(name: str, patch_shape, training: np.ndarray | None = None, sensor=None) -> Dictionary:
    """``dct``, ``haar`` or ``pca`` (``pca`` needs training patches (N, n), or uses the demo sources).

    Before anything is built: the memory the build takes (:func:`basis_memory`) and, with
    ``sensor`` (H, W), that the patches fit the sensor they will tile (:func:`check_fits`)."""

    ps = tuple(int(s) for s in patch_shape)
    require(len(ps) == 4 and min(ps) >= 1, f"basis {name!r}: patch shape must be 4 positive sides, got {ps}")
    if name not in ANALYTIC:
        raise LfsimError(f"unknown analytic basis {name!r}; known: {', '.join(ANALYTIC)}")
    n = int(np.prod(ps))
    N = 0 if name != "pca" else (PCA_PATCHES if training is None else int(np.shape(training)[0]))
    check_memory(basis_memory(name, n, N), f"the {name} basis of {'x'.join(map(str, ps))} patches ({n} x {n})")
    check_fits(ps, sensor, f"the {name} basis", "give a smaller --patch")
    if name == "dct":
        return Dictionary(dct4(ps), ps, {"kind": "dct"})
    if name == "haar":
        return Dictionary(haar4(ps), ps, {"kind": "haar"})
    if training is None:
        rng = np.random.default_rng(0)
        lfs = [load_lightfield(str(shared_lightfield(n)), views=ps[2]) for n in DEMO_TRAIN]
        training = training_patches(lfs, ps[0], PCA_PATCHES, None, rng)
        src = list(DEMO_TRAIN)
    else:
        src = ["given patches"]
    return Dictionary(pca_basis(training), ps, {"kind": "pca", "sources": src})


#: the demo training patches a ``pca`` basis is computed from when none are given
PCA_PATCHES = 100_000


def resolve_dictionary(spec: str, patch_shape=None, sensor=None) -> Dictionary:
    """A dictionary file, or the name of an analytic basis (needs ``patch_shape``).

    With ``sensor`` (H, W), the sensor the patches will tile: patches larger than it are refused
    before a basis is built, a file's arrays read or the demo dictionary learned
    (:func:`check_fits`)."""

    if spec in ANALYTIC:
        if patch_shape is None:
            raise LfsimError(f"basis {spec!r} needs a patch shape")
        return analytic_dictionary(spec, patch_shape, sensor=sensor)
    if spec == "demo":
        p = DEMO_SETTINGS["patch"]
        check_fits((p, p), sensor, "the demo dictionary", "give a dictionary of smaller patches")
        return demo_dictionary()
    return Dictionary.load(spec, sensor=sensor)
