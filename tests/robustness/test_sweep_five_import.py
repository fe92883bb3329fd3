"""Cases from a fifth pass over hostile input: view folders whose indices, integer depth, file-name
patterns or values the importer must refuse or read right."""

import os
import re
import warnings

import numpy as np
import pytest
from PIL import Image

from lfsim.cli import main
from lfsim.colour import srgb_to_linear
from lfsim.errors import LfsimError
from lfsim.io import import_lightfield
from lfsim.io.importers import MAX_GRID, folder_layout

from .conftest import one_line_error


def _views(folder, names, values, mode=None, size=(4, 4)):
    """One uniform view per name (``values[i]`` in view ``i``) of numpy type ``values.dtype``."""
    os.makedirs(folder, exist_ok=True)
    for n, x in zip(names, values):
        Image.fromarray(np.full(size, x, values.dtype), mode=mode).save(os.path.join(folder, n))
    return str(folder)


def _refused(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and message in err, err


@pytest.mark.parametrize("names,argv,message", [
    (["img_0_0.png", "img_200_200.png"], [],
     "img_200_200.png makes a 201x201 view grid, more than 64 views a side"),
    (["out_0_0_1_1_.png", "out_999_3_1_1_.png"], [], "out_999_3_1_1_.png makes a 1000x4 view grid"),
    (["img_0_0.png", "img_200_200.png"], ["--pattern", "img_{v}_{u}.png"],
     "pattern 'img_{v}_{u}.png': img_200_200.png makes a 201x201 view grid, more than 64 views a side"),
    (["v-0.png", "v-99999.png"], ["--pattern", "v-{k}.png"],
     "v-99999.png (index 99999) makes 100000 views, more than a 64x64 grid holds"),
    (["v-0.png", "v-99999.png"], ["--pattern", "v-{k}.png", "--grid", "4x4"], "more than a 64x64 grid holds"),
])
def test_a_grid_of_more_than_64_views_a_side_is_refused_before_it_is_enumerated(tmp_path, capsys, names, argv,
                                                                                 message):
    d = _views(tmp_path / "f", names, np.zeros(len(names), np.uint8), size=(1, 1))
    _refused(capsys, ["info", d, *argv], message)
    _refused(capsys, ["import", d, "-o", str(tmp_path / "x.exr"), *argv], message)
    assert not os.path.exists(tmp_path / "x.exr")


def test_the_grid_bound_is_64_views_a_side(tmp_path):
    d = _views(tmp_path / "row", [f"img_0_{u}.png" for u in range(MAX_GRID)], np.zeros(MAX_GRID, np.uint8), size=(1, 1))
    assert folder_layout(d)[2] == (1, 64)
    _views(d, ["img_0_64.png"], np.zeros(1, np.uint8), size=(1, 1))
    with pytest.raises(LfsimError, match="img_0_64.png makes a 1x65 view grid, more than 64 views a side"):
        folder_layout(d)


def test_32_bit_integer_views_are_fractions_of_the_int32_range(tmp_path):
    d = _views(tmp_path / "i32", [f"img_{v}_{u}.tif" for v in range(3) for u in range(3)],
               np.full(9, 10**9, np.int32), mode="I")
    x = 10**9 / (2**31 - 1)
    assert np.allclose(import_lightfield(d, srgb=False).data, x, rtol=1e-6)
    assert np.allclose(import_lightfield(d).data, srgb_to_linear(np.float32(x)), rtol=1e-6)
    full = _views(tmp_path / "full", [f"img_{v}_{u}.tif" for v in range(2) for u in range(2)],
                  np.full(4, 2**31 - 1, np.int32), mode="I")
    assert np.allclose(import_lightfield(full, srgb=False).data, 1.0)
    u16 = _views(tmp_path / "u16", [f"img_{v}_{u}.tif" for v in range(2) for u in range(2)],
                 np.full(4, 40000, np.uint16))
    assert np.allclose(import_lightfield(u16, srgb=False).data, 40000 / 65535)   # 16-bit views as before


def test_negative_integer_views_are_refused(tmp_path, capsys):
    d = _views(tmp_path / "neg", [f"img_{v}_{u}.tif" for v in range(3) for u in range(3)],
               np.array([5, 5, 5, -7, 5, 5, 5, 5, 5], np.int32), mode="I")
    _refused(capsys, ["import", d, "-o", str(tmp_path / "x.exr")],
             "img_1_0.tif: an integer image must hold values >= 0 (found -7); convert it first")


@pytest.mark.parametrize("spec", ["x", "X", "o", "b", "03d", "02x", "#x", "#06b", "d", ""])
def test_a_pattern_field_is_read_in_the_base_its_format_names(tmp_path, spec):
    field = "{k:" + spec + "}" if spec else "{k}"
    d = _views(tmp_path / "k", [f"view-{format(k, spec)}.png" for k in range(25)], np.arange(25, dtype=np.uint8) * 10)
    lf = import_lightfield(d, pattern=f"view-{field}.png", grid=(5, 5), srgb=False)
    assert np.array_equal(np.round(lf.data[:, :, 0, 0, 0] * 255).astype(int), np.arange(0, 250, 10).reshape(5, 5))
    assert import_lightfield(d, pattern=f"view-{field}.png", srgb=False).shape[:2] == (5, 5)


@pytest.mark.parametrize("spec", [">3", ",", "+d", "n", "c", "_x", " d"])
def test_a_pattern_field_format_that_cannot_be_read_back_is_refused(tmp_path, capsys, spec):
    d = _views(tmp_path / "k", [f"view-{k}.png" for k in range(4)], np.zeros(4, np.uint8))
    _refused(capsys, ["import", d, "-o", str(tmp_path / "x.exr"), "--pattern", "view-{k:" + spec + "}.png"],
             "cannot read field {k:" + spec + "} back from file names; use d, x, X, o or b")


@pytest.mark.parametrize("value,found", [(np.nan, "found nan"), (np.inf, "found inf"), (-np.inf, "found -inf"),
                                         (2.0, "found [2, 2]")])
def test_a_float_view_out_of_range_gets_one_line_and_no_warning(tmp_path, capsys, value, found):
    d = _views(tmp_path / "f", [f"img_{v}_{u}.tif" for v in range(3) for u in range(3)],
               np.full(9, value, np.float32), mode="F")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(LfsimError, match=re.escape(f"a float image must hold values in [0, 1] ({found})")):
            import_lightfield(d)
    _refused(capsys, ["import", d, "-o", str(tmp_path / "x.exr")], found)


def test_an_import_is_refused_from_its_first_views_header_when_it_cannot_fit(tmp_path, monkeypatch):
    """A small PNG can decode to gigabytes: the decoded views are estimated from one header
    before any is decoded."""
    import lfsim.errors as E

    d = tmp_path / "big"
    d.mkdir()
    for v in range(2):
        for u in range(2):
            Image.fromarray(np.zeros((64, 64, 3), np.uint8)).save(d / f"img_{v}_{u}.png")
    assert import_lightfield(str(d)).shape == (2, 2, 64, 64, 3)
    monkeypatch.setattr(E, "available_memory", lambda: 100_000)
    with pytest.raises(LfsimError, match="importing 4 views of 64x64 px .* needs about"):
        import_lightfield(str(d))
