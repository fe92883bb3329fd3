"""Priors are checked where they enter: a dictionary's stored second moments and a sheared
prior's texture autocovariance must be finite, non-degenerate and the right size, or the load
(or the reconstruction that would use them) is a one-line error -- never a silent all-zero or
exploding light field."""

import json

import numpy as np
import pytest

from lfsim.atoms import Dictionary
from lfsim.atoms.bases import dct4
from lfsim.atoms.sheared import ShearedPrior, autocovariance, capture_prior
from lfsim.capture import simulate_capture
from lfsim.errors import LfsimError
from lfsim.lightfield import LightField
from lfsim.optics import get_design
from lfsim.sensor import SensorModel
from lfsim.solve.baselines import view_mean
from lfsim.solve.sheared import reconstruct_sheared

SHAPE = (5, 5, 5, 5)


def _capture(rng, n=24):
    c = rng.uniform(0.2, 0.8, (n, n))
    lf = np.broadcast_to(c[None, None, :, :, None], (5, 5, n, n, 1)).astype(np.float32)
    return simulate_capture(LightField(lf), get_design("random", shear=0.5), SensorModel(read_noise=0.002), 0)


@pytest.mark.parametrize("scale", [0.0, 1e-25])
def test_degenerate_second_moments_are_refused(rng, scale, tmp_path):
    F = rng.standard_normal((625, 8)).astype(np.float32) * 0.1
    Dictionary(dct4(SHAPE), SHAPE, {"kind": "dct"}, F)  # a sound prior loads
    with pytest.raises(LfsimError, match="second moments are degenerate"):
        Dictionary(dct4(SHAPE), SHAPE, {"kind": "dct"}, F * scale)


def test_a_dictionary_whose_header_is_not_an_object_is_refused(tmp_path):
    D = Dictionary(dct4(SHAPE), SHAPE, {"kind": "dct"})
    D.save(str(tmp_path / "d.npz"))
    z = dict(np.load(tmp_path / "d.npz"))
    z["header"] = np.array(json.dumps([1, 2, 3]))
    np.savez(tmp_path / "bad.npz", **z)
    with pytest.raises(LfsimError, match="header is a JSON list"):
        Dictionary.load(str(tmp_path / "bad.npz"))


def test_a_negated_or_unnormalised_autocovariance_is_refused(rng):
    R = autocovariance(rng.standard_normal((40, 40)), 10, 5.0)
    ShearedPrior(R, 5, [0.0], [1e-3], 0.05)
    for bad in (-R, 3 * R, R + 2 * (np.abs(R) < 0.5)):
        with pytest.raises(LfsimError, match="not a normalised autocovariance"):
            ShearedPrior(bad, 5, [0.0], [1e-3], 0.05)


def test_an_autocovariance_too_small_for_the_windows_is_refused(rng):
    cap = _capture(rng)
    pr = capture_prior(view_mean(cap.operator, cap.images)[..., 0], patch=5, disparities=[-1.0, 0.0, 1.0])
    L = pr.lag
    small = pr.replace(R=pr.R[L - 2:L + 3, L - 2:L + 3])  # 5x5 where 2 L + 1 are needed
    with pytest.raises(LfsimError, match=r"R covers lags \+-2"):
        reconstruct_sheared(cap, small, adapt=0)
    rec, _ = reconstruct_sheared(cap, pr, adapt=0)
    assert np.isfinite(rec).all()


def test_a_vanishing_shear_is_carried_and_a_huge_read_noise_refused(rng):
    """``--shear 1e-320`` once overflowed the view shift (q / s); a read noise of 1e308 in a
    capture's metadata once overflowed the noise estimate."""
    from lfsim.io import Capture
    from lfsim.solve.lmmse import noise_sigma

    d = get_design("random", shear=1e-320)
    assert d.view_shift == 1.0 and np.isfinite(d.build((3, 3, 12, 12)).weights).all()
    with pytest.raises(LfsimError, match="read noise must lie in"):
        SensorModel(read_noise=1e308)
    cap = _capture(rng)
    bad = Capture(cap.images, cap.operator, {**cap.meta, "sensor": {"read_noise": 1e308}})
    with pytest.raises(LfsimError, match="out of range"):
        noise_sigma(bad)


def test_info_on_an_npz_with_an_object_array_is_one_line(tmp_path, capsys):
    from lfsim.cli import main

    np.savez(tmp_path / "obj.npz", a=np.array([{"x": 1}], dtype=object), b=np.arange(3))
    assert main(["info", str(tmp_path / "obj.npz")]) == 0
    out = capsys.readouterr().out
    assert "object array (not read" in out and "b: int64 (3,)" in out


@pytest.mark.parametrize("arrays,message", [
    ({"tile": np.array(0.5)}, "'tile' must be a non-empty numeric array of 2 dimensions"),
    ({"tile": np.ones((11, 11), np.float32), "tiles": np.ones(3)}, "'tiles' must be a non-empty numeric array of 3"),
    ({"tile": np.ones((11, 11), np.float32), "meta": np.array("not json{")}, "'meta' entry is not JSON"),
    ({"tile": np.ones((11, 11), np.float32), "meta": np.array("[1, 2]")}, "'meta' entry is a JSON list"),
])
def test_a_malformed_mask_file_is_one_line(tmp_path, arrays, message):
    from lfsim.design.maskfile import load_mask

    np.savez(tmp_path / "m.npz", **arrays)
    with pytest.raises(LfsimError, match=message):
        load_mask(str(tmp_path / "m.npz"))


