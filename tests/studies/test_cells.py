"""The camera-design studies' shared kit (lfsim.study.cells): one frozen configuration, one
scoring of a cell."""

import dataclasses
import json

import numpy as np
import pytest

from lfsim.study.cells import DesignsConfig, config, score, sparsity_for


def test_the_configuration_is_frozen_derivable_and_recorded_as_json():
    c = config(False)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.patch = 7
    full = config(True)
    assert (full.patch, full.atoms, full.size) == (11, 5000, 128) and c.patch == 5
    d = dataclasses.replace(c, noises=(0.0,))
    assert d.noises == (0.0,) and c.noises == (0.0, 0.005) and d.scenes == c.scenes
    assert json.loads(json.dumps(c.to_dict()))["scenes"] == list(c.scenes)
    assert DesignsConfig(**dataclasses.asdict(c)) == c


def test_a_cell_is_scored_against_its_truth():
    rng = np.random.default_rng(0)
    lf = rng.uniform(0.2, 0.8, (3, 3, 16, 16, 1)).astype(np.float32)
    perfect = score(lf, lf, 2)
    assert perfect["psnr"] > 100 and perfect["ssim"] == pytest.approx(1.0)
    noisy = score(lf, np.clip(lf + 0.01 * rng.standard_normal(lf.shape).astype(np.float32), 0, 1), 2)
    assert 38 < noisy["psnr"] < 42   # 20 log10(1 / 0.01) = 40 dB


def test_omp_takes_a_quarter_of_the_measurements():
    assert sparsity_for(25) == 6 and sparsity_for(5 * 25) == 31 and sparsity_for(3) == 2
