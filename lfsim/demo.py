"""``lfsim demo``: the main job on the embedded default scene."""

from __future__ import annotations

import os
import time

import numpy as np



def run_demo(outdir: str = "demo-out", quick: bool = False) -> int:
    from .commands import describe_lightfield, simulate_capture
    from .io import import_lightfield, write_lightfield
    from .optics import get_design
    from .sensor import SensorModel

    os.makedirs(outdir, exist_ok=True)
    t0 = time.perf_counter()
    from .data import shared_lightfield

    lf = import_lightfield(str(shared_lightfield("hci-antinous")), views=5, scale=0.25 if quick else 0.5)
    print(f"ground truth: {describe_lightfield(lf)}")
    write_lightfield(os.path.join(outdir, "groundtruth.exr"), lf)
    design = get_design("random")
    cap = simulate_capture(lf, design, SensorModel(read_noise=0.002, bits=12), seed=0)
    cap.save(os.path.join(outdir, "capture"))
    st = cap.stats()
    print(f"captured with {design.label()}: tau = {st['tau']:.3f}, sensor mean {st['mean']:.4f}, "
          f"range [{st['min']:.4f}, {st['max']:.4f}]")
    print(f"demo finished in {time.perf_counter() - t0:.1f} s; outputs in {outdir}/")
    return 0
