"""Studies: a parameter grid + one function returning metrics per cell.

A study is a :class:`Study` subclass living in ``studies/NAME.py`` (one file per study,
each runnable on its own: ``python studies/NAME.py``) and registered with
:func:`register`.  :func:`run_study` runs every cell of its grid, stores each finished
cell atomically as ``DIR/cells/<key>.json`` (so an interrupted study resumes from its
finished cells), then writes ``DIR/results.csv``, ``DIR/results.json`` (rows + the full
configuration) and lets the study draw its figures and state its findings next to the
paper's claims (``DIR/findings.md``).

A study folder is the study's own workspace, marked by ``DIR/study.json``: running the same
study again resumes it and re-writes its results in place (each file atomically, through
:mod:`lfsim.output`; a planted symbolic link is never followed); ``force`` runs every cell
again.  Any other non-empty folder is refused.

A study script runs inside the lfsim process: it is imported, and its ``grid``, ``setup``,
``run_cell`` and ``finish`` are called in place.  One that raises ``SystemExit`` (``sys.exit``)
there is stopped and named (:func:`run_study`: the study did not finish), never taken for a
finished study.  One that ends the process itself (``os._exit``, a signal it sends itself) ends
lfsim at once with the status it chose: nothing in the process runs after that call, so no
check here can see it, and a status of 0 then does not mean the study ran.  What does is its
results: ``findings.md`` is (re)written last, after ``results.csv`` and ``results.json``, only
by a run that finished, so a ``findings.md`` older than the run means the run did not finish.

Writing a study::

    from lfsim.study import Study, register

    @register
    class Shots(Study):
        name = "shots"
        description = "PSNR against number of shots (paper Fig. 6)"
        def grid(self, full):            # list of JSON-able dicts
            return [{"design": d, "shots": s} for d in ("random", "mura") for s in (1, 2, 5)]
        def run_cell(self, cell, ctx):   # -> dict of metrics
            ...
        def finish(self, rows, ctx):     # figures; returns a list of finding strings
            ...
"""

from __future__ import annotations

import csv
import hashlib
import io
import importlib.util
import json
import os
import sys
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

from ..progress import progress_bar
from ..data import DATASETS, available, cache_dir  # noqa: F401  (studies import cache_dir from here)
from ..data import json_default as _json_default, regular_file
from ..errors import LfsimError
from ..output import check as check_output, claim_folder, write_json, write_text

STUDIES: dict[str, type["Study"]] = {}
#: every real light field lfsim knows (a study's ``real_data`` when it reads any of them)
REAL_LIGHTFIELDS = tuple(DATASETS)


def studies_dir() -> Path:
    """The folder of study scripts: ``$LFSIM_STUDIES`` (which must name a folder), else ``studies/``
    beside the package."""
    env = os.environ.get("LFSIM_STUDIES") or None   # empty is not set, as for every LFSIM_ variable
    if env is not None and not os.path.isdir(env):
        raise LfsimError(f"LFSIM_STUDIES={env} names no folder of study scripts; unset it or point it at one")
    return Path(env) if env is not None else Path(__file__).resolve().parents[2] / "studies"


def unknown_study(name: str, studies: dict) -> LfsimError:
    """The error for a study name no script registers, naming the known ones, or the folder
    that holds none."""
    if not studies:
        return LfsimError(f"unknown study {name!r}: {studies_dir()} holds no study scripts"
                          + (" (LFSIM_STUDIES names it)" if os.environ.get("LFSIM_STUDIES") else ""))
    return LfsimError(f"unknown study {name!r}; known: {', '.join(sorted(studies))}")


def register(cls: type["Study"]) -> type["Study"]:
    """Register a study under its name; a second study of the same name (another script) is refused."""
    old = STUDIES.get(cls.name)
    if old is not None and (old.__module__, old.__qualname__) != (cls.__module__, cls.__qualname__):
        raise LfsimError(f"study {cls.name!r} is defined twice ({old.__module__} and {cls.__module__}); "
                         f"rename one of the scripts' studies")
    STUDIES[cls.name] = cls
    return cls


def cell_key(cell: dict) -> str:
    return hashlib.sha1(json.dumps(cell, sort_keys=True, default=str).encode()).hexdigest()[:16]


