import os

import pytest

import lfsim
from lfsim.errors import cpu_threads, LfsimError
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
        cpu_threads()
    monkeypatch.setenv("LFSIM_THREADS", "3")
    assert cpu_threads() == 3


@pytest.mark.render
@pytest.mark.slow
def test_scalar_fallback_renders_the_same_capture(tmp_path):
    """The scalar variant (one ray at a time through the Python sensor) agrees with the JIT one."""
    import json
    import subprocess
    import sys

    import numpy as np

    from lfsim.render import render_capture

    code = ("import json, lfsim\nfrom lfsim.render import render_capture\n"
            "c = render_capture('cards', 'dual-layer', views=3, size=(8, 6), spp=16, cache=False)\n"
            "print('OUT', json.dumps({'v': c.meta['variant'], 'img': c.images.tolist()}))\n")
    env = dict(os.environ, LFSIM_VARIANT="scalar_rgb", LFSIM_CACHE=str(tmp_path))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    out = json.loads([ln for ln in r.stdout.splitlines() if ln.startswith("OUT ")][0][4:])
    assert out["v"] == "scalar_rgb"
    jit = render_capture("cards", "dual-layer", views=3, size=(8, 6), spp=1024).images
    scalar = np.asarray(out["img"], np.float32)
    assert scalar.shape == jit.shape
    assert abs(scalar.mean() / jit.mean() - 1) < 0.15
