"""Folders of view images: layouts recognised by their names, patterns whose grid and index base
come from the file names, errors that name the fix, and one set of import options on every
command that reads a light field."""

import os

import numpy as np
import pytest
from PIL import Image

from lfsim.cli import build_parser, main
from lfsim.errors import LfsimError
from lfsim.io import import_lightfield
from lfsim.io.importers import detect_layout, folder_layout, pattern_layout


def _folder(path, names, size=(6, 8)):
    os.makedirs(path, exist_ok=True)
    for i, n in enumerate(names):   # view i is uniformly grey level i: the order is checkable
        Image.fromarray(np.full(size + (3,), i, np.uint8)).save(os.path.join(path, n))
    return str(path)


def _tm(path, V=7, U=7, pad=2):
    return _folder(path, [f"TM_{v:0{pad}d}_{u:0{pad}d}.png" for v in range(1, V + 1) for u in range(1, U + 1)])


def _grey(lf):
    from lfsim.colour import linear_to_srgb

    return np.round(linear_to_srgb(lf.data[:, :, 0, 0, 0]) * 255).astype(int)


def test_illum_tm_export_is_recognised_by_itself(tmp_path):
    d = _tm(tmp_path / "tm", 7, 5)
    fmt, mapping = detect_layout(d)
    assert fmt == "grid" and mapping[(0, 0)] == "TM_01_01.png" and mapping[(6, 4)] == "TM_07_05.png"
    lf = import_lightfield(d)
    assert lf.shape[:2] == (7, 5)
    assert np.array_equal(_grey(lf), np.arange(35).reshape(7, 5))   # row-major, 1-based names


@pytest.mark.parametrize("names,grid", [
    ([f"lf_{v}_{u}.png" for v in range(1, 4) for u in range(1, 4)], (3, 3)),       # Illum ESLF export, 1-based
    ([f"img_{v}_{u}.png" for v in range(3) for u in range(4)], (3, 4)),           # 0-based
    ([f"view-{v:02d}-{u:02d}.tif" for v in range(1, 3) for u in range(1, 3)], (2, 2)),
])
def test_other_view_grids_are_recognised(tmp_path, names, grid):
    _, _, g = folder_layout(_folder(tmp_path / "f", names))
    assert g == grid


def test_pattern_infers_grid_and_index_base(tmp_path):
    d = _tm(tmp_path / "tm")
    for pattern in ("TM_{v}_{u}.png", "TM_{v:02d}_{u:02d}.png"):   # '{v}' also reads zero-padded names
        m = pattern_layout(d, pattern)
        assert len(m) == 49 and m[(0, 0)] == "TM_01_01.png" and m[(6, 6)] == "TM_07_07.png"
    assert len(pattern_layout(d, "TM_{v}_{u}.png", grid=(7, 7))) == 49   # base 1 inferred with a grid too
    k = _folder(tmp_path / "k", [f"view-{k:02d}.png" for k in range(9)])
    assert pattern_layout(k, "view-{k:02d}.png")[(2, 2)] == "view-08.png"


def test_missing_views_name_the_fix(tmp_path):
    d = _tm(tmp_path / "tm")
    with pytest.raises(LfsimError, match=r"13 of 49 views missing.*give --index-base 1"):
        pattern_layout(d, "TM_{v}_{u}.png", grid=(7, 7), index_base=0)
    with pytest.raises(LfsimError, match=r"span a 7x7 grid: give --grid 7x7"):
        pattern_layout(d, "TM_{v}_{u}.png", grid=(8, 8))
    with pytest.raises(LfsimError, match="no file matches pattern"):
        pattern_layout(d, "view_{v}_{u}.png")
    with pytest.raises(LfsimError, match="must use"):
        pattern_layout(d, "TM_{a}.png")
    with pytest.raises(LfsimError, match="go with --pattern"):
        folder_layout(d, grid=(7, 7))


def test_cli_pattern_without_grid_imports(tmp_path, capsys):
    d = _tm(tmp_path / "tm")
    out = tmp_path / "a.exr"
    assert main(["import", d, "-o", str(out), "--pattern", "TM_{v}_{u}.png"]) == 0
    assert "found pattern layout: 7x7 views" in capsys.readouterr().out
    assert main(["import", d, "-o", str(tmp_path / "b.exr"), "--pattern", "TM_{v}_{u}.png", "--grid", "7x7",
                 "--index-base", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--index-base 1" in err


IMPORT_OPTIONS = ["--pattern", "TM_{v}_{u}.png", "--grid", "7x7", "--index-base", "1", "--linear", "--format", "grid"]


@pytest.mark.parametrize("argv", [
    ["import", "F", "-o", "x.exr"],
    ["learn", "F", "-o", "d.npz"],
    ["capture", "F", "-o", "cap", "--design", "random"],
    ["evaluate", "F"],
    ["info", "F"],
    ["reconstruct", "cap", "dct", "-o", "r.exr", "--truth", "F"],
])
def test_every_command_reading_a_light_field_takes_the_import_options(argv):
    a = build_parser(argv).parse_args(argv + IMPORT_OPTIONS)
    assert (a.pattern, a.grid, a.index_base, a.linear, a.format) == ("TM_{v}_{u}.png", "7x7", 1, True, "grid")
    if argv[0] != "info":
        assert hasattr(a, "scale")


def test_info_and_capture_read_a_folder_through_a_pattern(tmp_path, capsys):
    d = _tm(tmp_path / "tm", 5, 5)
    assert main(["info", d, "--pattern", "TM_{v}_{u}.png"]) == 0
    assert "pattern layout, 5x5 views of 8x6 px" in capsys.readouterr().out
    assert main(["capture", d, "-o", str(tmp_path / "cap"), "--design", "random", "--pattern", "TM_{v}_{u}.png",
                 "--scale", "0.5"]) == 0
    assert "4x3 px" in capsys.readouterr().out
