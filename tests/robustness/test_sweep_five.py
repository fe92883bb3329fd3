"""Cases from a fifth pass over hostile input: mask files whose members would inflate far
beyond what a mask can be (refused before they are inflated)."""

import numpy as np
import pytest

from lfsim.design.maskfile import MASK_LIMITS, load_mask
from lfsim.errors import LfsimError


def test_a_mask_tile_beyond_its_bound_is_refused_before_it_is_inflated(tmp_path):
    side = int(np.sqrt(MASK_LIMITS["tile"] / 4)) + 64  # just over the bound, a few hundred bytes compressed
    p = tmp_path / "bomb.npz"
    np.savez_compressed(p, tile=np.full((side, side), 0.5, np.float32))
    assert p.stat().st_size < 1 << 20
    with pytest.raises(LfsimError, match="member 'tile.npy' inflates to .* more than the 64 MiB a mask file"):
        load_mask(str(p))
    ok = tmp_path / "ok.npz"
    np.savez_compressed(ok, tile=np.full((11, 11), 0.5, np.float32))
    assert load_mask(str(ok))["tile"].shape == (11, 11)


@pytest.mark.parametrize("target", ["cap0/capture.json", "cap0/shot_00.exr", "rig/rig.json", "rig/darks/dark_00/frame_00.exr"])
def test_force_never_replaces_one_file_of_a_capture_or_rig_folder(base, tmp_path, capsys, target):
    """A capture or rig folder is written whole: ``--force`` on a single-file output (a JSON
    report, a reconstruction) that names a file inside one is refused, and nothing changes."""
    import shutil

    from .conftest import assert_refused

    ws = tmp_path / "ws"
    shutil.copytree(base / "cap0", ws / "cap0")
    (ws / "rig" / "darks" / "dark_00").mkdir(parents=True)
    (ws / "rig" / "rig.json").write_text('{"rig": 1}')
    shutil.copy(base / "cap0" / "shot_00.exr", ws / "rig" / "darks" / "dark_00" / "frame_00.exr")
    dest = str(ws / target)
    if target.endswith(".json"):
        argv = ["designs", "--json", dest, "--force"]
    else:
        argv = ["reconstruct", str(base / "cap0"), "dct", "--method", "no-angle", "-o", dest, "--force"]
    assert_refused(ws, capsys, argv, "not replacing it even with --force")


def test_force_never_replaces_a_workspace_manifest_but_its_writer_does(tmp_path, capsys):
    from lfsim.output import claim_folder, write_json

    from .conftest import assert_refused

    ws = tmp_path / "ws"
    claim_folder(ws / "study", "study.json")
    write_json(ws / "study" / "study.json", {"kind": "lfsim-study", "study": "dof"})
    assert_refused(ws, capsys, ["designs", "--json", str(ws / "study" / "study.json"), "--force"],
                   "is the manifest of the lfsim folder")
    write_json(ws / "study" / "study.json", {"kind": "lfsim-study", "study": "dof"}, force=True, manifest=True)


@pytest.mark.parametrize("hp", [1e308, -1.0, 0.0, "wide", True, float("nan")])
def test_a_sheared_priors_highpass_is_checked_when_it_is_made(hp):
    from lfsim.atoms.sheared import ShearedPrior

    R = np.zeros((9, 9))
    R[4, 4] = 1.0
    with pytest.raises(LfsimError, match="highpass must be a width in pixels"):
        ShearedPrior(R, 3, [0.0], [1.0], 0.01, None, {"highpass": hp})
    assert ShearedPrior(R, 3, [0.0], [1.0], 0.01, None, {"highpass": float("inf")}).meta["highpass"] == float("inf")


