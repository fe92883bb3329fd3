"""Data the studies and applications share: real light fields, training patches, and
dictionaries learned once and cached under :func:`lfsim.study.cache_dir`.

Held-out evaluation: dictionaries are learned from :data:`TRAIN` (or rendered training
scenes) and scored on :data:`TEST`, a light field none of them contains.

Without the real light fields (:func:`lfsim.data.available`) every study still runs:
:func:`study_lightfield` returns a rendered stand-in of the same size for an absent one
(:data:`lfsim.data.STAND_INS`: the ``cards`` scene for :data:`TEST`, seeded ``training`` scenes
for :data:`TRAIN`), :func:`standard_dictionary` learns from the stand-ins (cached apart), and
the runner says so in the log and the findings (:attr:`lfsim.study.Study.real_data`).
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
from pathlib import Path

import numpy as np

from ..errors import LfsimError
from ..lightfield import LightField
from ..data import STAND_INS, VIEW_SIZES, available, shared_lightfield, stand_in_label
from ..io import import_lightfield
from ..metrics import luma
from ..atoms.dictionary import Dictionary
from ..data import cache_dir
from ..atoms import DictionaryLearner
from ..atoms.training import training_patches
from ..render import camera, disparity, get_scene, render_lightfield

#: real light fields used for learning (three cameras: two Lytro Illum scenes and a Lytro 1)
TRAIN = ("illum-bikes_4_eslf", "illum-IMG_0288_eslf", "lytro1-img0001")
#: held-out real light field (rendered, HCI benchmark), never used for learning
TEST = "hci-antinous"


@functools.lru_cache(maxsize=16)
def _real(name: str, views: int, scale: float) -> LightField:
    return import_lightfield(str(shared_lightfield(name)), views=views, scale=scale)


def real_lightfield(name: str, views: int = 5, scale: float = 0.25, mono: bool = True,
                    size: tuple[int, int] | None = None, normalise: bool = True) -> LightField:
    """A real light field (central ``views x views``, resampled by ``scale``), optionally its
    luma only, centre-cropped to ``size = (H, W)`` and scaled so its 99.5th percentile is 0.9
    (dark captures would otherwise score high PSNR for nothing)."""
    return _as_studied(name, _real(name, int(views), float(scale)), mono, size, normalise)


def _as_studied(name: str, lf: LightField, mono: bool, size, normalise: bool) -> LightField:
    """``lf`` as the studies use it: luma only (``mono``), centre-cropped to ``size = (H, W)``,
    scaled so its 99.5th percentile is 0.9 (``normalise``)."""
    a = lf.data
    if mono and a.shape[-1] == 3:
        a = luma(a)[..., None]
    if size is not None:
        H, W = a.shape[2:4]
        h, w = int(size[0]), int(size[1])
        if h > H or w > W:
            raise LfsimError(f"{name}: cannot crop {w}x{h} from {W}x{H}")
        y0, x0 = (H - h) // 2, (W - w) // 2
        a = a[:, :, y0:y0 + h, x0:x0 + w]
    if normalise:
        a = prepared(a, mono=False)
    return LightField(np.ascontiguousarray(a, np.float32), lf.geometry, check=False)


def prepared(a: np.ndarray, mono: bool = True) -> np.ndarray:
    """A light field (V, U, H, W, C) as every study and benchmark scores it: luma (``mono``, for
    RGB), scaled so its 99.5th percentile is 0.9 and clipped to [0, 1] (dark captures would
    otherwise score high PSNR for nothing); float32."""
    a = to_luma(a) if mono else np.asarray(a, np.float32)
    return np.clip(a * (0.9 / max(float(np.percentile(a, 99.5)), 1e-6)), 0, 1).astype(np.float32)


def missing_real(names=None) -> list[str]:
    """Which of ``names`` (default: :data:`TRAIN` and :data:`TEST`) are absent on this machine."""
    names = list(names) if names is not None else [*TRAIN, TEST]
    return [n for n, ok in available(names).items() if not ok]


_STAND_INS: dict = {}  # rendered stand-ins of this process (the renders themselves are cached on disk)


def study_lightfield(name: str, views: int = 5, scale: float = 0.25, mono: bool = True,
                     size: tuple[int, int] | None = None, normalise: bool = True, spp: int = 32,
                     log=print) -> LightField:
    """:func:`real_lightfield` when ``name`` is present, else its rendered stand-in
    (:data:`lfsim.data.STAND_INS`) with the same views, size (``VIEW_SIZES x scale``, at least
    ``size = (H, W)``), luma and normalisation; renders come from the render cache."""
    if not missing_real([name]):
        return real_lightfield(name, views, scale, mono=mono, size=size, normalise=normalise)
    scene, params = STAND_INS[name]
    W0, H0 = VIEW_SIZES[name]
    W, H = max(1, round(W0 * scale)), max(1, round(H0 * scale))
    if size is not None:
        H, W = max(H, int(size[0])), max(W, int(size[1]))
    key = (name, int(views), W, H, int(spp))
    if key not in _STAND_INS:
        log(f"  {name} absent: {stand_in_label(name)}, {views}x{views} views of {W}x{H} px at {spp} spp")
        _STAND_INS[key] = render_lightfield(scene, views=int(views), size=(W, H), spp=int(spp),
                                            params=dict(params) or None)
    return _as_studied(name, _STAND_INS[key], mono, size, normalise)


def _key(cfg: dict) -> str:
    return hashlib.sha1(json.dumps(cfg, sort_keys=True, default=str).encode()).hexdigest()[:16]


def cached(kind: str, cfg: dict, build, log=print):
    """``build()`` -> :class:`~lfsim.atoms.dictionary.Dictionary`, cached by ``cfg`` under
    ``cache_dir()/dictionaries``.  Returns (dictionary, seconds spent learning, from_cache)."""

    path = Path(cache_dir()) / "dictionaries" / f"{kind}-{_key(cfg)}.npz"
    if path.exists():
        return Dictionary.load(str(path)), 0.0, True
    t0 = time.perf_counter()
    D = build()
    dt = time.perf_counter() - t0
    D.meta = {**D.meta, "config": cfg, "learn_seconds": round(dt, 2)}
    D.save(str(path), force=True)  # the cache's own file (a concurrent run may have written it)
    log(f"  learned {kind} dictionary {D!r} in {dt:.1f} s -> {path}")
    return D, dt, False


def dictionary_from_patches(X: np.ndarray, patch_shape: tuple, atoms: int, sparsity: int, seed: int = 0,
                     epochs: int = 6, sources: list | None = None):
    """Learn ``atoms`` light field atoms from training patches ``X`` (N, n) with
    :class:`lfsim.atoms.DictionaryLearner`; returns a :class:`Dictionary`."""

    est = DictionaryLearner(n_atoms=int(atoms), sparsity=int(sparsity), n_iter=int(epochs),
                            random_state=int(seed)).fit(X)
    return Dictionary(np.asarray(est.atoms_, np.float32), tuple(patch_shape),
                      {"kind": "learned", "sources": sources or [], "training_patches": int(X.shape[0]),
                       "sparsity": int(sparsity), "epochs": int(epochs),
                       "relative_error": [round(e, 5) for e in est.error_]})


def standard_dictionary(patch: int = 5, views: int = 5, atoms: int | None = None, coreset: int = 12000,
                        sparsity: int = 6, seed: int = 0, scale: float = 0.25, epochs: int = 6, lightfields=None,
                        sources: list | None = None, tag: str = "real", log=print):
    """The studies' learned dictionary: ``patch x patch x views x views`` atoms (default 2x
    overcomplete) from the real training light fields (their rendered stand-ins where absent,
    cached apart; or ``lightfields`` with their ``tag``), a coreset of ``coreset`` of 10x as
    many random patches.  Cached."""
    n = patch * patch * views * views
    atoms = int(atoms or 2 * n)
    absent = missing_real(TRAIN) if lightfields is None else []
    if absent:
        sources = sources or [n if n not in absent else stand_in_label(n) for n in TRAIN]
        tag = "stand-ins-" + "-".join(sorted(absent)) if tag == "real" else tag
    cfg = {"patch": patch, "views": views, "atoms": atoms, "coreset": coreset, "sparsity": sparsity,
           "seed": seed, "scale": scale, "epochs": epochs, "tag": tag, "sources": sources or list(TRAIN)}

    def build():
        lfs = lightfields if lightfields is not None else [study_lightfield(s, views, scale, log=log) for s in TRAIN]
        X = training_patches(lfs, patch, 10 * coreset, coreset, np.random.default_rng(seed))
        return dictionary_from_patches(X, (patch, patch, views, views), atoms, sparsity, seed, epochs,
                                sources=sources or list(TRAIN))

    return cached("learned", cfg, build, log)


def to_luma(a: np.ndarray) -> np.ndarray:
    """(V, U, H, W, C) -> (V, U, H, W, 1) luma, float32."""

    a = np.asarray(a, np.float32)
    return np.ascontiguousarray(luma(a)[..., None] if a.shape[-1] == 3 else a, np.float32)


class Lazy:
    """A sequence whose items are made on first use (a cached dictionary then renders nothing)."""

    def __init__(self, make):
        self._make = make
        self._items = None

    def _get(self):
        if self._items is None:
            self._items = list(self._make())
        return self._items

    def __iter__(self):
        return iter(self._get())

    def __len__(self):
        return len(self._get())

    def __getitem__(self, i):
        return self._get()[i]


def rendered_training(size: tuple[int, int], aperture: float, focus: float, depth_range: tuple[float, float],
                      scenes: int = 12, spp: int = 16):
    """``scenes`` renders (luma arrays) of the ``training`` scene through a camera of
    ``size = (W, H)``, ``aperture`` and ``focus``, with planes spanning ``depth_range`` (m);
    a lazy sequence: nothing renders until it is read (renders come from the render cache)."""

    man = camera(get_scene("training"))  # the scene states its parallax at its manifest camera
    par = sorted(float(x) for x in disparity(man, [max(depth_range), min(depth_range)]))

    def make():
        for s in range(scenes):
            lf = render_lightfield("training", views=5, size=tuple(size), spp=spp, focus=focus, aperture=aperture,
                                   params={"seed": s, "parallax": par})
            yield to_luma(lf.data)

    return Lazy(make)


def rendered_dictionary(size: tuple[int, int], aperture: float, focus: float, depth_range: tuple[float, float],
                        scenes: int = 12, spp: int = 16, patch: int = 5, atoms: int | None = None,
                        coreset: int = 12000, epochs: int = 6, log=print):
    """A dictionary learned from :func:`rendered_training` light fields; cached."""
    tag = (f"training-w{size[0]}x{size[1]}-a{aperture:.5f}-f{focus:g}-z{depth_range[0]:g}-{depth_range[1]:g}"
           f"-n{scenes}-spp{spp}")
    return standard_dictionary(patch=patch, views=5, atoms=atoms, coreset=coreset, epochs=epochs,
                               lightfields=rendered_training(size, aperture, focus, depth_range, scenes, spp),
                               sources=[tag], tag=tag, log=log)
