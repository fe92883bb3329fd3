"""Cases from a ninth pass over hostile input, in the reconstruction and the commands' start:
view grids wider than tall, a parallax test on a grid smaller than its own region, a folder of
study scripts holding one that fails, scene parameters read as infinite, a bad MPLBACKEND for
every command."""

import numpy as np
import pytest

from lfsim.capture import simulate_capture
from lfsim.cli import main
from lfsim.io import Capture
from lfsim.lightfield import LightField
from lfsim.metrics import lf_scores
from lfsim.optics import get_design
from lfsim.optics.pixelwise import PixelwiseOperator
from lfsim.sensor import SensorModel
from lfsim.solve import no_angle, reconstruct

from .conftest import one_line_error


def _texture_lf(V, U, n, seed=0):
    r = np.random.default_rng(seed)
    from scipy.ndimage import gaussian_filter

    t = gaussian_filter(r.standard_normal((n, n)), 1.5)
    t = 0.5 + 0.1 * t / t.std()
    return np.broadcast_to(t[None, None, :, :, None], (V, U, n, n, 1)).astype(np.float32)


@pytest.mark.parametrize("views", [(3, 5), (1, 5), (5, 3)])
def test_the_default_reconstructs_view_grids_wider_than_tall(views):
    """The capture's own prior covered lags for V views, the check asked for max(V, U): a 3x5 or
    1x5 grid was refused as a prior too small for its own windows."""
    lf = LightField(_texture_lf(*views, 30))
    cap = simulate_capture(lf, get_design("random", shear=0.5), SensorModel(read_noise=0.002), 0)
    rec, info = reconstruct(cap, None, method="sheared-capture")
    assert rec.data.shape == lf.data.shape
    photo = lf_scores(lf.data, no_angle(cap.operator, cap.images), 7)["psnr_y_mean_views"]
    assert lf_scores(lf.data, rec.data, 7)["psnr_y_mean_views"] >= photo - 0.1


def test_a_grid_smaller_than_one_test_region_keeps_the_photo():
    """On an untiled (calibrated) operator of a 16 px sensor the decoys were rolls of a 5x5 patch
    grid, smaller than one of the test's 9x9 regions: each decoy was one number, and the test
    found parallax in a scene without any (5.8 dB below the photo).  Such a grid is untestable."""
    lf = LightField(_texture_lf(5, 5, 16, seed=0))
    cap = simulate_capture(lf, get_design("random", shear=0.5), SensorModel(read_noise=0.002), 0)
    op = cap.operator
    untiled = Capture(cap.images, PixelwiseOperator(op.weights, None, op.name), cap.meta)
    rec, info = reconstruct(untiled, None, method="sheared-capture")
    assert info.get("parallax_test") is None
    photo = no_angle(untiled.operator, untiled.images)
    assert np.abs(rec.data - photo).max() < 1e-3 * photo.max()


