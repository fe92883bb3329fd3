"""Calibration from shifting-pinhole scans (Marwah et al. 2013, Sec. 5.1).

A pinhole array with period ``(Py, Px)`` macropixels is displayed on the LCoS; scan offset
``(a, b)`` opens the macropixels ``(m, n)`` with ``m mod Py = a`` and ``n mod Px = b``.  Binned
pixel ``(Y, X)`` of view ``(v, u)`` nominally crosses macropixel
``(O_y + Y + d (v - cv), O_x + X + d (u - cu))`` (origin ``O``, view shift ``d``), so it is lit in
the scan with offset ``(a_v(Y), b_u(X))``, the residues of that macropixel.  When the residues
of a pixel's ``V`` views are distinct, every scan lights each pixel through at most one view and
the ``Py Px`` scans of a uniform white target of radiance ``L`` give every ray's weight::

    w[v, u, Y, X] = scan_{a_v(Y), b_u(X)}[Y, X] / L.

With the pinholes showing a mask pattern's values the weights are that pattern's row of the
projection matrix Phi, measured through the real optics: vignetting, angle-dependent
attenuation, blur, the LCoS response and any shift, rotation or scale of the mask against the
sensor are in them.  With plain pinholes (pattern ``open``) they are the flat field that turns
pinhole scans of a scene into a light field: ``l[v, u] = scan[v, u] / w_open[v, u]``.

What a white target cannot tell apart is *which view* brought the light through a pinhole: a
ray whose footprint straddles two macropixels (a misaligned mask) is credited to the nominal
view of each macropixel.  This is exact for Lambertian content on the focal plane and a small
model error elsewhere; it is the calibration of the paper.

:class:`Calibrator` runs it on a recording: every scan set is checked (each pinhole offset once,
none missing, calibration frames not saturated, none unlit over its frame or, for the white
target, over a row, column or block of it where the set's other scans are lit, no two scans
holding each other's offsets' content), every scanned pattern's weights are measured and
compared with the displayed pattern (a mismatch names the better-matching pattern or a mask
origin under which the scans match; :func:`matches_nominal` is the rule, which a rig capture's
operator is held to as well), and a saved :class:`Calibration` is checked against the
recording's geometry and patterns before it is used.  No calibration, measured or loaded, may pass on average more than all the light through a
pattern (:data:`MAX_TRANSMISSION`).
"""

from __future__ import annotations

import json

import numpy as np

from ..errors import LfsimError
from ..optics.match import MATCH_MIN, MAX_TRANSMISSION, correlations, matches_nominal
from ..optics.pixelwise import PixelwiseOperator
from ..data import open_npz, regular_file
from ..io.capture import check_operator_weights
from ..output import write_npz
from ..progress import progress_bar
from .schema import SPEC_FILE


def view_offsets(views: int, view_shift: int) -> np.ndarray:
    """Macropixel offsets ``d (v - cv)`` of the views (integers)."""
    cv2 = views - 1  # 2 cv
    off2 = view_shift * (2 * np.arange(views) - cv2)
    if np.any(off2 % 2):
        raise LfsimError(f"{views} views with view shift {view_shift} do not land on whole macropixels")
    return off2 // 2


def check_spacing(views: int, view_shift: int, spacing) -> None:
    """Each pixel's views must fall on distinct pinhole residues."""
    off = view_offsets(views, view_shift)
    for axis, p in zip(("rows", "columns"), spacing):
        res = off % int(p)
        if len(set(res.tolist())) != views:
            raise LfsimError(f"pinhole spacing {int(p)} ({axis}) cannot separate {views} views {view_shift} "
                             f"macropixel(s) apart: two views of a pixel share a pinhole; use a spacing >= "
                             f"{view_shift * (views - 1) + 1}")


