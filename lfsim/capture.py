"""The capture step: a light field through a camera design and a sensor model -> :class:`Capture`.

``simulate_capture`` is the discrete model ``i = sensor(Phi l)``: the design builds its
operator for the light field's shape, the sensor adds noise, quantisation and saturation.
A physically rendered capture (:func:`lfsim.render.render_capture`) and a real rig
(:mod:`lfsim.rig`) produce the same :class:`~lfsim.io.Capture`.
"""

from __future__ import annotations

import numpy as np

from .io import Capture


def simulate_capture(lf, design, sensor, seed: int = 0, source: dict | None = None):
    """Discrete capture: ``sensor(Phi l)`` with the design's operator.  Radiance below zero (the
    noise a light field file may carry, down to the readers' -0.1 of its peak) reaches no
    sensor: it is taken as 0, and the share of such rays is recorded (``negative_fraction``)."""
    op = design.build(lf.shape)
    data = np.asarray(lf.data)
    neg = float((data < 0).mean()) if data.size else 0.0
    clean = op.forward(np.maximum(data, 0) if neg else data)
    images, clipped = sensor.record(clean, np.random.default_rng(seed))
    meta = {"design": design.to_dict(), "sensor": sensor.to_dict(), "seed": seed, "path": "discrete",
            "source": source or lf.geometry.source, "geometry": lf.geometry.to_dict(),
            **clipped, **({"negative_fraction": neg} if neg else {})}
    return Capture(images, op, meta)
