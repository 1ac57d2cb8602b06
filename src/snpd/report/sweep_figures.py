"""Figures of a sweep's aggregates (:func:`snpd.report.tables.aggregate`): each metric against the
first swept parameter (lambda in the preset), one line per value of the others, with the 95 %
interval as a band (a failure fraction's is the Wilson score interval); a failure heat map for two
axes. In a sweep of formations the failure fraction drawn is of the runs where some follower fails
(``any_failed_fraction``), and the labels say so.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np

from snpd.errors import ParameterError
from snpd.report.keys import sweep_last_key
from snpd.report.tables import value_order

__all__ = ["plot_sweep", "figures", "heatmap_rows"]

# legend labels longer than this (per-robot list values) go below the axes, not over the data; the
# preset's (45 characters) stay inside
LONG_LABEL = 60
DPI = 140


def _pyplot():
    """matplotlib.pyplot (Agg), imported when a figure is drawn: it takes about a second, which a
    sweep refused for a bad input need not wait for."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _short(name: str) -> str:
    return {"controller.neuron.lam": "lambda", "camera.noise_theta": "yaw noise [rad]",
            "camera.noise_xy": "xy noise [m]", "controller.neuron.eta": "eta"}.get(name, name)


def _series(agg, params, x):
    others = [p for p in params if p != x]
    lines: dict[tuple, list[dict[str, Any]]] = {}
    for row in agg:
        lines.setdefault(tuple(row[p] for p in others), []).append(row)
    for key, rows in lines.items():
        rows.sort(key=lambda r: r[x])
        label = ", ".join(f"{_short(p)} = {_text(v)}" for p, v in zip(others, key)) or "all"
        yield label, rows


def _text(v: Any) -> str:
    if v is None:  # an empty cell: null in the sweep file
        return "null"
    return v if isinstance(v, str) else f"{v:g}"


def _axis(values: set) -> tuple[list[Any], Any]:
    """The sorted values of a swept parameter and where each goes on its axis: the value itself for
    numbers; for words (``formation.shape: [wedge, column]``) their place in the sorted list."""
    if all(not isinstance(v, str) for v in values):
        return sorted(values), float
    names = sorted(values, key=str)
    return names, lambda v: float(names.index(v))


def _failed(agg: Sequence[dict[str, Any]]) -> tuple[str, str, str]:
    """The aggregate's failure fraction, its label and whose failure time the sweep has: follower
    1's (results.csv's metric columns) is the run's unless the runs are formations."""
    if "any_failed_fraction" in agg[0]:  # snpd.report.tables.aggregate of a sweep of formations
        return "any_failed_fraction", "fraction of runs where\nsome follower fails", " of follower 1"
    return "failure_fraction", "fraction of runs that fail", ""


def _legend(ax) -> None:
    if max((len(s) for s in ax.get_legend_handles_labels()[1]), default=0) > LONG_LABEL:
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(0.0, -0.18), borderaxespad=0.0)
    else:
        ax.legend(fontsize=8)


def heatmap_rows(agg: Sequence[dict[str, Any]], params: Sequence[str]) -> tuple[list[str], list[tuple]]:
    """The heat map's y axis: the fewest of ``params[1:]`` (in order) whose values tell the points
    apart at one x, and each row's label and values. One axis is the usual case; a zipped axis whose
    first key repeats a value (``robot.wheel_radius_error`` zipped with ``wheel_separation_error``)
    or a third independent axis needs more, else two points would share one cell."""
    others = list(params[1:])
    points = {tuple(row[p] for p in params) for row in agg}
    n = next((k for k in range(1, len(others) + 1)
              if len({(p[0], *p[1:k + 1]) for p in points}) == len(points)), len(others))
    keys = others[:n]
    ys = sorted({tuple(row[p] for p in keys) for row in agg}, key=lambda t: tuple(value_order(v) for v in t))
    labels = [" / ".join(_text(v) for v in t) for t in ys]  # the y label names the keys in this order
    return keys, list(zip(labels, ys))


def _xscale(ax, xs: np.ndarray, words: Sequence[str] | None = None) -> None:
    if words is not None:  # a parameter given as words: one tick each
        ax.set_xticks(range(len(words)), list(words))
        ax.set_xlim(-0.5, len(words) - 0.5)
        return
    pos = xs[xs > 0]
    if xs.size and (xs == 0).any() and pos.size and pos.max() / pos.min() > 20:
        # zero and several decades: linear up to the smallest positive value, logarithmic above
        ax.set_xscale("symlog", linthresh=float(pos.min()), linscale=0.5)
        ax.set_xlim(-0.2 * float(pos.min()), 1.3 * float(pos.max()))
    elif pos.size == xs.size and pos.size and pos.max() / pos.min() > 20:
        ax.set_xscale("log")


