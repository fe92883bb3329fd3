"""Mutation score of the core modules against their own tests.

A mutant is one small change to code that computes: an arithmetic operator flipped
(``+ -``, ``* /``), a comparison moved across its boundary or negated (``< <=``,
``> >=``, ``== !=``), a subscript index swapped (``[0] [1]``), a numeric constant changed
(``0 -> 1``, ``1 -> 0``, ``c -> c + 1``) or a ``not`` dropped.  Docstrings, type annotations,
error messages (anything inside ``raise``) and ``print`` calls are never mutated.

Each sampled mutant is written into a temporary copy of the package (the real files are
never touched), which is put first on ``PYTHONPATH``; the module's own tests then run with
``-x -q`` and a timeout.  A mutant is *killed* when the tests fail (or time out), *survives*
when they pass.  Survivors that are equivalent to the original (no observable change) can be
listed in :data:`EQUIVALENT` with a reason; they are reported apart and left out of the score.

Usage::

    python benchmarks/mutation.py                      # 22 mutants per module, seed 0
    python benchmarks/mutation.py --per-module 30 --seed 1 --json mutation.json
    python benchmarks/mutation.py --module sensor --all  # every mutant of one module
    python benchmarks/mutation.py --list                 # the sites, without running
"""

from __future__ import annotations

import argparse
import ast
import copy
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "lfsim"

#: module (relative to the package) -> its own tests (relative to the repository)
TARGETS: dict[str, list[str]] = {
    "metrics.py": ["tests/test_metrics.py"],
    "sensor.py": ["tests/test_sensor.py"],
    "optics/designs.py": ["tests/optics"],
    "optics/pixelwise.py": ["tests/optics"],
    "solve/reconstruct.py": ["tests/solve/test_reconstruct.py", "tests/solve/test_baselines.py"],
}
SHORT = {"metrics": "metrics.py", "sensor": "sensor.py", "designs": "optics/designs.py",
         "pixelwise": "optics/pixelwise.py", "reconstruct": "solve/reconstruct.py"}

#: mutants with no observable effect: (module, mutation, text of the original line, why).
#: A survivor matches when its module and mutation are equal and its line contains the text.
EQUIVALENT: list[tuple[str, str, str, str]] = [
    ("sensor.py", "4242 -> 4243", "default_rng([self.seed, 4242])",
     "salt of the fixed-pattern seed: another, equally distributed dark-offset pattern"),
    ("sensor.py", "0 -> 1", "seed: int = 0", "default seed of the fixed pattern: another realisation"),
    ("sensor.py", "+ -> -", "s = s + rng.normal(0.0, self.read_noise",
     "zero-mean Gaussian noise: -N(0, s^2) has the distribution of N(0, s^2)"),
    ("sensor.py", "+ -> -", "dn = dn + rng.normal(0.0, self.read_noise",
     "zero-mean Gaussian noise: -N(0, s^2) has the distribution of N(0, s^2)"),
    ("sensor.py", "> -> >=", "rng.normal(0.0, self.dsnu, tuple(shape) + (channels,)) if self.dsnu > 0",
     "a normal draw with sigma 0 is the zeros of the other branch"),
    ("sensor.py", "1 -> 0", "if int(v) != v or v < 1:",
     "bits = 0 (white level 0) is still rejected by the black-level check; file_bits by its own"),
    ("optics/designs.py", "2 -> 3", "s = 2 * int(np.lcm(max(Ty, 1), views))",
     "tau over three whole periods instead of two: the same mean transmission"),
    ("optics/designs.py", "1 -> 0", "s = 2 * int(np.lcm(max(Ty, 1), views))",
     "tile periods are >= 1 already, so max(T, 0) == max(T, 1)"),
    ("optics/designs.py", "11 -> 12", "Ty, Tx = (11, 11) if T is None",
     "reference size of an untiled mask's tau: any size estimates the same mean transmission"),
    ("solve/reconstruct.py", "[1] -> [0]", "d = pb.D.shape[1]",
     "d only sizes the empty result of a tile without patches, which cannot occur (tiles hold >= 1 grid row)"),
    ("solve/reconstruct.py", "0 -> 1", "sp.csr_matrix((0, d), dtype=np.float32)",
     "the empty result of a tile without patches, which cannot occur (tiles hold >= 1 grid row)"),
    ("solve/reconstruct.py", "is not -> is", "if pb.period is not None and per_key:",
     "large key groups then take the keyed-batch path: the same matrices, the same codes (a speed choice)"),
    ("solve/reconstruct.py", "1 -> 0", "max_workers=os.cpu_count() or 1",
     "os.cpu_count() is known here; the fallback is not reached"),
    ("solve/reconstruct.py", "1 -> 0", "grid.n_patches // (2 * (os.cpu_count() or 1)",
     "os.cpu_count() is known here; the fallback is not reached"),
    ("solve/reconstruct.py", "> -> >=", "sp.vstack(parts).tocsr() if len(parts) > 1 else parts[0]",
     "stacking a single part gives that part"),
    ("solve/reconstruct.py", "1 -> 0", "threadpool_limits(limits=1 if small else None",
     "the number of BLAS threads does not change the codes"),
]


