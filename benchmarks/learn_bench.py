"""Dictionary learning benchmark: lfsim's DictionaryLearner against one epoch of SPAMS trainDL.

Training: a coreset of the highest-variance patches of the shared Illum and Lytro light
fields; held out: random patches of the HCI scene.  Both learners get the same training
set and the same number of atoms; the held-out representation error (relative, OMP with
``--sparsity`` atoms) and the wall time are reported side by side, with the 4D DCT as a
reference.  Defaults are the demo size (7x7x5x5); ``--patch 11 --atoms 5000 --coreset
50000`` is the paper size.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--patch", type=int, default=7)
    ap.add_argument("--atoms", type=int, default=1225)
    ap.add_argument("--coreset", type=int, default=16000)
    ap.add_argument("--random", type=int, default=200000)
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--sparsity", type=int, default=8)
    ap.add_argument("--no-spams", action="store_true")
    ap.add_argument("--json")
    a = ap.parse_args(argv)

    from lfsim.atoms import DictionaryLearner, dct4, representation_error
    from lfsim.atoms.training import DEMO_TRAIN, load_lightfield, training_patches
    from lfsim.data import shared_lightfield

    rng = np.random.default_rng(0)
    p = a.patch
    lfs = [load_lightfield(str(shared_lightfield(n)), views=5) for n in DEMO_TRAIN]
    X = training_patches(lfs, p, a.random, a.coreset, rng)
    held = load_lightfield(str(shared_lightfield("hci-antinous")), views=5, scale=0.5)
    Xt = training_patches([held], p, 5000, None, np.random.default_rng(1))
    n = X.shape[1]
    print(f"training: {len(X)} patches ({p}x{p}x5x5, n = {n}), {a.atoms} atoms; held out: {len(Xt)} HCI patches; "
          f"load average {os.getloadavg()[0]:.1f}", flush=True)
    res = {"patch": p, "atoms": a.atoms, "coreset": len(X), "sparsity": a.sparsity}
    D0 = dct4((p, p, 5, 5))
    res["dct_heldout"] = representation_error(D0, Xt, a.sparsity)
    t = time.perf_counter()
    est = DictionaryLearner(n_atoms=a.atoms, sparsity=a.sparsity, n_iter=a.epochs, init=D0, random_state=0,
                            verbose=1).fit(X)
    res["lfsim_s"] = time.perf_counter() - t
    res["lfsim_heldout"] = representation_error(est.atoms_, Xt, a.sparsity)
    res["lfsim_train"] = est.error_[-1]
    print(f"lfsim (approximate K-SVD, {a.epochs} epochs): {res['lfsim_s']:.0f} s, held-out error "
          f"{res['lfsim_heldout']:.4f} (DCT {res['dct_heldout']:.4f})", flush=True)
    if not a.no_spams:
        import spams

        Xf = np.asfortranarray(X.T.astype(np.float64))
        bs = 512
        t = time.perf_counter()
        Ds = spams.trainDL(Xf, K=a.atoms, lambda1=0.15, mode=2, iter=int(np.ceil(len(X) / bs)), batchsize=bs,
                           numThreads=-1, verbose=False)
        res["spams_s"] = time.perf_counter() - t
        res["spams_heldout"] = representation_error(np.asarray(Ds, np.float32), Xt, a.sparsity)
        print(f"SPAMS trainDL (one epoch, {int(np.ceil(len(X) / bs))} minibatches of {bs}): {res['spams_s']:.0f} s, "
              f"held-out error {res['spams_heldout']:.4f}", flush=True)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