def plot_sweep(agg: Sequence[dict[str, Any]], params: Sequence[str], out_dir: str | Path, duration: float | None = None) -> list[Path]:
    """Figures of the aggregated sweep against its first swept parameter."""
    return [draw() for draw in figures(agg, params, out_dir, duration)]


def figures(agg: Sequence[dict[str, Any]], params: Sequence[str], out_dir: str | Path,
            duration: float | None = None) -> list[Callable[[], Path]]:
    """:func:`plot_sweep`'s figures, each a function that draws and saves one and returns its path
    (any of them, in any order or process)."""
    out_dir = Path(out_dir)
    if not params:
        return []
    x = params[0]
    xvalues, at = _axis({row[x] for row in agg})
    axis = _Axis(x, xvalues, at, np.array([at(v) for v in xvalues], dtype=float), xvalues if at is not float else None)
    last = sweep_last_key(agg[0])
    span = last[len("last_"):-1]
    out = [functools.partial(_failure_figure, agg, params, axis, duration, out_dir / f"failure_vs_{_slug(x)}.png")]
    formation = f"worst_rms_error_{last}_m_mean" in agg[0]  # a sweep of formations: the rest are follower 1's
    metrics = [("final_w1_x", "final $w_1$ of the $u_x$ neuron", True),
               (f"saturation_{last}", f"saturated share of the last {span} s", False),
               (f"rms_error_{last}_m", f"{'follower 1 ' if formation else ''}RMS error, last {span} s [m]", True)]
    if formation:
        metrics.append((f"worst_rms_error_{last}_m", f"worst follower's RMS error, last {span} s [m]", True))
    for metric, ylabel, log in metrics:
        out.append(functools.partial(_metric_figure, agg, params, axis, metric, ylabel, log,
                                     out_dir / f"{metric}_vs_{_slug(x)}.png"))
    if len(params) >= 2:
        out.append(functools.partial(_heatmap_figure, agg, params, axis, out_dir / "failure_heatmap.png"))
    return out


class _Axis(NamedTuple):
    """The first swept parameter: its name, sorted values, where each goes (``at``), those places,
    and the values as words (None for numbers)."""

    name: str
    values: list[Any]
    at: Callable[[Any], float]
    xs: np.ndarray
    words: list[Any] | None


def _failure_figure(agg, params, axis: _Axis, duration: float | None, path: Path) -> Path:
    plt = _pyplot()
    x, at = axis.name, axis.at
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    failed, failed_label, whose = _failed(agg)
    for i, (label, rows) in enumerate(_series(agg, params, x)):
        xv = np.array([at(r[x]) for r in rows])
        frac = np.array([r[failed] for r in rows])
        bars = [frac - [r[f"{failed}_low"] for r in rows], [r[f"{failed}_high"] for r in rows] - frac]
        # fractions of several lines often coincide (all 0 or all 1): each line's markers a size
        # smaller than the one before, so that those drawn first still show around the later ones
        a1.errorbar(xv, frac, yerr=bars, fmt="o-", color=f"C{i}", label=label, ms=max(3.0, 9.0 - 1.5 * i),
                    capsize=3, elinewidth=1)
        med = np.array([np.nan if r["failure_time_median_s"] is None else r["failure_time_median_s"] for r in rows])
        lo = np.array([np.nan if r["failure_time_q25_s"] is None else r["failure_time_q25_s"] for r in rows])
        hi = np.array([np.nan if r["failure_time_q75_s"] is None else r["failure_time_q75_s"] for r in rows])
        a2.plot(xv, med, "o-", color=f"C{i}", label=label)
        a2.fill_between(xv, lo, hi, color=f"C{i}", alpha=0.2)
    a1.set_ylabel(f"{failed_label}\n(bars: 95 % Wilson interval)")
    a1.set_ylim(-0.03, 1.03)
    a2.set_ylabel(f"failure time{whose} of failing runs [s]\n(median, band: quartiles)")
    if duration:
        a2.set_ylim(0, duration)
    for ax in (a1, a2):
        ax.set_xlabel(_short(x))
        _xscale(ax, axis.xs, axis.words)
        ax.grid(alpha=0.3)
    _legend(a1)
    fig.suptitle("Where the SNPD fails")
    return _save(fig, path)