def equivalent(module: str, site: "Site") -> str | None:
    for m, desc, text, why in EQUIVALENT:
        if m == module and desc == site.desc and text in site.source:
            return why
    return None

BINOP = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.FloorDiv: ast.Mult,
         ast.Pow: ast.Mult, ast.Mod: ast.FloorDiv}
CMPOP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq,
         ast.NotEq: ast.Eq, ast.Is: ast.IsNot, ast.IsNot: ast.Is, ast.In: ast.NotIn, ast.NotIn: ast.In}
SYM = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.FloorDiv: "//", ast.Pow: "**", ast.Mod: "%",
       ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=", ast.Eq: "==", ast.NotEq: "!=", ast.Is: "is",
       ast.IsNot: "is not", ast.In: "in", ast.NotIn: "not in"}


@dataclass
class Site:
    """One mutation: the ``index``-th mutable node in walk order, and what is done to it."""

    index: int
    line: int
    kind: str        # binop | cmp | subscript | const | not
    desc: str        # e.g. "+ -> -", "[0] -> [1]", "2 -> 3", "drop not"
    source: str = ""  # the original line, stripped


def _is_number(node) -> bool:
    return isinstance(node, ast.Constant) and type(node.value) in (int, float)


def _new_const(v):
    if v == 0:
        return type(v)(1)
    if v == 1:
        return type(v)(0)
    return v + 1


class _Marker(ast.NodeVisitor):
    """Mark the nodes that must not be mutated (docstrings, annotations, raise, print, f-strings)."""

    def __init__(self):
        self.frozen: set[int] = set()

    def _freeze(self, node):
        if node is not None:
            for n in ast.walk(node):
                self.frozen.add(id(n))

    def _docstring(self, node):
        body = getattr(node, "body", None)
        if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                and isinstance(body[0].value.value, str):
            self._freeze(body[0])

    def visit_Module(self, node):
        self._docstring(node)
        self.generic_visit(node)

    def visit_ClassDef(self, node):
        self._docstring(node)
        self.generic_visit(node)

    def visit_FunctionDef(self, node):
        self._docstring(node)
        self._freeze(node.returns)
        for a in node.args.args + node.args.kwonlyargs + node.args.posonlyargs:
            self._freeze(a.annotation)
        for a in (node.args.vararg, node.args.kwarg):
            if a is not None:
                self._freeze(a.annotation)
        self.generic_visit(node)

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_AnnAssign(self, node):
        self._freeze(node.annotation)
        self.generic_visit(node)

    def visit_Raise(self, node):
        self._freeze(node)

    def visit_JoinedStr(self, node):
        self._freeze(node)

    def visit_Call(self, node):
        if isinstance(node.func, ast.Name) and node.func.id == "print":
            self._freeze(node)
        self.generic_visit(node)


