"""Matplotlib figures for studies: view grids, EPIs, image panels, PSNR plots, histograms and
Pareto fronts.

Every function writes one PNG (Agg backend, no display needed) and returns its path.  Image
inputs are linear radiance (the conventions of :mod:`lfsim.lightfield`); they are
display-encoded (sRGB) here, at the edge, with one common white level per figure so that
panels stay comparable: ``white`` defaults to the 99.5th percentile of the first image.
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from ..errors import LfsimError
from ..output import write_file
from ..colour import linear_to_srgb
from ..lightfield import LightField, centre_views

def _plt():
    """matplotlib's pyplot, drawing off screen: lfsim only writes figure files, so the backend is
    Agg whatever ``$MPLBACKEND`` says (an unknown name there would fail inside matplotlib's import)."""
    os.environ["MPLBACKEND"] = "Agg"
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path) -> str:
    path = str(path)
    try:  # a figure in the caller's own output folder: re-drawn in place, atomically
        write_file(path, lambda tmp: fig.savefig(tmp, dpi=fig.dpi, bbox_inches="tight"), force=True,
                   kind="png" if path.lower().endswith(".png") else None)
    finally:
        _plt().close(fig)
    return path


def white_level(img, q: float = 99.5) -> float:
    """Display white level of a linear image: its ``q``-th percentile (at least 1e-6)."""
    a = np.asarray(img, np.float64)
    a = a[np.isfinite(a)]
    return float(max(np.percentile(a, q), 1e-6)) if a.size else 1.0


