"""The ten parameter studies: registration, grids, cell logic on tiny inputs, resumption."""

import dataclasses
import json

import numpy as np
import pytest

from lfsim.data import DATASETS
from lfsim.study import REAL_LIGHTFIELDS, Context, Study, StudyConfig, cell_key, load_studies, run_study

MINE = ("dof", "overcompleteness", "bases", "compression", "denoising", "undappling", "refocus", "animation",
        "runtime", "stability")


@pytest.fixture(scope="module")
def studies():
    return load_studies()


@pytest.mark.parametrize("name", MINE)
def test_registered_with_grid_claim_and_runtime(studies, name):
    cls = studies[name]
    st = cls()
    assert cls.description and cls.paper_claim and "min" in cls.runtime
    assert cls.data and set(cls.real_data) <= set(DATASETS), name
    for full in (False, True):
        g = st.grid(full)
        assert g, name
        json.dumps(g)  # cells are JSON-able configurations
        keys = [cell_key(c) for c in g]
        assert len(set(keys)) == len(keys), f"{name}: duplicate cells"
        flat = (str, int, float, bool, type(None))
        for c in g:  # a cell is one row of the results table: named scalars (or short lists of them)
            assert c and all(isinstance(k, str) for k in c), (name, c)
            assert all(isinstance(v, flat) or (isinstance(v, list) and all(isinstance(x, flat) for x in v))
                       for v in c.values()), (name, c)


def _mod(studies, name):
    import sys

    return sys.modules[studies[name].__module__]


@pytest.mark.parametrize("name", [n for n in MINE if n != "stability"] + ["breakeven"])
def test_configuration_is_frozen_and_recorded_as_json(studies, name):
    make = studies[name].configure
    c, full = make(False), make(True)
    assert isinstance(c, StudyConfig) and c != full
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.spp = 1
    d = json.loads(json.dumps(c.to_dict()))
    assert d == c.to_dict() and type(c)(**{f.name: getattr(c, f.name) for f in dataclasses.fields(c)}) == c


def test_overcompleteness_records_its_cases_by_name(studies):
    d = _mod(studies, "overcompleteness")._config(False).to_dict()
    assert list(d) == ["flat", "4d"] and d["4d"]["size"] == [64, 64] and d["flat"]["px"] == 20


def test_dof_lenslet_decodes_each_view(studies):
    m = _mod(studies, "dof")
    V = 5
    lf = np.zeros((V, V, 20, 20, 1), np.float32)
    for v in range(V):
        for u in range(V):
            lf[v, u] = 0.1 + 0.03 * (v * V + u)
    out = m.lenslet_views(lf)
    np.testing.assert_allclose(out, lf, atol=1e-6)  # a constant view is recovered exactly
    # a horizontal ramp is resolved only at the lenslet pitch: the upsampled view is smooth
    ramp = np.broadcast_to(np.sin(np.arange(20) * 2.5)[None, None, None, :, None], lf.shape).copy()
    err = np.abs(m.lenslet_views(ramp) - ramp).mean()
    assert err > 0.1


def test_dof_training_aperture_gives_the_stated_disparity(studies):
    from lfsim.render import disparity

    m = _mod(studies, "dof")
    cam, a = m._camera(m._config(False))
    d = disparity({**cam, "aperture": a}, min(m.DISTANCES))
    assert d == pytest.approx(m.TRAIN_DISPARITY)
    assert abs(disparity({**cam, "aperture": 2 * a}, min(m.DISTANCES))) > m.TRAIN_DISPARITY


