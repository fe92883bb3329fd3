import json

import pytest

from lfsim.cli import main


@pytest.mark.slow
@pytest.mark.render
@pytest.mark.needs_lightfields("hci-antinous", "illum-bikes_4_eslf", "illum-IMG_0288_eslf", "lytro1-img0001")
def test_demo_runs_end_to_end(tmp_path, shared_lf_dir):
    assert main(["demo", "-o", str(tmp_path), "--quick"]) == 0
    rep = json.loads((tmp_path / "report.json").read_text())
    s = rep["scores"]
    # measured 26.2 dB (atoms) vs 19.0 dB (DCT) at 240x135; floors set well below
    assert s["atoms"]["psnr_y_mean_views"] > 20.0
    assert s["atoms"]["psnr_y_mean_views"] > s["dct"]["psnr_y_mean_views"] + 3.0
    for f in ("groundtruth.exr", "reconstruction.exr", "demo.png", "capture/capture.json"):
        assert (tmp_path / f).exists()
