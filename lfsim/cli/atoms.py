"""``lfsim learn``: learn a dictionary of light field atoms."""

from __future__ import annotations

import os
import time

from ..errors import LfsimError
from . import COMMANDS, COUNT, EPOCHS, Number, PATCH, SCALE, SEED, VIEWS, add_force

#: random patches drawn before the coreset: each is read and ranked, so beyond this it is hours of drawing
RANDOM = Number(int, 1, 10**7)
from .core import add_import_args, load_from_args


def cmd_learn(a) -> int:
    from ..atoms.learn import representation_error
    from ..atoms.training import check_texture, learn_dictionary, training_patches

    import numpy as np

    from ..output import check

    if a.scales and len(set(a.scales)) != len(a.scales):
        raise LfsimError(f"--scales repeats a scale ({' '.join(f'{s:g}' for s in a.scales)}); give each once")
    inputs = list(a.lightfields) + [a.holdout]
    check(a.output, force=a.force, inputs=inputs, kind="npz", content="dictionary")
    if a.figure:
        check(a.figure, force=a.force, inputs=inputs, kind="png")
    t0 = time.perf_counter()
    print(f"learning {a.atoms} atoms of {a.patch}x{a.patch}x{a.views}x{a.views} from {len(a.lightfields)} light field(s)",
          flush=True)
    lfs = [load_from_args(a, s, views=a.views) for s in a.lightfields]
    check_texture(lfs, a.lightfields)
    held = load_from_args(a, a.holdout, views=a.views) if a.holdout else None  # read (or refused) before training
    if held is not None:
        check_texture([held], [a.holdout], "to measure a held-out error on")
        if a.patch > min(held.H, held.W):
            raise LfsimError(f"--holdout {a.holdout}: {a.patch} px patches do not fit its {held.W}x{held.H} px views")
    if a.scales:
        lfs = [lf.resample(s) if s != 1 else lf for lf in lfs for s in a.scales]
        print(f"training at pixel scales {', '.join(f'{s:g}' for s in a.scales)}: {len(lfs)} light fields", flush=True)
    D = learn_dictionary(lfs, patch=a.patch, views=a.views, atoms=a.atoms, coreset_size=a.coreset,
                         random_count=a.random, sparsity=a.sparsity, epochs=a.epochs, seed=a.seed, verbose=1)
    D.meta["sources"] = [os.path.abspath(s) for s in a.lightfields]
    D.meta["scales"] = [float(s) for s in (a.scales or [1.0])]
    line = f"final training representation error {D.meta['train_error']:.4f} (relative, {a.sparsity} atoms/patch)"
    if held is not None:
        X = training_patches([held], a.patch, 20000, 5000, np.random.default_rng(a.seed + 1))
        err = representation_error(D.atoms, X, a.sparsity)
        D.meta["holdout"] = {"source": os.path.abspath(a.holdout), "error": err}
        line += f"; held-out {err:.4f}"
    D.save(a.output, force=a.force, inputs=inputs)
    print(line)
    if a.figure:
        from ..viz.atoms import plot_atoms
        plot_atoms(D, a.figure, force=a.force)
        print(f"atom mosaic: {a.figure}")
    print(f"wrote {a.output} ({D.d} atoms, {D.overcompleteness:.2f}x overcomplete) in {time.perf_counter() - t0:.1f} s")
    return 0


def register(sub) -> None:
    p = sub.add_parser("learn", help=COMMANDS["learn"][1])
    p.add_argument("lightfields", nargs="+", metavar="LF", help="EXR light fields or importable folders")
    p.add_argument("-o", "--output", required=True, help="dictionary file (.npz)")
    p.add_argument("--patch", type=PATCH, default=11, help="patch side in pixels (default: %(default)s)")
    p.add_argument("--scales", type=SCALE, nargs="+", action="extend", metavar="S",
                   help="train over several pixel scales: each light field resampled by each S (recorded in the "
                        "dictionary; repeatable, the scales add up; default: as loaded)")
    p.add_argument("--views", type=VIEWS, default=5, help="central N x N views used (default: %(default)s)")
    p.add_argument("--atoms", type=Number(int, 1, 10**6), default=5000, help="dictionary atoms (default: %(default)s)")
    p.add_argument("--coreset", type=Number(int, 1, RANDOM.hi // 20), default=50000,
                   help="training patches kept, the highest-variance ones, at most 500000 (default: %(default)s)")
    p.add_argument("--random", type=RANDOM, help="random patches drawn before the coreset, at most 1e7 "
                                                 "(default: 20 x coreset)")
    p.add_argument("--sparsity", type=COUNT, default=8, help="atoms per training patch (default: %(default)s)")
    p.add_argument("--epochs", type=EPOCHS, default=10, help="learning epochs, sweeps over the training patches: "
                                                            "at most 1000 (default: %(default)s)")
    p.add_argument("--seed", type=SEED, default=0, help="seed of patch sampling and learning (default: %(default)s)")
    p.add_argument("--holdout", metavar="LF",
                   help="a light field to report the held-out representation error on (default: none)")
    p.add_argument("--figure", metavar="PNG", help="write an atom mosaic (default: none)")
    add_import_args(p)
    add_force(p)
    p.set_defaults(func=cmd_learn)
