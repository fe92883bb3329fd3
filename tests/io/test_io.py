import os

import numpy as np
import pytest

from lfsim import Geometry, LightField
from lfsim.errors import LfsimError
from lfsim.io import Capture, import_lightfield, read_image, read_lightfield, write_image, write_lightfield
from lfsim.io.importers import linear_to_srgb, pattern_layout, srgb_to_linear
from lfsim.optics import get_design


def test_exr_round_trip_is_bit_exact(tmp_path, rng):
    for C in (1, 3):
        data = (rng.random((3, 4, 9, 11, C)) * 100).astype(np.float32)
        data[0, 0, 0, 0, 0] = 1e-30
        lf = LightField(data, Geometry(focus=0.5, aperture=0.005, source={"scene": "x"}))
        p = tmp_path / f"lf{C}.exr"
        write_lightfield(str(p), lf)
        back = read_lightfield(str(p))
        assert back.data.tobytes() == lf.data.tobytes()
        assert back.geometry == lf.geometry


def test_exr_layers_are_named_per_view(tmp_path):
    import OpenEXR

    write_lightfield(str(tmp_path / "a.exr"), LightField(np.ones((2, 3, 4, 5, 3))))
    f = OpenEXR.File(str(tmp_path / "a.exr"), separate_channels=True)
    names = set(f.channels())
    assert {"v0u0.R", "v1u2.B"} <= names and len(names) == 18


def test_corrupt_and_missing_exr(tmp_path):
    with pytest.raises(LfsimError, match="no such file"):
        read_lightfield(str(tmp_path / "missing.exr"))
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"not an exr at all")
    with pytest.raises(LfsimError, match="not a readable OpenEXR"):
        read_lightfield(str(bad))
    write_lightfield(str(tmp_path / "ok.exr"), LightField(np.ones((2, 2, 8, 8, 3))))
    raw = (tmp_path / "ok.exr").read_bytes()
    (tmp_path / "trunc.exr").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(LfsimError):
        read_lightfield(str(tmp_path / "trunc.exr"))
    write_image(str(tmp_path / "img.exr"), np.ones((4, 4, 3)))
    with pytest.raises(LfsimError, match="not an lfsim light field"):
        read_lightfield(str(tmp_path / "img.exr"))


def test_image_round_trip(tmp_path, rng):
    img = rng.random((7, 5, 3)).astype(np.float32)
    write_image(str(tmp_path / "i.exr"), img, {"a": 1})
    back, meta = read_image(str(tmp_path / "i.exr"))
    assert back.tobytes() == img.tobytes() and meta["a"] == 1


def test_capture_folder_round_trip(tmp_path, rng):
    lf = rng.random((5, 5, 12, 14, 3)).astype(np.float32)
    op = get_design("mura", shots=2).build(lf.shape)
    cap = Capture(op.forward(lf), op, {"design": "mura"})
    cap.save(str(tmp_path / "cap"))
    back = Capture.load(str(tmp_path / "cap"))
    assert back.images.tobytes() == cap.images.tobytes()
    assert np.array_equal(back.operator.weights, op.weights) and back.operator.period == op.period
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".tmp")]
    with pytest.raises(LfsimError, match="missing"):
        os.remove(tmp_path / "cap" / "operator.npz")
        Capture.load(str(tmp_path / "cap"))
    with pytest.raises(LfsimError, match="NaN"):
        Capture(np.full(op.oshape + (3,), np.nan), op)
    with pytest.raises(LfsimError, match="do not match"):
        Capture(np.zeros((2, 3, 3, 3)), op)


def test_srgb_round_trip():
    x = np.linspace(0, 1, 101, dtype=np.float32)
    assert np.allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-5)


def _write_pngs(folder, names, rng, size=(6, 8)):
    from PIL import Image

    os.makedirs(folder, exist_ok=True)
    for n in names:
        Image.fromarray((rng.random(size + (3,)) * 255).astype(np.uint8)).save(os.path.join(folder, n))


def test_generic_patterns(tmp_path, rng):
    _write_pngs(tmp_path / "k", [f"view-{k:02d}.png" for k in range(1, 10)], rng)
    lf = import_lightfield(str(tmp_path / "k"), pattern="view-{k:02d}.png", index_base=1)
    assert lf.shape == (3, 3, 6, 8, 3)
    _write_pngs(tmp_path / "vu", [f"img_{v}_{u}.png" for v in range(2) for u in range(4)], rng)
    lf = import_lightfield(str(tmp_path / "vu"), pattern="img_{v}_{u}.png", grid=(2, 4))
    assert lf.shape == (2, 4, 6, 8, 3)
    with pytest.raises(LfsimError, match="missing"):
        pattern_layout(str(tmp_path / "vu"), "img_{v}_{u}.png", (3, 4))
    assert import_lightfield(str(tmp_path / "vu")).shape == (2, 4, 6, 8, 3)  # a 0-based v_u grid is recognised
    _write_pngs(tmp_path / "odd", ["a.png", "b.png"], rng)
    with pytest.raises(LfsimError, match="unknown layout"):
        import_lightfield(str(tmp_path / "odd"))


