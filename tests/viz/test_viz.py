"""Figures (lfsim.viz): what is drawn is the data -- display mapping, mosaics of atoms and views,
the Pareto front -- and every figure is a PNG written by the output rule."""

import numpy as np
import pytest

from lfsim.atoms.dictionary import Dictionary
from lfsim.errors import LfsimError
from lfsim.viz import pareto_front
from lfsim.viz.atoms import atom_mosaic, plot_atoms
from lfsim.viz.plots import epis, line_plot, to_display, view_grid, white_level


def test_display_maps_the_white_level_to_one_through_the_srgb_curve(rng):
    a = rng.uniform(0, 2, (32, 32)).astype(np.float32)
    w = white_level(a)
    assert w == pytest.approx(np.percentile(a, 99.5))
    d = to_display(a, w)
    assert d.min() >= 0 and d.max() == pytest.approx(1.0)
    # sRGB: 18 % grey of the white level displays near 0.46; monotone in the radiance
    assert to_display(np.array([[0.18 * w]]), w)[0, 0] == pytest.approx(0.4614, abs=2e-3)
    order = np.argsort(a.ravel())
    assert np.all(np.diff(d.ravel()[order]) >= -1e-7)
    assert white_level(np.full((4, 4), np.nan)) == 1.0 and np.isfinite(to_display(np.full((2, 2), np.inf))).all()


def test_pareto_front_keeps_exactly_the_points_no_other_dominates(rng):
    t = [1.0, 2.0, 3.0, 0.5, 2.5]
    q = [20.0, 25.0, 24.0, 10.0, 30.0]
    assert list(pareto_front(t, q)) == [3, 0, 1, 4]
    c, v = rng.uniform(0, 1, 200), rng.uniform(0, 1, 200)
    f = set(pareto_front(c, v).tolist())
    for i in range(200):
        dominated = np.any((c <= c[i]) & (v >= v[i]) & ((c < c[i]) | (v > v[i])))
        assert (i in f) == (not dominated)
    with pytest.raises(LfsimError, match="costs vs"):
        pareto_front([1, 2], [1])


def test_atom_mosaic_places_every_ray_where_it_belongs(tmp_path, rng):
    D = Dictionary(rng.standard_normal((3 * 3 * 2 * 4, 20)).astype(np.float32), (3, 3, 2, 4), {"kind": "test"})
    img = atom_mosaic(D, 20)
    # 5 x 4 atoms, each 2 x 4 views of 3 x 3 px with 1-pixel gaps between views, 4 between atoms
    assert img.shape == (4 * (2 * 3 + 1 + 4) + 4, 5 * (4 * 3 + 3 + 4) + 4) and img.min() >= 0 and img.max() <= 1
    one = np.zeros((3, 3, 2, 4), np.float32)
    one[1, 2, 1, 3] = 1.0                      # pixel (1, 2) of view (v=1, u=3) only
    tile = atom_mosaic(Dictionary(one.reshape(-1, 1), (3, 3, 2, 4), {"kind": "test"}), 1, gap=0)
    assert np.argwhere(tile == 1.0).tolist() == [[1 * (3 + 1) + 1, 3 * (3 + 1) + 2]]
    assert plot_atoms(D, str(tmp_path / "a.png")) and (tmp_path / "a.png").stat().st_size > 1000


def test_figures_are_pngs_and_follow_the_output_rule(tmp_path, rng):
    lf = rng.uniform(0, 1, (3, 3, 16, 16, 1)).astype(np.float32)
    paths = [view_grid(tmp_path / "g.png", lf, title="views"),
             epis(tmp_path / "e.png", [lf, lf], ["a", "b"]),
             line_plot(tmp_path / "l.png", {"x": ([1, 2, 3], [3, 1, 2])}, "x", "y")]
    for p in paths:
        with open(p, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    (tmp_path / "notes.png").write_text("not a figure\n")
    with pytest.raises(LfsimError):
        view_grid(tmp_path / "notes.png", lf)  # a file that is not a PNG is never replaced
    assert (tmp_path / "notes.png").read_text() == "not a figure\n"
