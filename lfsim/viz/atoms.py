"""Atoms as 4D mosaics (paper Fig. 4): each atom is a V x U grid of its p x p views."""

from __future__ import annotations

import numpy as np

from ..atoms.dictionary import Dictionary
from ..output import write_file
from .plots import _plt


def atom_mosaic(dictionary: Dictionary, n: int = 36, order: str = "variance", gap: int = 4,
                view_gap: int = 1) -> np.ndarray:
    """Image (rows, cols) of ``n`` atoms, each a V x U mosaic of its p x p views (``view_gap``
    mid-grey pixels between views, ``gap`` white pixels between atoms), scaled to [0, 1] per
    atom.  ``order='variance'`` shows the atoms with the most structure first (DC-like atoms
    last); ``'index'`` keeps the dictionary order."""
    p, _, V, U = dictionary.patch_shape
    A = dictionary.atoms
    n = int(min(n, A.shape[1]))
    sel = np.argsort(-A.var(axis=0))[:n] if order == "variance" else np.arange(n)
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    ah, aw = V * p + (V - 1) * view_gap, U * p + (U - 1) * view_gap
    th, tw = ah + gap, aw + gap
    out = np.ones((rows * th + gap, cols * tw + gap), np.float32)
    for k, j in enumerate(sel):
        a = A[:, j].reshape(p, p, V, U)
        lo, hi = a.min(), a.max()
        a = (a - lo) / (hi - lo) if hi > lo else np.full_like(a, 0.5)
        tile = np.full((ah, aw), 0.5, np.float32)
        for v in range(V):
            for u in range(U):
                y, x = v * (p + view_gap), u * (p + view_gap)
                tile[y:y + p, x:x + p] = a[:, :, v, u]
        r, c = divmod(k, cols)
        out[gap + r * th: gap + r * th + ah, gap + c * tw: gap + c * tw + aw] = tile
    return out


def plot_atoms(dictionary: Dictionary, path: str, n: int = 36, title: str | None = None, force: bool = False) -> str:
    """Write the atom mosaic to ``path`` (PNG) with matplotlib; returns the path."""
    plt = _plt()

    img = atom_mosaic(dictionary, n)
    fig, ax = plt.subplots(figsize=(8, 8 * img.shape[0] / img.shape[1] + 0.4))
    ax.imshow(img, cmap="gray", interpolation="nearest", vmin=0, vmax=1)
    ax.set_axis_off()
    p, _, V, U = dictionary.patch_shape
    ax.set_title(title or f"{min(n, dictionary.d)} of {dictionary.d} atoms ({dictionary.meta.get('kind', '?')}), "
                 f"most structured first\neach tile: one atom, its {V}x{U} views (rows v, columns u) "
                 f"of {p}x{p} px; a shift from view to view is parallax", fontsize=10)
    fig.tight_layout()
    try:
        write_file(path, lambda tmp: fig.savefig(tmp, dpi=150), force=force, kind="png")
    finally:
        plt.close(fig)
    return path
