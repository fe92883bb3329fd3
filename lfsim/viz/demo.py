"""The demo's figure: ground truth, coded image, the default reconstruction and the no-angle
baseline side by side, and epipolar images (EPIs) that show whether the parallax came back."""

from __future__ import annotations

import numpy as np

from ..colour import linear_to_srgb
from ..lightfield import centre_views
from ..output import write_file
from .plots import _plt, white_level


def demo_figure(path: str, gt, coded, recs: dict, scores: dict, default: str, force: bool = False) -> None:
    """``recs`` and ``scores`` hold ``default``, ``atoms`` and ``no-angle`` (V, U, H, W, C)."""
    plt = _plt()

    V, U, H, W = gt.shape[:4]
    c, cu = (v[0] for v in centre_views(V, U))  # the (first) centre view
    white = white_level(gt)
    disp = lambda a: linear_to_srgb(np.clip(a / white, 0, 1))  # noqa: E731
    row = H // 2
    stretch = max(4, int(round(0.12 * W / U)))  # EPI rows tall enough to read

    def epi(a):  # the centre view row's scanline ``row`` through every view column u
        return np.repeat(a[c, :, row], stretch, axis=0)

    def ps(name):
        s = scores[name]
        txt = f"{s['psnr_y_mean_views']:.2f} dB"
        if "angular_psnr_db" in s and name != "no-angle":
            txt += f", angular {s['angular_psnr_db']:+.2f} dB"
        return txt

    fig = plt.figure(figsize=(14, 8.6))
    gs = fig.add_gridspec(3, 4, height_ratios=[3, 1.1, 1.1])
    panels = [(gt[c, cu], "ground truth, centre view (Mitsuba)"),
              (coded / max(float(coded.mean()) / max(float(gt.mean()), 1e-6), 1e-6), "coded sensor image (physical render)"),
              (recs["default"][c, cu], f"{default}: {ps('default')}"),
              (recs["no-angle"][c, cu], f"no-angle baseline: {ps('no-angle')}")]
    for i, (img, title) in enumerate(panels):
        a = fig.add_subplot(gs[0, i])
        a.imshow(disp(img))
        a.set_title(title, fontsize=9)
        a.set_xticks([])
        a.set_yticks([])
    a.axhline(row, color="y", lw=0.6, alpha=0.6)
    epis = [(gt, "EPI, ground truth"), (recs["default"], f"EPI, {default}"), (recs["atoms"], f"EPI, atoms (paper): "
            f"{ps('atoms')}"), (recs["no-angle"], "EPI, no-angle baseline (no parallax by construction)")]
    for i, (lf, title) in enumerate(epis):
        a = fig.add_subplot(gs[1 + i // 2, (i % 2) * 2:(i % 2) * 2 + 2])
        a.imshow(disp(epi(lf)), interpolation="nearest", aspect="auto")
        a.set_title(f"{title}  (row y = {row}, centre view row)", fontsize=8)
        a.set_yticks((np.arange(U) + 0.5) * stretch - 0.5)
        a.set_yticklabels([f"u={u}" for u in range(U)], fontsize=6)
        a.set_xlabel("x (px)", fontsize=7)
        a.tick_params(axis="x", labelsize=6)
    fig.suptitle("lfsim demo: one coded shot of the 'cards' scene, 5x5 views (Y-PSNR, mean of views)", fontsize=11)
    fig.tight_layout()
    try:
        write_file(path, lambda tmp: fig.savefig(tmp, dpi=80), force=force, kind="png")
    finally:
        plt.close(fig)
