"""Cases from a fifth pass over hostile input: mask files whose members would inflate far
beyond what a mask can be (refused before they are inflated)."""

import numpy as np
import pytest

from lfsim.design.maskfile import MASK_LIMITS, load_mask
from lfsim.errors import LfsimError


def test_a_mask_tile_beyond_its_bound_is_refused_before_it_is_inflated(tmp_path):
    side = int(np.sqrt(MASK_LIMITS["tile"] / 4)) + 64  # just over the bound, a few hundred bytes compressed
    p = tmp_path / "bomb.npz"
    np.savez_compressed(p, tile=np.full((side, side), 0.5, np.float32))
    assert p.stat().st_size < 1 << 20
    with pytest.raises(LfsimError, match="member 'tile.npy' inflates to .* more than the 64 MiB a mask file"):
        load_mask(str(p))
    ok = tmp_path / "ok.npz"
    np.savez_compressed(ok, tile=np.full((11, 11), 0.5, np.float32))
    assert load_mask(str(ok))["tile"].shape == (11, 11)