def test_patch_is_refused_where_a_dictionary_file_brings_its_own_and_sets_sheared_windows(base, tmp_path, capsys):
    """``--patch`` sizes an analytic basis and sheared-capture's windows; a dictionary file's
    patches are its own, so a different ``--patch`` is refused rather than ignored."""
    from lfsim.atoms import Dictionary, analytic_dictionary
    from lfsim.cli import main

    from .conftest import assert_refused

    ws = tmp_path / "ws"
    ws.mkdir()
    D = analytic_dictionary("dct", (5, 5, 3, 3))
    Dictionary(D.atoms, D.patch_shape, {"kind": "dct"}).save(str(ws / "d5.npz"))
    cap = str(base / "cap0")
    assert_refused(ws, capsys, ["reconstruct", cap, str(ws / "d5.npz"), "--method", "atoms", "--patch", "3",
                                "-o", str(ws / "r.exr")], "brings its own 5 px patches")
    assert main(["reconstruct", cap, "dct", "--patch", "4", "-o", str(ws / "r.exr"), "--json", str(ws / "r.json")]) == 0
    import json

    assert json.loads((ws / "r.json").read_text())["prior"]["patch"] == 4


@pytest.mark.parametrize("tau, match", [(float("nan"), "'tau' entry must be one number"), (0.9, "less than the tau")])
def test_a_mask_files_tau_is_checked_against_its_codes(tmp_path, tau, match):
    p = tmp_path / "m.npz"
    np.savez(p, tile=np.full((5, 5), 0.5, np.float32), tau=np.float64(tau))
    with pytest.raises(LfsimError, match=match):
        load_mask(str(p))
    np.savez(p, tile=np.full((5, 5), 0.5, np.float32), tau=np.float64(0.5))
    assert float(load_mask(str(p))["tau"]) == 0.5


def test_shear_is_refused_with_a_coded_aperture_mask_file(base, tmp_path, capsys):
    from .conftest import assert_refused

    ws = tmp_path / "ws"
    ws.mkdir()
    np.savez(ws / "ca.npz", aperture_codes=np.full((1, 5, 5), 0.5, np.float32), tau=np.float64(0.5))
    lf = str(base / "lf.exr")
    assert_refused(ws, capsys, ["capture", lf, "-o", str(ws / "c"), "--design", "custom", "--mask",
                                str(ws / "ca.npz"), "--shear", "0.3"], "no shear to set")


@pytest.mark.parametrize("T, tau", [(1, 0.3), (1, 0.001), (11, 0.001), ((5, 5), 0.001)])
def test_a_binary_code_refuses_a_transmission_its_whole_pixels_cannot_approach(T, tau):
    from lfsim.optics.patterns import random_binary

    with pytest.raises(LfsimError, match="opens whole pixels"):
        random_binary(T, tau, np.random.default_rng(0))
    code = random_binary(11, 0.01, np.random.default_rng(0))  # 1 of 121: within a factor of two
    assert code.sum() == 1


def test_a_reference_far_too_dim_for_the_scored_range_is_warned_about():
    from lfsim.metrics import lf_scores

    rng = np.random.default_rng(1)
    ref = rng.uniform(0, 1, (3, 3, 16, 16, 1)).astype(np.float32)
    rec = np.clip(ref + 0.01 * rng.standard_normal(ref.shape), 0, 1).astype(np.float32)
    assert lf_scores(ref, rec)["warnings"] == []
    dim = lf_scores(ref * 1e-30, rec * 1e-30)
    assert dim["psnr_y_mean_views"] > 500 and any("far below the scored range" in w for w in dim["warnings"])


def test_the_linear_mmse_states_and_bounds_its_cost(base, monkeypatch, capsys):
    """Many shots make the linear MMSE's systems large: its arithmetic is estimated before any
    work, said when it is long, and refused past the bound every reconstruction shares."""
    import lfsim.errors as E
    from lfsim.atoms import Dictionary
    from lfsim.io import Capture
    from lfsim.solve.lmmse import lmmse_reconstruct

    cap = Capture.load(str(base / "cap0"))
    D = Dictionary.load(str(base / "dict.npz"))
    D = Dictionary(D.atoms, D.patch_shape, D.meta, np.eye(D.n, dtype=np.float32))
    monkeypatch.setattr(E, "MAX_GFLOP", 1e-4)
    with pytest.raises(LfsimError, match="linear MMSE of 1 shot.*TFLOP, more than"):
        lmmse_reconstruct(cap, D)


