"""Progress of long work on stderr, through tqdm: a bar on a terminal, a plain line every few seconds
elsewhere (a pipe, a log file, CI), nothing with ``quiet``.

tqdm redraws its bar in place with ``\\r``, which a log file keeps as one endless line, and it
redraws only when the count moves, so a slow step (a design, a long case) would look like a hang.
:func:`progress` therefore gives tqdm a stream that turns each redraw into a line of its own when
stderr is not a terminal, and a heartbeat thread that redraws (elapsed time, time left) when the
count has not moved for a while.
"""

from __future__ import annotations

import contextlib
import sys
import threading

#: seconds between two lines when stderr is not a terminal (and between heartbeats on one)
LOG_INTERVAL_S = 5.0
TTY_INTERVAL_S = 1.0
_PLAIN = "{desc}: {n_fmt}/{total_fmt} {unit} [{elapsed} elapsed, {remaining} left{postfix}]"
_NO_TOTAL = "{desc} [{elapsed} elapsed{postfix}]"


class _Lines:
    """A text stream for tqdm that writes each redraw as one line (``\\r`` and blank writes dropped)."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text: str) -> int:
        for piece in text.replace("\r", "\n").split("\n"):
            if piece.strip():
                self._stream.write(piece.strip() + "\n")
        return len(text)

    def flush(self) -> None:
        self._stream.flush()


def _heartbeat(bar, stop: threading.Event, interval_s: float) -> None:
    while not stop.wait(interval_s):
        if bar._time() - bar.last_print_t >= interval_s:
            bar.refresh()


@contextlib.contextmanager
def progress(total: int | None = None, *, desc: str, unit: str = "step", quiet: bool = False,
             stream=None, interval_s: float | None = None):
    """A tqdm bar for a ``with`` block (closed at its end, also on an interrupt).

    Parameters
    ----------
    total : int, optional
        The count the work goes to (cases, runs); None: unknown (the bar shows the elapsed time).
    desc, unit : str
        What the bar says before the count, and the count's unit.
    quiet : bool
        Show nothing (``--quiet``): the bar is a disabled tqdm, its calls do nothing.
    stream : text stream, optional
        Where to write (default ``sys.stderr``).
    interval_s : float, optional
        Seconds between two lines off a terminal and between heartbeats (default
        :data:`LOG_INTERVAL_S`, on a terminal :data:`TTY_INTERVAL_S`).

    Yields
    ------
    tqdm.tqdm
        ``update(n)``, ``set_description``, ``set_postfix`` as tqdm has them.
    """
    from tqdm import tqdm

    stream = sys.stderr if stream is None else stream
    if quiet:
        with tqdm(total=total, disable=True) as bar:
            yield bar
        return
    tty = bool(getattr(stream, "isatty", lambda: False)())
    interval = interval_s if interval_s is not None else TTY_INTERVAL_S if tty else LOG_INTERVAL_S
    fmt = _NO_TOTAL if total is None else None if tty else _PLAIN
    bar = tqdm(total=total, desc=desc, unit=unit, file=stream if tty else _Lines(stream),
               dynamic_ncols=tty, mininterval=0.2 if tty else interval, smoothing=0.1, bar_format=fmt,
               disable=False)
    stop = threading.Event()
    beat = threading.Thread(target=_heartbeat, args=(bar, stop, interval), daemon=True,
                            name="activebelt-progress")
    beat.start()
    try:
        yield bar
    finally:
        stop.set()
        beat.join()
        bar.close()
