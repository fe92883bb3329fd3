"""The design and shots studies: grids, summaries and the claim checks (no solves)."""

import sys

import numpy as np
import pytest

from lfsim.study import load_studies


@pytest.fixture(scope="module")
def mods():
    load_studies()
    return sys.modules["lfsim_studies.designs"], sys.modules["lfsim_studies.shots"]


def _row(design, tau, mu, psnr, noise=0.0, scene="a"):
    return {"design": design, "scene": scene, "noise": noise, "tau": tau, "mu": mu, "psnr": psnr,
            "ridge_psnr": psnr - 1, "upsample_psnr": psnr - 5 if design == "lenslet" else None}


def test_design_grid_and_claims_agree_on_paper_like_numbers(mods):
    dm, _ = mods
    cells = dm.Designs().grid(False)
    assert {c["design"] for c in cells} == set(dm.DESIGNS) and len(cells) == len(set(map(str, cells)))
    rows = [_row("lenslet", 1.0, 9.0, 24), _row("coded-aperture", 0.5, 7.0, 26), _row("mura", 0.5, 6.0, 27),
            _row("random", 0.5, 5.0, 28), _row("optimised", 0.5, 4.8, 29), _row("dual-layer", 0.25, 4.5, 27.5),
            _row("open", 1.0, 8.0, 25)]
    summ = dm.summarise(rows)
    f = dm.findings(summ, {}, {"seeds": 2, "random_uniform": [5.1, 5.2], "random_binary": [5.3, 5.4],
                               "optimised": 4.8, "optimised_binary": 4.9})
    text = "\n".join(f)
    assert text.count("DIFFERS") == 0 and text.count("AGREES") == 5
    assert "plain upsampling 19.00 dB" in text


def test_design_claims_report_differences(mods):
    dm, _ = mods
    rows = [_row("lenslet", 1.0, 3.0, 24), _row("random", 0.5, 5.0, 28), _row("optimised", 0.5, 4.8, 27),
            _row("dual-layer", 0.25, 6.0, 27.5)]
    f = dm.findings(dm.summarise(rows), {})
    # lenslet not worst, lenslet among the best mu, dual layer not lower, optimised not the best PSNR
    assert sum(line.startswith("DIFFERS") for line in f) == 4


def test_shots_claims(mods):
    _, sm = mods
    P = {("random", 1): 25, ("random", 2): 27, ("random", 5): 27.5, ("mura", 1): 24, ("mura", 2): 26,
         ("mura", 5): 26.4, ("sos", 1): 23, ("sos", 2): 25, ("sos", 5): 25.3, ("optimised", 1): 27.2,
         ("optimised", 2): 27.6, ("optimised", 5): 27.8}
    table = [{"pattern": k[0], "shots": k[1], "noise": 0.0, "psnr": v} for k, v in P.items()]
    f = sm.shots_findings(table)
    assert sum(line.startswith("AGREES") for line in f) == 4
    P[("random", 5)] = 26.0  # no longer rising
    f = sm.shots_findings([{"pattern": k[0], "shots": k[1], "noise": 0.0, "psnr": v} for k, v in P.items()])
    assert f[0].startswith("DIFFERS")