def phases(views: int, view_shift: int, origin, spacing, H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole offsets lighting each (view, pixel): ``a`` (V, H) and ``b`` (U, W)."""
    off = view_offsets(views, view_shift)
    a = (int(origin[0]) + np.arange(H)[None, :] + off[:, None]) % int(spacing[0])
    b = (int(origin[1]) + np.arange(W)[None, :] + off[:, None]) % int(spacing[1])
    return a, b


def required_offsets(views, view_shift, origin, spacing, H, W) -> list[tuple[int, int]]:
    a, b = phases(views, view_shift, origin, spacing, H, W)
    return [(int(i), int(j)) for i in np.unique(a) for j in np.unique(b)]


def assemble(scans: dict, views: int, view_shift: int, origin, spacing) -> np.ndarray:
    """Binned scans ``{(a, b): (H, W, C)}`` -> per-ray values (V, U, H, W, C)."""
    first = next(iter(scans.values()))
    H, W, C = first.shape
    a, b = phases(views, view_shift, origin, spacing, H, W)
    Py, Px = int(spacing[0]), int(spacing[1])
    stack = np.full((Py, Px, H, W, C), np.nan, np.float32)
    for (i, j), img in scans.items():
        stack[i, j] = img
    Y = np.arange(H)[:, None]
    X = np.arange(W)[None, :]
    out = np.empty((views, views, H, W, C), np.float32)
    for v in range(views):
        for u in range(views):
            out[v, u] = stack[a[v][:, None], b[u][None, :], Y, X]
    if np.isnan(out).any():
        missing = sorted({(int(i), int(j)) for i in np.unique(a) for j in np.unique(b)} - set(scans))
        raise LfsimError(f"pinhole scans missing for offsets {missing[:5]}")
    return out


def nominal_scans(weights: np.ndarray, views: int, view_shift: int, origin, spacing) -> dict:
    """What each pinhole offset's scan shows, from per-ray weights (V, U, H, W): the inverse of
    :func:`assemble`, ``{(a, b): (H, W)}`` with 0 where the offset lights no view of a pixel."""
    V, U, H, W = weights.shape
    a, b = phases(views, view_shift, origin, spacing, H, W)
    stack = np.zeros((int(spacing[0]), int(spacing[1]), H, W), np.float32)
    Y = np.arange(H)[:, None]
    X = np.arange(W)[None, :]
    for v in range(V):
        for u in range(U):
            stack[a[v][:, None], b[u][None, :], Y, X] += weights[v, u]
    return {(int(i), int(j)): stack[i, j] for i in np.unique(a) for j in np.unique(b)}


def nominal_weights(pattern: np.ndarray, views: int, view_shift: int, origin, H: int, W: int) -> np.ndarray:
    """The ideal operator's weights (V, U, H, W) for a displayed pattern (Hm, Wm) of codes:
    ``pattern[O_y + Y + d (v - cv), O_x + X + d (u - cu)] / (V U)``."""
    off = view_offsets(views, view_shift)
    P = np.asarray(pattern, np.float32)
    rows = int(origin[0]) + np.arange(H)[None, :] + off[:, None]
    cols = int(origin[1]) + np.arange(W)[None, :] + off[:, None]
    if rows.min() < 0 or rows.max() >= P.shape[0] or cols.min() < 0 or cols.max() >= P.shape[1]:
        raise LfsimError(f"mask pattern of {P.shape[0]}x{P.shape[1]} macropixels does not cover the sensor footprint: "
                         f"rows {rows.min()}..{rows.max()} and columns {cols.min()}..{cols.max()} are needed")
    out = np.empty((views, views, H, W), np.float32)
    for v in range(views):
        for u in range(views):
            out[v, u] = P[rows[v][:, None], cols[u][None, :]]
    return out / (views * views)


def correlation(a: np.ndarray, b: np.ndarray) -> float:
    a = np.asarray(a, np.float64).ravel()
    b = np.asarray(b, np.float64).ravel()
    a = a - a.mean()
    b = b - b.mean()
    den = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return float((a * b).sum() / den) if den > 0 else 0.0


#: how much better two scans must fit each other's offsets than their own before they are taken
#: as exchanged: sound recordings gain at most 0.05 (typical optics) to 0.24 (an LCoS blur of two
#: macropixels), exchanged scans 0.25 to 1.5 (19 in 20 of them; the rest fit alike either way)
EXCHANGE_BY = 0.25
#: a scanned pattern passing less than this fraction of its nominal light is refused (its scans'
#: frames or exposure are wrong: :meth:`Calibrator._check_light`), and so is a scan bringing less
#: than this fraction of what its set's scans bring, over the whole frame or a region of it
#: (:meth:`Calibrator._check_lit`): sound scans of the simulated prototype bring 0.2 or more of the
#: set's typical light in every region, down to its extreme settings (an LCoS gamma of 20, 99 %
#: vignetting, a blur of 8 LCoS pixels, a mask rotated to the limit its calibration takes)
NEARLY_BLACK = 0.02
#: a scan's region is judged only where its rays' displayed codes pass at least this share of the
#: light fully open codes pass through the same rays (by the set's own response,
#: :func:`expected_light`): where a pattern shows (nearly) black, no light is expected to go by
RAYS_LIT = 0.1

#: relative agreement required between a saved calibration's weights and the statistics it
#: records of them (and absolute, for its correlations): float32 weights reproduce their
#: statistics to about 1e-6; a rescaling within the white target's uncertainty (a percent) is let
#: through, weights scaled by a factor, exchanged or flipped are not
STATS_TOL = 0.02

#: the most multiply-adds :func:`exchanged_scans` spends comparing a set's scans pairwise (the
#: pixels compared are thinned beyond it: thousands of scans, a large sensor)
MAX_EXCHANGE_WORK = 2**31


def exchanged_scans(scans: dict, nominal: dict) -> tuple[float, tuple, tuple, float, float]:
    """The exchange of two scans that fits their nominal scans best.

    ``scans`` and ``nominal`` map pinhole offsets to a scan's image (H, W) and to what it
    shows nominally (:func:`nominal_scans`).  For every pair of offsets the two
    scans' correlation with their nominal scans is taken as labelled and exchanged.  Returns
    (gain in correlation, offset, other offset, correlation exchanged, as labelled) of the pair
    whose exchange gains most (:data:`EXCHANGE_BY` says how much sound and exchanged scans
    gain, where each scan spans a pinhole period).  A pair is judged, not a scan's fit to each
    offset alone: at a small sensor or with a smooth pattern that often favours a neighbouring
    offset in a sound recording."""
    keys = list(scans)
    K = len(keys)
    if K < 2:
        return 0.0, None, None, 0.0, 0.0
    P = int(np.asarray(scans[keys[0]]).size)
    step = max(1, -(-K * K * P // MAX_EXCHANGE_WORK))
    S = np.stack([np.asarray(scans[k], np.float64).ravel()[::step] for k in keys])
    N = np.stack([np.asarray(nominal[k], np.float64).ravel()[::step] for k in keys])
    n = 2 * S.shape[1]
    G = S @ N.T                          # G[i, j]: scan i against offset j's nominal scan
    s1, s2, n1, n2 = S.sum(axis=1), (S * S).sum(axis=1), N.sum(axis=1), (N * N).sum(axis=1)
    ms, mn = (s1[:, None] + s1[None, :]) / n, (n1[:, None] + n1[None, :]) / n
    vs = (s2[:, None] + s2[None, :]) / n - ms * ms
    vn = (n2[:, None] + n2[None, :]) / n - mn * mn
    vn[vn <= 1e-9 * float(n2.max()) / n] = 0    # two offsets that show one value (up to rounding) tell nothing
    den = np.sqrt(np.maximum(vs, 0) * vn)
    d = np.diag(G)
    labelled = np.divide((d[:, None] + d[None, :]) / n - ms * mn, den, out=np.zeros((K, K)), where=den > 0)
    swapped = np.divide((G + G.T) / n - ms * mn, den, out=np.zeros((K, K)), where=den > 0)
    gain = swapped - labelled
    np.fill_diagonal(gain, -np.inf)
    i, j = np.unravel_index(int(np.argmax(gain)), gain.shape)
    return float(gain[i, j]), keys[i], keys[j], float(swapped[i, j]), float(labelled[i, j])


def expected_light(ray: np.ndarray, codes: np.ndarray, flat: np.ndarray | None, bins: int = 16
                   ) -> tuple[np.ndarray, np.ndarray]:
    """What each ray of a scan set is expected to bring, from the set itself.

    ``ray`` (V, U, H, W) is the set's light per ray (:func:`assemble`), ``codes`` the displayed
    codes the rays cross (V, U, H, W, in [0, 1]; ``open``: 1), ``flat`` the flat field's weights
    (or None: uniform).  The pattern's response (the LCoS curve, unknown to the rig) is read off
    the set: ``tau(c)``, the median of ``ray / flat`` over the rays of each of ``bins`` code bins,
    made non-decreasing.  Returns (``flat tau(codes)``, ``flat tau_max``): the light each ray
    brings by its code, and what a fully open code would bring through it.  A few dead rays move
    no median: this is the reference a dead region of one scan is found against."""
    V, U = ray.shape[:2]
    flat = np.full(ray.shape, 1.0 / (V * U)) if flat is None else np.asarray(flat, np.float64)
    t = np.asarray(ray, np.float64) / np.maximum(flat, 1e-30)
    idx = np.clip((np.asarray(codes) * bins).astype(int), 0, bins - 1).ravel()
    t = t.ravel()
    order = np.argsort(idx, kind="stable")
    starts = np.searchsorted(idx[order], np.arange(bins))
    ends = np.searchsorted(idx[order], np.arange(bins), side="right")
    have = ends > starts
    med = np.zeros(bins)
    med[have] = [np.median(t[order[a:b]]) for a, b in zip(starts[have], ends[have])]
    med = np.interp(np.arange(bins), np.flatnonzero(have), med[have])
    tau = np.maximum.accumulate(np.clip(med, 0, None))
    return flat * tau[idx].reshape(flat.shape), flat * tau[-1]


def region_sums(img: np.ndarray, spacing, regions: bool) -> tuple[np.ndarray, list]:
    """Sums of scans ``img`` (K, H, W) over the regions a scan is judged in: the whole frame, and
    with ``regions`` every row, every column and every block of a pinhole period (sliding).
    Returns (sums (K, R), [(kind, index)] of the R regions; kind 'frame', 'row', 'column' or
    'block' with its top-left pixel)."""
    K, H, W = img.shape
    out = [img.sum(axis=(1, 2))[:, None]]
    labels: list = [("frame", 0)]
    if regions:
        out += [img.sum(axis=2), img.sum(axis=1)]
        labels += [("row", y) for y in range(H)] + [("column", x) for x in range(W)]
        py, px = min(int(spacing[0]), H), min(int(spacing[1]), W)
        c = np.zeros((K, H + 1, W + 1))
        c[:, 1:, 1:] = img.cumsum(axis=1).cumsum(axis=2)
        box = c[:, py:, px:] - c[:, :-py, px:] - c[:, py:, :-px] + c[:, :-py, :-px]
        out.append(box.reshape(K, -1))
        labels += [("block", (y, x)) for y in range(H - py + 1) for x in range(W - px + 1)]
    return np.concatenate(out, axis=1), labels


def dead_extent(labels: list, dead: np.ndarray, spacing, binning: int, H: int, W: int) -> str:
    """Where one scan's dead regions lie, in raw pixels of its frame (``dead``: a flag per region)."""
    rows = [i for (k, i), d in zip(labels, dead) if d and k == "row"]
    cols = [i for (k, i), d in zip(labels, dead) if d and k == "column"]
    blocks = [i for (k, i), d in zip(labels, dead) if d and k == "block"]
    py, px = min(int(spacing[0]), H), min(int(spacing[1]), W)

    def span(lo: int, hi: int) -> str:   # binned pixels lo..hi as raw ones
        return f"{lo * binning}-{(hi + 1) * binning - 1}"

    if rows and not cols:
        return f"raw rows {span(min(rows), max(rows))}"
    if cols and not rows:
        return f"raw columns {span(min(cols), max(cols))}"
    ys = [y for y, _ in blocks] + rows
    ye = [y + py - 1 for y, _ in blocks] + rows
    xs = [x for _, x in blocks] + cols
    xe = [x + px - 1 for _, x in blocks] + cols
    ys, ye = (min(ys), max(ye)) if ys else (0, H - 1)
    xs, xe = (min(xs), max(xe)) if xs else (0, W - 1)
    return f"raw rows {span(ys, ye)}, columns {span(xs, xe)}"


class Calibration:
    """Measured per-ray weights of every calibrated pattern.

    Attributes
    ----------
    weights : dict of str -> ndarray of shape (V, U, H, W)
        ``weights[name]`` is the calibrated Phi row block of pattern ``name`` (``'open'``: the
        plain-pinhole flat field), in units of (sensor radiance) / (white target radiance).
    meta : dict
        views, binning, origin, spacing, view_shift, white_radiance, per-pattern statistics
        (channel gains, correlation with the nominal pattern, clipped negatives), source folder.
    where : str
        Names the calibration in errors.  A pattern whose mean transmission (mean weight x
        ``V U``) exceeds :data:`MAX_TRANSMISSION` is refused.
    """

    def __init__(self, weights: dict, meta: dict | None = None, where: str = "calibration"):
        if not weights:
            raise LfsimError(f"{where}: no calibrated patterns")
        shapes = {k: np.asarray(w).shape for k, w in weights.items()}
        first = next(iter(shapes.values()))
        if any(s != first or len(s) != 4 for s in shapes.values()):
            raise LfsimError(f"{where}: weights must all be (V, U, H, W) of one shape, got {shapes}")
        self.weights = {k: np.ascontiguousarray(w, np.float32) for k, w in weights.items()}
        self.meta = dict(meta or {})
        self.where = where
        V, U = first[:2]
        stats = self.meta.get("stats")
        if stats is not None and not isinstance(stats, dict):
            raise LfsimError(f"{where}: meta.stats must be a mapping of pattern -> statistics, got {type(stats).__name__}")
        for k, w in self.weights.items():
            t = float(np.mean(w, dtype=np.float64)) * V * U
            if not t <= MAX_TRANSMISSION:
                raise LfsimError(f"{where}: pattern {k!r} has a mean transmission of {t:.4g} (mean weight x views), "
                                 f"above {MAX_TRANSMISSION:g}: a mask passes at most all the light (weights scaled, "
                                 f"or calibration.white_radiance too small?)")
            if stats is not None:
                self._check_stats(k, t, stats.get(k))

    def _check_stats(self, name: str, transmission: float, st) -> None:
        """The weights of pattern ``name`` must be those its statistics (``meta.stats``, recorded
        when it was calibrated) describe: the same mean transmission and, for the flat field, the
        same light per view.  Weights scaled, flipped or exchanged with another pattern's after
        calibration are refused here, naming the file, before any capture is written with them."""
        where = self.where
        said = st.get("mean_weight_x_views") if isinstance(st, dict) else None
        if isinstance(said, bool) or not isinstance(said, (int, float)) or not np.isfinite(said):
            raise LfsimError(f"{where}: meta.stats has no mean transmission (mean_weight_x_views) for pattern {name!r}; "
                             f"not a calibration lfsim wrote, or its meta was altered")
        if not abs(transmission - said) <= STATS_TOL * max(abs(said), 1e-12):
            raise LfsimError(f"{where}: the weights of pattern {name!r} have a mean transmission of {transmission:.4g}, its "
                             f"meta.stats say {said:.4g}: the weights were altered (scaled, or exchanged with another "
                             f"pattern's) after calibration; calibrate again")
        flat = st.get("flat_per_view")
        if flat is not None:
            w = self.weights[name]
            V, U = w.shape[:2]
            pv = w.mean(axis=(2, 3), dtype=np.float64) * V * U
            try:
                flat = np.asarray(flat, np.float64)
            except (TypeError, ValueError):
                flat = None
            # the share of the light each view brings (its scale is judged above), to the 4 decimals recorded
            if flat is None or flat.shape != pv.shape or not flat.mean() > 0 or \
                    not np.all(np.abs(pv / pv.mean() - flat / flat.mean()) <= 1e-3):
                raise LfsimError(f"{where}: the weights of pattern {name!r} bring other light per view than its "
                                 f"meta.stats flat_per_view says: the weights were altered (flipped or rearranged) "
                                 f"after calibration; calibrate again")

    @property
    def shape(self) -> tuple[int, int, int, int]:
        return next(iter(self.weights.values())).shape

    @property
    def patterns(self) -> list[str]:
        return list(self.weights)

    def operator(self, patterns: list[str] | str, name: str | None = None) -> PixelwiseOperator:
        """The calibrated operator of shots through ``patterns`` (one shot each)."""
        if isinstance(patterns, str):
            patterns = [patterns]
        missing = [p for p in patterns if p not in self.weights]
        if missing:
            raise LfsimError(f"calibration has no pattern(s) {missing}; calibrated: {', '.join(self.weights)}")
        w = np.stack([self.weights[p] for p in patterns])
        return PixelwiseOperator(w, None, name or ("calibrated " + "+".join(patterns)))

    def flat(self) -> np.ndarray:
        if "open" not in self.weights:
            raise LfsimError("calibration has no plain-pinhole (pattern 'open') scans, needed to turn training scans "
                             "into light fields")
        return self.weights["open"]

    def save(self, path: str, force: bool = False, inputs=()) -> str:
        """Write the calibration (npz) under the output rule: an existing file only with ``force``."""
        arrays = {f"w__{k}": w for k, w in self.weights.items()}
        arrays["meta"] = np.array(json.dumps({**self.meta, "patterns": self.patterns}))
        return write_npz(path, arrays, force=force, inputs=inputs)

    @classmethod
    def load(cls, path: str) -> "Calibration":
        import os

        if not os.path.exists(path):
            raise LfsimError(f"{path}: no such calibration file")
        regular_file(path)
        try:
            z = open_npz(path, "calibration")
            meta = json.loads(str(z["meta"]))
            weights = {k[3:]: z[k] for k in z.files if k.startswith("w__")}
        except LfsimError:
            raise
        except Exception as e:
            raise LfsimError(f"{path}: not an lfsim calibration ({e})") from None
        if not isinstance(meta, dict) or meta.get("kind") != "lfsim-rig-calibration":
            raise LfsimError(f"{path}: not an lfsim calibration (kind {meta.get('kind') if isinstance(meta, dict) else meta!r})")
        if not isinstance(meta.get("stats"), dict) or set(meta["stats"]) != set(weights):
            raise LfsimError(f"{path}: meta.stats (the statistics lfsim rig calibrate records for every pattern, "
                             f"which its weights are checked against) is missing or does not list every pattern: "
                             f"the file was altered; calibrate again (lfsim rig calibrate)")
        for k, w in weights.items():   # the same checks as any operator read from a file
            check_operator_weights(f"{path} (pattern {k})", np.asarray(w)[None], [-1, -1])
        cal = cls(weights, meta, path)
        V, U = cal.shape[:2]
        if "views" in meta and (isinstance(meta["views"], bool) or meta["views"] != V):
            raise LfsimError(f"{path}: meta says {meta['views']} views, the weights have {V}x{U}")
        wr = meta.get("white_radiance", 1.0)
        if isinstance(wr, bool) or not isinstance(wr, (int, float)) or not np.isfinite(wr) or wr <= 0:
            raise LfsimError(f"{path}: white_radiance must be a positive number, got {wr!r}")
        return cal

    def __repr__(self) -> str:
        V, U, H, W = self.shape
        return f"Calibration({', '.join(self.patterns)}; {V}x{U} views, {W}x{H} px)"


class Calibrator:
    """The calibration of one recording from its pinhole scans.

    ``spec``, ``decoder`` and ``patterns`` are the recording's :class:`~lfsim.rig.spec.RigSpec`,
    :class:`~lfsim.rig.frames.FrameDecoder` and :class:`~lfsim.rig.patterns.Patterns`.
    """

    def __init__(self, spec, decoder, patterns):
        self.spec = spec
        self.decoder = decoder
        self.patterns = patterns

    def scans(self, frames: list, what: str, check_saturation: bool, pattern: str = "open", white: bool = False,
              flat: np.ndarray | None = None) -> dict:
        """Binned scans {(a, b): (H, W, C)} of a list of pinhole frames through the displayed
        ``pattern`` (training scans: ``'open'``), checked: every offset once, none unlit
        (:meth:`_check_lit`; ``white``: scans of the uniform white target, judged region by
        region, against the flat field's weights ``flat`` when measured), and with
        ``check_saturation`` none saturated."""
        s = self.spec
        V, U, H, W = s.shape
        need = required_offsets(s.views, s.view_shift, s.origin, s.spacing, H, W)
        seen: dict = {}
        for i, f in enumerate(frames):
            key = (int(f["offset"][0]), int(f["offset"][1]))
            if key in seen:
                raise LfsimError(f"{what}: pinhole offset {list(key)} appears twice ({frames[seen[key]]['file']} and "
                                 f"{f['file']})")
            seen[key] = i
        missing = [k for k in need if k not in seen]
        if missing:
            raise LfsimError(f"{what}: {len(missing)} of {len(need)} pinhole scans missing (offsets "
                             f"{', '.join(str(list(k)) for k in missing[:6])}{' ...' if len(missing) > 6 else ''})")
        out, sats = {}, []
        for key in need:
            f = frames[seen[key]]
            img, sat = self.decoder.binned(f)
            out[key] = img
            sats.append((sat, f["file"]))
        if check_saturation:
            tol = float(s.sensor.get("saturation_tolerance", 1e-4))
            npx = s.raw_shape[0] * s.raw_shape[1] * s.channels
            bad = [(n, fn) for n, fn in sats if n > tol * npx]
            if bad:
                worst = max(bad)
                raise LfsimError(f"{what}: {len(bad)} of {len(sats)} frames saturated (more than {tol:.2%} of pixels "
                                 f"at the white level; worst {self.decoder.describe(worst[1])} with {worst[0]} "
                                 f"pixels): recapture them with a shorter exposure")
        self._check_lit(what, {k: frames[seen[k]]["file"] for k in need}, out, pattern, white, flat)
        return out

    def _check_lit(self, what: str, files: dict, scans: dict, pattern: str, white: bool = False,
                   flat: np.ndarray | None = None) -> None:
        """Refuse a scan of a set that brings almost no light, over its whole frame or, for scans
        of the uniform white target (``white``), over any row, column or pinhole-period block of
        it: less than :data:`NEARLY_BLACK` of what the set's scans typically bring there (their
        median), each taken relative to the light its rays are expected to bring through
        ``pattern`` (:func:`expected_light`: the flat field ``flat`` times the pattern's response
        as the set shows it).  A region, the whole frame as any other, is judged where a scan's
        rays pass at least :data:`RAYS_LIT` of the open light (a scan whose codes pass almost none
        brings almost none by design) and three scans of the set or more (the whole frame: two)
        are judged, alike (their spread within half their median).  An unlit frame among sound ones (the light off,
        the pinholes closed, the wrong file), or one with dead rows, columns or a dead block (a
        readout fault, something in the beam), left a set's mean transmission nearly whole, and
        those rays were calibrated as black.  Scans of a scene (training) are judged over the
        whole frame only: their views differ region by region where the scene has parallax."""
        s = self.spec
        V, U, H, W = s.shape
        keys = list(scans)
        ray = assemble(scans, s.views, s.view_shift, s.origin, s.spacing).mean(axis=-1)
        codes = self.patterns.ideal_weights(pattern) * (V * U)
        exp_w, open_w = expected_light(ray, codes, flat)
        exp_s = nominal_scans(exp_w, s.views, s.view_shift, s.origin, s.spacing)
        open_s = nominal_scans(open_w, s.views, s.view_shift, s.origin, s.spacing)
        M, labels = region_sums(np.stack([np.asarray(scans[k], np.float64).mean(axis=-1) for k in keys]), s.spacing, white)
        E, _ = region_sums(np.stack([exp_s[k] for k in keys]).astype(np.float64), s.spacing, white)
        F, _ = region_sums(np.stack([open_s[k] for k in keys]).astype(np.float64), s.spacing, white)
        # the whole frame as every region: a scan whose codes pass almost none of the open light
        # (a mask tile of the pinhole period shows one code at every pinhole of a scan, nearly
        # black for some scans) brings almost none by design and cannot be told unlit
        judged = (E > 0) & (E >= RAYS_LIT * F)
        ratio = np.where(judged, M / np.where(judged, E, 1.0), np.nan)
        n = judged.sum(axis=0)
        some = n > 0
        typical = np.zeros(n.shape)
        spread = np.zeros(n.shape)
        typical[some] = np.nanmedian(ratio[:, some], axis=0)
        spread[some] = np.nanmedian(np.abs(ratio[:, some] - typical[some]), axis=0)
        # a region is judged where its scans bring clear light, alike: three of them at least (the
        # whole frame: two), their spread within half their median (else the set as a whole brings
        # no clear light there: the frame's own check, _check_light, says so)
        clear = (n >= 3) & (typical > 0) & (spread <= 0.5 * typical)
        clear[0] = n[0] >= 2 and typical[0] > 0 and spread[0] <= 0.5 * typical[0]
        share = np.where(judged & clear[None], ratio / np.where(clear, typical, 1.0)[None], np.inf)
        dead = share < NEARLY_BLACK
        if not dead.any():
            return
        worst = int(np.argmin(share.min(axis=1)))
        k = keys[worst]
        if dead[worst, 0]:
            others = int(dead[:, 0].sum()) - 1
            more = f" (and {others} more scan(s) of the set)" if others else ""
            raise LfsimError(f"{what}: {self.decoder.describe(files[k])} (pinhole offset {list(k)}){more} is unlit: "
                             f"it brings {max(share[worst, 0], 0.0):.3g} of the light the set's scans typically "
                             f"bring through their pinholes; recapture it (light off, pinholes not displayed, or the "
                             f"wrong file?)")
        others = int(dead.any(axis=1).sum()) - 1
        more = f" (and {others} more scan(s) of the set)" if others else ""
        where = dead_extent(labels, dead[worst], s.spacing, s.binning, H, W)
        raise LfsimError(f"{what}: {self.decoder.describe(files[k])} (pinhole offset {list(k)}){more} is unlit in "
                         f"{where} of the frame: it brings {max(float(share[worst].min()), 0.0):.3g} of the light the "
                         f"set's scans bring there through their pinholes, where the rest of it is lit; recapture it "
                         f"(a readout fault, or something in the beam?)")

    def calibrate(self, source: str, progress: bool = False) -> Calibration:
        """Calibrate every scanned pattern; ``source`` names the recording in the result's meta."""
        s, pats = self.spec, self.patterns
        scans = s.data["calibration"]["scans"]
        V, U, H, W = s.shape
        weights, stats = {}, {}
        # the flat field first: a white target too dim for every scan set is named as such (the
        # results keep rig.json's order)
        items = sorted(scans.items(), key=lambda kv: kv[0] != "open")
        if progress:
            items = progress_bar(items, desc="calibrate", unit="pattern", leave=False)
        nominal = {p: pats.ideal_weights(p) for p in pats.names()}
        for name, frames in items:
            what = f"calibration scans of pattern {name!r}"
            sc = self.scans(frames, what, check_saturation=True, pattern=name if name in nominal else "open",
                            white=True, flat=weights.get("open"))
            ray = assemble(sc, s.views, s.view_shift, s.origin, s.spacing) / s.white_radiance
            gains = ray.mean(axis=(0, 1, 2, 3))
            w = ray.mean(axis=-1)
            neg = int((w < 0).sum())
            w = np.clip(w, 0, None)
            st = {"channel_means": [float(g) for g in gains], "clipped_negative": neg,
                  "mean_weight_x_views": float(w.mean() * V * U)}
            self._check_light(what, name, frames, float(w.mean() * V * U),
                              float(np.mean(nominal[name] if name in nominal else pats.ideal_weights("open")) * V * U))
            if name == "open":
                # the angular flat field: how much light each view brings; its centroid should sit
                # on the centre view (a whole-macropixel error in mask.origin moves it by a view)
                pv = w.mean(axis=(2, 3)) * V * U
                cy = float((pv.sum(axis=1) * np.arange(V)).sum() / pv.sum() - (V - 1) / 2)
                cx = float((pv.sum(axis=0) * np.arange(U)).sum() / pv.sum() - (U - 1) / 2)
                st["flat_per_view"] = np.round(pv, 4).tolist()
                st["flat_centroid_views"] = [cy, cx]
                self._check_exchanges(what, frames, sc, pats.ideal_weights("open"))
            else:
                names = list(nominal)
                corrs, per = correlations(w[None], np.stack([nominal[p] for p in names]))
                own = names.index(name)
                corr, per_view = float(corrs[0, own]), per[0, own]
                worst = np.unravel_index(int(np.argmin(per_view)), per_view.shape)
                ok, better = matches_nominal(corr, per_view, {p: float(corrs[0, i]) for i, p in enumerate(names)
                                                              if p != name})
                if not ok:
                    hint = (f"; pattern {max(better, key=better.get)!r} matches better "
                            f"({max(better.values()):.2f})") if better else self._origin_hint(name, sc, per_view.min())
                    raise LfsimError(f"{what} do not match the displayed pattern {s.data['patterns'][name]} "
                                     f"(correlation {corr:.2f} with its nominal weights, worst view "
                                     f"{tuple(int(i) for i in worst)} {per_view.min():.2f}, needs >= {MATCH_MIN}{hint}): "
                                     f"wrong pattern file, scans or mask.origin?")
                self._check_exchanges(what, frames, sc, nominal[name])
                st["correlation_with_nominal"] = corr
                st["worst_view_correlation"] = float(per_view.min())
            weights[name] = w
            stats[name] = st
        weights, stats = {k: weights[k] for k in scans}, {k: stats[k] for k in scans}
        return Calibration(weights, {
            "kind": "lfsim-rig-calibration", "views": s.views, "binning": s.binning,
            "origin": list(s.origin), "spacing": list(s.spacing), "view_shift": s.view_shift,
            "white_radiance": s.white_radiance, "source": source, "stats": stats,
            "pattern_hashes": {p: pats.digest(p) for p in weights}}, f"{source}: calibration")

    def _check_light(self, what: str, name: str, frames: list, measured: float, nominal: float) -> None:
        """Refuse a scan set that brings almost none of the light its pattern passes: a mean
        transmission below :data:`NEARLY_BLACK` of the displayed pattern's nominal one (the same
        rule for the plain pinholes' flat field and for every mask pattern).  The scans' frames
        and their stated exposure are what such a set gets wrong (a frame darkened, an exposure
        written too long), so the message names them; the flat field names the white target's
        radiance too.  Left alone, the calibrated operator passed 1e-20 of the light and the
        reconstruction came out 1e20 too bright, blamed on the light field."""
        if not nominal > 0 or measured >= NEARLY_BLACK * nominal:
            return
        exps = sorted({float(f["exposure"]) for f in frames})
        exp = f"{exps[0]:g}" if len(exps) == 1 else f"{exps[0]:g} to {exps[-1]:g}"
        files = f"{self.decoder.describe(frames[0]['file'])}" + (f" and {len(frames) - 1} more" if len(frames) > 1 else "")
        scans = (f"the scans' exposure (calibration.scans.{name}[*].exposure in {SPEC_FILE}: {exp}) or the scan "
                 f"files ({files})")
        if name == "open":
            raise LfsimError(f"{what}: the flat field is nearly black (mean transmission {measured:.3g} of "
                             f"calibration.white_radiance {self.spec.white_radiance:g}); white_radiance too large, "
                             f"pinholes closed or lens capped, or {scans} wrong by that factor?")
        raise LfsimError(f"{what} are nearly black (mean transmission {measured:.3g}, {measured / nominal:.3g} of the "
                         f"displayed pattern's nominal {nominal:.3g}, where the flat field passes its own): {scans} "
                         f"are wrong by that factor")

    def _check_exchanges(self, what: str, frames: list, scans: dict, nominal: np.ndarray) -> None:
        """Refuse a scan set in which two scans hold each other's offsets' content: exchanged,
        they fit what their offsets show nominally by :data:`EXCHANGE_BY` better than as
        labelled (:func:`exchanged_scans`).  Some sets cannot tell: those whose offsets all
        show the same (plain pinholes lighting every pixel), and those of a sensor smaller than
        a pinhole period (a scan then shows too little of its pattern; the optics' fall-off
        decides)."""
        s = self.spec
        H, W = next(iter(scans.values())).shape[:2]
        if H < s.spacing[0] or W < s.spacing[1]:
            return
        gain, k, j, swapped, labelled = exchanged_scans(
            {key: img.mean(axis=-1) for key, img in scans.items()},
            nominal_scans(nominal, s.views, s.view_shift, s.origin, s.spacing))
        if gain > EXCHANGE_BY:
            files = {(int(f["offset"][0]), int(f["offset"][1])): f["file"] for f in frames}
            raise LfsimError(f"{what}: {self.decoder.describe(files[k])} (pinhole offset {list(k)}) fits offset "
                             f"{list(j)}, and {self.decoder.describe(files[j])} (offset {list(j)}) fits offset "
                             f"{list(k)}: exchanged, the two correlate {swapped:.2f} with what their offsets show, as "
                             f"labelled {labelled:.2f}; scan files swapped, or their offsets in {SPEC_FILE}?")

    def _origin_hint(self, name: str, scans: dict, current: float) -> str:
        """Suggest a mask origin within 2 macropixels under which the scans match ``name``."""
        s = self.spec
        V, U, H, W = s.shape
        best = (current, None)
        for dy in range(-2, 3):
            for dx in range(-2, 3):
                o = (s.origin[0] + dy, s.origin[1] + dx)
                if (dy, dx) == (0, 0):
                    continue
                try:
                    nom = nominal_weights(self.patterns.pattern(name), s.views, s.view_shift, o, H, W)
                    ray = assemble(scans, s.views, s.view_shift, o, s.spacing).mean(axis=-1)
                except LfsimError:
                    continue
                score = min(correlation(ray[v, u], nom[v, u]) for v in range(V) for u in range(U))
                if score > best[0]:
                    best = (score, o)
        if best[1] is None or best[0] < MATCH_MIN:
            return ""
        return f"; with mask.origin {list(best[1])} they match (worst view {best[0]:.2f})"

    def check(self, cal: Calibration) -> None:
        """Refuse a saved calibration unless it was made with this recording's geometry and patterns."""
        s = self.spec
        if tuple(cal.shape) != s.shape:
            raise LfsimError(f"calibration is for a {cal.shape} light field, this rig records {s.shape}")
        ours = {"binning": s.binning, "origin": list(s.origin), "spacing": list(s.spacing),
                "view_shift": s.view_shift}
        for k, v in ours.items():   # the geometry the weights were measured with must be this rig's
            if k in cal.meta and cal.meta[k] != v:
                raise LfsimError(f"calibration was made with {k} {cal.meta[k]}, this rig's {SPEC_FILE} says {v}")
        for p, h in cal.meta.get("pattern_hashes", {}).items():
            if p in s.pattern_names() + ["open"] and self.patterns.digest(p) != h:
                raise LfsimError(f"calibration was made with a different pattern {p!r} than {SPEC_FILE} shows")
        # the weights must follow the patterns they calibrate by the rule a calibration is made by
        # (matches_nominal), and correlate with them as the calibration's own statistics say
        names = self.patterns.names()
        stats = cal.meta.get("stats") or {}
        mine = [p for p in cal.patterns if p in names]
        if not mine:
            return
        nominal = np.stack([self.patterns.ideal_weights(p) for p in names])
        corrs, per = correlations(np.stack([cal.weights[p] for p in mine]), nominal)
        for i, p in enumerate(mine):
            own = names.index(p)
            corr, per_view = float(corrs[i, own]), per[i, own]
            ok, better = matches_nominal(corr, per_view, {q: float(corrs[i, j]) for j, q in enumerate(names) if q != p})
            if not ok:
                hint = (f"; pattern {max(better, key=better.get)!r} matches them better ({max(better.values()):.2f})"
                        if better else "")
                raise LfsimError(f"{cal.where}: the weights of pattern {p!r} do not match the pattern {SPEC_FILE} "
                                 f"displays (correlation {corr:.2f} with its nominal weights, worst view "
                                 f"{float(per_view.min()):.2f}, needs >= {MATCH_MIN}{hint}): weights altered or "
                                 f"exchanged, or a calibration of another rig?")
            said = stats.get(p, {}).get("correlation_with_nominal") if isinstance(stats.get(p), dict) else None
            if said is not None and not (isinstance(said, (int, float)) and abs(corr - said) <= STATS_TOL):
                raise LfsimError(f"{cal.where}: the weights of pattern {p!r} correlate {corr:.4f} with its nominal "
                                 f"weights, its meta.stats say {said!r}: the weights were altered after calibration; "
                                 f"calibrate again")