def test_the_mask_search_time_limit_bounds_every_restart_together():
    import time

    from lfsim.design import mask_model, optimise_codes
    from lfsim.design.optimise import MAX_RESTARTS

    D = np.random.default_rng(0).standard_normal((3 * 3 * 3 * 3, 40))
    model = mask_model((3, 3, 3, 3), tile=3, tau=0.5)
    t0 = time.perf_counter()
    res = optimise_codes(model, D, restarts=MAX_RESTARTS, max_iter=5, time_limit=0.5)
    assert time.perf_counter() - t0 < 10 and 1 <= len(res.restarts) < MAX_RESTARTS
    with pytest.raises(LfsimError, match="restarts must be at most"):
        optimise_codes(model, D, restarts=MAX_RESTARTS + 1)


def test_lfsim_threads_is_bounded(monkeypatch):
    from lfsim.errors import cpu_threads

    monkeypatch.setenv("LFSIM_THREADS", "100000")
    with pytest.raises(LfsimError, match="LFSIM_THREADS must be an integer from 1 to"):
        cpu_threads()
    monkeypatch.setenv("LFSIM_THREADS", "2")
    assert cpu_threads() == 2


@pytest.mark.parametrize("kw, match", [({"mask_pitch": 1e-6}, "footprint spans"), ({"shots": 1.0}, "shots must be"),
                                       ({"seed": -1}, "seed must be"), ({"seed": True}, "seed must be")])
def test_a_mask_design_the_model_cannot_build_is_refused_at_construction(kw, match):
    from lfsim.optics.designs import MaskAtOffset

    with pytest.raises(LfsimError, match=match):
        MaskAtOffset(**kw)


def test_learning_from_constant_light_fields_is_refused_before_the_epochs(tmp_path, capsys):
    from lfsim.io import write_lightfield
    from lfsim.lightfield import LightField

    from .conftest import assert_refused

    ws = tmp_path / "ws"
    ws.mkdir()
    write_lightfield(str(ws / "flat.exr"), LightField(np.full((3, 3, 12, 12, 1), 0.4, np.float32)))
    assert_refused(ws, capsys, ["learn", str(ws / "flat.exr"), "--patch", "3", "--views", "3", "--atoms", "8",
                                "--coreset", "50", "--epochs", "1", "--sparsity", "2", "-o", str(ws / "d.npz")],
                   "flat.exr) is constant: there is nothing to learn atoms from")


def test_a_dataset_folder_of_a_few_stray_images_is_not_present(tmp_path, monkeypatch):
    from PIL import Image

    from lfsim.data import DATASETS, available

    for name in DATASETS:
        (tmp_path / name).mkdir()
        for k in range(4):
            Image.fromarray(np.zeros((4, 4), np.uint8)).save(tmp_path / name / f"junk_{k}.png")
    monkeypatch.setenv("LFSIM_SHARED_LIGHTFIELDS", str(tmp_path))
    assert not any(available().values())
    V, U = DATASETS["lytro1-img0001"]["views"]
    for k in range(V * U):
        Image.fromarray(np.zeros((4, 4), np.uint8)).save(tmp_path / "lytro1-img0001" / f"v_{k}.png")
    assert available(["lytro1-img0001"]) == {"lytro1-img0001": True}


def test_a_value_beyond_float32_is_named_not_cast_to_inf():
    from lfsim.atoms.sheared import ShearedPrior
    from lfsim.errors import check_array

    with pytest.raises(LfsimError, match="values reach 1e\\+300, beyond the range of float32"):
        check_array(np.array([1.0, 1e300]), "scales")
    R = np.zeros((9, 9))
    R[4, 4] = 1.0
    with pytest.raises(LfsimError, match="contrast scales must lie in"):
        ShearedPrior(R, 3, [0.0], [1e20], 0.01)


