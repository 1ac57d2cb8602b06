"""Names of the summary metrics over the end of a run, which say how long that window is.

``metrics.last_window`` (default 10 s) sets the window; its keys are named for it: ``last_10s`` by
default, ``last_5s`` for 5 s. A summary records its window as ``last_window_s``; one written before
that key existed is a 10 s summary (the window was fixed then), so old run folders, recordings'
analyses and sweeps stay readable.
"""

from __future__ import annotations

import re
from typing import Any, Iterable, Mapping

__all__ = ["window_key", "last_key", "sweep_last_key", "DEFAULT_WINDOW"]

DEFAULT_WINDOW = 10.0
_SWEEP_COLUMN = re.compile(r"^saturation_(last_[0-9.e+-]+s)(?:_mean)?$")  # results.csv or summary.csv


def window_key(window: float) -> str:
    """``last_<window>s``: ``last_10s`` for 10 s, ``last_2.5s`` for 2.5 s."""
    return f"last_{float(window):g}s"


def last_key(summary: Mapping[str, Any]) -> str:
    """The windowed key of a run summary (``last_10s`` for summaries without ``last_window_s``)."""
    return window_key(summary.get("last_window_s", DEFAULT_WINDOW))


def sweep_last_key(columns: Iterable[str]) -> str:
    """The windowed key of a sweep's results.csv or summary.csv, from its column names
    (``saturation_last_10s``, ``saturation_last_10s_mean``)."""
    for c in columns:
        m = _SWEEP_COLUMN.match(c)
        if m:
            return m.group(1)
    return window_key(DEFAULT_WINDOW)
