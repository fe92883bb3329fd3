"""The demo's figure: ground truth, coded image, reconstruction, EPIs, the analytic baseline."""

from __future__ import annotations

import numpy as np
from ..colour import linear_to_srgb
from ..output import write_file


def demo_figure(path: str, gt, coded, rec, rec_dct, scores: dict, force: bool = False) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    V = gt.shape[0]
    c = V // 2
    disp = lambda a: linear_to_srgb(np.clip(a / max(float(np.percentile(gt, 99.5)), 1e-6), 0, 1))  # noqa: E731
    fig, ax = plt.subplots(2, 3, figsize=(13, 6.2))
    ax[0, 0].imshow(disp(gt[c, c]))
    ax[0, 0].set_title("ground truth, centre view (Mitsuba)")
    ax[0, 1].imshow(disp(coded / max(coded.mean() / gt.mean(), 1e-6)))
    ax[0, 1].set_title("coded sensor image (physical render)")
    ax[0, 2].imshow(disp(rec[c, c]))
    ax[0, 2].set_title(f"atoms: {scores['atoms']['psnr_y_mean_views']:.1f} dB (Y, mean of views)")
    row = gt.shape[2] // 2
    epi = lambda a: np.repeat(a[c, :, row], 6, axis=0)  # noqa: E731  (U rows, stretched for display)
    ax[1, 0].imshow(disp(epi(gt)), interpolation="nearest")
    ax[1, 0].set_title("EPI (ground truth)")
    ax[1, 1].imshow(disp(epi(rec)), interpolation="nearest")
    ax[1, 1].set_title("EPI (atoms)")
    ax[1, 2].imshow(disp(rec_dct[c, c]))
    ax[1, 2].set_title(f"4D DCT: {scores['dct']['psnr_y_mean_views']:.1f} dB")
    for a in ax.ravel():
        a.set_xticks([])
        a.set_yticks([])
    fig.tight_layout()
    try:
        write_file(path, lambda tmp: fig.savefig(tmp, dpi=80), force=force, kind="png")
    finally:
        plt.close(fig)