def test_flatland_patches_and_reconstruction(studies, rng):
    m = _mod(studies, "overcompleteness")
    lf = rng.uniform(0, 1, (5, 5, 3, 30, 1)).astype(np.float32)
    E = m.epis(lf)
    assert E.shape == (3, 5, 30)
    np.testing.assert_array_equal(E[1], lf[2, :, 1, :, 0])
    P = m.flat_patches(E, 20)
    assert P.shape == (3 * 11, 100)
    np.testing.assert_array_equal(P[12].reshape(20, 5), E[1, :, 1:21].T)  # rows ordered (x, u)
    # a light field that is constant along angle lies in the span of "constant in u" atoms
    flat = np.repeat(rng.uniform(0.2, 0.8, (4, 1, 30)), 5, axis=1).astype(np.float32)
    D = np.kron(np.eye(20), np.ones((5, 1)) / np.sqrt(5)).astype(np.float32)  # (100, 20)
    rec = m.flat_reconstruct(flat, D, 20, 20)
    np.testing.assert_allclose(rec, flat, atol=1e-4)
    use = m.usage(D, m.flat_patches(flat, 20), 20)
    assert use.shape == (20,) and use.sum() > 0
    assert m._gini(np.ones(10)) == pytest.approx(0.0)
    assert m._gini([0, 0, 0, 10]) > 0.7


def test_runtime_grid_varies_one_factor_around_the_base(studies):
    g = studies["runtime"]().grid(False)
    groups = {c["group"] for c in g}
    assert {"omp K", "lasso lambda", "stride (omp)", "patch size", "dictionary size"} <= groups
    assert any(c["solver"] == "omp" and c["sparsity"] == 8 and c["stride"] == 1 and c["patch"] == 5 for c in g)
    for c in g:
        assert (c["lam"] is None) == (c["solver"] in ("omp", "ormp"))


def test_stability_covers_every_extreme(studies):
    fams = {c["family"] for c in studies["stability"]().grid(False)}
    assert {"shear", "tau", "noise", "scene", "lambda", "K", "singular", "invalid"} <= fams
    cases = studies["stability"]().grid(False)
    shears = [c["shear"] for c in cases if c["family"] == "shear"]
    taus = [c["tau"] for c in cases if c["family"] == "tau"]
    assert min(shears) == 0 and max(shears) == 1 and min(taus) <= 0.05 and max(taus) == 1


@pytest.mark.needs_lightfields("hci-antinous")
def test_resumes_from_finished_cells(studies, shared_lf_dir, tmp_path, monkeypatch):
    """Run a tiny compression study, delete one cell, rerun: only that cell is recomputed."""
    import lfsim.study.kit as data
    from lfsim.atoms.bases import dct4
    from lfsim.atoms.dictionary import Dictionary

    m = _mod(studies, "compression")
    monkeypatch.setattr(m, "KAPPAS", (1, 4))
    tiny = m.CompressionConfig(size=(18, 18), coreset=10, epochs=1, sparsity=2)
    monkeypatch.setattr(m, "_config", lambda full: tiny)
    monkeypatch.setattr(m.Compression, "configure", staticmethod(lambda full: tiny))
    ps = (9, 9, 5, 5)
    monkeypatch.setattr(data, "standard_dictionary",
                        lambda **kw: (Dictionary(dct4(ps), ps, {"kind": "dct"}), 0.0, True))
    calls = []
    orig = m.Compression.run_cell
    monkeypatch.setattr(m.Compression, "run_cell", lambda self, cell, ctx: calls.append(cell) or orig(self, cell, ctx))
    out = tmp_path / "c"
    rows = run_study("compression", out, log=lambda *a: None)
    assert len(rows) == 4 and len(calls) == 4
    assert (out / "results.csv").exists() and (out / "findings.md").exists()
    assert json.loads((out / "results.json").read_text())["configuration"] == tiny.to_dict()
    assert (out / "compression_psnr_kappa.png").stat().st_size > 1000
    victim = sorted((out / "cells").glob("*.json"))[0]
    gone = json.loads(victim.read_text())
    victim.unlink()
    calls.clear()
    rows2 = run_study("compression", out, log=lambda *a: None)
    assert len(calls) == 1 and calls[0]["basis"] == gone["basis"] and calls[0]["kappa"] == gone["kappa"]
    assert len(rows2) == 4
    again = next(r for r in rows2 if r["basis"] == gone["basis"] and r["kappa"] == gone["kappa"])
    assert again["psnr"] == pytest.approx(gone["psnr"])
    text = (out / "findings.md").read_text()
    assert "Paper:" in text and "dB" in text


