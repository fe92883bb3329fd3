"""Cases from a tenth pass over hostile input: mask files holding NaN or Inf judged by their
range or meaning first, view grids too small for a command's default blamed on an option nobody
gave, a data variable naming nothing left unnamed when the data is then missing, a light field
given as a shot image, folders holding only hidden files, and a study script that exits."""

import json
import shutil

import numpy as np
import OpenEXR
import pytest
from PIL import Image

from lfsim.cli import main
from lfsim.errors import LfsimError, check_array
from lfsim.io import import_lightfield, load_lightfield, write_lightfield
from lfsim.lightfield import LightField
from lfsim.optics.patterns import user_tile
from lfsim.optics.pixelwise import PixelwiseOperator

from .conftest import assert_refused, one_line_error


def _lf(V, U, n=12, C=1, seed=0):
    return LightField(np.random.default_rng(seed).uniform(0.1, 0.9, (V, U, n, n, C)).astype(np.float32))


def _nan(a, value=np.nan, at=(1, 1)):
    a = np.array(a, copy=True)
    a[at] = value
    return a


# -- 1. NaN or Inf in a mask file is named before any check of its range or meaning ------------

_T = np.random.default_rng(3).uniform(0.2, 0.8, (7, 7)).astype(np.float32)
_B = (_T > 0.5).astype(np.float32)
_A = np.random.default_rng(4).uniform(0.2, 0.8, (2, 5, 5)).astype(np.float32)

MASKS = {
    # a binary claim: NaN was "neither 0 nor 1 (an edited or damaged file)"
    "nan_binary": ({"tile": _nan(_B), "binary": True}, "'tile' holds 1 NaN"),
    "nan_meta_binary": ({"tile": _nan(_B), "meta": json.dumps({"binary": True})}, "'tile' holds 1 NaN"),
    "nan_aperture_binary": ({"aperture_codes": _nan((_A > 0.5).astype(np.float32), at=(0, 1, 1)), "binary": True},
                            "'aperture_codes' holds 1 NaN"),
    # a stated tau: -Inf was "its codes transmit -inf on average, less than the tau"
    "neginf_tau": ({"tile": _nan(_T, -np.inf), "tau": np.float64(0.4)}, "'tile' holds 1 Inf"),
    "inf_both_tau": ({"tile": _nan(_nan(_T, np.inf), -np.inf, (2, 2)), "tau": np.float64(0.4)}, "'tile' holds 2 Inf"),
    "nan_tiles_low_tau": ({"tile": _T * 0.5, "tiles": np.stack([_T * 0.5, _nan(_T)]), "tau": np.float64(0.45)},
                          "'tiles' holds 1 NaN"),
    # one tile in 'tiles' was not read at all: its NaN went unnoticed
    "nan_single_tiles": ({"tile": _T, "tiles": _nan(_T)[None]}, "'tiles' holds 1 NaN"),
    "nan_float64": ({"tile": _nan(_nan(_T.astype(np.float64)), 1e300, (0, 0))}, "'tile' holds 1 NaN"),
}


@pytest.mark.parametrize("name", sorted(MASKS))
def test_nan_or_inf_in_a_mask_file_is_named_first(tmp_path, capsys, name):
    arrays, said = MASKS[name]
    write_lightfield(str(tmp_path / "lf.exr"), _lf(5, 5, 24))
    np.savez(tmp_path / "m.npz", **arrays)
    m = str(tmp_path / "m.npz")
    for argv in (["capture", str(tmp_path / "lf.exr"), "-o", str(tmp_path / "c"), "--design", "custom", "--mask", m],
                 ["evaluate", str(tmp_path / "lf.exr"), "--design", "optimised", "--mask", m]):
        assert_refused(tmp_path, capsys, argv, f"{m}: its {said}")


def test_the_mask_reader_names_nan_before_its_own_checks(tmp_path):
    from lfsim.design import load_mask

    np.savez(tmp_path / "m.npz", tile=_nan(_B), binary=True, tau=np.float64(0.9))
    with pytest.raises(LfsimError, match=r"'tile' holds 1 NaN among its 49 values"):
        load_mask(str(tmp_path / "m.npz"))


def test_array_checks_name_nan_before_range_and_overflow():
    with pytest.raises(LfsimError, match="1 NaN"):
        check_array(np.array([[np.nan, 1e300]]), "x", lo=0.0, hi=1.0)
    with pytest.raises(LfsimError, match="contains 1 NaN"):
        user_tile(np.array([[np.nan, 5.0]]))
    with pytest.raises(LfsimError, match="NaN or Inf"):
        PixelwiseOperator(np.full((1, 1, 1, 2, 2), np.nan))
    with pytest.raises(LfsimError, match="beyond float32"):   # was "NaN or Inf": the cast made the Inf
        PixelwiseOperator(np.full((1, 1, 1, 2, 2), 1e300))