def _candidates(tree):
    """(node, kind, description) of every mutable node, in ``ast.walk`` order."""
    m = _Marker()
    m.visit(tree)
    index_consts = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Subscript) and _is_number(node.slice) and node.slice.value in (0, 1):
            index_consts.add(id(node.slice))
    out = []
    for node in ast.walk(tree):
        if id(node) in m.frozen:
            continue
        if isinstance(node, (ast.BinOp, ast.AugAssign)) and type(node.op) in BINOP:
            new = BINOP[type(node.op)]
            out.append((node, "binop", f"{SYM[type(node.op)]} -> {SYM[new]}"))
        elif isinstance(node, ast.Compare):
            for i, op in enumerate(node.ops):
                if type(op) in CMPOP:
                    out.append(((node, i), "cmp", f"{SYM[type(op)]} -> {SYM[CMPOP[type(op)]]}"))
        elif isinstance(node, ast.Subscript) and id(node.slice) in index_consts:
            v = node.slice.value
            out.append((node, "subscript", f"[{v}] -> [{1 - v}]"))
        elif _is_number(node) and id(node) not in index_consts:
            out.append((node, "const", f"{node.value!r} -> {_new_const(node.value)!r}"))
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            out.append((node, "not", "drop not"))
    return out


def sites(path: Path) -> list[Site]:
    src = path.read_text()
    lines = src.splitlines()
    tree = ast.parse(src)
    res = []
    for i, (node, kind, desc) in enumerate(_candidates(tree)):
        n = node[0] if isinstance(node, tuple) else node
        res.append(Site(i, n.lineno, kind, desc, lines[n.lineno - 1].strip()))
    return res


class _DropNot(ast.NodeTransformer):
    def __init__(self, target):
        self.target = target

    def visit_UnaryOp(self, node):
        if node is self.target:
            return node.operand
        return self.generic_visit(node)


def mutate(src: str, index: int) -> str:
    """Source of the module with mutation ``index`` applied."""
    tree = ast.parse(src)
    node, kind, _ = _candidates(tree)[index]
    if kind == "binop":
        node.op = BINOP[type(node.op)]()
    elif kind == "cmp":
        cmp, i = node
        cmp.ops[i] = CMPOP[type(cmp.ops[i])]()
    elif kind == "subscript":
        node.slice = ast.Constant(1 - node.slice.value)
    elif kind == "const":
        node.value = _new_const(node.value)
    elif kind == "not":
        tree = _DropNot(node).visit(tree)
    return ast.unparse(ast.fix_missing_locations(tree))


def run_tests(pkg_parent: Path, tests: list[str], timeout: float) -> tuple[str, float, str]:
    """('passed' | 'failed' | 'timeout', seconds, tail of the output)."""
    env = dict(os.environ, PYTHONPATH=str(pkg_parent) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               PYTHONDONTWRITEBYTECODE="1")
    # -P: do not put the working directory (holding the real package) first on sys.path
    cmd = [sys.executable, "-P", "-m", "pytest", "-x", "-q", "-p", "no:randomly", *tests]
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.perf_counter() - t0, ""
    status = "passed" if r.returncode == 0 else "failed"
    return status, time.perf_counter() - t0, (r.stdout + r.stderr)[-2000:]


