"""Files and requests that lie about their size: an ``.npz`` whose members inflate far beyond
what it may hold is refused before anything is inflated; a coreset larger than the patches the
training light fields hold is all of those patches, once each; a ``--shots`` that contradicts a
multi-shot mask file is refused naming both (and the default is not taken for a choice)."""

import json
import zipfile

import numpy as np
import pytest
from numpy.lib import format as npf

from lfsim.cli import main
from .conftest import assert_refused


def _bomb(path, member="tile.npy", shape=(4096, 8192), dtype="<f4", data_bytes=None, extra=()):
    """An .npz whose ``member`` is an .npy of ``shape`` zeros, deflated (128 MiB to ~130 KiB);
    ``data_bytes`` writes only that many data bytes (a header that lies)."""
    n = int(np.prod(shape)) * np.dtype(dtype).itemsize if data_bytes is None else data_bytes
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, arr in extra:
            with zf.open(name, "w") as f:
                npf.write_array(f, arr)
        with zf.open(member, "w", force_zip64=True) as f:
            npf.write_array_header_1_0(f, {"descr": dtype, "fortran_order": False, "shape": shape})
            chunk = bytes(1 << 22)
            while n > 0:
                f.write(chunk[:n])
                n -= len(chunk)


@pytest.fixture
def pinned_memory(monkeypatch):
    monkeypatch.setattr("lfsim.errors.available_memory", lambda: 64 * 2**20)


def test_an_npz_bomb_is_refused_before_it_is_inflated(ws, capsys, pinned_memory):
    _bomb("bomb_mask.npz")
    _bomb("bomb_dict.npz", member="atoms.npy", extra=[("header.npy", np.array("{}"))])
    assert (ws / "bomb_mask.npz").stat().st_size < 2**20  # small on disk, 128 MiB inflated
    said = "member 'tile.npy', which inflates to 128 MiB"
    assert_refused(ws, capsys, ["capture", "lf.exr", "--design", "custom", "--mask", "bomb_mask.npz", "-o", "o"],
                   "bomb_mask.npz: member 'tile.npy' inflates to 128 MiB")  # beyond a mask file's own bound
    assert_refused(ws, capsys, ["info", "bomb_mask.npz"], said)
    assert_refused(ws, capsys, ["reconstruct", "cap0", "bomb_dict.npz", "-o", "r.exr"],
                   "bomb_dict.npz: reading member 'atoms.npy', which inflates to 128 MiB")
    # ordinary files still load under the same (small) memory
    from lfsim.atoms import Dictionary
    from lfsim.io import Capture

    assert Dictionary.load("dict.npz").d > 0 and Capture.load("cap0").images.shape[0] == 1


def test_an_npy_header_that_claims_more_than_its_member_holds_is_refused(ws, capsys):
    _bomb("liar.npz", shape=(100000, 100000), data_bytes=64)
    assert_refused(ws, capsys, ["info", "liar.npz"], "liar.npz: member 'tile.npy' says it holds a float32 array "
                                                     "of shape (100000, 100000) (37.3 GiB), but holds only 64 bytes")


def test_an_operator_larger_than_its_capture_is_refused(ws, capsys):
    """The manifest says what the operator may hold (shots x V U H W weights): a member beyond
    that is refused by name, whatever memory the machine has."""
    z = dict(np.load("cap0/operator.npz"))
    np.savez_compressed("cap0/operator.npz", **{**z, "weights": np.zeros((64, 5, 5, 12, 12), np.float64)})
    assert_refused(ws, capsys, ["info", "cap0"], "operator.npz: member 'weights.npy' inflates to 1.76 MiB")


def test_a_coreset_beyond_the_patch_positions_trains_on_every_patch_once(ws, capsys):
    """lf.exr (12x12 px, one channel) holds 8 x 8 = 64 patches of 5 px: a coreset of 500 was
    500 draws (with replacement) of them, each patch repeated; it is now all 64, once each."""
    from lfsim.atoms import Dictionary
    from lfsim.atoms.training import all_patches, patch_positions
    from lfsim.io import load_lightfield

    lf = load_lightfield("lf.exr")
    assert patch_positions([lf], 5) == 64 and len(np.unique(all_patches([lf], 5), axis=0)) == 64
    assert main(["learn", "lf.exr", "-o", "d.npz", "--patch", "5", "--atoms", "20", "--coreset", "500",
                 "--random", "1000", "--epochs", "1", "--sparsity", "2"]) == 0
    out = capsys.readouterr().out
    assert "the coreset (500) is not smaller than the 64 patch positions" in out and "training on all 64" in out
    assert Dictionary.load("d.npz").meta["learner"]["coreset"] == 64
    # more atoms than the patches there are: refused before any training, naming both numbers
    assert_refused(ws, capsys, ["learn", "lf.exr", "-o", "d2.npz", "--patch", "5", "--atoms", "100",
                                "--coreset", "500", "--random", "1000"],
                   "100 atoms from 64 training patches (every 5 px patch the training light fields hold); an atom "
                   "needs patches to be learned from (lower --atoms, or give more or larger light fields)")


def test_shots_that_contradict_a_multi_shot_mask_file_are_refused(ws, capsys):
    tiles = np.random.default_rng(0).uniform(0.05, 0.95, (2, 5, 5)).astype(np.float32)
    np.savez("m2.npz", tiles=tiles, tile=tiles[0], meta=np.array(json.dumps({"shots": 2})))
    for shots in ("1", "3"):
        assert_refused(ws, capsys, ["capture", "lf.exr", "--design", "optimised", "--mask", "m2.npz",
                                    "--shots", shots, "-o", "c"],
                       f"m2.npz: holds 2 tiles, one per shot; --shots is {shots} (drop --shots, or give --shots 2)")
    for extra in ([], ["--shots", "2"]):  # the file's own count, given or not
        assert main(["capture", "lf.exr", "--design", "optimised", "--mask", "m2.npz", *extra, "-o", "c",
                     "--force"]) == 0
        assert "2 shot(s)" in capsys.readouterr().out
    codes = np.random.default_rng(1).uniform(0.1, 0.9, (2, 5, 5)).astype(np.float32)
    np.savez("ap2.npz", aperture_codes=codes)
    # the default --shots is not "--shots 1": the file's two codes are used
    assert main(["capture", "lf.exr", "--design", "optimised", "--mask", "ap2.npz", "-o", "c2"]) == 0
    assert "2 shot(s)" in capsys.readouterr().out
    assert_refused(ws, capsys, ["capture", "lf.exr", "--design", "optimised", "--mask", "ap2.npz", "--shots", "1",
                                "-o", "c3"], "ap2.npz: holds codes for 2 shot(s), --shots is 1")
