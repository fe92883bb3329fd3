import numpy as np
import pytest

from lfsim.data import available, shared_lightfields_dir


def pytest_configure(config):
    config.addinivalue_line("markers", "needs_lightfields(*names): reads these real light fields "
                                       "(lfsim data); skipped for each one absent")


def needs_lightfields(*names):
    """The mark of a test that reads the real light fields ``names``: it is skipped, naming
    them, when any is absent (``LFSIM_SHARED_LIGHTFIELDS=/nonexistent`` skips them all).
    Spelled ``@pytest.mark.needs_lightfields("hci-antinous", ...)`` in test modules."""
    return pytest.mark.needs_lightfields(*names)


def _needed(node) -> list[str]:
    return [n for m in node.iter_markers("needs_lightfields") for n in m.args]


def pytest_runtest_setup(item):
    names = _needed(item)
    missing = [n for n, ok in available(names).items() if not ok] if names else []
    if missing:
        pytest.skip(f"real light field(s) absent: {', '.join(missing)}")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def shared_lf_dir(request):
    """The real light fields' folder, for a test marked with the names it reads
    (:func:`needs_lightfields`)."""
    if not _needed(request.node):
        pytest.fail("a test reading real light fields names them: @pytest.mark.needs_lightfields(NAME, ...)")
    d = shared_lightfields_dir()
    if d is None:
        pytest.skip("shared real light fields not present")
    return str(d)