def atomic_json(path: Path, obj) -> None:
    """A study's own JSON file, (re-)written atomically."""
    write_json(path, obj, default=_json_default, force=True)


def write_table(path: Path, rows: list[dict], fieldnames: list[str] | None = None) -> None:
    """A study's own CSV table, (re-)written atomically: one column per scalar key (first seen
    first) unless ``fieldnames`` are given."""
    if fieldnames is None:
        fieldnames = []
        for r in rows:
            fieldnames += [k for k in r if k not in fieldnames and not isinstance(r[k], (list, dict))]
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=fieldnames, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in fieldnames})
    write_text(path, buf.getvalue(), force=True)


MANIFEST = "study.json"


def _study_folder(out: Path, name: str, force: bool) -> None:
    """Refuse ``out`` unless it is new, empty or this study's own folder; mark it."""
    check_output(out, folder=MANIFEST, reuse=True)
    m = out / MANIFEST
    if m.is_file() and not m.is_symlink():
        try:
            with open(m) as f:
                owner = json.load(f).get("study")
        except (OSError, ValueError, AttributeError, RecursionError):
            raise LfsimError(f"{m}: unreadable study manifest; remove the folder or choose another -o") from None
        if owner != name:
            raise LfsimError(f"{out}: is the folder of study {owner!r}, not {name!r}; choose another -o")
        return
    claim_folder(out, MANIFEST)
    write_json(m, {"kind": "lfsim-study", "study": name})


def _finished(p: Path) -> bool:
    """A finished cell: a regular file (a planted link or FIFO is not read)."""
    return p.is_file() and not p.is_symlink()


def _cached_cell(p: Path, log=print) -> dict | None:
    """A finished cell's row, or None when the cell must be (re)computed: absent, not a regular
    file, empty or corrupt (a run killed while an older lfsim wrote it, or a file put there)."""
    if not _finished(p):
        return None
    try:
        with open(p) as f:
            row = json.load(f)
    except (OSError, ValueError, RecursionError):
        row = None
    if not isinstance(row, dict):
        log(f"  {p.name}: unreadable cell file; computing the cell again")
        return None
    return row


@dataclass(frozen=True)
class StudyConfig:
    """Base of a study's settings: a frozen dataclass (``dataclasses.replace`` derives another),
    recorded in results and cache keys as :meth:`to_dict`."""

    def to_dict(self) -> dict:
        """The settings as JSON data by field name (or a field's ``metadata["key"]``): tuples as
        lists, a nested configuration as its own dict."""
        return {f.metadata.get("key", f.name): _plain(getattr(self, f.name)) for f in fields(self)}


def _plain(v):
    if isinstance(v, StudyConfig):
        return v.to_dict()
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    return v


@dataclass
class Context:
    """What a study's cells share: output folder, size flag, a scratch dict for cached data."""

    outdir: Path
    full: bool = False
    shared: dict = field(default_factory=dict)
    log: callable = print


class Study:
    name = "study"
    description = ""
    paper_claim = ""
    runtime = ""  # documented runtime at default size on 2 cores
    data = "rendered scenes"  # what data it uses, with and without the real light fields (lfsim study --list)
    real_data: tuple = ()  # the real light fields it reads when present (rendered stand-ins where absent)
    #: ``configure(full) -> StudyConfig``: the study's settings, recorded in ``results.json``
    configure = None

    def grid(self, full: bool) -> list[dict]:  # pragma: no cover - abstract
        raise NotImplementedError

    def setup(self, ctx: Context) -> None:
        """Prepare shared data (dictionaries, light fields) in ``ctx.shared``; cached by callers."""

    def run_cell(self, cell: dict, ctx: Context) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def finish(self, rows: list[dict], ctx: Context) -> list[str]:
        """Draw figures; return findings (one line each, claim vs measurement)."""
        return []


