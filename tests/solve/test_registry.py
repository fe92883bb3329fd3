"""Every registered reconstructor behind one protocol: configured at construction, refusing
options it does not take, returning a valid light field and report; the defaults are stated
once and are the same for the Python API and the command line."""

import numpy as np
import pytest

from lfsim.atoms import Dictionary, analytic_dictionary
from lfsim.atoms.sheared import train_sheared_prior
from lfsim.capture import simulate_capture
from lfsim.errors import LfsimError
from lfsim.lightfield import LightField
from lfsim.optics import get_design
from lfsim.sensor import SensorModel
from lfsim.solve import no_angle, reconstruct
from lfsim.solve.reconstruct import DEFAULTS, REGISTRY, Reconstructor, make_reconstructor


def _dictionary(rng):
    D = analytic_dictionary("dct", (5, 5, 3, 3))
    n = D.atoms.shape[0]
    X = (0.4 + rng.uniform(-0.01, 0.01, (400, n))).astype(np.float32)  # training patches: near-flat
    D = Dictionary(D.atoms, D.patch_shape, D.meta, X.T / np.sqrt(400))
    tex = np.broadcast_to(rng.uniform(0.2, 0.6, (1, 1, 24, 24)), (3, 3, 24, 24))
    D.sheared = train_sheared_prior([tex], patch=5, fit_size=24)
    return D


@pytest.fixture(scope="module")
def flat_case():
    rng = np.random.default_rng(0)
    lf = np.full((3, 3, 24, 24, 1), 0.4, np.float32)  # a flat scene: every method gives the photo
    cap = simulate_capture(LightField(lf), get_design("random", shear=0.5), SensorModel(read_noise=0.0), 0)
    return lf, cap, _dictionary(rng)


@pytest.mark.parametrize("method", sorted(REGISTRY))
def test_every_reconstructor_runs_and_reports(method, flat_case):
    lf, cap, D = flat_case
    r = make_reconstructor(method, D, stride=3)
    assert isinstance(r, Reconstructor) and r.name == method
    rec, rep = r.reconstruct(cap)
    assert isinstance(rec, LightField) and rec.data.shape == lf.shape and np.isfinite(rec.data).all()
    assert rep["method"] == method and rep["stride"] == 3 and rep["time_total_s"] >= 0
    photo = no_angle(cap.operator, cap.images)
    assert np.allclose(photo, 0.4, atol=1e-5)
    err = np.abs(rec.data - photo).max()
    assert err < (5e-3 if method == "lmmse" else 1e-4), (method, err)  # the LMMSE shrinks by its noise floor


@pytest.mark.parametrize("method", sorted(REGISTRY))
def test_every_reconstructor_refuses_a_foreign_option(method, flat_case):
    _, _, D = flat_case
    with pytest.raises(LfsimError, match="takes no option"):
        make_reconstructor(method, D, bogus=1)


def test_options_of_one_method_are_refused_by_another(flat_case):
    _, cap, D = flat_case
    with pytest.raises(LfsimError, match="takes no option.*sparsity"):
        reconstruct(cap, D, method="lmmse", sparsity=8)
    with pytest.raises(LfsimError, match="takes no option.*solver"):
        reconstruct(cap, D, solver="omp")  # the default method is not the sparse coder


def test_the_defaults_are_the_command_lines(flat_case):
    from lfsim.cli import build_parser

    _, cap, D = flat_case
    _, rep = reconstruct(cap, D)
    assert rep["method"] == DEFAULTS["method"] and rep["stride"] == DEFAULTS["stride"]
    a = build_parser().parse_args(["reconstruct", "cap", "dct", "-o", "x.exr"])
    assert (a.method, a.stride, a.solver, a.sparsity, a.merge) == tuple(DEFAULTS[k] for k in
                                                                        ("method", "stride", "solver", "sparsity", "merge"))
    _, rep = reconstruct(cap, D, method="atoms")
    assert (rep["solver"], rep["sparsity"], rep["stride"], rep["merge"]) == tuple(DEFAULTS[k] for k in
                                                                                  ("solver", "sparsity", "stride", "merge"))


def test_a_reconstructor_is_validated_at_construction():
    with pytest.raises(LfsimError, match="stride"):
        make_reconstructor("no-angle", stride=0)
    with pytest.raises(LfsimError, match="needs a dictionary"):
        make_reconstructor("lmmse")
    with pytest.raises(LfsimError, match="unknown solver"):
        make_reconstructor("atoms", analytic_dictionary("dct", (5, 5, 3, 3)), solver="magic")


def test_sheared_settings_are_checked_when_the_reconstructor_is_made():
    with pytest.raises(LfsimError, match="still"):
        make_reconstructor("sheared-capture", still=2.0)
    with pytest.raises(LfsimError, match="precision"):
        make_reconstructor("sheared-capture", precision="half")
    with pytest.raises(LfsimError, match="moments=True needs"):
        make_reconstructor("sheared-capture", moments=True)
    r = make_reconstructor("sheared-capture", stride=3, decoys=0)
    assert r.settings.stride == 3 and r.settings.decoys == 0 and r.settings.still == 0.5
