import os

import pytest

import lfsim
from lfsim.errors import LfsimError
from lfsim.render import setup


def test_probe_is_cached_on_disk(tmp_path, monkeypatch):
    monkeypatch.setenv("LFSIM_CACHE", str(tmp_path))
    first = setup.probe_backends()
    files = os.listdir(tmp_path / "probe")
    assert len(files) == 1 and files[0].startswith("backends-")
    assert setup.probe_backends() == first
    assert {"llvm", "cuda"} <= set(first)


def test_variant_override_is_checked(monkeypatch):
    monkeypatch.setenv("LFSIM_VARIANT", "no_such_variant")
    with pytest.raises(LfsimError, match="LFSIM_VARIANT"):
        setup.choose_variant()
    monkeypatch.setenv("LFSIM_VARIANT", "scalar_rgb")
    assert setup.choose_variant()[0] == "scalar_rgb"


def test_default_variant_uses_a_jit_backend_when_llvm_works():
    pr = setup.probe_backends()
    v, backend, note = setup.choose_variant(mono=True)
    if pr["cuda"]:
        assert v == "cuda_ad_mono"
    elif pr["llvm"] and lfsim._llvm.STATUS:
        assert v == "llvm_ad_mono" and note == ""
    else:
        assert v == "scalar_rgb" and "scalar_rgb" in note and "\n" not in note


def test_thread_count_from_environment(monkeypatch):
    monkeypatch.setenv("LFSIM_THREADS", "0")
    with pytest.raises(LfsimError, match="LFSIM_THREADS"):
        setup._threads()
    monkeypatch.setenv("LFSIM_THREADS", "3")
    assert setup._threads() == 3
