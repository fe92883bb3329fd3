"""The command line: one table of commands, fast start-up, and help for every option."""

import argparse
import subprocess
import sys

import pytest

from lfsim.cli import COMMANDS, build_parser


def _subparsers(p):
    return next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))


def _all_parsers():
    top = build_parser()
    out = []

    def walk(p, prefix):
        sub = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        out.append((prefix, p))
        for s in sub:
            for name, child in s.choices.items():
                walk(child, f"{prefix} {name}".strip())

    walk(top, "")
    return top, out


def test_command_table_matches_what_the_modules_register():
    top = build_parser()
    sub = _subparsers(top)
    assert list(sorted(sub.choices)) == sorted(COMMANDS)
    helps = {a.dest: a.help for a in sub._choices_actions}
    assert helps == {name: help for name, (_, help) in COMMANDS.items()}


def test_help_and_argument_errors_import_no_command_code():
    code = ("import sys\nfrom lfsim.cli import main\n"
            "for argv in (['--help'], ['capture']):\n"
            "    try:\n        main(argv)\n    except SystemExit:\n        pass\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('mitsuba', 'drjit', 'sklearn', 'scipy', "
            "'matplotlib') or m in ('lfsim.render', 'lfsim.solve', 'lfsim.cli.solve', 'lfsim._llvm'))\n"
            "print('BAD', bad)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "BAD []" in r.stdout, r.stdout + r.stderr


def _options():
    _, parsers = _all_parsers()
    for name, p in parsers:
        if not name:
            continue
        for a in p._actions:
            if a.option_strings and not isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
                yield name, a


@pytest.mark.parametrize("name,action", [pytest.param(n, a, id=f"{n} {a.option_strings[-1]}") for n, a in _options()])
def test_every_option_has_help_with_its_default_and_choices(name, action):
    h = action.help or ""
    assert h and h != argparse.SUPPRESS, f"lfsim {name} {action.option_strings[-1]}: no help"
    if not any(action.default is x for x in (None, False, argparse.SUPPRESS)) and action.required is False:
        assert "%(default)" in h or "default" in h, f"lfsim {name} {action.option_strings[-1]}: default not shown"
    if action.choices and action.metavar:   # a metavar hides the choice list: the help must give it
        assert all(str(c) in h for c in action.choices), f"lfsim {name} {action.option_strings[-1]}: choices hidden"


@pytest.mark.parametrize("name,action", [pytest.param(n, a, id=f"{n} {a.option_strings[-1]}") for n, a in _options()])
def test_every_numeric_option_is_bounded(name, action):
    """No bare int/float: each numeric option states its range (cli.Number) or its choices, so
    an out-of-range size or count is refused while parsing, before anything is allocated."""
    from lfsim.cli import Number

    if action.type in (int, float):
        assert action.choices, f"lfsim {name} {action.option_strings[-1]}: unbounded {action.type.__name__}"
    if isinstance(action.type, Number) and action.default is not None and action.default is not argparse.SUPPRESS:
        for v in (action.default if isinstance(action.default, (list, tuple)) else [action.default]):
            action.type(str(v))   # the default itself lies in the stated range


@pytest.mark.parametrize("argv,message", [
    (["capture", "x", "-o", "y", "--design", "random", "--tile", "100000"], "--tile: must be an integer in [1, 8192]"),
    (["capture", "x", "-o", "y", "--design", "random", "--seed", "-1"], "--seed: must be an integer in [0, "),
    (["learn", "x", "-o", "d.npz", "--epochs", "0"], "--epochs: must be an integer in [1, 1000]"),
    (["reconstruct", "c", "dct", "-o", "r.exr", "--patch", "1e3"], "--patch: expected an integer"),
    (["evaluate", "x", "--border", "-5"], "--border: must be an integer >= 0"),
    (["optimise-mask", "d", "-o", "m.npz", "--iterations", "-5"], "--iterations: must be an integer in [1, 10000]"),
    (["evaluate", "x", "--scale", "nan"], "--scale: must be a number in (0, 16]"),
    (["show-setup", "cards", "-o", "s.png", "--window", "100000", "100000"], "--window: must be an integer in [16, 8192]"),
    (["rig", "simulate", "cards", "-o", "r", "--gamma", "0"], "--gamma: must be a number in [0.1, 10]"),
])
def test_out_of_range_options_are_refused_in_one_line(capsys, argv, message):
    from lfsim.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
