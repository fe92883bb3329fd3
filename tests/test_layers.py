"""The package's import graph: every import runs down the layers, no package cycle, and
function-body imports only where a heavy optional dependency must stay lazy."""

import ast
from pathlib import Path

import lfsim

ROOT = Path(lfsim.__file__).parent

#: layers from the ground up; a module imports only from its own package or lower layers
LAYERS = {
    "errors": 0, "_paths": 0, "_kernels": 1, "_llvm": 1, "colour": 1, "progress": 1, "data": 1, "output": 1,
    "lightfield": 1, "sensor": 2, "metrics": 2, "optics": 2,
    "io": 3,
    "capture": 4, "sparse": 4, "render": 4,
    "atoms": 5,
    "solve": 6, "design": 6,
    "pipeline": 7,
    "rig": 8, "apps": 8, "study": 8, "viz": 8,
    "demo": 9, "cli": 10, "_entry": 11,
}
#: third-party modules that stay lazy (slow to import, or optional)
LAZY_OK = {"mitsuba", "drjit", "pyvista", "vtk", "matplotlib", "distributed", "spams", "PIL", "OpenEXR", "Imath",
           "tqdm", "dask", "scipy", "sklearn", "tempfile", "json", "shutil", "subprocess", "concurrent", "threading",
           "importlib", "inspect", "glob", "signal", "errno", "stat", "os", "sys", "time", "math", "re", "hashlib",
           "fcntl", "functools", "itertools", "csv", "platform", "resource", "warnings", "gc", "numba", "numpy"}


def _modules():
    for f in sorted(ROOT.rglob("*.py")):
        rel = f.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        pkg = parts[:-1] if parts[-1] == "__init__" else parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield f, parts, pkg


def _targets(tree, parts, is_init):
    """(node, absolute dotted target inside lfsim or None, in a function body)."""
    funcs = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for n in ast.walk(node):
                funcs.add(id(n))
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom):
            if n.level:
                base = parts if is_init else parts[:-1]
                base = base[:len(base) - (n.level - 1)] if n.level > 1 else base
                mods = [base + (n.module.split(".") if n.module else [])]
                if not n.module:  # from . import x: x may be a submodule
                    mods = [base + [a.name] for a in n.names]
                for m in mods:
                    yield n, m, id(n) in funcs
            elif (n.module or "").split(".")[0] == "lfsim":
                yield n, n.module.split(".")[1:], id(n) in funcs
            else:
                yield n, None, id(n) in funcs
        elif isinstance(n, ast.Import):
            for a in n.names:
                tgt = a.name.split(".")[1:] if a.name.split(".")[0] == "lfsim" else None
                yield n, tgt, id(n) in funcs


def _edges():
    out = []
    for f, parts, _ in _modules():
        tree = ast.parse(f.read_text())
        for node, tgt, lazy in _targets(tree, parts, f.name == "__init__.py"):
            out.append((f, parts, node, tgt, lazy))
    return out


def test_every_module_has_a_layer():
    missing = {parts[0] for _, parts, _ in _modules() if parts and parts[0] not in LAYERS}
    assert not missing, f"modules without a layer: {sorted(missing)}"


def test_imports_run_down_the_layers():
    bad = []
    for f, parts, node, tgt, _ in _edges():
        if not parts or tgt is None or not tgt:
            continue
        src, dst = parts[0], tgt[0]
        if src == dst or dst not in LAYERS:  # the package root (``from .. import __version__``)
            continue
        if LAYERS[dst] >= LAYERS[src]:
            bad.append(f"{'.'.join(parts)}:{node.lineno} imports lfsim.{'.'.join(tgt)} "
                       f"(layer {LAYERS[dst]} >= {LAYERS[src]})")
    assert not bad, "\n".join(bad)


def test_no_package_cycle():
    graph = {}
    for _, parts, _, tgt, _ in _edges():
        if parts and tgt and parts[0] != tgt[0] and tgt[0] in LAYERS:
            graph.setdefault(parts[0], set()).add(tgt[0])
    seen, stack = set(), []

    def visit(n):
        if n in stack:
            raise AssertionError("package cycle: " + " -> ".join(stack[stack.index(n):] + [n]))
        if n in seen:
            return
        stack.append(n)
        for m in graph.get(n, ()):
            visit(m)
        stack.pop()
        seen.add(n)

    for n in list(graph):
        visit(n)


def test_function_body_imports_only_for_lazy_dependencies():
    """Inside the package, lfsim's own modules are imported at the top of a module; only the
    command line (``lfsim.cli``, which loads a command's code when the command runs, so that
    ``lfsim --help`` stays fast), the console command's guard (``lfsim._entry``) and the package
    root's lazy public names import them lazily.  Third-party imports in function bodies are
    limited to :data:`LAZY_OK`."""
    bad = []
    for f, parts, node, tgt, lazy in _edges():
        if not lazy or not parts or parts[0] in ("cli", "_entry"):
            continue
        if tgt is not None:
            bad.append(f"{'.'.join(parts)}:{node.lineno} imports lfsim.{'.'.join(tgt)} inside a function")
        else:
            names = [node.module] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
            for nm in names:
                if nm.split(".")[0] not in LAZY_OK:
                    bad.append(f"{'.'.join(parts)}:{node.lineno} imports {nm} inside a function")
    assert not bad, "\n".join(bad)