@pytest.mark.parametrize("arrays, said", [
    ({"tile": np.zeros((5, 5), np.float32)}, "m.npz: tile lets no light through"),
    ({"tile": np.full((5, 5), 1e-8, np.float32)}, "m.npz: tile: 25 value(s) between 0 and 1e-06"),
    ({"aperture_codes": np.stack([np.ones((5, 5)), np.zeros((5, 5))]).astype(np.float32)},
     "m.npz: the aperture code of shot 1 lets no light through"),
    ({"tile": np.ones((5, 5), np.float32), "tiles": np.stack([np.ones((5, 5)), np.zeros((5, 5))]).astype(np.float32)},
     "m.npz: tile 1 of its 'tiles' lets no light through"),
    ({"tile": _T, "tiles": np.ones((2, 5, 7), np.float32)}, "m.npz: its 'tile' (7, 7) is not the first of its 'tiles'"),
    ({"tile": _T, "tiles": np.ones((3, 7, 7), np.float32), "aperture_codes": _A},
     "holds both 'tiles' (one mask tile per shot) and 'aperture_codes'"),
    ({}, "found an empty zip archive (no arrays)"),
])
def test_mask_file_codes_are_judged_naming_the_file(tmp_path, capsys, arrays, said):
    """A shot of zero aperture codes was captured, into a folder the capture reader refuses; a
    file with both kinds of codes silently dropped its aperture codes; the tile checks did not
    name the file."""
    write_lightfield(str(tmp_path / "lf.exr"), _lf(5, 5, 24))
    np.savez(tmp_path / "m.npz", **arrays)
    argv = ["capture", str(tmp_path / "lf.exr"), "-o", str(tmp_path / "c"), "--design", "custom",
            "--mask", str(tmp_path / "m.npz")]
    assert_refused(tmp_path, capsys, argv, said)


def test_aperture_codes_for_another_view_grid_say_so(tmp_path, capsys):
    write_lightfield(str(tmp_path / "lf.exr"), _lf(5, 5, 24))
    np.savez(tmp_path / "m.npz", aperture_codes=_A[:, :3, :3])
    argv = ["capture", str(tmp_path / "lf.exr"), "-o", str(tmp_path / "c"), "--design", "custom",
            "--mask", str(tmp_path / "m.npz")]
    assert_refused(tmp_path, capsys, argv, "the codes are for 3x3 views: aperture codes hold one weight per view")


# -- 2. a grid too small for a command's default names the grid, not an option never given ------

def _views_folder(d, V, U):
    d.mkdir()
    for v in range(V):
        for u in range(U):
            Image.new("RGB", (12, 12), (40 * v, 40 * u, 90)).save(d / f"view_{v}_{u}.png")
    return d


