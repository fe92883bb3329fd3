"""The simulated rig on Mitsuba ground truth: a rendered scene recorded through the prototype."""

import numpy as np
import pytest

from lfsim.rig import Prototype, SimulatedRig

pytestmark = pytest.mark.render


def test_rendered_scene_through_the_nonideal_prototype():
    pytest.importorskip("mitsuba")
    rig = SimulatedRig("random", Prototype.typical(), size=(16, 16), render_options={"spp": 4})
    rec = rig.record(captures={"cards": "cards"})
    truth = rec.truth("cards")
    assert truth.shape == (5, 5, 16, 16, 3)
    assert truth.geometry.source.get("scene") == "cards"
    cal, ideal = rec.capture(scene="cards"), rec.capture(scene="cards", operator="ideal")
    r = [np.linalg.norm(c.operator.forward(truth.data) - c.images) / np.linalg.norm(c.images) for c in (cal, ideal)]
    assert r[0] < 0.06 and r[1] > 3 * r[0]
