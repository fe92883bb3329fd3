"""The one capture -> reconstruct -> score loop (lfsim.pipeline): one loop (run), the command
line's evaluate on it with the baselines, and the error-against-run-time runner."""

import numpy as np
import pytest

from lfsim.atoms import analytic_dictionary
from lfsim.errors import LfsimError
from lfsim.lightfield import LightField
from lfsim.pipeline import Result, evaluate, run, run_config
from lfsim.sensor import SensorModel
from lfsim.solve.reconstruct import DEFAULTS


@pytest.fixture(scope="module")
def lf():
    rng = np.random.default_rng(0)
    from scipy.ndimage import gaussian_filter

    t = gaussian_filter(rng.standard_normal((28, 30)), 1.2)
    t = 0.5 + 0.1 * t / t.std()
    a = np.stack([np.stack([np.roll(t, v - 1, 0)[:, 1:29] for v in range(3)]) for _ in range(3)])
    return LightField(a.transpose(1, 0, 2, 3)[..., None].astype(np.float32))


def test_run_scores_unless_told_not_to(lf):
    D = analytic_dictionary("dct", (5, 5, 3, 3))
    r = run(lf, "random", D, SensorModel(read_noise=0.0), method="atoms", sparsity=4, stride=3)
    assert isinstance(r, Result) and r.reconstruction.shape == lf.shape
    assert np.isfinite(r.scores["psnr_y_mean_views"]) and r.report["time_capture_s"] >= 0
    q = run(lf, "random", D, method="atoms", sparsity=4, stride=3, scored=False)
    assert q.scores == {} and np.array_equal(q.reconstruction.data, r.reconstruction.data)  # same seed, same capture


def test_evaluate_uses_the_command_lines_defaults_and_reports_the_baselines(lf):
    D = analytic_dictionary("dct", (5, 5, 3, 3))
    res = evaluate(lf, design="random", dictionary=D, sensor=0.0)
    rep = res.report
    assert rep["method"] == DEFAULTS["method"] and rep["stride"] == DEFAULTS["stride"]
    assert rep["gain_over_no_angle_db"] == pytest.approx(rep["psnr_y_mean_views"] - rep["psnr_no_angle_y_mean_views"])
    assert res.capture.images.shape[0] == 1 and res.reconstruction.shape == lf.shape
    with pytest.raises(LfsimError, match="takes no option"):
        evaluate(lf, design="random", dictionary=D, solver="omp")  # not an option of the default
    with pytest.raises(LfsimError, match="sensor must be"):
        evaluate(lf, design="random", dictionary=D, sensor="loud")
    # a sensor model is used as given, a number is an ideal sensor's read noise
    q = evaluate(lf, design="random", dictionary=D, sensor=SensorModel(read_noise=0.0), method="no-angle", stride=3)
    assert q.report["stride"] == 3 and q.report["noise"]["read_noise"] == 0.0


def test_run_config_scores_any_method(lf):
    from lfsim.capture import simulate_capture
    from lfsim.optics import get_design

    cap = simulate_capture(lf, get_design("random"), SensorModel(read_noise=0.0), 0)
    D = analytic_dictionary("dct", (5, 5, 3, 3))
    a = run_config(cap, lf, D, "atoms", solver="omp", sparsity=4, stride=3)
    assert a["solver"] == "omp" and a["sparsity"] == 4 and a["stride"] == 3 and a["seconds"] > 0
    n = run_config(cap, lf, D, "no-angle", stride=3)
    assert n["solver"] == "no-angle" and n["sparsity"] is None and np.isfinite(n["psnr"])
