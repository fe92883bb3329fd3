"""Cases from a seventh pass over hostile input: a one-view capture, and a many-shot capture whose
residual-level selection alone is beyond the cost bound."""

import os

import numpy as np
import pytest

from lfsim.capture import simulate_capture
from lfsim.lightfield import LightField
from lfsim.optics import get_design
from lfsim.sensor import SensorModel
from lfsim.solve import reconstruct

from .conftest import assert_refused


def test_a_one_view_capture_reconstructs_to_its_photo(tmp_path, capsys):
    """One view has no parallax: every method gives a writable light field (the no-angle
    baseline was a read-only broadcast for one view, and clipping it raised)."""
    rng = np.random.default_rng(3)
    lf = LightField(rng.uniform(0.1, 0.9, (1, 1, 16, 16, 1)).astype(np.float32))
    cap = simulate_capture(lf, get_design("random"), SensorModel(read_noise=0.0), 0)
    for method in ("no-angle", "sheared-capture"):
        rec, _ = reconstruct(cap, None, method=method)
        assert rec.data.shape == (1, 1, 16, 16, 1) and rec.data.flags.writeable and np.isfinite(rec.data).all()
    w = cap.operator.weights[0, 0, 0]
    ok = w > 0.2 * w.max()  # where the mask passes enough light (not filled in), the photo is the light field
    photo, _ = reconstruct(cap, None, method="no-angle")
    assert np.allclose(photo.data[0, 0, ..., 0][ok], lf.data[0, 0, ..., 0][ok], rtol=1e-4, atol=1e-5)


def test_the_residual_levels_selection_counts_in_the_cost_bound(tmp_path, capsys):
    """64 shots of a 12 x 12 sensor: the residual level's selection alone (3136 x 3136
    eigen-decompositions) is beyond the bound, refused up front with its cost."""
    rng = np.random.default_rng(4)
    lf = LightField(rng.uniform(0.1, 0.9, (5, 5, 12, 12, 1)).astype(np.float32))
    simulate_capture(lf, get_design("random", shots=64), SensorModel(read_noise=0.002), 0).save(str(tmp_path / "c64"))
    assert_refused(tmp_path, capsys, ["reconstruct", str(tmp_path / "c64"), "dct", "-o", str(tmp_path / "r.exr")],
                   "TFLOP")


def test_library_environment_variables_are_checked_before_their_libraries_load(base, tmp_path, capsys, monkeypatch):
    """NUMBA_NUM_THREADS=0 failed inside numba's import (a traceback); now one line before any
    module loads.  An unknown MPLBACKEND no longer matters: lfsim writes figure files with Agg."""
    for bad in ("0", "-3", "many"):
        monkeypatch.setenv("NUMBA_NUM_THREADS", bad)
        assert_refused(tmp_path, capsys, ["info", str(base / "cap0")], "NUMBA_NUM_THREADS must be an integer")
    monkeypatch.delenv("NUMBA_NUM_THREADS")
    monkeypatch.setenv("MPLBACKEND", "bogus")
    from lfsim.cli import main

    out = tmp_path / "atoms.png"
    assert main(["learn", str(base / "lf.exr"), "-o", str(tmp_path / "d.npz"), "--patch", "3", "--atoms", "20",
                 "--coreset", "100", "--epochs", "1", "--figure", str(out)]) == 0
    assert out.stat().st_size > 0


def test_a_spectral_render_variant_is_refused_by_name(monkeypatch):
    """lfsim's scenes are RGB (their textures are linear RGB data): a spectral or polarised
    variant failed deep inside Mitsuba; it is refused naming the usable ones."""
    import mitsuba as mi

    from lfsim.errors import LfsimError
    from lfsim.render.setup import choose_variant

    spectral = [v for v in mi.variants() if "spectral" in v.split("_")]
    if not spectral:
        import pytest

        pytest.skip("this Mitsuba has no spectral variant")
    monkeypatch.setenv("LFSIM_VARIANT", spectral[0])
    import pytest

    with pytest.raises(LfsimError, match="RGB or mono variant; built here"):
        choose_variant()


def test_an_empty_mask_tile_is_refused_in_one_line(base, tmp_path, capsys):
    """A (0, 0) tile printed numpy's empty-mean warnings before its error; refused on load."""
    np.savez(tmp_path / "empty.npz", tile=np.zeros((0, 0), np.float32), tau=np.float64(0.5))
    assert_refused(tmp_path, capsys, ["capture", str(base / "lf.exr"), "-o", str(tmp_path / "c"), "--design", "custom",
                                      "--mask", str(tmp_path / "empty.npz")], "non-empty numeric array")


def test_a_render_variant_whose_backend_does_not_run_here_is_refused(monkeypatch):
    """LFSIM_VARIANT=cuda_ad_rgb without a GPU failed inside Mitsuba; refused naming the backend."""
    import mitsuba as mi
    import pytest

    from lfsim.errors import LfsimError
    from lfsim.render import setup

    if "cuda_ad_rgb" not in mi.variants():
        pytest.skip("this Mitsuba has no CUDA variant")
    monkeypatch.setattr(setup, "probe_backends", lambda **kw: {"cuda": False, "llvm": False})
    monkeypatch.setenv("LFSIM_VARIANT", "cuda_ad_rgb")
    with pytest.raises(LfsimError, match="its cuda backend does not run here"):
        setup.choose_variant()


