"""Progress bars for long work: shown on a terminal, left out when stderr is a file or a pipe
(a log or a captured stream keeps only whole lines, and an error stays one line)."""

from __future__ import annotations

import sys


def progress_bar(iterable=None, *, disable: bool = False, **kw):
    """A ``tqdm`` bar over ``iterable`` (or with ``total=``), shown only on a terminal."""
    from tqdm import tqdm

    tty = getattr(sys.stderr, "isatty", lambda: False)()
    return tqdm(iterable, disable=disable or not tty, **kw)