@pytest.mark.parametrize("kind", ["exr", "folder"])
@pytest.mark.parametrize("command", [["evaluate", "--design", "random"], ["learn", "-o", "d.npz", "--patch", "3"]])
def test_a_grid_too_small_for_the_default_views_describes_the_grid(tmp_path, capsys, monkeypatch, kind, command):
    monkeypatch.chdir(tmp_path)
    src = "lf.exr" if kind == "exr" else "lf"
    if kind == "exr":
        write_lightfield(str(tmp_path / src), _lf(3, 5))
    else:
        _views_folder(tmp_path / src, 3, 5)
    argv = [command[0], src, *command[1:]]
    before = set(tmp_path.iterdir())
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "a 3x5 view grid (3 rows of 5 views)" in err, err
    assert f"central 5x5 views lfsim {command[0]} reads by default" in err and "--views" not in err, err
    assert main(argv + ["--views", "5"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "--views 5 asks for the central 5x5 views" in err and "--views 3 at most" in err
    assert set(tmp_path.iterdir()) == before


def test_the_library_blames_no_option_for_a_small_grid(tmp_path):
    write_lightfield(str(tmp_path / "lf.exr"), _lf(1, 5))
    d = _views_folder(tmp_path / "v", 2, 2)
    for read in (lambda: load_lightfield(str(tmp_path / "lf.exr"), views=5), lambda: import_lightfield(str(d), views=3),
                 lambda: _lf(2, 7).crop_views(3)):
        with pytest.raises(LfsimError) as e:
            read()
        said = str(e.value)
        assert "--views" not in said and "view grid" in said and "views a side are needed" in said


def test_odd_grids_capture_and_reconstruct(tmp_path):
    for V, U in ((1, 5), (5, 1), (2, 2), (1, 1)):
        write_lightfield(str(tmp_path / f"lf{V}{U}.exr"), _lf(V, U, 16))
        assert main(["capture", str(tmp_path / f"lf{V}{U}.exr"), "-o", str(tmp_path / f"c{V}{U}"),
                     "--design", "random"]) == 0
        assert main(["reconstruct", str(tmp_path / f"c{V}{U}"), "dct", "-o", str(tmp_path / f"r{V}{U}.exr")]) == 0


# -- 3. a data variable naming nothing is named when the data is then missing -------------------

def test_a_data_variable_naming_nothing_is_named_when_the_data_is_missing(tmp_path, monkeypatch, capsys):
    from lfsim.data import shared_lightfield

    gone = tmp_path / "no" / "such"
    monkeypatch.setenv("LFSIM_SHARED_LIGHTFIELDS", str(gone))
    with pytest.raises(LfsimError, match=f"LFSIM_SHARED_LIGHTFIELDS={gone} names no folder"):
        shared_lightfield("hci-antinous")
    (tmp_path / "empty").mkdir()
    monkeypatch.setenv("LFSIM_SHARED_LIGHTFIELDS", str(tmp_path / "empty"))
    with pytest.raises(LfsimError, match=f"the folder LFSIM_SHARED_LIGHTFIELDS={tmp_path / 'empty'} names has no "
                                         "hci-antinous/"):
        shared_lightfield("hci-antinous")
    monkeypatch.setenv("LFSIM_SHARED_LIGHTFIELDS", str(gone))
    write_lightfield(str(tmp_path / "lf.exr"), _lf(2, 2, 16))
    assert_refused(tmp_path, capsys, ["evaluate", str(tmp_path / "lf.exr"), "--views", "2", "--dictionary", "pca"],
                   f"LFSIM_SHARED_LIGHTFIELDS={gone} names no folder")


def test_a_tilde_of_no_user_is_one_line(tmp_path, monkeypatch, capsys):
    """``Path.expanduser`` raised RuntimeError ("Could not determine home directory")."""
    from lfsim._paths import cache_root
    from lfsim.data import cache_dir

    monkeypatch.setenv("LFSIM_SHARED_LIGHTFIELDS", "~no-such-user-here/x")
    assert main(["data"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "LFSIM_SHARED_LIGHTFIELDS=~no-such-user-here/x: its ~ names no home folder" in err
    monkeypatch.setenv("LFSIM_CACHE", "~no-such-user-here/x")
    assert cache_root() is None
    with pytest.raises(LfsimError, match="LFSIM_CACHE=~no-such-user-here/x cannot be created or written"):
        cache_dir()


# -- 4. a light field given as a shot image is named for what it is -----------------------------

def _capture(tmp_path, C=3):
    from lfsim.capture import simulate_capture
    from lfsim.optics import get_design
    from lfsim.sensor import SensorModel

    cap = tmp_path / "cap"
    simulate_capture(_lf(5, 5, 24, C), get_design("random"), SensorModel(), 0).save(str(cap))
    return cap


def _exr(path, chans):
    h = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(h, {k: np.full((24, 24), 0.3, np.float32) for k in chans}).write(str(path))


def test_a_light_field_given_as_a_shot_image_is_summarised(tmp_path, capsys):
    cap = _capture(tmp_path)
    (cap / "shot_00.exr").unlink()
    write_lightfield(str(tmp_path / "lf.exr"), _lf(5, 5, 24, 3))
    shutil.copy(tmp_path / "lf.exr", cap / "shot_00.exr")
    for argv in (["reconstruct", str(cap), "dct", "-o", str(tmp_path / "r.exr")], ["info", str(cap)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert one_line_error(err) and "a light field of 5x5 views (75 channels: v0u0.B, v0u0.G, v0u0.R, v0u1.B, ...)" \
            in err and f"lfsim info {cap / 'shot_00.exr'}" in err and "v4u4" not in err and len(err) < 400, err


@pytest.mark.parametrize("chans, said", [
    (["R"], "a shot image needs R, G, B or Y channels; it holds 1 channel(s) (R)"),
    (["R", "G"], "it holds 2 channel(s) (G, R)"),
    ([f"c{i}" for i in range(40)], "it holds 40 channel(s) (c0, c1, c10, c11, ...)"),
    (["v0u0.Y", "v0u1.Y"], "a light field of 2 view layers (2 channels: v0u0.Y, v0u1.Y)"),
])
def test_a_shot_image_without_colour_channels_is_summarised(tmp_path, capsys, chans, said):
    cap = _capture(tmp_path)
    _exr(cap / "shot_00.exr", chans)
    assert_refused(tmp_path, capsys, ["reconstruct", str(cap), "dct", "-o", str(tmp_path / "r.exr")], said)


def test_an_rgba_shot_reads_its_colour_and_info_summarises_channels(tmp_path, capsys):
    cap = _capture(tmp_path)
    _exr(cap / "shot_00.exr", ["R", "G", "B", "A"])
    assert main(["reconstruct", str(cap), "dct", "-o", str(tmp_path / "r.exr")]) == 0
    capsys.readouterr()
    _exr(tmp_path / "many.exr", [f"c{i:02d}" for i in range(40)])
    assert main(["info", str(tmp_path / "many.exr")]) == 0
    assert "40 channel(s) (c00, c01, c02, c03, c04, c05, ...)" in capsys.readouterr().out


# -- 5. a folder holding only hidden files says so ----------------------------------------------

@pytest.mark.parametrize("names, said", [
    ([".v_0_0.png", ".v_0_1.png", ".v_1_0.png", ".v_1_1.png"], "it holds only hidden files (4: .v_0_0.png, .v_0_1.png"),
    (["._x.png", "._y.png"], "it holds only hidden files (2: ._x.png, ._y.png)"),
])
def test_a_folder_of_hidden_views_says_so(tmp_path, capsys, names, said):
    d = tmp_path / "views"
    d.mkdir()
    for n in names:
        Image.new("RGB", (8, 8)).save(d / n, format="PNG")
    for argv in (["import", str(d), "-o", str(tmp_path / "x.exr")], ["info", str(d)],
                 ["learn", str(d), "-o", str(tmp_path / "d.npz")],
                 ["import", str(d), "-o", str(tmp_path / "x.exr"), "--pattern", "v_{v}_{u}.png"]):
        assert_refused(tmp_path, capsys, argv, f"{d}: no view images: {said}")


def test_a_pattern_naming_hidden_files_says_so(tmp_path, capsys):
    d = tmp_path / "views"
    d.mkdir()
    for v in range(2):
        for u in range(2):
            Image.new("RGB", (8, 8)).save(d / f".v_{v}_{u}.png", format="PNG")
    assert_refused(tmp_path, capsys, ["import", str(d), "-o", str(tmp_path / "x.exr"), "--pattern", ".v_{v}_{u}.png"],
                   "pattern '.v_{v}_{u}.png' matches only hidden files (4: .v_0_0.png ...), which are not read as "
                   "views")


def test_hidden_images_beside_other_files_and_folders_of_folders_are_named(tmp_path, capsys):
    d = tmp_path / "views"
    d.mkdir()
    Image.new("RGB", (8, 8)).save(d / ".v_0_0.png", format="PNG")
    (d / "notes.txt").write_text("x\n")
    assert_refused(tmp_path, capsys, ["info", str(d)],
                   "its 1 hidden image file(s) (.v_0_0.png) are not read as views")
    p = tmp_path / "parent"
    (p / "a").mkdir(parents=True)
    (p / "b").mkdir()
    assert_refused(tmp_path, capsys, ["info", str(p)], "it holds only 2 folder(s) (a, b); give the folder that holds")


# -- 6. a study script that exits --------------------------------------------------------------

_STUDY = """
import sys
from lfsim.study import Study, register

@register
class Exits(Study):
    name = "{name}"
    description = "exits"
    def grid(self, full):
        return [{{"a": 1}}]
    def run_cell(self, cell, ctx):
        {body}
"""


def test_a_study_that_calls_sys_exit_is_not_a_finished_study(tmp_path, monkeypatch, capsys):
    """sys.exit(0) in run_cell ended `lfsim study` with status 0 and no results.  (os._exit cannot
    be seen from inside the process: the runner's docstring says so.)"""
    import sys

    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "exits_ten.py").write_text(_STUDY.format(name="exits-ten", body="sys.exit(0)"))
    monkeypatch.setenv("LFSIM_STUDIES", str(tmp_path / "s"))
    sys.modules.pop("lfsim_studies.exits_ten", None)
    try:
        assert main(["study", "exits-ten", "-o", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert one_line_error(err) and "study 'exits-ten': its run_cell exited with 0" in err, err
        assert not (tmp_path / "out" / "findings.md").exists()
    finally:
        sys.modules.pop("lfsim_studies.exits_ten", None)
        from lfsim.study.runner import STUDIES

        STUDIES.pop("exits-ten", None)


def test_an_empty_studies_variable_is_not_set_and_an_empty_folder_is_named(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("LFSIM_STUDIES", "")
    from lfsim.study.runner import studies_dir

    assert studies_dir().name == "studies"
    (tmp_path / "none").mkdir()
    monkeypatch.setenv("LFSIM_STUDIES", str(tmp_path / "none"))
    monkeypatch.setattr("lfsim.study.runner.STUDIES", {})
    assert main(["study", "nosuch"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and f"unknown study 'nosuch': {tmp_path / 'none'} holds no study scripts" in err