def load_studies() -> dict[str, type[Study]]:
    d = studies_dir()
    if d.is_dir():
        for f in sorted(d.glob("*.py")):
            if f.name.startswith("_"):
                continue
            modname = f"lfsim_studies.{f.stem}"
            if modname in sys.modules:
                continue
            regular_file(f)  # a FIFO named x.py would block the import forever
            spec = importlib.util.spec_from_file_location(modname, f)
            mod = importlib.util.module_from_spec(spec)
            sys.modules[modname] = mod
            try:
                spec.loader.exec_module(mod)
            except KeyboardInterrupt:
                raise
            except BaseException as e:  # a script that fails on import (or exits) is named, not a traceback
                sys.modules.pop(modname, None)
                what = f"exited with {e.code!r}" if isinstance(e, SystemExit) else f"{type(e).__name__}: {e}"
                raise LfsimError(f"{f}: this study script failed to load ({str(what)[:200]}); fix it, or point "
                                 f"LFSIM_STUDIES at a folder holding only study scripts") from None
    return STUDIES


def run_study(name: str, outdir: str | Path | None = None, full: bool = False, log=print,
              force: bool = False) -> list[dict]:
    studies = load_studies()
    if name not in studies:
        raise unknown_study(name, studies)
    study = studies[name]()
    out = Path(outdir or Path("results") / name)
    _study_folder(out, name, force)
    ctx = Context(out, full, log=log)
    absent = [n for n, ok in available(study.real_data).items() if not ok] if study.real_data else []
    note = (f"no real light fields on this machine: {', '.join(absent)} absent; rendered scenes used instead "
            f"(data: {study.data})" if absent else "")
    if note:
        log(f"study {name}: {note}")
    cells = _call(study, "grid", full)
    done = 0
    rows = []
    todo = []
    for cell in cells:
        # cells computed on stand-ins, or at full size, are cached apart from the others
        key = {**cell, **({"_stand_ins": absent} if absent else {}), **({"_full": True} if full else {})}
        p = out / "cells" / f"{cell_key(key)}.json"
        row = _cached_cell(p, log) if not force else None
        if row is not None:
            rows.append(row)
            done += 1
        else:
            todo.append((cell, p))
    log(f"study {name}: {len(cells)} cells, {done} already done" + (" (--full)" if full else ""))
    if todo:
        _call(study, "setup", ctx)
    for cell, p in progress_bar(todo, desc=name, unit="cell", disable=not todo):
        t0 = time.perf_counter()
        metrics = _call(study, "run_cell", cell, ctx)
        row = {**cell, **metrics, "cell_seconds": round(time.perf_counter() - t0, 3)}
        atomic_json(p, row)
        rows.append(row)
    order = {cell_key(c): i for i, c in enumerate(cells)}
    rows.sort(key=lambda r: order.get(cell_key({k: r[k] for k in cells[0] if k in r}) if cells else "", 0))
    _write_table(out, name, rows, study, full)
    findings = ([note] if note else []) + list(_call(study, "finish", rows, ctx) or [])
    text = f"# {name}: {study.description}\n\nPaper: {study.paper_claim}\n\n" + "".join(f"- {line}\n" for line in findings)
    write_text(out / "findings.md", text, force=True)
    for line in findings:
        log(f"  {line}")
    log(f"study {name}: wrote {out}/results.csv, results.json, findings.md")
    return rows


def _call(study: Study, method: str, *args):
    """``study.method(*args)``; a ``SystemExit`` from the study's code (``sys.exit`` in a script)
    is a one-line error naming the study, the method and the status, not an exit of lfsim that
    would look like a finished study."""
    try:
        return getattr(study, method)(*args)
    except SystemExit as e:
        where = sys.modules.get(type(study).__module__)
        where = getattr(where, "__file__", None) or type(study).__module__
        raise LfsimError(f"study {study.name!r}: its {method} exited with {e.code!r} ({where}); the study did not "
                         "finish (its finished cells are kept: running it again resumes)") from None


def _write_table(out: Path, name: str, rows: list[dict], study: Study, full: bool) -> None:
    write_table(out / "results.csv", rows)
    conf = study.configure(full).to_dict() if study.configure is not None else None
    atomic_json(out / "results.json", {"study": name, "description": study.description,
                                        "paper_claim": study.paper_claim, "full": full, "configuration": conf,
                                        "rows": rows})


def main(name: str, argv: list[str] | None = None) -> None:
    """Run one study as a script: ``python studies/NAME.py [OUTDIR] [--full]``."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    out = next((a for a in args if not a.startswith("--")), None)
    run_study(name, out, full="--full" in args)
