"""The ``lfsim`` console command: runs the command line inside a guard, so that Ctrl-C while
the modules load or the environment is checked ends with the same one line and exit status
(130) as Ctrl-C later (``import lfsim`` itself loads nothing heavy, see :mod:`lfsim`).  Ctrl-C
before this runs at all -- while the interpreter itself starts, in its first tens of
milliseconds -- is the interpreter's own to report."""

import sys


def main() -> int:
    try:
        from lfsim.cli import main as cli_main

        return cli_main()
    except KeyboardInterrupt:   # one the command's own handlers did not see (they clean up what they wrote)
        print("lfsim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