class _Tiny(Study):
    name = "tiny-real"
    description = "a study that reads a real light field"
    data = "hci-antinous; a rendered stand-in where absent"
    real_data = REAL_LIGHTFIELDS

    def grid(self, full):
        return [{"k": 1}, {"k": 2}]

    def run_cell(self, cell, ctx):
        return {"twice": 2 * cell["k"]}

    def finish(self, rows, ctx):
        return [f"{len(rows)} cells"]


def test_without_real_data_the_findings_say_so_and_cells_are_cached_apart(tmp_path, monkeypatch):
    from lfsim.study import runner

    monkeypatch.setitem(runner.STUDIES, "tiny-real", _Tiny)
    monkeypatch.setattr(runner, "load_studies", lambda: runner.STUDIES)
    monkeypatch.setenv("LFSIM_SHARED_LIGHTFIELDS", str(tmp_path / "nothing-here"))
    logged = []
    run_study("tiny-real", tmp_path / "out", log=logged.append)
    text = (tmp_path / "out" / "findings.md").read_text()
    assert "- no real light fields on this machine: " in text and "rendered scenes used instead" in text
    assert any("no real light fields on this machine" in line for line in logged)
    stand_in_cells = {p.name for p in (tmp_path / "out" / "cells").glob("*.json")}
    assert len(stand_in_cells) == 2 and not stand_in_cells & {f"{cell_key(c)}.json" for c in _Tiny().grid(False)}

    from PIL import Image

    data = tmp_path / "data"   # every real light field present (as many tiny views as each has)
    for n in DATASETS:
        (data / n).mkdir(parents=True)
        for k in range(int(np.prod(DATASETS[n]["views"]))):
            Image.fromarray(np.zeros((2, 2, 3), np.uint8)).save(data / n / f"v{k}.png")
    monkeypatch.setenv("LFSIM_SHARED_LIGHTFIELDS", str(data))
    run_study("tiny-real", tmp_path / "out", log=logged.append)
    assert "no real light fields" not in (tmp_path / "out" / "findings.md").read_text()
    cells = {p.name for p in (tmp_path / "out" / "cells").glob("*.json")}
    assert cells - stand_in_cells == {f"{cell_key(c)}.json" for c in _Tiny().grid(False)}


def test_study_lightfield_without_data_is_a_rendered_stand_in(monkeypatch):
    from lfsim.study import kit as sd

    monkeypatch.setenv("LFSIM_SHARED_LIGHTFIELDS", "/nonexistent")
    calls = []

    def fake_render(scene, **kw):
        from lfsim.lightfield import LightField

        calls.append((scene, kw))
        W, H = kw["size"]
        return LightField(np.random.default_rng(0).random((kw["views"], kw["views"], H, W, 3)).astype(np.float32))

    monkeypatch.setattr(sd, "render_lightfield", fake_render)
    monkeypatch.setattr(sd, "_STAND_INS", {})
    lf = sd.study_lightfield(sd.TEST, 5, 0.25, size=(40, 48), log=lambda *a: None)
    assert calls[0][0] == "cards" and calls[0][1]["size"] == (128, 128)   # HCI's 512 x 512 views at scale 0.25
    assert lf.shape == (5, 5, 40, 48, 1) and 0 <= lf.data.min() and lf.data.max() <= 1
    sd.study_lightfield(sd.TRAIN[2], 5, 0.25, log=lambda *a: None)
    assert calls[1][0] == "training" and calls[1][1]["params"] == {"seed": 2} and calls[1][1]["size"] == (64, 64)
