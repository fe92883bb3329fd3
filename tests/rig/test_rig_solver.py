"""The paper's workflow with the sparse solver (slow): training light fields from pinhole scans of
real light fields through the non-ideal prototype, a dictionary learned from them, and a held-out
real light field reconstructed with the calibrated and the ideal operator."""

import os

import pytest

from lfsim.rig import Prototype, SimulatedRig

pytestmark = pytest.mark.slow


@pytest.mark.needs_lightfields("lytro1-img0001", "illum-bikes_4_eslf", "hci-antinous")
def test_calibrated_operator_reconstructs_better_than_ideal(shared_lf_dir):
    pytest.importorskip("lfsim.solve")
    from lfsim.atoms.training import learn_dictionary
    from lfsim.rig.compare import compare, solver_reconstructor

    src = [os.path.join(shared_lf_dir, n) for n in ("lytro1-img0001", "illum-bikes_4_eslf")]
    rig = SimulatedRig("random", Prototype.typical(), size=(48, 48), training=src)
    train = rig.training_lightfields()
    d = learn_dictionary(train, patch=5, views=5, atoms=400, coreset_size=4000, epochs=2, seed=0)
    rec = solver_reconstructor(d, method="atoms", solver="omp", sparsity=8, stride=1)  # the paper's method
    rep = compare(os.path.join(shared_lf_dir, "hci-antinous"), rec, prototype=Prototype.typical(), size=(32, 32),
                  border=4)
    cal, ideal, aligned = (rep[k]["psnr_rgb"] for k in ("calibrated", "ideal", "aligned"))
    assert cal > ideal + 3          # measured at 48 x 48: 35.6 vs 30.4 dB
    assert cal > aligned - 0.5      # measured: within 0.05 dB
