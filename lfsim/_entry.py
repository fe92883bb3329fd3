"""The ``lfsim`` console command: imports the command line inside a guard, so that Ctrl-C while
the modules load ends with the same one line and exit status (130) as Ctrl-C later (``import
lfsim`` itself loads nothing heavy, see :mod:`lfsim`)."""

import sys


def main() -> int:
    try:
        from lfsim.cli import main as cli_main
    except KeyboardInterrupt:
        print("lfsim: interrupted", file=sys.stderr)
        return 130
    return cli_main()


if __name__ == "__main__":
    sys.exit(main())
