import os

import numpy as np
import pytest

SHARED_LF = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "lightfields"))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def shared_lf_dir():
    if not os.path.isdir(SHARED_LF):
        pytest.skip("shared real light fields not present")
    return SHARED_LF
