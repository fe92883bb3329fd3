"""Scores say their range: values are clipped to [0, 1] before scoring, so a reference or a
reconstruction outside it is reported (in the scores, their JSON and the printed verdict),
and a gain between infinite scores is "not defined", never NaN."""

import numpy as np
import pytest

from lfsim.metrics import lf_scores
from lfsim.pipeline import verdict, with_baselines


def _lf(rng, scale=1.0):
    return (rng.uniform(0.1, 0.9, (3, 3, 16, 16, 1)) * scale).astype(np.float32)


def test_in_range_scores_carry_no_warning(rng):
    a = _lf(rng)
    s = lf_scores(a, a + 0.01, 2)
    assert s["warnings"] == [] and s["reference_outside_range"] == 0 and s["scored_range"] == [0.0, 1.0]


def test_a_reference_far_outside_the_range_is_reported_not_called_perfect(rng):
    a = _lf(rng, 6e13)
    b = np.full_like(a, 2.0)  # a failed reconstruction: both clip to 1 and the PSNR is infinite
    s = lf_scores(a, b, 2)
    assert s["psnr_y_mean_views"] == float("inf")
    assert s["reference_outside_range"] == 1.0 and any("reference lies outside" in w for w in s["warnings"])
    base = {"no_angle": s, "lmmse": None, "lmmse_prior": None}
    out = with_baselines(s, base)
    assert out["gain_over_no_angle_db"] is None  # inf - inf: not a number, so not one in the JSON
    line = verdict(out)
    assert "nan" not in line.lower() and "gain not defined" in line and "WARNING" in line


def test_an_overshooting_reconstruction_is_reported(rng):
    a = _lf(rng)
    s = lf_scores(a, a * 1.6, 2)
    assert s["reconstruction_outside_range"] > 0.1 and any("reconstruction lies outside" in w for w in s["warnings"])


@pytest.mark.parametrize("k", [1e4, 1e12, 1e-30])
def test_every_estimator_is_scale_equivariant(rng, k):
    """Real rigs deliver raw counts: the same capture with its images times k reconstructs to
    k times the whole light field, and the same images under an operator times 1/k also to k
    times it, for every reconstruction method (a noiseless capture, so no absolute noise level
    breaks the symmetry).  Beyond the radiance bound the capture is refused instead
    (:func:`test_a_capture_beyond_the_radiance_bound_is_refused`)."""
    from lfsim.atoms import Dictionary, analytic_dictionary
    from lfsim.atoms.sheared import train_sheared_prior
    from lfsim.capture import simulate_capture
    from lfsim.io import Capture
    from lfsim.lightfield import LightField
    from lfsim.optics import PixelwiseOperator, get_design
    from lfsim.sensor import SensorModel
    from lfsim.solve import reconstruct
    from lfsim.solve.reconstruct import RECONSTRUCTIONS

    from scipy.ndimage import gaussian_filter
    t = gaussian_filter(rng.standard_normal((40, 44)), 1.5)
    t = 0.5 + 0.1 * t / t.std()
    lf = np.stack([np.roll(t, u - 2, 1) for u in range(5)])  # parallax of 1 px/view in x
    lf = np.broadcast_to(lf[None, :, :, :, None], (5, 5, 40, 44, 1))[..., 2:42, :].astype(np.float32)
    cap = simulate_capture(LightField(lf), get_design("random", shear=0.5), SensorModel(read_noise=0.0), 0)
    D = analytic_dictionary("dct", (5, 5, 5, 5))
    X = rng.uniform(0, 1, (2000, 625)).astype(np.float32)
    D = Dictionary(D.atoms, D.patch_shape, D.meta, X[:200].T / np.sqrt(200))
    D.sheared = train_sheared_prior([lf[..., 0]], patch=5, fit_size=32)
    big = Capture(cap.images * k, cap.operator, cap.meta)
    op = cap.operator
    # an operator in other units (weights 1/k)
    dim = Capture(cap.images, PixelwiseOperator(op.weights / np.float32(k), op.period, op.name), cap.meta)
    for method in RECONSTRUCTIONS:
        kw = {"sparsity": 4} if method.startswith("atoms") else {}
        a, _ = reconstruct(cap, D, method=method, stride=3, **kw)
        peak = float(np.abs(a.data).max())
        for other in (big, dim):
            b, _ = reconstruct(other, D, method=method, stride=3, **kw)
            err = float(np.abs(b.data.astype(np.float64) / k - a.data).max()) / peak
            assert err < 1e-3, (method, k, err)


def test_a_capture_beyond_the_radiance_bound_is_refused(rng):
    from lfsim.capture import simulate_capture
    from lfsim.errors import LfsimError
    from lfsim.io import Capture
    from lfsim.io.exr import MAX_RADIANCE
    from lfsim.lightfield import LightField
    from lfsim.optics import get_design
    from lfsim.sensor import SensorModel

    cap = simulate_capture(LightField(_lf(rng)), get_design("random"), SensorModel(), 0)
    with pytest.raises(LfsimError, match="implausibly large sensor values"):
        Capture(cap.images * np.float32(10 * MAX_RADIANCE), cap.operator, cap.meta)


def test_capture_without_clipping_does_not_report_saturation(tmp_path, capsys, rng):
    from lfsim.cli import main
    from lfsim.io import write_lightfield
    from lfsim.lightfield import LightField

    write_lightfield(str(tmp_path / "lf.exr"), LightField(_lf(rng)))
    assert main(["capture", str(tmp_path / "lf.exr"), "-o", str(tmp_path / "c"), "--design", "random",
                 "--no-saturate", "--exposure", "1e6"]) == 0
    out = capsys.readouterr().out
    assert "not clipped" in out and "saturated 100" not in out


def test_an_empty_or_foreign_dataset_folder_is_not_present(tmp_path, monkeypatch):
    from PIL import Image

    from lfsim.data import available

    (tmp_path / "hci-antinous").mkdir()                       # empty
    (tmp_path / "lytro1-img0001").symlink_to("/usr/bin")       # a link to a system folder
    good = tmp_path / "illum-bikes_4_eslf"
    good.mkdir()
    for k in range(64):   # the 8x8 views the dataset has
        Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(good / f"lf_{k // 8 + 1}_{k % 8 + 1}.png")
    monkeypatch.setenv("LFSIM_SHARED_LIGHTFIELDS", str(tmp_path))
    have = available(["hci-antinous", "lytro1-img0001", "illum-bikes_4_eslf"])
    assert have == {"hci-antinous": False, "lytro1-img0001": False, "illum-bikes_4_eslf": True}


def test_the_writer_applies_the_readers_rule(tmp_path):
    """A light field lfsim would refuse to read is refused before it is written."""
    import pytest

    from lfsim.errors import LfsimError
    from lfsim.io import read_lightfield, write_lightfield
    from lfsim.lightfield import LightField

    ok = LightField(np.full((2, 2, 4, 4, 1), 0.5, np.float32))
    write_lightfield(str(tmp_path / "ok.exr"), ok)
    assert read_lightfield(str(tmp_path / "ok.exr")).shape == ok.shape
    huge = LightField(np.full((2, 2, 4, 4, 1), 5.7e29, np.float32), check=False)
    with pytest.raises(LfsimError, match="implausibly large radiance"):
        write_lightfield(str(tmp_path / "huge.exr"), huge)
    assert not (tmp_path / "huge.exr").exists()
