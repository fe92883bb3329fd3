"""The dictionary file: atoms (n, d) + patch shape + provenance, as ``.npz`` + JSON header.

On disk: ``atoms`` (float32, n x d, one atom per column, rows ordered (py, px, v, u)),
``header`` (a JSON string: patch shape, overcompleteness, training sources and the pixel
scale(s) and disparity range they were taken at, learner settings, representation error)
and, optionally, ``moments``: a factor ``F`` (n x r) of the training patches' second-moment
matrix, ``Sigma ~ F F^T``, so that the linear-MMSE baseline needs no training data at
evaluation time, and ``sheared_*``: the statistics of the disparity-aware prior
(:class:`~lfsim.atoms.sheared.ShearedPrior`; its scalars under ``sheared_prior`` in the
header).  A file is the whole prior a reconstruction needs.  The write goes to a temporary file renamed into place.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from ..errors import LfsimError, check_array
from ..data import check_npz_sizes, open_npz
from ..output import write_npz
from .sheared import ShearedPrior

FORMAT = "lfsim-dictionary/1"
GENERIC_PRIOR = "generic (exponential correlation, disparity -1..1 px)"


#: the least mean second moment per ray a stored prior may have (radiance is O(1) in lfsim's units)
MIN_MOMENT = 1e-12


def generic_moments(patch_shape, disparity=(-1.0, 1.0), rho: float = 0.85, mean_var: float = 0.1,
                    detail_var: float = 0.01, steps: int = 9) -> np.ndarray:
    """Second moments (n, n) of a generic light field patch prior: a constant term
    (``mean_var``, the patch mean) plus ``detail_var`` times an exponential spatial
    correlation ``rho ** r`` between samples, where ``r`` is the distance after shifting each
    view by ``delta`` pixels per view step, averaged over ``steps`` disparities ``delta`` in
    ``disparity`` (Lambertian scenes at a spread of depths).  Rows ordered (py, px, v, u)."""
    p, _, V, U = (int(s) for s in patch_shape)
    y, x, v, u = (a.ravel().astype(np.float64) for a in np.meshgrid(np.arange(p), np.arange(p), np.arange(V) - (V - 1) / 2,
                                                                   np.arange(U) - (U - 1) / 2, indexing="ij"))
    K = np.zeros((y.size, y.size))
    for d in np.linspace(float(disparity[0]), float(disparity[1]), int(steps)):
        ry = (y[:, None] - y[None]) + d * (v[:, None] - v[None])
        rx = (x[:, None] - x[None]) + d * (u[:, None] - u[None])
        K += rho ** np.hypot(ry, rx)
    return mean_var + detail_var * K / int(steps)


def _check_member_sizes(path: str, header: dict) -> None:
    """Before the arrays are inflated: no member larger than the header's patch shape and atom
    count allow (float64 at most, the second moments' factor at most square, a sheared prior's
    tables at most 64 MiB each)."""
    ps, d = header.get("patch_shape"), header.get("atoms")
    if not (isinstance(ps, list) and len(ps) == 4 and all(isinstance(v, int) and not isinstance(v, bool) and v > 0
                                                          for v in ps) and isinstance(d, int) and d > 0):
        return  # the header's own checks name what is wrong
    n = int(np.prod(ps))
    check_npz_sizes(path, "dictionary", {"atoms": 8 * n * d, "moments": 8 * n * max(n, d), None: 64 << 20},
                    f"for {d} atoms of {'x'.join(map(str, ps))}, as its header says")


def check_fits(patch_shape, sensor=None, what: str = "dictionary", advice: str = "") -> None:
    """Refuse patches of ``patch_shape`` (p, p, V, U) larger than a sensor of ``sensor`` (H, W)
    px, which they could not tile.  A basis's name or a file's header is enough, so this runs
    before any atom is built or read; ``what`` (a file, a basis) begins the message, ``advice``
    ends it."""
    p = int(patch_shape[0])
    if sensor is not None and p > min(int(sensor[0]), int(sensor[1])):
        H, W = int(sensor[0]), int(sensor[1])
        raise LfsimError(f"{what}: patch {p} larger than the {W}x{H} sensor it would tile (patches of at most "
                         f"{min(H, W)} px fit){'; ' + advice if advice else ''}")


@dataclass
class Dictionary:
    """Light field atoms as the columns of ``atoms`` (n, d), ``n = p*p*V*U``.

    Parameters
    ----------
    atoms : ndarray of shape (n, d)
    patch_shape : (p, p, V, U)
    meta : dict
        Provenance: ``kind`` (learned / dct / haar / pca), training sources, learner
        settings, errors.
    moments : ndarray of shape (n, r), optional
        Factor of the training patches' second moments, ``Sigma ~ F F^T``.
    sheared : ShearedPrior, optional
        The disparity-aware prior learned from the same training light fields.
    """

    atoms: np.ndarray
    patch_shape: tuple
    meta: dict = field(default_factory=dict)
    moments: np.ndarray | None = None
    sheared: ShearedPrior | None = None

    def __post_init__(self):
        try:
            ps = tuple(int(s) for s in self.patch_shape)
        except (TypeError, ValueError):
            raise LfsimError(f"dictionary: patch shape must be 4 integers (p, p, V, U), got {self.patch_shape!r}") \
                from None
        if len(ps) != 4 or ps[0] != ps[1] or min(ps) < 1:
            raise LfsimError(f"dictionary: patch shape must be (p, p, V, U), got {self.patch_shape}")
        A = check_array(self.atoms, "dictionary atoms", 2)
        if A.shape[0] != int(np.prod(ps)):
            raise LfsimError(f"dictionary: atoms have {A.shape[0]} rows, patch shape {ps} needs {int(np.prod(ps))}")
        if A.shape[1] < 1:
            raise LfsimError("dictionary: no atoms")
        norms = np.linalg.norm(A.astype(np.float64), axis=0)
        med = float(np.median(norms))
        bad = np.nonzero(~(norms > 1e-8 * med) | (norms > 1e8 * med))[0] if med > 0 else np.arange(A.shape[1])
        if bad.size:
            raise LfsimError(f"dictionary: {bad.size} of {A.shape[1]} atoms are degenerate (zero, or norms more than "
                             f"1e8 from the median {med:.3g}; first: atom {int(bad[0])}, norm {norms[bad[0]]:.3g})")
        # atoms that repeat (up to sign and scale: the same direction) add nothing; a dictionary whose
        # atoms take fewer than a tenth of the directions it could span is degenerate (a learner fed
        # repeated patches may repeat some atoms; this is far beyond that).  One projection on a
        # random direction per atom, O(n d), tells the directions apart
        h = np.abs(np.random.default_rng(0).standard_normal(A.shape[0]) @ A) / norms
        distinct = int(np.unique(np.round(h / max(float(h.max()), 1e-300), 5)).size)  # float32 products agree to ~1e-6
        if distinct < A.shape[1] and distinct < max(2, min(A.shape) // 10):
            raise LfsimError(f"dictionary: only {distinct} of its {A.shape[1]} atoms point in different directions "
                             "(the rest repeat them): degenerate atoms, not a learned dictionary")
        self.atoms = np.ascontiguousarray(A)
        self.patch_shape = ps
        if self.moments is not None:
            F = check_array(self.moments, "dictionary moments", 2)
            if F.shape[0] != A.shape[0] or F.shape[1] < 1:
                raise LfsimError(f"dictionary: moments factor has shape {F.shape}, expected ({A.shape[0]}, r)")
            power = float(np.square(F, dtype=np.float64).sum()) / F.shape[0]  # mean diagonal of F F^T
            if not power > MIN_MOMENT:
                raise LfsimError(f"dictionary: the stored second moments are degenerate (mean {power:.3g} per ray; "
                                 f"a prior of radiance needs more than {MIN_MOMENT:g})")
            self.moments = np.ascontiguousarray(F, np.float32)

    @property
    def moments_source(self) -> str:
        """Where :meth:`second_moments` comes from, in words (no computation)."""
        return "training patches" if self.moments is not None else GENERIC_PRIOR

    def second_moments(self) -> tuple[np.ndarray, str]:
        """The patch prior ``Sigma`` (n, n) of the linear-MMSE baseline and where it came from:
        the stored training moments, else the generic parallax prior of
        :func:`generic_moments` (the dictionary's atoms themselves make a poor prior: their
        unit norms give the patch mean no more weight than any detail)."""
        if self.moments is not None:
            F = self.moments.astype(np.float64)
            return F @ F.T, self.moments_source
        return generic_moments(self.patch_shape), self.moments_source

    @property
    def n(self) -> int:
        return self.atoms.shape[0]

    @property
    def d(self) -> int:
        return self.atoms.shape[1]

    @property
    def p(self) -> int:
        return self.patch_shape[0]

    @property
    def views(self) -> tuple[int, int]:
        return self.patch_shape[2], self.patch_shape[3]

    @property
    def overcompleteness(self) -> float:
        return self.d / self.n

    def header(self) -> dict:
        h = {"format": FORMAT, "patch_shape": list(self.patch_shape), "atoms": self.d,
             "overcompleteness": self.overcompleteness, **self.meta}
        if self.sheared is not None:
            h["sheared_prior"] = self.sheared.header()
        return h

    def save(self, path: str, force: bool = False, inputs=()) -> str:
        """Write the dictionary (npz) under the output rule: an existing file only with ``force``."""
        path = os.path.abspath(path)
        if not path.endswith(".npz"):
            raise LfsimError(f"{path}: a dictionary file must end in .npz")
        header = np.array(json.dumps(self.header()))
        arrays = {"atoms": self.atoms, "header": header}
        if self.moments is not None:
            arrays["moments"] = self.moments
        if self.sheared is not None:
            arrays.update(self.sheared.to_arrays())
        return write_npz(path, arrays, compressed=False, force=force, inputs=inputs)

    @classmethod
    def load(cls, path: str, sensor=None) -> "Dictionary":
        """Read a dictionary file; with ``sensor`` (H, W), one whose header's patches are larger
        than that sensor is refused before its arrays are read (:func:`check_fits`)."""
        if not os.path.exists(path):
            raise LfsimError(f"{path}: no such dictionary file")
        z = open_npz(path, "dictionary")
        try:
            header = json.loads(str(z["header"]))  # a few KiB: the archive's sizes were checked on opening
            if not isinstance(header, dict):
                raise LfsimError(f"the header is a JSON {type(header).__name__}, not an object")
            ps = header.get("patch_shape")
            if isinstance(ps, list) and len(ps) == 4 and all(isinstance(v, int) and not isinstance(v, bool)
                                                             for v in ps):
                check_fits(ps, sensor, path, "learn one of smaller patches (lfsim learn --patch)")
            _check_member_sizes(path, header)
            atoms = z["atoms"]
            moments = z["moments"] if "moments" in z.files else None
            for what, arr in (("atoms", atoms), ("moments", moments)):
                if arr is not None and arr.dtype.kind != "f":
                    raise LfsimError(f"its {what} are {arr.dtype} values; a dictionary's are floating point "
                                     "(lfsim writes float32)")
            sheared = ShearedPrior.from_arrays(z, header["sheared_prior"]) if "sheared_prior" in header else None
        except LfsimError as e:
            raise LfsimError(str(e) if str(e).startswith(f"{path}: ") else f"{path}: {e}") from None
        except Exception as e:
            raise LfsimError(f"{path}: not a dictionary file ({type(e).__name__}: {e})") from None
        if header.get("format") != FORMAT:
            raise LfsimError(f"{path}: unknown dictionary format {header.get('format')!r}")
        ps = header.get("patch_shape")
        if not (isinstance(ps, list) and len(ps) == 4 and all(isinstance(v, int) and not isinstance(v, bool)
                                                              and 0 < v <= 1024 for v in ps)):
            raise LfsimError(f"{path}: the header's patch_shape must be four positive integers (p, p, V, U), got {ps!r}")
        meta = {k: v for k, v in header.items()
                if k not in ("format", "patch_shape", "atoms", "overcompleteness", "sheared_prior")}
        D = cls(atoms, tuple(ps), meta, moments, sheared)  # the arrays' own checks first
        if "atoms" in header and header["atoms"] != D.d:
            raise LfsimError(f"{path}: the header says {header['atoms']!r} atoms, the file holds {D.d} "
                             "(a damaged or edited file)")
        return D

    def __repr__(self) -> str:
        return (f"Dictionary({self.meta.get('kind', '?')}, patch {self.patch_shape}, {self.d} atoms, "
                f"{self.overcompleteness:.2g}x)")
