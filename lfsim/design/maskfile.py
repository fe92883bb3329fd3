"""The mask file (``mask.npz``): codes found by the optimiser, as the capture side reads them.

Arrays: ``tile`` (the first shot's tile, read by ``--design optimised --mask``), ``tiles``
(S, Ty, Tx) when there are several, ``aperture_codes`` (S, V, U) when any, ``tau``,
``objective`` (what was minimised: ``mu`` or ``task-mse``), its ``value``,
``value_continuous`` and ``value_initial``, ``binary``, ``history`` (rows: iteration, value,
step, seconds) and ``meta`` (JSON: summary, patch geometry, the template design, provenance).
"""

from __future__ import annotations

import json
import os

import numpy as np

from ..data import json_default as _json_default, open_npz, regular_file
from ..errors import LfsimError
from ..optics.pixelwise import check_shots
from ..output import write_npz


def save_mask(result, path: str, force: bool = False, inputs=()) -> str:
    """Write ``result`` (an :class:`~lfsim.design.optimise.OptimisationResult`) as a mask file
    (the layout above); refuses to replace a file without ``force``."""
    if not str(path).endswith(".npz"):
        raise LfsimError(f"{path}: a mask file must end in .npz")
    arrays: dict = {}
    tiles = [result.codes[k] for k in sorted(result.codes) if k.startswith("tile")]
    aps = [result.codes[k] for k in sorted(result.codes) if k.startswith("aperture")]
    if tiles:
        arrays["tile"] = np.asarray(tiles[0], np.float32)
        if len(tiles) > 1:
            arrays["tiles"] = np.stack(tiles).astype(np.float32)
    if aps:
        arrays["aperture_codes"] = np.stack(aps).astype(np.float32)
    tau_min = min(result.tau.values()) if result.tau else float("nan")
    arrays["tau"] = np.float64(tau_min)
    arrays["objective"] = np.array(result.objective)
    arrays["value"] = np.float64(result.value)
    arrays["value_continuous"] = np.float64(result.value_continuous)
    arrays["value_initial"] = np.float64(result.value_initial)
    arrays["binary"] = np.bool_(result.binary)
    arrays["history"] = np.array([[h["iteration"], h["value"], h["step"], h["seconds"]] for h in result.history],
                                 np.float64).reshape(-1, 4)
    m = result.model
    meta = {**result.summary(), "patch": [m.p, m.p, m.V, m.U] if m else None,
            "template": m.template.to_dict() if m else None, "provenance": result.provenance}
    arrays["meta"] = np.array(json.dumps(meta, default=_json_default))
    return write_npz(path, arrays, force=force, inputs=inputs)


#: the most a mask file's members may inflate to (bytes): a tile of 4096 x 4096 float32 (the
#: side of a mask that covers a large sensor untiled), 16 such tiles, aperture codes of 64 shots
#: of 64 x 64 views, an optimisation history of a million rows; the scalars and ``meta`` little
MASK_LIMITS = {"tile": 4 << 24, "tiles": 64 << 24, "aperture_codes": 8 << 18, "history": 32 << 20,
               "meta": 1 << 20, None: 1 << 16}


def load_mask(path: str) -> dict:
    """Read a ``mask.npz``: arrays plus the decoded ``meta`` dict (each member bounded by
    :data:`MASK_LIMITS` before anything is inflated; a file that says its codes are binary holds
    only 0 and 1)."""
    if not os.path.exists(path):
        raise LfsimError(f"{path}: no such mask file")
    regular_file(path)
    try:
        z = open_npz(path, "mask", limit=MASK_LIMITS, limit_from="a tile of at most 4096 x 4096 float32 per shot")
        out = {k: z[k] for k in z.files}
    except LfsimError:
        raise
    except Exception as e:
        raise LfsimError(f"{path}: unreadable mask file ({e})") from None
    if "tile" not in out and "aperture_codes" not in out:
        raise LfsimError(f"{path}: not a mask file (no 'tile' or 'aperture_codes')")
    for key, ndim in (("tile", (2,)), ("tiles", (3,)), ("aperture_codes", (2, 3))):
        if key in out and (out[key].ndim not in ndim or out[key].dtype.kind not in "fiub" or out[key].size == 0):
            raise LfsimError(f"{path}: '{key}' must be a non-empty numeric array of {' or '.join(f'{d}' for d in ndim)} "
                             f"dimensions, got {out[key].dtype} of shape {out[key].shape}")
    for key in ("tiles", "aperture_codes"):   # one code per shot: the shot bound holds for a file's codes too
        if key in out and out[key].ndim == 3:
            check_shots(len(out[key]), f"{path}: its '{key}' (one per shot)")
    if "tau" in out:   # the transmission the codes were optimised under: each code block meets it
        tau = out["tau"]
        if tau.shape != () or tau.dtype.kind not in "fiu" or not 0 < float(tau) <= 1:
            raise LfsimError(f"{path}: its 'tau' entry must be one number in (0, 1], got {tau!r}")
        blocks = [out["tile"]] if "tile" in out else []
        blocks += list(out.get("tiles", [])) + list(out.get("aperture_codes", []))
        worst = min(float(np.mean(b)) for b in blocks)
        if worst < float(tau) - 1e-6:
            raise LfsimError(f"{path}: its codes transmit {worst:.4g} on average, less than the tau {float(tau):.4g} "
                             "they were optimised for (an edited or damaged file)")
    if "meta" in out:
        try:
            meta = json.loads(str(out["meta"]))
        except (ValueError, RecursionError):
            raise LfsimError(f"{path}: its 'meta' entry is not JSON (or nested too deeply)") from None
        if not isinstance(meta, dict):
            raise LfsimError(f"{path}: its 'meta' entry is a JSON {type(meta).__name__}, not an object")
        out["meta"] = meta
    else:
        out["meta"] = {}
    _check_binary(out, path)
    return out


def _check_binary(z: dict, path: str) -> None:
    """A mask file that says its codes are binary (its ``binary`` entry, or its meta's) holds
    only 0 and 1: the claim is what a printed mask relies on, so continuous codes under it are
    refused with their count."""
    said = []
    if "binary" in z:
        b = z["binary"]
        if b.shape != () or b.dtype.kind not in "bi" or int(b) not in (0, 1):
            raise LfsimError(f"{path}: its 'binary' entry must be one boolean, got {b.dtype} of shape {b.shape}")
        if bool(b):
            said.append("its 'binary' entry")
    flag = z["meta"].get("binary")
    if flag is not None and not isinstance(flag, bool):
        raise LfsimError(f"{path}: its meta's 'binary' must be true or false, got {str(flag)[:40]!r}")
    if flag:
        said.append("its meta")
    if not said:
        return
    blocks = [np.asarray(z[k]) for k in ("tile", "tiles", "aperture_codes") if k in z]
    bad = sum(int(np.count_nonzero((b != 0) & (b != 1))) for b in blocks)
    if bad:
        total = sum(b.size for b in blocks)
        raise LfsimError(f"{path}: {' and '.join(said)} {'say' if len(said) > 1 else 'says'} the codes are binary, "
                         f"but {bad} of {total} code values are neither 0 nor 1 (an edited or damaged file)")
