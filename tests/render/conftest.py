import numpy as np
import pytest


@pytest.fixture(scope="session", autouse=True)
def _render_cache(tmp_path_factory):
    """Renders of the test suite go to a private cache (shared by the tests of one run)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("LFSIM_CACHE", str(tmp_path_factory.mktemp("lfsim-cache")))
    yield
    mp.undo()


def rel_rms(a, b, norm):
    """RMS of a - b relative to the RMS of ``norm``."""
    a, b, norm = (np.asarray(x, np.float64) for x in (a, b, norm))
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(norm ** 2)))