def test_import_keeps_row_major_order(tmp_path):
    from PIL import Image

    os.makedirs(tmp_path / "h")
    for k in range(9):
        Image.fromarray(np.full((4, 4, 3), k * 20, np.uint8)).save(tmp_path / "h" / f"input_Cam{k:03d}.png")
    lf = import_lightfield(str(tmp_path / "h"))
    srgb = np.round(linear_to_srgb(lf.data[:, :, 0, 0, 0]) * 255)
    assert np.array_equal(srgb, np.arange(9).reshape(3, 3) * 20)


@pytest.mark.parametrize("name,fmt,grid", [
    pytest.param(n, f, g, marks=pytest.mark.needs_lightfields(n))
    for n, f, g in [("hci-antinous", "hci", (9, 9)), ("illum-bikes_4_eslf", "grid", (8, 8)),
                    ("lytro1-img0001", "lytro", (10, 10))]])
def test_import_shared_light_fields(shared_lf_dir, name, fmt, grid):
    lf = import_lightfield(os.path.join(shared_lf_dir, name), views=5, scale=0.25)
    src = lf.geometry.source
    assert src["format"] == fmt and tuple(src["grid"]) == grid
    assert lf.V == lf.U == 5 and lf.C == 3
    assert 0 <= lf.data.min() and lf.data.max() <= 1


def _read_pfm(path):
    with open(path, "rb") as f:
        kind = f.readline().strip()
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        data = np.frombuffer(f.read(), "<f4" if scale < 0 else ">f4")
    return np.flipud(data.reshape(h, w, 3 if kind == b"PF" else 1)[..., 0])


@pytest.mark.needs_lightfields("hci-antinous")
def test_hci_parallax_sign(shared_lf_dir):
    """View right of centre = centre shifted by +d (the conventions block), d from HCI's ground truth."""
    folder = os.path.join(shared_lf_dir, "hci-antinous")
    lf = import_lightfield(folder, views=3)
    d = _read_pfm(os.path.join(folder, "gt_disp_lowres.pfm"))
    for lo, hi in ((-3.0, -2.2), (1.0, 2.0)):
        region = (d > lo) & (d < hi)
        c, r = lf.data[1, 1, ..., 1], lf.data[1, 2, ..., 1]
        errs = {s: np.abs(np.roll(c, -s, axis=1) - r)[region].mean() for s in range(-4, 5)}
        assert lo - 0.5 <= min(errs, key=errs.get) <= hi + 0.5


def test_capture_files_that_lie_are_refused(tmp_path, rng):
    from lfsim.capture import simulate_capture
    from lfsim.io import Capture
    from lfsim.lightfield import LightField
    from lfsim.optics import get_design
    from lfsim.sensor import IDEAL

    lf = LightField(rng.uniform(0.1, 0.9, (3, 3, 22, 22, 1)).astype(np.float32))
    cap = simulate_capture(lf, get_design("random", tile=5), IDEAL)
    good = tmp_path / "good"
    cap.save(str(good))
    Capture.load(str(good))

    def tamper(name, **arrays):
        d = tmp_path / name
        cap.save(str(d))
        z = dict(np.load(d / "operator.npz"))
        z.update(arrays)
        np.savez_compressed(d / "operator.npz", **z)
        return str(d)

    w = cap.operator.weights
    with pytest.raises(LfsimError, match="do not repeat with its stated period 4x4"):
        Capture.load(tamper("period", period=np.array([4, 4])))
    with pytest.raises(LfsimError, match="let no light through"):
        Capture.load(tamper("zero", weights=np.zeros_like(w)))
    with pytest.raises(LfsimError, match="negative"):
        Capture.load(tamper("neg", weights=w - 1.0))
    bad = tmp_path / "negimg"
    Capture(-cap.images - 0.5, cap.operator, cap.meta).save(str(bad))
    with pytest.raises(LfsimError, match="sensor images go negative"):
        Capture.load(str(bad))


def test_one_scale_bound_for_the_parser_the_importer_and_resample(tmp_path, rng):
    """``import --scale 8`` is inside the command line's (0, 16]; the importer and
    ``LightField.resample`` take the same bound (:data:`lfsim.lightfield.MAX_SCALE`)."""
    from lfsim.cli import SCALE
    from lfsim.lightfield import MAX_SCALE

    assert SCALE.hi == MAX_SCALE
    _write_pngs(tmp_path / "vu", [f"img_{v}_{u}.png" for v in range(2) for u in range(2)], rng, size=(3, 4))
    assert import_lightfield(str(tmp_path / "vu"), pattern="img_{v}_{u}.png", grid=(2, 2), scale=8).shape == (2, 2, 24, 32, 3)
    with pytest.raises(LfsimError, match=r"\(0, 16\]"):
        import_lightfield(str(tmp_path / "vu"), pattern="img_{v}_{u}.png", grid=(2, 2), scale=17)
