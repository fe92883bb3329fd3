"""One way to stack shots: :func:`lfsim.optics.pixelwise.stack_shots` (used by every multi-shot
design, :meth:`PixelwiseOperator.stack` and the code model's operator) and :class:`Stacked`
(general operators) share their checks and agree."""

import numpy as np
import pytest

from lfsim.errors import LfsimError
from lfsim.optics import PixelwiseOperator, Stacked, get_design, stack_shots


def _ops(shape=(3, 3, 24, 30)):
    return [get_design("ura").build(shape), get_design("random", tile=(4, 6)).build(shape),
            get_design("coded-aperture").build(shape)]


def test_stack_shots_equals_pairwise_stacking():
    a, b, c = _ops()
    st = stack_shots([a, b, c])
    pair = a.stack(b).stack(c)
    assert np.array_equal(st.weights, pair.weights)
    assert st.period == pair.period and st.name == pair.name == f"{a.name}+{b.name}+{c.name}"
    assert stack_shots([a, c], "two").name == "two" and stack_shots([a, c]).period == a.period


def test_stack_shots_of_one_operator_keeps_its_weights():
    a = _ops()[0]
    st = stack_shots([a], "renamed")
    assert st.weights is a.weights and st.period == a.period and st.name == "renamed" and a.name != "renamed"


def test_stack_shots_period_none_when_it_exceeds_the_sensor():
    a, b, _ = _ops((3, 3, 24, 30))  # ura 5x7 and 4x6: lcm (20, 42) > 30
    assert stack_shots([a, b]).period is None


def test_stacked_and_stack_shots_agree(rng):
    ops = _ops((3, 3, 10, 12))
    x = rng.standard_normal((3, 3, 10, 12, 2)).astype(np.float32)
    y = rng.standard_normal((3, 10, 12, 2)).astype(np.float32)
    st, gen = stack_shots(ops), Stacked(ops)
    assert st.oshape == gen.oshape and st.name == gen.name
    np.testing.assert_allclose(st.forward(x), gen.forward(x), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(st.adjoint(y), gen.adjoint(y), rtol=1e-5, atol=1e-7)


def test_stack_shots_refusals():
    a = PixelwiseOperator(np.ones((1, 1, 1, 4, 4)), (1, 1), "a")
    with pytest.raises(LfsimError, match="no operators"):
        stack_shots([])
    with pytest.raises(LfsimError, match="stack: b takes"):
        stack_shots([a, PixelwiseOperator(np.ones((1, 1, 1, 4, 5)), (1, 1), "b")])
    with pytest.raises(LfsimError, match="not a pixelwise operator"):
        stack_shots([a, Stacked([a])])
    with pytest.raises(LfsimError, match="no operators"):
        Stacked([])


@pytest.mark.parametrize("name", ["random", "ura", "coded-aperture", "dual-layer", "ideal-per-view"])
def test_multi_shot_design_is_its_shots_stacked(name):
    d = get_design(name, shots=3)
    shape = (3, 3, 22, 26)
    op = d.build(shape)
    shots = [d._build_shot(shape, k) for k in range(3)]
    ref = shots[0].stack(shots[1]).stack(shots[2])
    assert np.array_equal(op.weights, ref.weights) and op.period == ref.period and op.name == d.label()