def test_a_study_script_that_fails_to_load_is_named(tmp_path, monkeypatch, capsys):
    (tmp_path / "helper.py").write_text("import sys\nx = int(sys.argv[1])\n")
    monkeypatch.setenv("LFSIM_STUDIES", str(tmp_path))
    assert main(["study", "--list"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "helper.py: this study script failed to load (ValueError" in err
    (tmp_path / "helper.py").write_text("raise SystemExit(3)\n")
    import sys

    sys.modules.pop("lfsim_studies.helper", None)
    assert main(["study", "--list"]) == 2
    assert "exited with 3" in capsys.readouterr().err


@pytest.mark.parametrize("value", ["seed=1e400", "planes=-1e400", "seed=NaN"])
def test_a_scene_parameter_read_as_infinite_is_refused(tmp_path, capsys, value):
    argv = ["render", "training", "--set", value, "--size", "16", "9", "--views", "3", "--spp", "4", "--no-cache",
            "-o", str(tmp_path / "a.exr")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and value.split("=")[0] in err and not (tmp_path / "a.exr").exists()


def test_matplotlib_draws_with_agg_whatever_mplbackend_says(monkeypatch):
    """pyvista imports matplotlib: an unknown MPLBACKEND failed inside that import in show-setup."""
    from lfsim.errors import check_environment

    monkeypatch.setenv("MPLBACKEND", "bogus")
    check_environment()
    import os

    assert os.environ["MPLBACKEND"] == "Agg"


def test_a_huge_rig_frame_is_refused_from_its_header(base, tmp_path, capsys):
    """A 9000 x 9000 frame (a few hundred KB compressed) was decoded -- gigabytes -- before its
    size was compared with rig.json's sensor."""
    import resource
    import shutil

    from PIL import Image

    rig = tmp_path / "rig"
    shutil.copytree(base / "rig0", rig)
    frame = next(p for p in sorted((rig / "captures" / "s").iterdir()) if p.suffix == ".png")
    Image.new("L", (9000, 9000)).save(frame)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    assert main(["rig", "check", str(rig)]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and f"{frame.name}: a sensor frame of shape (9000, 9000)" in err
    grew = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 2 ** 10  # MiB
    assert grew < 50, f"{grew:.0f} MiB decoded"


def test_rig_calibrate_refuses_an_npz_of_another_kind_before_the_work(base, tmp_path, capsys):
    out = tmp_path / "d.npz"
    shutil_copy = __import__("shutil").copy
    shutil_copy(base / "dict.npz", out)
    assert main(["rig", "calibrate", str(base / "rig0"), "-o", str(out), "--force"]) == 2
    cap = capsys.readouterr()
    assert one_line_error(cap.err) and "dictionary" in cap.err and "calibrated" not in cap.out


def test_a_fifo_or_a_second_study_of_one_name_in_the_studies_folder_is_refused(tmp_path, monkeypatch, capsys):
    import os
    import sys

    monkeypatch.setenv("LFSIM_STUDIES", str(tmp_path))
    os.mkfifo(tmp_path / "a.py")  # opening it to import would block forever
    assert main(["study", "--list"]) == 2
    assert "a.py: is not a regular file" in capsys.readouterr().err
    os.remove(tmp_path / "a.py")
    body = ("from lfsim.study import Study, register\n@register\nclass S(Study):\n    name = 'twin'\n"
            "    def grid(self, full):\n        return []\n")
    (tmp_path / "one.py").write_text(body)
    (tmp_path / "two.py").write_text(body)
    for m in ("lfsim_studies.one", "lfsim_studies.two"):
        sys.modules.pop(m, None)
    assert main(["study", "--list"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "study 'twin' is defined twice" in err
    from lfsim.study.runner import STUDIES

    STUDIES.pop("twin", None)


def test_a_scene_parameter_set_twice_is_refused(tmp_path, capsys):
    argv = ["render", "training", "--set", "seed=1", "--set", "seed=2", "--size", "16", "9", "--views", "3",
            "--spp", "4", "--no-cache", "-o", str(tmp_path / "a.exr")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "--set seed given more than once ('1' and '2')" in err


def test_pixels_at_the_top_adc_code_count_as_saturated():
    """With --bits 2 --exposure 4 the report said 1.30 % saturated where 2.47 % read the top
    code: a pixel rounded to full scale reads as saturated as one clipped there."""
    from lfsim.sensor import SensorModel

    x = np.linspace(0.0, 1.0, 1000, dtype=np.float32)  # 0.84 and up round to the top of 2 bits (level 3 of 3)
    img, clipped = SensorModel(bits=2).record(x, np.random.default_rng(0))
    top = float((img >= img.max()).mean())
    assert clipped["saturated_fraction"] == pytest.approx(top) and top > 0.15
    img, clipped = SensorModel().record(x, np.random.default_rng(0))  # no ADC: only the white level itself
    assert clipped["saturated_fraction"] == pytest.approx(1 / 1000)


def test_the_parsers_fov_bound_is_the_renderers():
    """The CLI keeps its own copy (importing the renderer would load Mitsuba to parse options)."""
    from lfsim.cli import render as cli_render
    from lfsim.render import core

    assert cli_render.MAX_FOV == core.MAX_FOV