def _metric_figure(agg, params, axis: _Axis, metric: str, ylabel: str, log: bool, path: Path) -> Path:
    plt = _pyplot()
    x, at = axis.name, axis.at
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for i, (label, rows) in enumerate(_series(agg, params, x)):
        xv = np.array([at(r[x]) for r in rows])
        m = np.array([np.nan if r[f"{metric}_mean"] is None else r[f"{metric}_mean"] for r in rows])
        h = np.array([np.nan if r[f"{metric}_ci95"] is None else r[f"{metric}_ci95"] for r in rows])
        ax.plot(xv, m, "o-", color=f"C{i}", label=label)
        ax.fill_between(xv, m - h, m + h, color=f"C{i}", alpha=0.2)
    ax.set_xlabel(_short(x))
    ax.set_ylabel(ylabel + "\n(mean, band: 95 % CI)")
    _xscale(ax, axis.xs, axis.words)
    if log:
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    _legend(ax)
    return _save(fig, path)


def _heatmap_figure(agg, params, axis: _Axis, path: Path) -> Path:
    plt = _pyplot()
    x, at, xs = axis.name, axis.at, axis.xs
    keys, ys = heatmap_rows(agg, params)
    row_of = {v: i for i, (_, v) in enumerate(ys)}
    grid = np.full((len(ys), len(xs)), np.nan)
    failed, failed_label, _ = _failed(agg)
    for row in agg:
        grid[row_of[tuple(row[p] for p in keys)], int(np.searchsorted(xs, at(row[x])))] = row[failed]
    fig, ax = plt.subplots(figsize=(7, 3.8))
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap="Reds", vmin=0, vmax=1)
    ax.set_xticks(range(len(xs)), [_text(v) for v in axis.values])
    ax.set_yticks(range(len(ys)), [label for label, _ in ys])
    ax.set_xlabel(_short(x))
    ax.set_ylabel(_short(keys[0]) if len(keys) == 1 else " / ".join(_short(k).rsplit(".", 1)[-1] for k in keys))
    for (i, j), v in np.ndenumerate(grid):
        if np.isfinite(v):
            ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=8, color="k" if v < 0.6 else "w")
    fig.colorbar(im, ax=ax, label=failed_label)
    return _save(fig, path)


def _slug(name: str) -> str:
    return name.replace("controller.neuron.", "").replace(".", "_")


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.set_dpi(DPI)  # laid out at the saved resolution: the text measured once serves the drawing too
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    _pyplot().close(fig)
    return path


class FigureProcess:
    """:func:`plot_sweep` in a process of its own, started before a sweep's runs: matplotlib is
    imported there while the runs go (about half a second of one core), and the figures are then
    drawn by two processes at once, each taking the next figure not yet taken. :meth:`plot` waits
    for all of them and raises the error of a figure that failed, as drawing in this process would;
    leaving the ``with`` block ends the process. Where processes cannot be forked (not Linux), the
    figures are drawn here."""

    def __init__(self, parts: int = 2) -> None:
        import multiprocessing
        import sys

        self._proc = self._conn = None
        self._drawing = False
        if sys.platform.startswith("linux"):  # fork: the child starts with this process's modules
            ctx = multiprocessing.get_context("fork")
            self._conn, child = ctx.Pipe()
            # not a daemon, which could not start its helpers; close() ends it
            self._proc = ctx.Process(target=_serve, args=(child, parts), name="snpd-figures")
            self._proc.start()
            child.close()

    def plot(self, agg: Sequence[dict[str, Any]], params: Sequence[str], out_dir: str | Path,
             duration: float | None = None) -> list[Path]:
        """:func:`plot_sweep`'s figures (the same files), drawn in the process."""
        if self._proc is None:
            return plot_sweep(agg, params, out_dir, duration)
        self._conn.send((list(agg), list(params), Path(out_dir), duration))
        self._drawing = True  # until it answers: an interrupted command does not wait for the figures
        try:
            paths = _answer(self._conn, self._proc)
        except Exception:  # the process's own error (it has stopped drawing), or it ended
            self._drawing = False
            raise
        self._drawing = False
        return paths

    def close(self) -> None:
        """End the process: at once while it draws (the command was interrupted), else when it has
        read the end of the pipe."""
        if self._proc is not None:
            if self._drawing:
                self._proc.terminate()  # its SIGTERM handler ends its helpers too
            self._conn.close()
            self._proc.join(timeout=5)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join()
            self._proc = None

    def __enter__(self) -> "FigureProcess":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _answer(conn: Any, proc: Any) -> Any:
    """What a figure process sent back: its result, or its error raised here."""
    try:
        kind, value = conn.recv()
    except EOFError:
        proc.join()
        raise RuntimeError(f"the figure process ended (exit code {proc.exitcode}) before it drew the figures") from None
    if kind == "error":
        raise value
    if kind == "parameter":  # a ParameterError, sent as its parts (its __init__ does not unpickle)
        raise ParameterError(*value)
    return value