def which_package(pkg_parent: Path) -> str:
    env = dict(os.environ, PYTHONPATH=str(pkg_parent))
    r = subprocess.run([sys.executable, "-P", "-c", f"import {PACKAGE}; print({PACKAGE}.__file__)"], cwd=ROOT,
                       env=env, capture_output=True, text=True)
    return r.stdout.strip()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--per-module", type=int, default=22, help="mutants sampled per module (default 22)")
    ap.add_argument("--all", action="store_true", help="every mutant, no sampling")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--module", action="append", help=f"only these modules ({', '.join(SHORT)})")
    ap.add_argument("--timeout", type=float, default=None, help="seconds per test run (default 3x baseline + 30)")
    ap.add_argument("--list", action="store_true", help="list the sampled mutants and exit")
    ap.add_argument("--json", help="write the report here")
    args = ap.parse_args(argv)

    mods = [SHORT.get(m, m) for m in args.module] if args.module else list(TARGETS)
    for m in mods:
        if m not in TARGETS:
            ap.error(f"unknown module {m!r}")
    plan = {}
    for m in mods:
        rnd = random.Random(f"{args.seed}:{m}")  # a module's sample does not depend on the others run
        all_sites = sites(ROOT / PACKAGE / m)
        chosen = all_sites if args.all or args.per_module >= len(all_sites) else \
            sorted(rnd.sample(all_sites, args.per_module), key=lambda s: s.index)
        plan[m] = (all_sites, chosen)
    if args.list:
        for m, (all_sites, chosen) in plan.items():
            print(f"{m}: {len(chosen)} of {len(all_sites)} sites")
            for s in chosen:
                print(f"  #{s.index:<4d} line {s.line:<4d} {s.desc:<14s} {s.source}")
        return 0

    report = {"seed": args.seed, "per_module": None if args.all else args.per_module, "modules": {}}
    tmp = Path(tempfile.mkdtemp(prefix="lfsim-mutants-"))
    try:
        shutil.copytree(ROOT / PACKAGE, tmp / PACKAGE, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        got = which_package(tmp)
        if not got.startswith(str(tmp)):
            print(f"error: the temporary package is not the one imported ({got})", file=sys.stderr)
            return 2
        for m in mods:
            all_sites, chosen = plan[m]
            tests = TARGETS[m]
            real = tmp / PACKAGE / m
            original = real.read_text()
            # baseline: the unparsed (formatting-free) but unmutated module must pass
            real.write_text(ast.unparse(ast.parse(original)))
            status, base_t, tail = run_tests(tmp, tests, timeout=max(600.0, args.timeout or 0))
            if status != "passed":
                print(f"error: tests of {m} fail without any mutation:\n{tail}", file=sys.stderr)
                return 2
            timeout = args.timeout or 3 * base_t + 30
            print(f"{m}: {len(chosen)} of {len(all_sites)} mutants, tests {' '.join(tests)} "
                  f"(baseline {base_t:.1f} s, timeout {timeout:.0f} s)", flush=True)
            rows = []
            for s in chosen:
                real.write_text(mutate(original, s.index))
                status, t, _ = run_tests(tmp, tests, timeout)
                eq = equivalent(m, s)
                outcome = "killed" if status in ("failed", "timeout") else ("equivalent" if eq else "survived")
                rows.append({**asdict(s), "outcome": outcome, "status": status, "seconds": round(t, 1),
                             "reason": eq})
                print(f"  #{s.index:<4d} line {s.line:<4d} {s.desc:<14s} {outcome:<10s} {t:5.1f} s  {s.source[:70]}",
                      flush=True)
            real.write_text(original)
            killed = sum(r["outcome"] == "killed" for r in rows)
            equiv = sum(r["outcome"] == "equivalent" for r in rows)
            scored = len(rows) - equiv
            report["modules"][m] = {"sites": len(all_sites), "mutants": len(rows), "killed": killed,
                                    "survived": scored - killed, "equivalent": equiv,
                                    "score": killed / scored if scored else 1.0, "tests": tests, "mutants_run": rows}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    print()
    print(f"{'module':<22s} {'mutants':>7s} {'killed':>7s} {'survived':>8s} {'equiv':>5s} {'score':>6s}")
    tk = ts = 0
    for m, r in report["modules"].items():
        print(f"{m:<22s} {r['mutants']:>7d} {r['killed']:>7d} {r['survived']:>8d} {r['equivalent']:>5d} "
              f"{100 * r['score']:>5.0f}%")
        tk += r["killed"]
        ts += r["killed"] + r["survived"]
    report["overall_score"] = tk / ts if ts else 1.0
    print(f"{'overall':<22s} {'':>7s} {tk:>7d} {ts - tk:>8d} {'':>5s} {100 * report['overall_score']:>5.0f}%")
    for m, r in report["modules"].items():
        for row in r["mutants_run"]:
            if row["outcome"] == "survived":
                print(f"  survived  {m}:{row['line']}  {row['desc']:<14s} {row['source'][:80]}")
            elif row["outcome"] == "equivalent":
                print(f"  equivalent {m}:{row['line']}  {row['desc']:<14s} {row['reason']}")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
