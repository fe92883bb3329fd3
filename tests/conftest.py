import numpy as np
import pytest

from lfsim.data import shared_lightfields_dir


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def shared_lf_dir():
    d = shared_lightfields_dir()
    if d is None:
        pytest.skip("shared real light fields not present")
    return str(d)
