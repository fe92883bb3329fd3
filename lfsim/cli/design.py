"""``lfsim optimise-mask``: optimised codes for a dictionary (paper Eq. 8).

::

    lfsim optimise-mask dict.npz -o mask.npz [--tau 0.5 --tile T --binary --seed S]
                        [--kind mask|coded-aperture|dual-layer --shots N --restarts R]

The mask file stores ``tile`` (read by ``lfsim capture --design optimised --mask mask.npz``),
``tiles`` / ``aperture_codes`` for several shots or other designs, ``tau``, ``mu``, the
convergence ``history`` and, in ``meta``, the dictionary's provenance.
"""

from __future__ import annotations

import os
import time

import numpy as np

from ..errors import LfsimError
from . import COUNT, ITERATIONS, Number, POSITIVE, SEED, SHOTS, TRANSMISSION, add_force


def load_dictionary(path: str):
    """A dictionary file as ``(atoms (n, d), patch_shape, provenance)``."""
    from ..atoms.dictionary import Dictionary

    d = Dictionary.load(path)
    if d.d < 2:
        raise LfsimError(f"{path}: {d.d} atom; the coherence mu (Eq. 8) needs at least 2 atoms")
    prov = {"path": os.path.abspath(path), "atoms": d.d, "patch_shape": list(d.patch_shape), **d.meta}
    return np.asarray(d.atoms), tuple(d.patch_shape), prov


def reference_mu(model, D, tau: float, seeds: int = 5) -> float:
    """Mean mu of random tiles of the same tau under the same model (for the printout)."""
    from ..design import codes_mu, project_box_mean

    vals = []
    for s in range(seeds):
        rng = np.random.default_rng([s, 4242])
        codes = [project_box_mean(rng.uniform(max(0, 2 * b.tau - 1), min(1, 2 * b.tau), b.shape), b.tau)
                 for b in model.blocks]
        vals.append(codes_mu(model, D, codes, zero_columns="drop"))
    return float(np.mean(vals))


def cmd_optimise_mask(a) -> int:
    from .. import design as O
    from ..output import check

    uses = {"mask": ("tile", "positions"), "coded-aperture": (), "dual-layer": ("tile", "positions", "aperture_tau")}
    for opt in ("tile", "positions", "aperture_tau"):  # an option the design ignores is refused, not dropped
        if getattr(a, opt) is not None and opt not in uses[a.kind]:
            raise LfsimError(f"--{opt.replace('_', '-')} does not apply to --kind {a.kind} (it would be "
                             f"ignored); drop it")
    if a.swaps is not None and not a.binary:
        raise LfsimError("--swaps sets the binarisation's swap trials; it goes with --binary (it would be ignored)")
    a.tile = 11 if a.tile is None else a.tile
    a.aperture_tau = 0.5 if a.aperture_tau is None else a.aperture_tau
    check(a.output, force=a.force, inputs=[a.dictionary], kind="npz", content="mask")
    t0 = time.perf_counter()
    D, ps, prov = load_dictionary(a.dictionary)
    p, _, V, U = ps
    print(f"dictionary {a.dictionary}: {D.shape[1]} atoms of {p}x{p}x{V}x{U}")
    tau = O.check_feasible_tau(a.tau)
    positions = "all" if a.positions is None else a.positions
    if a.kind == "mask":
        model = O.mask_model(ps, tile=a.tile, tau=tau, shots=a.shots, positions=positions, seed=a.seed)
    elif a.kind == "coded-aperture":
        model = O.aperture_model(ps, tau=tau, shots=a.shots)
    else:
        model = O.dual_layer_model(ps, tile=a.tile, tau=tau, aperture_tau=a.aperture_tau, shots=a.shots,
                                   positions=positions, seed=a.seed)
    n_free = sum(int(np.prod(b.shape)) for b in model.blocks)
    print(f"optimising {a.kind} ({a.shots} shot(s)): {n_free} free code values, {model.K} patch position(s), "
          f"tau >= {tau:g}, {a.restarts} restart(s), seed {a.seed}")
    log = print if a.verbose else None
    res = O.optimise_codes(model, D, restarts=a.restarts, seed=a.seed, max_iter=a.iterations, binary=a.binary,
                           swaps=200 if a.swaps is None else a.swaps, zero_columns="drop" if a.drop_zero else "error",
                           dtype=np.float32 if a.float32 else np.float64, time_limit=a.time_limit,
                           provenance={"dictionary": prov, "command": "optimise-mask",
                                       "settings": {k: v for k, v in vars(a).items() if k != "func"}}, log=log)
    if res.note:
        print(res.note)
    for r in res.restarts:
        print(f"  restart {r['restart']}: mu {r['value_initial']:.4f} -> {r['value']:.4f} "
              f"({r['iterations']} iterations, {r['seconds']:.1f} s)")
    if tau < 1:
        ref = reference_mu(model, D, tau)
        print(f"mu {res.mu:.4f} (random codes of the same tau: {ref:.4f}); transmission "
              + ", ".join(f"{k} {v:.3f}" for k, v in res.transmission().items()))
    res.save(a.output, force=a.force, inputs=[a.dictionary])
    print(f"wrote {a.output} in {time.perf_counter() - t0:.1f} s")
    return 0


def register(sub) -> None:
    p = sub.add_parser("optimise-mask", help="optimise mask / aperture codes for a dictionary (min mu, Eq. 8)")
    p.add_argument("dictionary", help="dictionary .npz (lfsim learn)")
    p.add_argument("-o", "--output", required=True, help="mask .npz")
    p.add_argument("--tau", type=TRANSMISSION, default=0.5, help="minimum mean transmission (default: %(default)s)")
    p.add_argument("--tile", type=Number(int, 1, 1024), help="mask tile period T (mask and dual layer; default: 11)")
    p.add_argument("--binary", action="store_true", help="binarise for a printable mask, reports mu before/after (default: continuous codes)")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the initial codes (default: %(default)s)")
    p.add_argument("--restarts", type=Number(int, 1, 10000), default=3,
                   help="random restarts, the best kept (default: %(default)s)")
    p.add_argument("--iterations", type=ITERATIONS, default=150,
                   help="maximum iterations per restart, at most 10000 (default: %(default)s)")
    p.add_argument("--shots", type=SHOTS, default=1, help="optimise one code per shot (default: %(default)s)")
    p.add_argument("--kind", choices=["mask", "coded-aperture", "dual-layer"], default="mask",
                   help="the kind of camera whose codes are optimised: a mask tile per shot, aperture codes, or "
                        "both layers (default: %(default)s)")
    p.add_argument("--aperture-tau", type=TRANSMISSION, help="dual layer: aperture code transmission (default: 0.5)")
    p.add_argument("--positions", type=COUNT,
                   help="use a seeded subset of the distinct patch positions, for speed (default: all)")
    p.add_argument("--swaps", type=Number(int, 0, 10**5), help="with --binary: maximum swap trials, at most 100000 "
                                                                "(default: 200)")
    p.add_argument("--time-limit", type=POSITIVE, help="seconds for the whole search: the restart running then stops, no further one starts "
                        "(default: no limit)")
    p.add_argument("--float32", action="store_true", help="single precision products, about 2x faster (default: double)")
    p.add_argument("--drop-zero", action="store_true",
                   help="leave zero-norm projected atoms out of mu (default: such atoms are an error)")
    p.add_argument("-v", "--verbose", action="store_true", help="print every iteration")
    add_force(p)
    p.set_defaults(func=cmd_optimise_mask)
