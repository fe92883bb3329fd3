import pytest


@pytest.fixture(scope="session", autouse=True)
def _render_cache(tmp_path_factory):
    """Renders of the test suite go to a private cache (shared by the tests of one run)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("LFSIM_CACHE", str(tmp_path_factory.mktemp("lfsim-cache")))
    yield
    mp.undo()