def to_display(img, white: float | None = None) -> np.ndarray:
    """Linear (H, W[, C]) -> sRGB-encoded float in [0, 1] after dividing by ``white``."""

    a = np.nan_to_num(np.asarray(img, np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    if a.ndim == 3 and a.shape[-1] == 1:
        a = a[..., 0]
    w = white_level(a) if white is None else float(white)
    return linear_to_srgb(np.clip(a / w, 0, 1))


def image_panels(path, images: Sequence, titles: Sequence[str] | None = None, ncols: int | None = None,
                 white: float | None = None, suptitle: str | None = None, size: float = 2.2,
                 per_image_white: bool = False) -> str:
    """Images side by side (rows of ``ncols``), one white level for all unless ``per_image_white``."""
    plt = _plt()
    images = [np.asarray(im) for im in images]
    if not images:
        raise LfsimError("image_panels: no images")
    n = len(images)
    ncols = ncols or n
    nrows = (n + ncols - 1) // ncols
    w = white if white is not None else white_level(images[0])
    h0, w0 = images[0].shape[:2]
    fig, axes = plt.subplots(nrows, ncols, figsize=(size * ncols, size * nrows * h0 / max(w0, 1) + 0.3 * nrows),
                             dpi=80, squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        ax.axis("off")
        if k >= n:
            continue
        im = images[k]
        ax.imshow(to_display(im, None if per_image_white else w), cmap="gray", vmin=0, vmax=1,
                  interpolation="nearest")
        if titles is not None and k < len(titles):
            ax.set_title(titles[k], fontsize=8)
    if suptitle:
        fig.suptitle(suptitle, fontsize=9)
    return _save(fig, path)


def view_grid(path, lf, title: str | None = None, gap: int = 2, white: float | None = None) -> str:
    """All views of a light field (LightField or (V, U, H, W, C) array) tiled as one image."""

    L = lf if isinstance(lf, LightField) else LightField(np.clip(np.nan_to_num(np.asarray(lf)), 0, None), check=False)
    g = L.view_grid(gap=gap)
    return image_panels(path, [g], [title] if title else None, white=white or white_level(L.data), size=5)


def epis(path, lfs: Sequence, titles: Sequence[str], row: int | None = None, white: float | None = None) -> str:
    """Horizontal EPIs (U x W) through the same pixel row of several light fields, stacked."""
    plt = _plt()
    arrs = [np.asarray(getattr(x, "data", x)) for x in lfs]
    V, U, H, W = arrs[0].shape[:4]
    row = H // 2 if row is None else row
    cv = centre_views(V, U)[0][0]  # the (first) centre view row
    w = white or white_level(arrs[0])
    fig, axes = plt.subplots(len(arrs), 1, figsize=(5, 0.55 * len(arrs) * max(U, 3) / 3 + 0.3), dpi=80, squeeze=False)
    for ax, a, t in zip(axes[:, 0], arrs, titles):
        e = a[cv, :, row]
        e = np.repeat(e, max(1, W // (8 * U)), axis=0)  # stretch the angular axis for legibility
        ax.imshow(to_display(e, w), cmap="gray", vmin=0, vmax=1, aspect="auto", interpolation="nearest")
        ax.set_ylabel(t, fontsize=7, rotation=0, ha="right", va="center")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"EPIs through row {row} (views u across, vertical)", fontsize=8)
    return _save(fig, path)


def line_plot(path, series: dict, xlabel: str, ylabel: str, title: str | None = None, logx: bool = False,
              logy: bool = False, vlines: Sequence[float] = (), markers: bool = True, legend_loc: str = "best",
              vspan: tuple | None = None, note: str | None = None) -> str:
    """Lines ``{label: (x, y)}``; ``vspan=(x0, x1, label)`` shades a range (e.g. the training range)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 3.4), dpi=90)
    if vspan is not None:
        ax.axvspan(vspan[0], vspan[1], color="0.9", label=vspan[2] if len(vspan) > 2 else None, zorder=0)
    for label, (x, y) in series.items():
        x = np.asarray(x, float)
        y = np.asarray(y, float)
        o = np.argsort(x)
        ax.plot(x[o], y[o], marker="o" if markers else None, ms=3.5, lw=1.4, label=str(label))
    for v in vlines:
        ax.axvline(v, color="0.5", lw=0.8, ls="--")
    if logx:
        ax.set_xscale("log")
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=9)
    if note:
        ax.text(0.01, 0.01, note, transform=ax.transAxes, fontsize=6.5, color="0.3", va="bottom")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc=legend_loc)
    return _save(fig, path)


def histograms(path, data: dict, xlabel: str, title: str | None = None, bins: int = 30, logy: bool = True) -> str:
    """One small histogram panel per entry of ``{label: values}``."""
    plt = _plt()
    n = len(data)
    fig, axes = plt.subplots(1, n, figsize=(2.1 * n, 2.2), dpi=80, squeeze=False)
    for ax, (label, vals) in zip(axes[0], data.items()):
        v = np.asarray(vals, float)
        ax.hist(v, bins=bins, color="C0")
        if logy:
            ax.set_yscale("log")
        ax.set_title(str(label), fontsize=8)
        ax.set_xlabel(xlabel, fontsize=7)
        ax.tick_params(labelsize=6)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def pareto_front(cost, value) -> np.ndarray:
    """Indices of the points not dominated by any other (lower cost and higher value), by cost."""
    c = np.asarray(cost, float)
    v = np.asarray(value, float)
    if c.shape != v.shape:
        raise LfsimError(f"pareto_front: {c.shape} costs vs {v.shape} values")
    order = np.lexsort((-v, c))
    front, best = [], -np.inf
    for i in order:
        if np.isfinite(v[i]) and np.isfinite(c[i]) and v[i] > best:
            front.append(int(i))
            best = v[i]
    return np.asarray(front, int)


def pareto_plot(path, cost, value, groups: Sequence[str], xlabel: str = "wall time (s)",
                ylabel: str = "PSNR (dB)", title: str | None = None, labels: Sequence[str] | None = None) -> str:
    """Scatter coloured by group, Pareto front drawn as a step line; the front's points are
    numbered on the plot and named in a key beside it (long labels never overlap the data)."""
    plt = _plt()
    c = np.asarray(cost, float)
    v = np.asarray(value, float)
    f = pareto_front(c, v)
    keyed = labels is not None and len(f)
    fig, ax = plt.subplots(figsize=(9.5 if keyed else 6, 4.5), dpi=90)
    for g in dict.fromkeys(groups):
        sel = np.array([x == g for x in groups])
        ax.scatter(c[sel], v[sel], s=16, label=str(g))
    if len(f):
        ax.step(c[f], v[f], where="post", color="k", lw=1, label="Pareto front")
        if keyed:
            key = []
            for n, i in enumerate(f, 1):
                ax.annotate(str(n), (c[i], v[i]), fontsize=7, xytext=(4, -9 if n % 2 else 4),
                            textcoords="offset points")
                key.append(f"{n}: {labels[i]}  ({v[i]:.2f}, {c[i]:.3g} s)")
            fig.subplots_adjust(right=0.58)
            fig.text(0.6, 0.88, "Pareto front\n" + "\n".join(key), fontsize=7, va="top", family="monospace")
    ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return _save(fig, path)


def atom_panels(path, D, patch_shape: tuple, n: int = 48, title: str | None = None, order=None) -> str:
    """Central views of ``n`` atoms (columns of ``D`` (n_rows, d), rows ordered ``patch_shape``),
    each on its own symmetric grey scale; ``order`` picks which atoms (default: first n)."""
    plt = _plt()
    D = np.asarray(D, np.float32)
    idx = np.arange(min(n, D.shape[1])) if order is None else np.asarray(order)[:n]
    ps = tuple(int(s) for s in patch_shape)
    cols = int(np.ceil(np.sqrt(len(idx) * 1.5)))
    rows = int(np.ceil(len(idx) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(0.55 * cols, 0.55 * rows + 0.3), dpi=80, squeeze=False)
    for k, ax in enumerate(axes.ravel()):
        ax.axis("off")
        if k >= len(idx):
            continue
        a = D[:, idx[k]].reshape(ps)
        if a.ndim == 4:  # (p, p, V, U): central view
            a = a[:, :, ps[2] // 2, ps[3] // 2]
        elif a.ndim == 2 and ps[0] < ps[1]:
            pass
        m = float(np.abs(a).max()) or 1.0
        ax.imshow(a, cmap="RdBu_r", vmin=-m, vmax=m, interpolation="nearest", aspect="auto")
    if title:
        fig.suptitle(title, fontsize=8)
    return _save(fig, path)
