"""The dictionary file: atoms (n, d) + patch shape + provenance, as ``.npz`` + JSON header.

On disk: ``atoms`` (float32, n x d, one atom per column, rows ordered (py, px, v, u)) and
``header`` (a JSON string: patch shape, overcompleteness, training sources, learner
settings, representation error).  The write goes to a temporary file renamed into place.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field

import numpy as np

from ..errors import LfsimError, check_array
from ..data import regular_file
from ..output import write_npz

FORMAT = "lfsim-dictionary/1"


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
    """

    atoms: np.ndarray
    patch_shape: tuple
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        ps = tuple(int(s) for s in self.patch_shape)
        if len(ps) != 4 or ps[0] != ps[1] or min(ps) < 1:
            raise LfsimError(f"dictionary: patch shape must be (p, p, V, U), got {self.patch_shape}")
        A = check_array(self.atoms, "dictionary atoms", 2)
        if A.shape[0] != int(np.prod(ps)):
            raise LfsimError(f"dictionary: atoms have {A.shape[0]} rows, patch shape {ps} needs {int(np.prod(ps))}")
        if A.shape[1] < 1:
            raise LfsimError("dictionary: no atoms")
        self.atoms = np.ascontiguousarray(A)
        self.patch_shape = ps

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
        return {"format": FORMAT, "patch_shape": list(self.patch_shape), "atoms": self.d,
                "overcompleteness": self.overcompleteness, **self.meta}

    def save(self, path: str, force: bool = False, inputs=()) -> str:
        """Write the dictionary (npz) under the output rule: an existing file only with ``force``."""
        path = os.path.abspath(path)
        if not path.endswith(".npz"):
            raise LfsimError(f"{path}: a dictionary file must end in .npz")
        header = np.array(json.dumps(self.header()))
        return write_npz(path, {"atoms": self.atoms, "header": header}, compressed=False, force=force, inputs=inputs)

    @classmethod
    def load(cls, path: str) -> "Dictionary":
        if not os.path.exists(path):
            raise LfsimError(f"{path}: no such dictionary file")
        regular_file(path)
        try:
            z = np.load(path, allow_pickle=False)
            atoms, header = z["atoms"], json.loads(str(z["header"]))
        except Exception as e:
            raise LfsimError(f"{path}: not a dictionary file ({type(e).__name__}: {e})") from None
        if header.get("format") != FORMAT:
            raise LfsimError(f"{path}: unknown dictionary format {header.get('format')!r}")
        meta = {k: v for k, v in header.items() if k not in ("format", "patch_shape", "atoms", "overcompleteness")}
        return cls(atoms, tuple(header["patch_shape"]), meta)

    def __repr__(self) -> str:
        return (f"Dictionary({self.meta.get('kind', '?')}, patch {self.patch_shape}, {self.d} atoms, "
                f"{self.overcompleteness:.2g}x)")