def test_shot_images_of_other_shapes_are_named(base, tmp_path):
    import os
    import shutil

    from lfsim.capture import simulate_capture
    from lfsim.io import Capture, read_image, read_lightfield, write_image
    from lfsim.optics import get_design
    from lfsim.sensor import SensorModel

    lf = read_lightfield(str(base / "lf.exr"))
    c = tmp_path / "c2"
    simulate_capture(lf, get_design("random", shots=2), SensorModel(), 0).save(str(c))
    img, meta = read_image(str(c / "shot_01.exr"))
    write_image(str(tmp_path / "half.exr"), np.ascontiguousarray(img[: img.shape[0] // 2]), meta)
    os.replace(tmp_path / "half.exr", c / "shot_01.exr")
    with pytest.raises(LfsimError, match="shot_01.exr: a shot image of shape"):
        Capture.load(str(c))
    shutil.rmtree(c)


def test_checks_that_needed_the_work_first_now_come_before_it(base, tmp_path, capsys, monkeypatch):
    """Second pass: a border that leaves nothing, a constant or too small held-out light field,
    --swaps without --binary, a bad LFSIM_THREADS on a path that never reads it, and
    dictionary atoms of an integer type are refused before any work."""
    from lfsim.atoms import Dictionary
    from lfsim.io import write_lightfield
    from lfsim.lightfield import LightField

    from .conftest import assert_refused

    ws = tmp_path / "ws"
    ws.mkdir()
    cap, lf, d = str(base / "cap0"), str(base / "lf.exr"), str(base / "dict.npz")
    assert_refused(ws, capsys, ["evaluate", lf, "--method", "no-angle", "--border", "6"], "leaves nothing of a 12x12")
    assert_refused(ws, capsys, ["reconstruct", cap, d, "--method", "no-angle", "--truth", lf, "--border", "6",
                                "-o", str(ws / "r.exr")], "leaves nothing of a 12x12")
    write_lightfield(str(ws / "zero.exr"), LightField(np.zeros((5, 5, 12, 12, 1), np.float32)))
    learn = ["learn", lf, "--patch", "3", "--atoms", "8", "--coreset", "50", "--epochs", "1", "--sparsity", "2",
             "-o", str(ws / "d.npz")]
    assert_refused(ws, capsys, learn + ["--holdout", str(ws / "zero.exr")], "to measure a held-out error on")
    assert_refused(ws, capsys, ["optimise-mask", d, "-o", str(ws / "m.npz"), "--swaps", "5"], "goes with --binary")
    monkeypatch.setenv("LFSIM_THREADS", "abc")
    assert_refused(ws, capsys, ["reconstruct", cap, d, "--method", "no-angle", "-o", str(ws / "r.exr")],
                   "LFSIM_THREADS must be an integer")
    monkeypatch.delenv("LFSIM_THREADS")
    D = Dictionary.load(d)
    np.savez(ws / "int8.npz", **{**dict(np.load(d)), "atoms": (D.atoms * 100).astype(np.int8)})
    assert_refused(ws, capsys, ["reconstruct", cap, str(ws / "int8.npz"), "--method", "atoms", "-o",
                                str(ws / "r.exr")], "its atoms are int8 values")


def test_radiance_the_reader_admits_below_zero_reaches_no_sensor(base):
    """One rule for slightly negative light fields (file noise down to -0.1 of the peak): the
    reader admits them, and the capture takes them as 0 and records their share."""
    from lfsim.capture import simulate_capture
    from lfsim.io import read_lightfield
    from lfsim.lightfield import LightField
    from lfsim.optics import get_design
    from lfsim.sensor import SensorModel

    lf = read_lightfield(str(base / "lf.exr"))
    d = lf.data.copy()
    d[0, 0, 0, :3] = -0.02
    cap = simulate_capture(LightField(d, check=False), get_design("random"), SensorModel(), 0)  # as the reader gives it
    ref = simulate_capture(LightField(np.maximum(d, 0)), get_design("random"), SensorModel(), 0)
    assert np.array_equal(cap.images, ref.images) and cap.meta["negative_fraction"] > 0
    assert "negative_fraction" not in ref.meta