def _serve(conn: Any, parts: int) -> None:
    """A figure process: import pyplot, wait for one sweep's table, draw its figures with ``parts - 1``
    helpers forked from here (pyplot already imported), send back their paths or the first error."""
    import multiprocessing
    import os
    import signal
    import warnings

    helpers: list[Any] = []

    def end(signum: int, frame: Any) -> None:  # the command is interrupted: no figure drawn after it
        for proc in helpers:
            proc.kill()
        os._exit(128 + signum)

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the command's to handle: it ends this process
    signal.signal(signal.SIGTERM, end)
    try:
        _warm_up()
        job = conn.recv()
    except EOFError:  # the command ended without figures (an error, or nothing to draw)
        return
    except BaseException as exc:  # noqa: BLE001 - sent to the command, raised there
        _send_error(conn, exc)
        return
    try:
        draws = figures(*job)
        ctx = multiprocessing.get_context("fork")
        taken = ctx.Value("i", 0)
        answers = []
        for _ in range(min(parts, len(draws)) - 1):
            mine, theirs = ctx.Pipe()
            proc = ctx.Process(target=_draw_share, args=(theirs, draws, taken), daemon=True, name="snpd-figures")
            proc.start()
            theirs.close()
            helpers.append(proc)
            answers.append((mine, proc))
        paths = _draw_next(draws, taken)
        for mine, proc in answers:
            done, caught = _answer(mine, proc)
            proc.join()
            paths.update(done)
            for message, category, filename, lineno in caught:
                warnings.warn_explicit(message, category, filename, lineno, module=__name__,
                                       registry=globals().setdefault("__warningregistry__", {}))
        conn.send(("ok", [paths[i] for i in range(len(draws))]))
    except BaseException as exc:  # noqa: BLE001 - sent to the command, raised there
        _send_error(conn, exc)


def _warm_up() -> None:
    """Import pyplot and draw a figure with what the sweep's figures need (a font, mathtext, a
    legend, a colour bar) into memory: matplotlib loads and caches these on first use, here while
    the runs go rather than in the first figure."""
    import io

    plt = _pyplot()
    fig, (ax, a2) = plt.subplots(1, 2, figsize=(4, 2))
    ax.plot([0, 1], [1, 2], "o-", label="x")
    ax.fill_between([0, 1], [0, 1], [1, 2], alpha=0.2)
    ax.set_xscale("symlog", linthresh=0.1)
    ax.set_yscale("log")
    ax.set_ylabel("$w_1$ [m]")
    ax.legend(fontsize=8)
    fig.colorbar(a2.imshow([[0.0, 1.0]], cmap="Reds"), ax=a2)
    a2.text(0, 0, "0.50", fontsize=8)
    fig.set_dpi(DPI)
    fig.tight_layout()
    fig.savefig(io.BytesIO(), dpi=DPI)
    plt.close(fig)


def _draw_share(conn: Any, draws: Sequence[Callable[[], Path]], taken: Any) -> None:
    import signal
    import warnings

    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # (not the figure process's handler)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            done = _draw_next(draws, taken)
        # warned once by the figure process, as when one process drew every figure
        conn.send(("ok", (done, [(str(w.message), w.category, w.filename, w.lineno) for w in caught])))
    except BaseException as exc:  # noqa: BLE001 - sent to the figure process, raised there
        _send_error(conn, exc)


def _draw_next(draws: Sequence[Callable[[], Path]], taken: Any) -> dict[int, Path]:
    """Draw the next figure no process has taken, until none is left; their paths by index."""
    done = {}
    while True:
        with taken.get_lock():
            i = taken.value
            taken.value += 1
        if i >= len(draws):
            return done
        done[i] = draws[i]()


def _send_error(conn: Any, exc: BaseException) -> None:
    import pickle
    import traceback

    if isinstance(exc, ParameterError):  # as the command reports it: the parameter, its value, why
        conn.send(("parameter", (exc.name, exc.value, exc.reason)))
        return
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # noqa: BLE001 - an exception that does not survive pickling: its text
        exc = RuntimeError("".join(traceback.format_exception(exc)).rstrip())
    conn.send(("error", exc))
