"""Cases from an eleventh pass over hostile input, rig side: a mask whose tile period equals the
pinhole spacing (every pinhole of a scan shows one code, some scans nearly black codes), a
binning whose raw sensor cannot fit in memory, the baselines beside rig compare's scores, fully
saturated capture shots, and an interrupted training export."""

import json
import shutil

import numpy as np
import pytest

from lfsim.cli import main
from lfsim.errors import LfsimError
from lfsim.rig import FolderRig, Prototype, SimulatedRig

from .conftest import assert_refused, one_line_error


# -- 1. a tile period equal to the pinhole spacing ------------------------------------------------

@pytest.mark.parametrize("preset, shots", [("typical", 2), ("ideal", 2), ("typical", 3)])
def test_a_tile_of_the_pinhole_spacing_records_and_calibrates(base, tmp_path, capsys, preset, shots):
    """With a 5-macropixel tile and pinholes 5 apart, every pinhole of a scan shows the same code;
    a scan whose code is nearly black brings nearly no light by design.  It was refused as unlit,
    so the simulated prototype refused its own sound recording."""
    out = tmp_path / "g"
    argv = ["rig", "simulate", str(base / "lf.exr"), "--size", "16", "16", "-o", str(out), "--shots", str(shots),
            "--tile", "5", "--preset", preset, "--dark-frames", "1"]
    assert main(argv) == 0, capsys.readouterr().err
    assert main(["rig", "calibrate", str(out), "-o", str(tmp_path / "cal.npz")]) == 0, capsys.readouterr().err


# -- 2. a binning whose raw sensor does not fit ---------------------------------------------------

def test_the_raw_sensor_and_its_memory_are_stated_before_recording(base, tmp_path, capsys):
    assert main(["rig", "simulate", str(base / "lf.exr"), "--size", "12", "12", "-o", str(tmp_path / "g"), "--views",
                 "3", "--binning", "2", "--dark-frames", "0"]) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "recording: raw sensor 24x24 px (12x12 px binned 2x), about " in out
    assert out.index("working memory") < out.index("recorded ")


def test_a_recording_that_does_not_fit_is_refused_with_its_estimate(base, tmp_path, capsys, monkeypatch):
    """--binning 64 ran over two minutes at 4 GB and more, its cost stated nowhere."""
    import lfsim.errors

    def record(*a, **k):
        raise AssertionError("recorded a prototype that does not fit in memory")

    monkeypatch.setattr(SimulatedRig, "record", record)
    monkeypatch.setattr(lfsim.errors, "available_memory", lambda: 2 ** 20)
    argv = ["rig", "simulate", str(base / "lf.exr"), "--size", "12", "12", "-o", str(tmp_path / "g"), "--views", "3",
            "--binning", "16"]
    assert_refused(tmp_path, capsys, argv, "at binning 16 (12x12 px binned) on 192x192 raw px and 3x3 views "
                                           "needs about ")
    assert not (tmp_path / "g").exists()
    with pytest.raises(LfsimError, match="on 192x192 raw px and 3x3 views needs about .* of memory"):
        SimulatedRig("random", Prototype.ideal(views=3, binning=16), size=(12, 12))


