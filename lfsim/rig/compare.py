"""Calibrated against ideal forward models on the same non-ideal captures.

:func:`compare` records one scene through a non-ideal prototype and through the same
prototype with perfect optics (same sensor, same noise seed), and reconstructs:

``calibrated``          non-ideal captures, operator calibrated from the pinhole scans
``ideal``               the *same* non-ideal captures, the nominal (design) operator
``aligned``             aligned-prototype captures, the nominal operator
``aligned_calibrated``  aligned-prototype captures, its calibrated operator

Each score stands beside the baselines of the same captures and operator, as every other
command reports them (:func:`lfsim.pipeline.baselines`): the no-angle photo and, given a
``prior`` dictionary, the linear MMSE, with a verdict in words (:func:`lfsim.pipeline.verdict`).
It also reports how well each operator explains its captures from the ground truth
(``model_residual = |Phi l - i| / |i|``: noise plus model error) and the calibration's
statistics.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import LfsimError
from ..pipeline import baselines, score, verdict, with_baselines
from .prototype import Prototype
from .simulated import SimulatedRig
from ..solve import reconstruct


def solver_reconstructor(dictionary, **options):
    """A reconstructor using :func:`lfsim.solve.reconstruct` with ``dictionary``."""

    def run(capture):
        lf, _ = reconstruct(capture, dictionary, **options)
        return lf

    return run


def compare(scene, reconstructor, design="random", prototype: Prototype | None = None, size=(48, 48),
            seed: int = 0, border: int = 0, render_options: dict | None = None, prior=None,
            stride: int = 2) -> dict:
    """Scores of the four reconstructions (see the module docstring).

    Parameters
    ----------
    scene
        Anything :meth:`SimulatedRig.scene_lightfield` takes.
    reconstructor : callable
        ``reconstructor(capture) -> LightField`` (e.g. :func:`solver_reconstructor`).
    prototype : Prototype
        The non-ideal prototype (default :meth:`Prototype.typical`).
    prior : Dictionary, optional
        The dictionary whose second moments give the linear-MMSE baseline (patch ``stride``);
        None: the no-angle baseline alone.

    Returns
    -------
    dict with one entry per case (:func:`lfsim.metrics.lf_scores` with the baselines' keys of
    :func:`lfsim.pipeline.with_baselines`, its ``verdict``, ``model_residual`` and ``seconds``),
    ``calibration`` statistics and the ``prototype`` parameters.
    """
    if not callable(reconstructor):
        raise LfsimError("compare: reconstructor must be a callable capture -> LightField")
    proto = prototype or Prototype.typical()
    out: dict = {"prototype": proto.to_dict(), "size": list(size)}
    for label, p in (("nonideal", proto), ("aligned", proto.aligned())):
        rig = SimulatedRig(design, p, size=size, seed=seed, render_options=render_options)
        rec = rig.record(captures={"scene": scene})
        truth = rec.truth("scene").data
        cal = rec.calibrate()
        out.setdefault("calibration", {})[label] = cal.meta["stats"]
        for op in ("calibrated", "ideal"):
            name = {("nonideal", "calibrated"): "calibrated", ("nonideal", "ideal"): "ideal",
                    ("aligned", "ideal"): "aligned", ("aligned", "calibrated"): "aligned_calibrated"}[(label, op)]
            cap = rec.capture(scene="scene", operator=op)
            resid = float(np.linalg.norm(cap.operator.forward(truth) - cap.images) / np.linalg.norm(cap.images))
            t0 = time.perf_counter()
            lf = reconstructor(cap)
            secs = time.perf_counter() - t0
            data = lf.data if hasattr(lf, "data") else np.asarray(lf)
            r = with_baselines(score(truth, data, border), baselines(cap, truth, prior, border, stride=stride))
            out[name] = {**r, "verdict": verdict(r), "model_residual": resid, "seconds": round(secs, 2)}
    return out
