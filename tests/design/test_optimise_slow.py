"""Paper-size mask optimisation (11x11x5x5 atoms, 5000 atoms, tile 11): runs at the m x m size."""

import time

import numpy as np
import pytest

from lfsim.atoms.bases import dct4
from lfsim import design as O


@pytest.mark.slow
def test_paper_size_dictionary_optimises_in_minutes():
    rng = np.random.default_rng(0)
    ps, d = (11, 11, 5, 5), 5000
    n = int(np.prod(ps))
    B = dct4(ps)
    decay = (1.0 / (1.0 + np.arange(n)) ** 0.7).astype(np.float32)
    D = B @ (rng.standard_normal((n, d)).astype(np.float32) * decay[:, None])
    D /= np.linalg.norm(D, axis=0)
    model = O.mask_model(ps, tile=11, tau=0.5)
    assert model.K == 121
    t0 = time.perf_counter()
    res = O.optimise_codes(model, D, restarts=1, max_iter=5, dtype=np.float32)
    dt = time.perf_counter() - t0
    assert res.mu < res.value_initial and res.tile.mean() >= 0.5
    assert dt < 600, f"5 iterations took {dt:.0f} s"
