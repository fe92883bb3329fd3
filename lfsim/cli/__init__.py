"""The ``lfsim`` command.

Each subsystem registers its own subcommands (a ``register(subparsers)`` function in its
``cli`` module, listed in :data:`COMMANDS`); only the module of the command being run is
imported, so ``lfsim --help`` and argument errors return at once.  Bad input exits with status 2 and a
one-line reason; no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import sys

from ..errors import LfsimError
from ..optics.patterns import MAX_TILE
from ..optics.pixelwise import MAX_SHOTS

#: every command: name -> (the module that registers it, its one-line help).  ``lfsim --help``
#: and a command's own parsing read this table and import only the module of the command
#: being run (``tests/test_cli.py`` checks the table against what the modules register).
COMMANDS = {
    "import": ("lfsim.cli.core", "import a folder of view images as an EXR light field"),
    "render": ("lfsim.cli.render", "render a scene's light field with Mitsuba (all views in one pass)"),
    "capture": ("lfsim.cli.core", "simulate a coded capture of a light field (or render one physically)"),
    "designs": ("lfsim.cli.core", "list every camera design with its transmission tau"),
    "info": ("lfsim.cli.core", "describe a light field, image, capture folder or npz"),
    "learn": ("lfsim.cli.atoms", "learn a dictionary of light field atoms"),
    "optimise-mask": ("lfsim.cli.design", "optimise mask / aperture codes for a dictionary (min mu, Eq. 8)"),
    "reconstruct": ("lfsim.cli.solve", "reconstruct a light field from a capture folder"),
    "evaluate": ("lfsim.cli.solve", "capture, reconstruct and score a ground-truth light field"),
    "rig": ("lfsim.cli.rig", "hardware rig folders: simulate, check, calibrate, training, reconstruct"),
    "study": ("lfsim.cli.core", "run a study (lfsim study --list)"),
    "demo": ("lfsim.cli.core", "the main job on the embedded default scene"),
    "show-setup": ("lfsim.cli.render", "draw the camera, the scene and ray bundles off screen (pyvista)"),
    "data": ("lfsim.cli.data", "list the real light fields lfsim knows, their sources and licences, "
                               "and which are present"),
}


class _Once:
    """Mixed into argparse's single-valued actions (``store``, ``store_true``, ...): an option
    given twice is refused by name.  Left to argparse, the last value silently wins
    (``--train A --train B`` kept B only); an option that gathers values says so with
    ``action="append"`` or ``"extend"``, which this leaves alone."""

    def __call__(self, parser, namespace, values, option_string=None):
        given = parser.__dict__.setdefault("_given", set())   # this parse's options (Parser resets it)
        if option_string is not None:
            if id(self) in given:
                raise argparse.ArgumentError(self, "given more than once; it holds one setting, which a second "
                                                   "one would silently replace: give it once")
            given.add(id(self))
        super().__call__(parser, namespace, values, option_string)


def _once(base):
    return type(f"Once{base.__name__}", (_Once, base), {})


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, like every other lfsim error, and which
    refuses a single-valued option given twice (:class:`_Once`): every command's parser and
    sub-parser is one (argparse makes sub-parsers of the parent's class)."""

    #: the command named on the command line (set by :func:`build_parser`), so that the
    #: top-level parser's errors (``unrecognized arguments``) name it too
    command: str | None = None

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        for name, base in (("store", argparse._StoreAction), ("store_const", argparse._StoreConstAction),
                           ("store_true", argparse._StoreTrueAction), ("store_false", argparse._StoreFalseAction)):
            self.register("action", name, _once(base))
        self.register("action", None, self._registry_get("action", "store"))

    def parse_known_args(self, args=None, namespace=None):
        self._given = set()
        return super().parse_known_args(args, namespace)

    def error(self, message):  # noqa: D401 - argparse's hook
        prog = f"lfsim {self.command}" if self.command else self.prog
        self.exit(2, f"{prog}: error: {message} (see {prog} --help)\n")


