"""The code model's per-shot parts (:class:`lfsim.design.optimise.Shot`) and its operator (the
designs' shots stacked by :func:`lfsim.optics.pixelwise.stack_shots`)."""

import numpy as np
import pytest

from lfsim.design import Shot, aperture_model, dual_layer_model, mask_model

PS = (3, 3, 3, 3)


def test_each_model_has_one_shot_part_per_shot():
    m = mask_model(PS, tile=3, tau=0.5, shots=3)
    assert m.S == 3 and [s.mask_block for s in m.shots] == [0, 1, 2] and not m._shared_tile()
    assert all(s.has_mask and s.aperture_block is None and s.aperture_fixed.shape == (3, 3) for s in m.shots)
    m = mask_model(PS, tile=3, tau=0.5, shots=2, shared=True)
    assert [s.mask_block for s in m.shots] == [0, 0] and m._shared_tile()
    m = aperture_model(PS, tau=0.5, shots=2)
    assert [(s.has_mask, s.aperture_block) for s in m.shots] == [(False, 0), (False, 1)] and not m._shared_tile()
    m = dual_layer_model(PS, tile=3, tau=0.5, shots=2)
    assert [(s.mask_block, s.aperture_block) for s in m.shots] == [(0, 1), (0, 2)]


def test_shot_parts_are_frozen():
    with pytest.raises(AttributeError):
        Shot().mask_block = 1


@pytest.mark.parametrize("make", [lambda: mask_model(PS, tile=3, tau=0.5, shots=2),
                                  lambda: aperture_model(PS, tau=0.5, shots=2),
                                  lambda: dual_layer_model(PS, tile=3, tau=0.5, shots=2)])
def test_operator_patch_weights_are_the_model_weights(make):
    m = make()
    c = m.random_codes(np.random.default_rng(1))
    op = m.operator(c, m.ref_shape)
    assert op.oshape[0] == m.S
    W = m.weights(c)
    for k, (y, x) in enumerate(m.positions):
        pw = op.patch_weights(int(y), int(x), m.p).reshape(m.S, m.p * m.p, m.V, m.U)
        np.testing.assert_allclose(pw, W[k], rtol=1e-6, atol=1e-7)
