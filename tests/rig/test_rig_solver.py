"""The full pipeline with the sparse solver: a real light field through the non-ideal prototype,
reconstructed with the calibrated and the ideal operator (slow: learns/loads the demo dictionary)."""

import pytest

from lfsim.rig import Prototype

pytestmark = pytest.mark.slow


def test_calibrated_operator_reconstructs_better_than_ideal(shared_lf_dir):
    solve = pytest.importorskip("lfsim.solve")
    from lfsim.rig.compare import compare, solver_reconstructor

    rec = solver_reconstructor(solve.demo_dictionary(verbose=False), solver="omp", sparsity=8, stride=2)
    rep = compare(f"{shared_lf_dir}/hci-antinous", rec, prototype=Prototype.typical(), size=(32, 32), border=4)
    cal, ideal, aligned = (rep[k]["psnr_centre_view"] for k in ("calibrated", "ideal", "aligned"))
    assert cal > ideal + 2
    assert cal > aligned - 1
    assert rep["calibrated"]["psnr_rgb"] > rep["ideal"]["psnr_rgb"]
