"""``lfsim data``: the real light fields lfsim knows, where they come from, which are here."""

from __future__ import annotations

import os


def cmd_data(a) -> int:
    from ..data import DATASETS, available, shared_lightfields_dir

    root = shared_lightfields_dir()
    env = os.environ.get("LFSIM_SHARED_LIGHTFIELDS")
    if env and root is None:
        print(f"data folder: none: LFSIM_SHARED_LIGHTFIELDS={env} names no folder (unset it to use "
              f"../shared/data/lightfields beside the checkout)")
    else:
        print(f"data folder: {root if root else 'none'} (set LFSIM_SHARED_LIGHTFIELDS, or place "
              f"../shared/data/lightfields beside the checkout)")
    have = available()
    for name, d in DATASETS.items():
        print(f"\n{name}  [{'present' if have[name] else 'missing'}]")
        for k in ("what", "source", "licence", "used_by"):
            print(f"  {k.replace('_', ' '):8s} {d[k]}")
    missing = [n for n, ok in have.items() if not ok]
    print("\n" + ("all datasets present" if not missing else
                  f"{len(missing)} missing: studies and the demo use rendered scenes in their place and say so"))
    return 0


def register(sub) -> None:
    p = sub.add_parser("data", help="list the real light fields lfsim knows, their sources and licences, "
                                    "and which are present")
    p.set_defaults(func=cmd_data)