@pytest.mark.parametrize("entry", ["../victim.txt", "{victim}", "link/f.txt", "sub/../../victim.txt"])
def test_a_stamp_recording_paths_outside_its_folder_deletes_nothing(base, tmp_path, capsys, entry):
    """A forged stamp listed ``../victim.txt`` (or an absolute path: an endless loop) as a file
    lfsim wrote, and ``--force`` deleted it outside the folder; now such a stamp makes the folder
    not lfsim's: refused, nothing anywhere removed."""
    from lfsim.cli import main

    assert main(["capture", str(base / "lf.exr"), "-o", str(tmp_path / "evil"), "--design", "random"]) == 0
    capsys.readouterr()
    victim = tmp_path / "victim.txt"
    victim.write_text("data\n")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "f.txt").write_text("x\n")
    os.symlink("../out", tmp_path / "evil" / "link")
    (tmp_path / "evil" / ".lfsim-folder").write_text(
        "written by lfsim; manifest capture.json\nfile capture.json\nfile operator.npz\nfile shot_00.exr\n"
        f"file {entry.format(victim=victim)}\n")
    assert_refused(tmp_path, capsys, ["capture", str(base / "lf.exr"), "-o", str(tmp_path / "evil"), "--design",
                                      "random", "--force"], "records paths outside the folder")
    assert victim.read_text() == "data\n" and (tmp_path / "out" / "f.txt").exists()


def test_the_demo_never_takes_an_unstamped_folder_of_its_file_names(tmp_path, capsys):
    """A user's folder holding a file named like the demo's (groundtruth.exr) was taken for the
    demo's and overwritten without --force; a folder is the demo's only with lfsim's stamp."""
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "groundtruth.exr").write_bytes(b"the user's own file")
    assert_refused(tmp_path, capsys, ["demo", "--quick", "-o", str(mine)], "not a folder lfsim wrote")
    assert (mine / "groundtruth.exr").read_bytes() == b"the user's own file"


def test_an_import_grid_or_index_base_that_would_drop_views_is_refused(tmp_path, capsys):
    """--grid 2x2 over a 3x3 {v}/{u} set kept the top-left corner, --index-base 1 over 0-based
    names dropped row and column 0, both without a word (a {k} pattern already refused)."""
    from PIL import Image

    (tmp_path / "v").mkdir()
    rng = np.random.default_rng(0)
    for a in range(3):
        for b in range(3):
            Image.fromarray(rng.integers(20, 230, (8, 8, 3), dtype=np.uint8)).save(tmp_path / "v" / f"lf_{a}_{b}.png")
    args = ["import", str(tmp_path / "v"), "-o", str(tmp_path / "o.exr"), "--pattern", "lf_{v}_{u}.png"]
    assert_refused(tmp_path, capsys, args + ["--grid", "2x2"], "finds 3x3 views but --grid 2x2")
    assert_refused(tmp_path, capsys, args + ["--index-base", "1"], "below --index-base 1")
    from lfsim.cli import main

    assert main(args) == 0


@pytest.mark.parametrize("link", [os.symlink, os.link])
def test_a_scan_linked_to_another_offsets_scan_is_refused(base, tmp_path, capsys, link):
    """A calibration scan replaced by a (hard or symbolic) link to another offset's scan passed
    rig check: two offsets were calibrated from one frame.  Names that are one file are refused."""
    import json as _json
    import shutil

    rig = tmp_path / "rig"
    shutil.copytree(base / "rig0", rig, symlinks=True)
    spec = _json.loads((rig / "rig.json").read_text())
    frames = next(iter(spec["calibration"]["scans"].values()))
    a, b = frames[0]["file"], frames[1]["file"]
    os.unlink(rig / a)
    link(os.path.relpath(rig / b, (rig / a).parent) if link is os.symlink else rig / b, rig / a)
    assert_refused(tmp_path, capsys, ["rig", "check", str(rig)], "is the same file as")


@pytest.mark.parametrize("argv", [["evaluate", "{lf}", "--json", "", "--method", "no-angle"],
                                  ["evaluate", "{lf}", "-o", "", "--method", "no-angle"],
                                  ["designs", "--json", ""], ["study", ""], ["study", "compression", "-o", ""],
                                  ["reconstruct", "{cap}", "", "-o", "{tmp}/r.exr"]])
def test_an_empty_path_or_name_is_refused_not_taken_as_absent(base, tmp_path, capsys, argv):
    """'--json ""', '-o ""' and an empty study or dictionary name were taken as absent (the
    option ignored, the study list printed, the output written to a default place)."""
    argv = [a.format(lf=base / "lf.exr", cap=base / "cap0", tmp=tmp_path) for a in argv]
    assert_refused(tmp_path, capsys, argv, "is empty; give a path or name")


def test_scheduler_runs_the_sheared_default_and_is_refused_where_unused(base, tmp_path, capsys):
    """--scheduler was refused for sheared-capture as "the sparse coder", though its classes run
    on Dask (same bits as in-process); it is passed on, and refused by its own name elsewhere."""
    from lfsim.cli import main
    from lfsim.io import read_lightfield

    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    assert main(["reconstruct", str(base / "cap0"), "dct", "-o", str(a)]) == 0
    assert main(["reconstruct", str(base / "cap0"), "dct", "-o", str(b), "--scheduler", "threads"]) == 0
    assert np.array_equal(read_lightfield(str(a)).data, read_lightfield(str(b)).data)
    assert_refused(tmp_path, capsys, ["reconstruct", str(base / "cap0"), "dct", "-o", str(tmp_path / "c.exr"),
                                      "--method", "lmmse", "--scheduler", "threads"], "runs the atoms and sheared methods")