class Number:
    """An argparse ``type``: an int or float within stated bounds.  Every numeric option of every
    command has one (``tests/cli/test_cli.py`` checks), so a size, count or weight out of range
    is refused while parsing, with the range in the message, before anything is read or
    allocated.  ``Number(int, 1, 64)``; ``Number(float, 0, 1, lo_open=True)`` is (0, 1]."""

    def __init__(self, kind=int, lo=None, hi=None, *, lo_open=False, hi_open=False):
        self.kind, self.lo, self.hi, self.lo_open, self.hi_open = kind, lo, hi, lo_open, hi_open

    def describe(self) -> str:
        what = "an integer" if self.kind is int else "a number"
        if self.lo is not None and self.hi is not None and self.hi == 2 ** 31 - 1:  # a bound only C needs
            return f"{what} {'>' if self.lo_open else '>='} {self.lo} (at most {self.hi})"
        if self.lo is not None and self.hi is not None:
            return f"{what} in {'(' if self.lo_open else '['}{self.lo}, {self.hi}{')' if self.hi_open else ']'}"
        if self.lo is not None:
            return f"{what} {'>' if self.lo_open else '>='} {self.lo}"
        if self.hi is not None:
            return f"{what} {'<' if self.hi_open else '<='} {self.hi}"
        return what

    def __call__(self, s: str):
        try:
            v = self.kind(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {self.describe()}, got {s!r}") from None
        ok = math.isfinite(v)
        if ok and self.lo is not None:
            ok = v > self.lo if self.lo_open else v >= self.lo
        if ok and self.hi is not None:
            ok = v < self.hi if self.hi_open else v <= self.hi
        if not ok:
            raise argparse.ArgumentTypeError(f"must be {self.describe()}, got {s}")
        return v

    def __repr__(self) -> str:
        return f"Number({self.describe()})"


#: the shared ranges, so every command bounds the same quantity the same way
VIEWS = Number(int, 1, 64)          # views per side of a light field
PIXELS = Number(int, 1, 16384)      # an image side in pixels
PATCH = Number(int, 1, 64)          # a patch side in pixels
SEED = Number(int, 0, 2**32 - 1)
COUNT = Number(int, 1, 2**31 - 1)   # a positive count (atoms, patches, ...): what a C int carries
NONNEG = Number(int, 0, 2**31 - 1)
#: iteration counts: each iteration is a pass over the whole problem, so a count beyond these is
#: hours of work that a typo asked for (the defaults are 10 epochs, 150-300 iterations)
EPOCHS = Number(int, 1, 1000)       # learning sweeps over the training patches
ITERATIONS = Number(int, 1, 10**4)  # solver / optimiser iterations
SHOTS = Number(int, 1, MAX_SHOTS)   # lfsim.optics.pixelwise.MAX_SHOTS: every source of shots obeys it
TILE = Number(int, 1, MAX_TILE)     # a mask tile side in mask pixels
POSITIVE = Number(float, 0, lo_open=True)
NONNEG_REAL = Number(float, 0)
NOISE = Number(float, 0, 1e3)       # read noise, units of the white level (lfsim.sensor.MAX_READ_NOISE)
FRACTION = Number(float, 0, 1)
TRANSMISSION = Number(float, 0.001, 1)
SCALE = Number(float, 0, 16, lo_open=True)  # lfsim.lightfield.MAX_SCALE (the importers' and resample's bound)
BITS = Number(int, 1, 32)


def add_force(p, help: str = "replace an existing output file of the kind this command writes (an EXR, npz, "
                              "PNG or JSON file, recognised by its content; never a folder, a link or "
                              "another kind of file)") -> None:
    """Every command that writes takes ``--force`` (the output rule: :mod:`lfsim.output`)."""
    p.add_argument("--force", action="store_true", help=help)


class _Only:
    """Stands in for the subparsers object handed to a module's ``register``: only the
    parsers of ``wanted`` are added; the module's other commands go to a throw-away parser."""

    def __init__(self, sub, wanted: set):
        self._sub, self._wanted = sub, wanted

    def add_parser(self, name, **kw):
        if name in self._wanted:
            return self._sub.add_parser(name, **kw)
        return Parser(prog=f"lfsim {name}", add_help=False)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``lfsim`` parser.  With ``argv`` only the command it names gets its full parser
    (and only that command's module is imported); without, every command does."""
    from .. import __version__

    p = Parser(prog="lfsim", description="Compressive light field camera testbed")
    p.add_argument("--version", action="version", version=f"lfsim {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    if argv is None:
        wanted = set(COMMANDS)
    else:
        words = [x for x in argv if not x.startswith("-")]
        first = words[0] if words else None
        wanted = {first} if first in COMMANDS else set()
        if wanted:
            p.command = f"rig {words[1]}" if first == "rig" and len(words) > 1 else first
    done = set()
    for name, (module, help) in COMMANDS.items():
        if name not in wanted:
            sub.add_parser(name, help=help, add_help=False)
        elif module not in done:
            importlib.import_module(module).register(_Only(sub, wanted))
            done.add(module)
    return p


def _one_line_warnings() -> None:
    """Warnings on the command line are one line each (the message, not Python's source line)."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        text = str(message).strip().splitlines()[0] if str(message).strip() else category.__name__
        print(text if text.startswith("lfsim") else f"lfsim: warning: {text}", file=file or sys.stderr)

    warnings.showwarning = show


def _option_name(dest: str) -> str:
    """An argument's name as the user typed it: ``output`` is ``-o``, other options ``--name``,
    positional arguments their name in capitals."""
    if dest == "output":
        return "-o/--output"
    return dest.upper() if dest in POSITIONALS else "--" + dest.replace("_", "-")


#: the positional arguments' destinations (named in capitals in messages)
POSITIONALS = frozenset({"lightfield", "capture", "dictionary", "folder", "name", "scene", "path", "rig", "study"})


def main(argv: list[str] | None = None) -> int:
    if argv is None:   # the console script (tests call main with a list and keep Python's warnings)
        _one_line_warnings()
    argv = sys.argv[1:] if argv is None else list(argv)
    from ..errors import check_environment

    try:  # $LFSIM_THREADS and the like, once, before any module that reads them loads
        check_environment()
    except LfsimError as e:
        print(f"lfsim: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:   # the checks may ask a subprocess (the OpenMP runtime's rules)
        print("lfsim: interrupted", file=sys.stderr)
        return 130
    try:
        parser = build_parser(argv)  # imports the command's modules: Ctrl-C here is the same one line
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version, or a one-line argument error (Parser.error)
        return int(e.code or 0)
    except KeyboardInterrupt:
        print(f"lfsim {' '.join(a for a in argv[:2] if not a.startswith('-'))}: interrupted".replace("lfsim :", "lfsim:"),
              file=sys.stderr)
        return 130
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    empty = sorted(k for k, v in vars(args).items() if isinstance(v, str) and v == "" and k not in ("func", "pattern"))
    if empty:  # an empty path or name is never "absent": '-o ""' would otherwise be ignored
        print(f"lfsim {args.command}: error: {_option_name(empty[0])} is empty; give a path or name, or leave it out",
              file=sys.stderr)
        return 2
    name = " ".join([args.command] + ([args.rig_command] if getattr(args, "rig_command", None) else []))
    try:
        rc = args.func(args)
        if sys.stdout is not None:
            sys.stdout.flush()
    except LfsimError as e:
        print(f"lfsim {name}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"lfsim {name}: interrupted", file=sys.stderr)
        return 130
    except MemoryError as e:  # an allocation no estimate foresaw (another process took the memory meanwhile)
        detail = str(e).replace("Unable to allocate", "could not allocate") if str(e) else "an allocation failed"
        print(f"lfsim {name}: error: out of memory: {detail}; free memory or make the job smaller", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of our output went away (``lfsim info x | head``): stop quietly
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 141
    except OSError as e:  # the environment failed us (a full disk under stdout, a vanished folder): one line
        where = f" ({e.filename})" if getattr(e, "filename", None) else ""
        try:
            print(f"lfsim {name}: error: {e.strerror or e}{where}", file=sys.stderr)
        except OSError:
            pass
        return 2
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
