"""Progress bars that suit where they go: live on a terminal, none on a file or a pipe.

Redirected (CI, a scheduler, `make layout > log 2>&1`), a bar's redraws are carriage returns that make most
of the log; there the stages' own lines (one per stage, per epoch of training) say how far a run is.
"""
from __future__ import annotations

from tqdm import tqdm


def bar(iterable=None, show: bool = True, **kw) -> tqdm:
    """tqdm over `iterable`, drawn only when `show` and stderr is a terminal (tqdm's disable=None), at most
    one redraw a second unless `mininterval` says otherwise; the other keywords are tqdm's."""
    kw.setdefault("mininterval", 1.0)
    return tqdm(iterable, disable=None if show else True, **kw)
