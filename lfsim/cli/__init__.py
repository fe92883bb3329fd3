"""The ``lfsim`` command.

Each subsystem registers its own subcommands (a ``register(subparsers)`` function in its
``cli`` module, listed in :data:`COMMAND_MODULES`).  Bad input exits with status 2 and a
one-line reason; no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from ..errors import LfsimError

COMMAND_MODULES = [
    "lfsim.cli.core",           # import, capture, designs, info, study, demo
    "lfsim.cli.design",        # optimise-mask
    "lfsim.cli.render",        # render, show-setup
    "lfsim.cli.rig",           # rig simulate, check, calibrate, training, reconstruct
    "lfsim.cli.atoms",         # learn
    "lfsim.cli.solve",         # reconstruct, evaluate
    "lfsim.cli.data",          # data
]


def add_force(p, help: str = "replace an existing output that this command wrote (nothing else)") -> None:
    """Every command that writes takes ``--force`` (the output rule: :mod:`lfsim.output`)."""
    p.add_argument("--force", action="store_true", help=help)


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    p = argparse.ArgumentParser(prog="lfsim", description="Compressive light field camera testbed")
    p.add_argument("--version", action="version", version=f"lfsim {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        rc = args.func(args)
    except LfsimError as e:
        print(f"lfsim {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lfsim {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
