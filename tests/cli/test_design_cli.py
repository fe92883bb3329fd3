"""``lfsim optimise-mask``: runs end to end, writes a mask the capture path reads, refuses bad input."""

import numpy as np
import pytest

from lfsim.atoms.dictionary import Dictionary
from lfsim.cli import main
from lfsim.optics import get_design


@pytest.fixture
def dict_file(tmp_path):
    rng = np.random.default_rng(0)
    D = Dictionary(rng.standard_normal((81, 30)).astype(np.float32), (3, 3, 3, 3), {"kind": "test", "sources": ["x"]})
    path = tmp_path / "dict.npz"
    D.save(str(path))
    return path


def test_optimise_mask_command(tmp_path, dict_file, capsys):
    out = tmp_path / "mask.npz"
    rc = main(["optimise-mask", str(dict_file), "-o", str(out), "--tau", "0.5", "--tile", "4", "--binary",
               "--seed", "3", "--restarts", "2", "--iterations", "20"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "binarised" in text and "restart 1" in text and "wrote" in text
    z = np.load(out)
    tile = z["tile"]
    assert tile.shape == (4, 4) and set(np.unique(tile)) <= {0.0, 1.0} and tile.mean() >= 0.5
    assert float(z["tau"]) == 0.5 and z["history"].shape[1] == 4
    op = get_design("optimised", mask_tile=tile).build((3, 3, 8, 8))
    assert op.tau() == pytest.approx(tile.mean(), rel=1e-6)


@pytest.mark.parametrize("design", ["coded-aperture", "dual-layer"])
def test_optimise_other_designs(tmp_path, dict_file, design):
    out = tmp_path / f"{design}.npz"
    tile = ["--tile", "3"] if design == "dual-layer" else []  # a coded aperture has no mask tile to set
    assert main(["optimise-mask", str(dict_file), "-o", str(out), "--kind", design, *tile,
                 "--shots", "2", "--restarts", "1", "--iterations", "10"]) == 0
    z = np.load(out)
    assert z["aperture_codes"].shape == (2, 3, 3)


def test_tau_one_reports_the_open_mask(tmp_path, dict_file, capsys):
    assert main(["optimise-mask", str(dict_file), "-o", str(tmp_path / "m.npz"), "--tau", "1", "--tile", "3"]) == 0
    assert "only the open mask" in capsys.readouterr().out


@pytest.mark.parametrize("args,msg", [(["--tau", "1.5"], "--tau: must be"), (["--tau", "0"], "--tau: must be"),
                                      (["--tile", "0"], "tile")])
def test_bad_input_exits_with_a_reason(tmp_path, dict_file, capsys, args, msg):
    rc = main(["optimise-mask", str(dict_file), "-o", str(tmp_path / "m.npz")] + args)
    assert rc == 2
    err = capsys.readouterr().err
    assert msg in err and err.count("\n") == 1


def test_missing_dictionary(tmp_path, capsys):
    assert main(["optimise-mask", str(tmp_path / "none.npz"), "-o", str(tmp_path / "m.npz")]) == 2
    assert "no such dictionary" in capsys.readouterr().err


def test_a_mask_file_with_one_tile_per_shot_is_a_catalogue_design(tmp_path, capsys):
    """A jointly optimised multi-shot mask file captures as the mask-per-shot design (shot k
    under tile k), which round-trips through the capture folder."""
    from lfsim.io import Capture, write_lightfield
    from lfsim.lightfield import LightField
    from lfsim.optics.designs import MaskPerShot, design_from_dict

    rng = np.random.default_rng(0)
    tiles = rng.random((2, 5, 5)).astype(np.float32) * 0.9 + 0.05
    np.savez(tmp_path / "m.npz", tiles=tiles, tile=tiles[0])
    write_lightfield(str(tmp_path / "lf.exr"), LightField(rng.random((3, 3, 20, 20, 1)).astype(np.float32)))
    assert main(["capture", str(tmp_path / "lf.exr"), "-o", str(tmp_path / "cap"), "--design", "optimised",
                 "--mask", str(tmp_path / "m.npz")]) == 0
    cap = Capture.load(str(tmp_path / "cap"))
    d = design_from_dict(cap.meta["design"])
    assert isinstance(d, MaskPerShot) and d.shots == 2 and cap.images.shape[0] == 2
    ref = MaskPerShot(tiles=tiles.tolist()).build((3, 3, 20, 20))
    assert np.allclose(cap.operator.weights, ref.weights)
    from lfsim.optics import MaskAtOffset

    one = MaskAtOffset(pattern="custom", custom=tiles[1].tolist()).build((3, 3, 20, 20))
    assert np.allclose(ref.weights[1], one.weights[0])  # shot 1 is the mask of tile 1
    assert main(["capture", str(tmp_path / "lf.exr"), "-o", str(tmp_path / "cap3"), "--design", "optimised",
                 "--mask", str(tmp_path / "m.npz"), "--shots", "3"]) == 2
    assert "one per shot" in capsys.readouterr().err