def test_a_binning_beyond_what_the_optics_resolve_is_refused_with_the_reason(base, tmp_path, capsys):
    argv = ["rig", "simulate", str(base / "lf.exr"), "--size", "12", "12", "-o", str(tmp_path / "g"), "--binning", "64"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "--binning: must be an integer in [1, 16], got 64" in err, err


# -- 3. rig compare's scores beside their baselines ------------------------------------------------

def test_rig_compare_reports_every_score_beside_its_baselines(base, tmp_path, capsys):
    """rig compare printed and saved PSNRs alone, with no no-angle or linear-MMSE baseline and no
    word when a reconstruction lost to one."""
    out = tmp_path / "cmp.json"
    argv = ["rig", "compare", str(base / "lf.exr"), str(base / "dict.npz"), "--size", "12", "12", "--stride", "3",
            "--sparsity", "4", "--json", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    report = json.loads(out.read_text())
    for case in ("calibrated", "ideal", "aligned", "aligned_calibrated"):
        r = report[case]
        for k in ("psnr_no_angle_y_mean_views", "gain_over_no_angle_db", "psnr_lmmse_y_mean_views",
                  "gain_over_lmmse_db", "verdict"):
            assert k in r, (case, k)
        assert r["psnr_lmmse_y_mean_views"] is not None
        assert any(w in r["verdict"] for w in ("below the", "level with the", "beats ")), r["verdict"]
        line = next(ln for ln in printed.splitlines() if ln.strip().startswith(f"{case}:"))
        assert "no-angle baseline" in line and "linear MMSE" in line, line


# -- 4. a fully saturated capture shot -------------------------------------------------------------

@pytest.fixture(scope="module")
def world(tmp_path_factory, base):
    """A 16x16 px, 3-view rig of the typical prototype with a capture and a training scan set."""
    root = tmp_path_factory.mktemp("sweep11-rig")
    lf = str(base / "lf.exr")
    SimulatedRig("random", Prototype.typical(views=3), size=(16, 16), dark_frames=1).write_folder(
        str(root / "rig"), captures={"s": lf}, training={"t": lf, "u": lf})
    return root


@pytest.fixture
def rig(world, tmp_path):
    shutil.copytree(world / "rig", tmp_path / "rig")
    return tmp_path / "rig"


def _fill(folder, rel, value):
    from PIL import Image

    path = folder / rel
    a = np.asarray(Image.open(path))
    Image.fromarray(np.full_like(a, value)).save(path)


def test_a_fully_saturated_shot_is_refused_naming_it(rig, tmp_path, capsys):
    """Every pixel of a shot at the top code printed "saturated pixels [...]" and "ok", and rig
    capture wrote the capture: it records nothing of the scene."""
    spec = json.loads((rig / "rig.json").read_text())
    shot = spec["captures"]["s"]["shots"][0]["file"]
    _fill(rig, shot, int(spec["sensor"]["white_level"]))
    said = f"capture 's': {rig}/{shot}: sensor: every pixel reads {int(spec['sensor']['white_level'])}"
    assert_refused(tmp_path, capsys, ["rig", "check", str(rig)], said)
    assert_refused(tmp_path, capsys, ["rig", "capture", str(rig), "-o", str(tmp_path / "c")], "every pixel saturated")
    with pytest.raises(LfsimError, match="lower exposure"):
        FolderRig(str(rig)).capture(scene="s", operator="ideal")


def test_a_partly_saturated_shot_still_records(rig):
    """Highlights that saturate part of a shot are a capture like any other."""
    from PIL import Image

    spec = json.loads((rig / "rig.json").read_text())
    shot = spec["captures"]["s"]["shots"][0]["file"]
    a = np.asarray(Image.open(rig / shot)).copy()
    a[: a.shape[0] // 2] = int(spec["sensor"]["white_level"])
    Image.fromarray(a).save(rig / shot)
    cap = FolderRig(str(rig)).capture(scene="s", operator="ideal")
    assert cap.meta["saturated_pixels"][0] >= a.size // 2


# -- 5. an interrupted training export -------------------------------------------------------------

def test_an_interrupted_training_export_leaves_nothing_behind(world, tmp_path, capsys, monkeypatch):
    """Ctrl-C after the first training light field was written left the folder stamped with a
    partial set in it, and the re-run needed --force."""
    import lfsim.io

    real = lfsim.io.write_lightfield
    calls = []

    def interrupted(path, *a, **k):
        calls.append(path)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(path, *a, **k)

    monkeypatch.setattr(lfsim.io, "write_lightfield", interrupted)
    out = tmp_path / "train_int"
    assert main(["rig", "training", str(world / "rig"), "-o", str(out)]) == 130
    assert len(calls) == 2
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name != "rig"], list(tmp_path.iterdir())
    monkeypatch.setattr(lfsim.io, "write_lightfield", real)
    assert main(["rig", "training", str(world / "rig"), "-o", str(out)]) == 0, capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["t.exr", "u.exr"]
    assert main(["rig", "training", str(world / "rig"), "-o", str(out)]) == 2
    assert "pass --force" in capsys.readouterr().err
    assert main(["rig", "training", str(world / "rig"), "-o", str(out), "--force"]) == 0
