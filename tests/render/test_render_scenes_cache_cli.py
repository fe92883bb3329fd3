"""Scenes and their manifests, the render cache, bad input, the commands."""

import os

import numpy as np
import pytest

from lfsim.cli import main
from lfsim.errors import LfsimError
from lfsim.optics.designs import CodedAperture, MaskAtOffset
from lfsim.render import camera, core, disparity, get_scene, render_capture, render_lightfield, scene_names

TINY = dict(views=3, size=(24, 16), spp=1)


def test_library_has_the_scenes_with_manifests():
    names = scene_names()
    for n in ("cards", "chart-at-depth", "occluded", "glass-and-gloss", "carousel", "training", "plane"):
        assert n in names
        sc = get_scene(n)
        assert {"max_depth", "channels", "frames", "depth_range", "materials"} <= set(sc.needs)
        assert all("licence" in t for t in sc.manifest["textures"])


@pytest.mark.render
@pytest.mark.parametrize("name", ["cards", "chart-at-depth", "occluded", "glass-and-gloss", "carousel", "training"])
def test_every_scene_renders_what_its_manifest_needs(name):
    sc = get_scene(name)
    lf = render_lightfield(name, **TINY)
    assert lf.shape == (3, 3, 16, 24, sc.needs["channels"])
    assert np.isfinite(lf.data).all() and lf.data.mean() > 0
    assert lf.geometry.source["max_depth"] == sc.needs["max_depth"]


@pytest.mark.render
def test_animated_scene_has_frames():
    f0 = render_lightfield("carousel", **TINY, frame=0)
    f1 = render_lightfield("carousel", **TINY, frame=1)
    assert np.abs(f0.data - f1.data).mean() > 1e-3
    with pytest.raises(LfsimError, match="frame 8 outside 0..7"):
        render_lightfield("carousel", **TINY, frame=8)
    with pytest.raises(LfsimError, match="frame"):
        render_lightfield("cards", **TINY, frame=1)