_WHILE_IMPORTING = ("import builtins\n"
                    "real = builtins.__import__\n"
                    "def imp(name, *a, **k):\n"
                    "    if name == 'lfsim.cli':\n"
                    "        raise KeyboardInterrupt\n"
                    "    return real(name, *a, **k)\n"
                    "builtins.__import__ = imp\n")
_WHILE_RUNNING = ("import lfsim.cli\n"   # anywhere the command's own handlers do not reach
                  "def boom(argv=None):\n"
                  "    raise KeyboardInterrupt\n"
                  "lfsim.cli.main = boom\n")


@pytest.mark.parametrize("setup", [_WHILE_IMPORTING, _WHILE_RUNNING], ids=["importing", "running"])
def test_ctrl_c_while_the_modules_load_is_one_line(setup):
    """The console command runs lfsim inside a guard (``lfsim._entry``): an interrupt during
    the imports, or anywhere the command's own handlers do not reach, is "interrupted", exit
    130, like one later on."""
    import subprocess
    import sys

    code = "import sys\n" + setup + "import lfsim._entry\nsys.exit(lfsim._entry.main())\n"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 130 and r.stderr.strip() == "lfsim: interrupted", (r.returncode, r.stderr)


@pytest.mark.parametrize("content,found", [(b"hello\n", "found text"), (b"", "found an empty file"),
                                           (None, "found a single .npy array")])
def test_a_file_that_is_not_an_npz_archive_is_named_for_what_it_is(tmp_path, content, found):
    """Every npz reader (masks, dictionaries, operators, calibrations, ``lfsim info``) goes
    through one check: a text file or a bare .npy is not reported as "pickled data"."""
    from lfsim.atoms import Dictionary
    from lfsim.data import open_npz
    from lfsim.design.maskfile import load_mask

    p = tmp_path / "x.npz"
    if content is None:
        np.save(tmp_path / "x.npy", np.ones(3))
        (tmp_path / "x.npy").rename(p)
    else:
        p.write_bytes(content)
    for load, what in ((open_npz, "npz"), (load_mask, "mask"), (Dictionary.load, "dictionary")):
        with pytest.raises(LfsimError, match=f"not an? {what} file .*{found}"):
            load(str(p))


def test_sheared_many_shots_is_refused_up_front_with_its_cost():
    """64 shots of a 24x24 sensor: 3136 x 3136 matrices per patch matrix and class -- refused
    before anything large is allocated, the estimate in the message."""
    import time

    from lfsim.capture import simulate_capture
    from lfsim.lightfield import LightField
    from lfsim.optics import get_design
    from lfsim.sensor import SensorModel
    from lfsim.solve import reconstruct

    lf = LightField(np.random.default_rng(0).random((5, 5, 24, 24, 1)).astype(np.float32))
    cap = simulate_capture(lf, get_design("random", shear=0.5, shots=64), SensorModel(read_noise=0.002), 0)
    t = time.perf_counter()
    with pytest.raises(LfsimError, match=r"64 shot\(s\) make 3136 x 3136 .*TFLOP, more than"):
        reconstruct(cap, None, method="sheared-capture", stride=2)
    assert time.perf_counter() - t < 30


def test_an_autocovariance_that_is_not_positive_semidefinite_is_refused(rng):
    """R negated off the centre keeps R[L, L] = 1 and |R| <= 1 but is no autocovariance: the
    covariance of a patch window built from it has negative eigenvalues.  (The Fourier transform
    of the lag window is not the test: the estimates the code makes are truncated
    autocovariances, whose window transform dips 5-25 % below zero, so it would refuse them.)"""
    from scipy.ndimage import gaussian_filter

    from lfsim.atoms.sheared import window_min_eigenvalue

    texture = gaussian_filter(rng.standard_normal((80, 80)), 2.0)
    pr = ShearedPrior(autocovariance(texture, 20, 5.0), 5, [0.0], [1e-3], 0.05)
    S = np.real(np.fft.fft2(np.fft.ifftshift(pr.R)))
    assert S.min() < -1e-3 * S.max() and window_min_eigenvalue(pr.R, 5)[0] >= -1e-9  # a sound prior
    L = pr.lag
    bad = -pr.R
    bad[L, L] = 1.0
    with pytest.raises(LfsimError, match=r"R is not an autocovariance \(not positive semi-definite: the "
                                         r"covariance of a 5x5 window built from it has eigenvalue -"):
        pr.replace(R=bad)


def test_a_fractional_patch_in_a_stored_prior_is_refused(rng, tmp_path):
    R = autocovariance(rng.standard_normal((40, 40)), 10, 5.0)
    pr = ShearedPrior(R, 5, [0.0], [1e-3], 0.05)
    D = Dictionary(dct4(SHAPE), SHAPE, {"kind": "dct"}, sheared=pr)
    D.save(str(tmp_path / "d.npz"))
    assert Dictionary.load(str(tmp_path / "d.npz")).sheared.patch == 5
    z = dict(np.load(tmp_path / "d.npz"))
    h = json.loads(str(z["header"]))
    for patch in (5.5, "5", None):
        h["sheared_prior"]["patch"] = patch
        np.savez(tmp_path / "bad.npz", **{**z, "header": np.array(json.dumps(h))})
        with pytest.raises(LfsimError, match=rf"bad.npz: sheared prior: (the header's )?patch must be an integer "
                                             rf">= 2, got {patch!r}"):
            Dictionary.load(str(tmp_path / "bad.npz"))
