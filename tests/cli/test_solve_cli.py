"""``lfsim learn``, ``lfsim reconstruct`` and ``lfsim evaluate`` end to end."""

import json

import numpy as np
import pytest

from lfsim.cli import main
from lfsim.io import write_lightfield
from lfsim.lightfield import LightField


@pytest.fixture
def lf_file(tmp_path, rng):
    yy, xx = np.mgrid[0:24, 0:24].astype(np.float32)
    data = np.empty((5, 5, 24, 24, 1), np.float32)
    for v in range(5):
        for u in range(5):
            data[v, u, :, :, 0] = 0.5 + 0.3 * np.sin(0.2 * (xx + 0.5 * u)) * np.cos(0.15 * (yy + 0.5 * v))
    f = tmp_path / "lf.exr"
    write_lightfield(str(f), LightField(data))
    return str(f)


def test_learn_capture_reconstruct_evaluate(tmp_path, lf_file, capsys):
    d = str(tmp_path / "d.npz")
    assert main(["learn", lf_file, "-o", d, "--patch", "3", "--atoms", "300", "--coreset", "500",
                 "--random", "2000", "--epochs", "2", "--sparsity", "4", "--figure", str(tmp_path / "a.png")]) == 0
    out = capsys.readouterr().out
    assert "representation error" in out and (tmp_path / "a.png").exists()
    cap = str(tmp_path / "cap")
    assert main(["capture", lf_file, "-o", cap, "--design", "random"]) == 0
    rec = str(tmp_path / "rec.exr")
    assert main(["reconstruct", cap, d, "-o", rec, "--method", "atoms", "--stride", "2", "--sparsity", "4",
                 "--json", str(tmp_path / "r.json")]) == 0
    r = json.load(open(tmp_path / "r.json"))
    assert r["patches"] > 0 and r["method"] == "atoms"
    # the default method, scored against the ground truth beside the baselines
    capsys.readouterr()
    assert main(["reconstruct", cap, d, "-o", str(tmp_path / "rec2.exr"), "--truth", lf_file, "--json",
                 str(tmp_path / "r2.json")]) == 0
    out = capsys.readouterr().out
    assert "no-angle baseline" in out and "linear MMSE" in out and "angular PSNR" in out
    r2 = json.load(open(tmp_path / "r2.json"))
    assert r2["method"] == "sheared-capture" and "psnr_no_angle_y_mean_views" in r2["scores"]
    rep = str(tmp_path / "e.json")
    for method in ("atoms", "sheared-capture"):
        assert main(["evaluate", lf_file, "--design", "random", "--dictionary", "dct", "--patch", "4",
                     "--method", method, "--stride", "2", "--json", rep, "--force"]) == 0
        r = json.load(open(rep))
        for k in ("psnr_rgb", "psnr_y_mean_views", "psnr_worst_view", "psnr_centre_view", "ssim_y_mean_views",
                  "border_px", "time_capture_s", "time_reconstruct_s", "design", "tau", "mu", "method",
                  "psnr_no_angle_y_mean_views", "gain_over_no_angle_db", "psnr_lmmse_y_mean_views",
                  "angular_psnr_db", "angular_correlation"):
            assert k in r, k
        assert r["gain_over_no_angle_db"] == r["psnr_y_mean_views"] - r["psnr_no_angle_y_mean_views"]
        assert r["border_px"] == 4 and r["method"] == method
    assert r["psnr_y_mean_views"] > 20


def test_cli_bad_input_one_line(tmp_path, lf_file, capsys):
    assert main(["reconstruct", str(tmp_path / "nope"), "dct", "-o", str(tmp_path / "x.exr")]) == 2
    err = capsys.readouterr().err
    assert "no such capture folder" in err and len(err.strip().splitlines()) == 1
    assert main(["evaluate", lf_file, "--dictionary", str(tmp_path / "missing.npz")]) == 2
    assert "no such dictionary" in capsys.readouterr().err


def test_learn_over_several_scales(tmp_path, lf_file, capsys):
    from lfsim.atoms import Dictionary

    d = str(tmp_path / "d.npz")
    assert main(["learn", lf_file, "-o", d, "--patch", "3", "--atoms", "100", "--coreset", "300", "--random", "1000",
                 "--epochs", "1", "--sparsity", "2", "--scales", "1", "0.5"]) == 0
    assert "pixel scales 1, 0.5: 2 light fields" in capsys.readouterr().out
    assert Dictionary.load(d).meta["scales"] == [1.0, 0.5]
    assert main(["learn", lf_file, "-o", str(tmp_path / "e.npz"), "--scales", "0"]) == 2