def test_training_planes_are_seeded_and_within_the_parallax_range():
    import mitsuba as mi  # noqa: F401  (the scene builder needs a variant)

    from lfsim.render.setup import init

    init()
    sc = get_scene("training")
    cam = camera(sc)

    def depths(seed):
        objs = sc.build(sc.params({"seed": seed}), 0)
        return np.array([-float(np.array(o["to_world"].matrix)[2, 3]) for o in objs.values()])

    a, b, c = depths(1), depths(1), depths(2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    d = disparity(cam, a)
    lo, hi = sc.params()["parallax"]
    assert d.min() >= lo - 1e-5 and d.max() <= hi + 1e-5   # float32 transforms
    assert d.max() - d.min() > 0.5 * (hi - lo)   # the planes spread over the range


@pytest.mark.render
def test_cache_hit_key_and_no_cache(monkeypatch):
    a = render_lightfield("cards", **TINY, seed=11)
    assert not a.geometry.source.get("from_cache")
    b = render_lightfield("cards", **TINY, seed=11)
    assert b.geometry.source.get("from_cache") and np.array_equal(a.data, b.data)
    c = render_lightfield("cards", **TINY, seed=12)
    assert not c.geometry.source.get("from_cache") and not np.array_equal(a.data, c.data)
    d = render_lightfield("cards", **TINY, seed=11, cache=False)
    assert not d.geometry.source.get("from_cache")
    k1 = a.geometry.source["cache_key"]
    monkeypatch.setattr("lfsim.__version__", "999.0")
    e = render_lightfield("cards", **TINY, seed=11)
    assert e.geometry.source["cache_key"] != k1 and not e.geometry.source.get("from_cache")


@pytest.mark.render
def test_interrupted_render_leaves_nothing_in_the_cache(monkeypatch):
    import mitsuba as mi

    from lfsim.render import cache

    folder = os.path.dirname(cache.path("lightfield", "cards", "x", ".npz"))
    before = set(os.listdir(folder)) if os.path.isdir(folder) else set()

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(mi, "render", boom)
    with pytest.raises(KeyboardInterrupt):
        render_lightfield("cards", **TINY, seed=21)
    monkeypatch.undo()

    # an interruption while the file is written: no partial file, no temporary left
    real = np.savez

    def half(f, **kw):
        f.write(b"PK\x03\x04 partial")
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez", half)
    with pytest.raises(KeyboardInterrupt):
        render_lightfield("cards", **TINY, seed=22)
    monkeypatch.setattr(np, "savez", real)
    after = set(os.listdir(folder)) if os.path.isdir(folder) else set()
    assert after == before
    lf = render_lightfield("cards", **TINY, seed=22)   # and the next run renders and stores it
    assert not lf.geometry.source.get("from_cache")
    assert render_lightfield("cards", **TINY, seed=22).geometry.source.get("from_cache")


@pytest.mark.parametrize("kw, msg", [
    (dict(spp=-4), "spp must be an integer >= 1"),
    (dict(spp=0), "spp must be"),
    (dict(spp=2.5), "spp must be"),
    (dict(focus=-1.0), "focus must be > 0"),
    (dict(focus=0.0), "focal plane must lie in front of the lens"),
    (dict(aperture=0.0), "aperture must be > 0"),
    (dict(aperture=float("nan")), "aperture must be > 0"),
    (dict(views=0), "views must be"),
    (dict(size=(0, 10)), "width must be"),
    (dict(view_model="disc"), "view_model"),
    (dict(params={"nope": 1}), "no parameter 'nope'"),
])
def test_bad_input_gives_one_line_errors(kw, msg):
    args = {**TINY, **kw}
    with pytest.raises(LfsimError, match=msg) as e:
        render_lightfield("cards", **args)
    assert "\n" not in str(e.value)


def test_unknown_scene_and_bad_masks():
    with pytest.raises(LfsimError, match="unknown scene 'nosuch'; known: .*cards"):
        render_lightfield("nosuch", **TINY)
    with pytest.raises(LfsimError, match=r"values must lie in \[0.0, 1.0\]"):
        render_capture("cards", MaskAtOffset(pattern="custom", custom=[[0.5, 1.5], [0.2, 0.1]]), **TINY)
    with pytest.raises(LfsimError, match=r"values must lie in \[0.0, 1.0\]"):
        render_capture("cards", CodedAperture(codes=[[[0, 1, 0], [1, -0.5, 1], [0, 1, 0]]]), **TINY)
    with pytest.raises(LfsimError, match="aperture_model"):
        render_capture("cards", "random", **TINY, aperture_model="iris")
    with pytest.raises(LfsimError, match="unknown design"):
        render_capture("cards", "nosuch", **TINY)


def test_pass_planning_keeps_stratification():
    n, per, kind = core._passes(64, 25 * 480 * 270, None)
    assert n * per == 64 and kind == "stratified" and int(per ** 0.5) ** 2 == per
    n, per, kind = core._passes(10, 100, None)
    assert n * per == 10 and kind == "independent"


def test_cli_bad_input_exits_2_with_one_line(capsys):
    assert main(["render", "nosuch", "-o", "x.exr"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("lfsim render: error: unknown scene") and "\n" not in err
    assert main(["render", "cards", "-o", "x.exr", "--spp", "-1"]) == 2
    assert "--spp: must be" in capsys.readouterr().err


@pytest.mark.render
def test_cli_render_writes_a_light_field(tmp_path, capsys):
    from lfsim.io.exr import read_lightfield

    out = tmp_path / "lf.exr"
    assert main(["render", "chart-at-depth", "-o", str(out), "--views", "3", "--size", "24", "16", "--spp", "1",
                 "--set", "distance=1.4", "--focus", "1.2"]) == 0
    lf = read_lightfield(str(out))
    assert lf.shape == (3, 3, 16, 24, 1)
    assert lf.geometry.focus == 1.2 and lf.geometry.source["params"]["distance"] == 1.4
    assert "wrote" in capsys.readouterr().out


@pytest.mark.render
def test_cli_renders_every_frame_of_an_animation(tmp_path):
    out = tmp_path / "car.exr"
    assert main(["render", "carousel", "-o", str(out), "--views", "3", "--size", "16", "12", "--spp", "1",
                 "--set", "frames=3", "--all-frames"]) == 0
    assert sorted(os.listdir(tmp_path)) == ["car_f000.exr", "car_f001.exr", "car_f002.exr"]


@pytest.mark.render
def test_show_setup_draws_a_png(tmp_path):
    out = tmp_path / "setup.png"
    assert main(["show-setup", "cards", "-o", str(out), "--window", "400", "300"]) == 0
    from PIL import Image

    im = np.asarray(Image.open(out).convert("RGB"), np.float32)
    assert im.shape == (300, 400, 3) and im.std() > 5   # something was drawn on the white page


def test_every_numeric_scene_parameter_has_a_range_its_default_lies_in():
    from lfsim.render.scenes import get_scene, scene_names

    for name in scene_names():
        sc = get_scene(name)
        ranges = sc.manifest.get("ranges", {})
        for k, v in sc.manifest.get("params", {}).items():
            if isinstance(v, bool) or not isinstance(v, (int, float, list)):
                continue
            assert k in ranges, f"{name}: parameter {k} has no range"
            lo, hi = ranges[k]
            assert all(lo <= x <= hi for x in (v if isinstance(v, list) else [v])), (name, k)
    with pytest.raises(LfsimError, match=r"leaves must lie in \[0, 5000\]"):
        get_scene("occluded").params({"leaves": "100000000"})
    with pytest.raises(LfsimError, match="frames=1.5 is not a valid int"):
        get_scene("carousel").params({"frames": "1.5"})
    with pytest.raises(LfsimError, match="must be ascending"):
        get_scene("training").params({"parallax": "[1.5, -1.5]"})
