"""Progress you can see: no stage of a run stays silent for long.

The pipeline marks its long stages with :func:`stage` (the abstraction, the flow pipes, the
synthesis, the independent checks, the simulation, ...). A daemon thread watches the
``dqverify`` log: when a stage has printed nothing for :data:`BEAT_S` seconds it logs
"… still <stage> (N s)", so a run on a terminal or in a CI log shows a line at least every few
seconds; numba's compilations say so themselves (:mod:`dqverify.systems.kernels`). Under
``--quiet`` the log is not shown, and neither are these lines.

On a terminal the command line shows a bar instead (:func:`bars`, tqdm): one line per running
stage with its elapsed time and what it is at, and the log's lines printed above it; the
"still" lines are then not printed.

A caller can also follow the stages directly: :func:`listen` registers a callback
``progress(stage, seconds)`` that is called when a stage starts (``seconds`` 0) and at every
beat (``dqverify.api.solve(..., progress=...)``; a notebook can drive a bar with it).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time

__all__ = ["stage", "listen", "note", "bars", "BEAT_S"]

log = logging.getLogger("dqverify.progress")

#: seconds without a line on the log after which a running stage says it is still running
BEAT_S = 3.0

_lock = threading.Lock()
_stages: list = []  # (name, start) of the running stages, innermost last
_listeners: list = []
_last = [time.perf_counter()]
_started = [False]
_detail = [""]  # what the innermost stage last said of itself (a fixed point's level)
_bar = {"on": False, "file": None, "bars": []}  # terminal bars (tqdm): one per running stage


class _Seen(logging.Handler):
    """Notes the time of every record of the ``dqverify`` log (shown or not). Being a handler
    of that logger, it would hide Python's last-resort handler (warnings on stderr when the
    application configured no logging): it passes such records on to it itself."""

    def emit(self, record) -> None:
        _last[0] = time.perf_counter()
        if record.levelno >= logging.WARNING and not _configured(record.name):
            last = logging.lastResort
            if last is not None and record.levelno >= last.level:
                last.handle(record)


def _configured(name: str) -> bool:
    """Whether a handler other than ours would see a record of logger ``name``."""
    lg = logging.getLogger(name)
    while lg is not None:
        if any(not isinstance(h, _Seen) for h in lg.handlers):
            return True
        if not lg.propagate:
            return False
        lg = lg.parent
    return False


def _start() -> None:
    with _lock:
        if _started[0]:
            return
        _started[0] = True
    logging.getLogger("dqverify").addHandler(_Seen(level=logging.INFO))
    threading.Thread(target=_watch, name="dqverify-progress", daemon=True).start()


def _watch() -> None:
    while True:
        time.sleep(0.5)
        with _lock:
            top = _stages[-1] if _stages else None
            listeners = list(_listeners)
        if top is None:
            continue
        if _bar["on"]:
            _refresh_bar()
            continue
        now = time.perf_counter()
        if now - _last[0] >= BEAT_S and now - top[1] >= BEAT_S:
            detail = _detail[0]
            log.info("... still %s (%.0f s%s)", top[0], now - top[1],
                     f"; {detail}" if detail else "")
            _last[0] = now
            for f in listeners:
                _call(f, top[0], now - top[1])


def _refresh_bar() -> None:
    with _lock:
        bar = _bar["bars"][-1] if _bar["bars"] else None
    if bar is not None:
        bar.set_postfix_str(_detail[0], refresh=True)


def _open_bar(name):
    import shutil

    from tqdm import tqdm
    # the terminal's width (a terminal that reports none, as some ptys do, gets 100)
    size = shutil.get_terminal_size((100, 24))
    return tqdm(total=None, desc=name, file=_bar["file"], leave=False, mininterval=0.5,
                bar_format="dqverify: {desc} {elapsed}{postfix}", ncols=size.columns,
                nrows=max(size.lines, 2))


@contextlib.contextmanager
def bars(file):
    """Inside: the stages show as tqdm bars on ``file`` (a terminal), and the ``dqverify``
    log's lines are printed above them. Without tqdm installed, the plain lines stay."""
    try:
        from tqdm.contrib.logging import logging_redirect_tqdm
    except ImportError:
        yield
        return
    _bar["on"], _bar["file"] = True, file
    try:
        with logging_redirect_tqdm(loggers=[logging.getLogger()]):
            yield
    finally:
        _bar["on"] = False
        with _lock:
            left, _bar["bars"] = _bar["bars"], []
        for b in left:
            b.close()


def _call(f, name, seconds) -> None:
    try:
        f(name, seconds)
    except Exception:  # noqa: BLE001 - a caller's callback must not break the run
        log.debug("progress callback failed", exc_info=True)


@contextlib.contextmanager
def stage(name: str):
    """Mark the running stage ``name`` (e.g. "synthesis (until)") for the progress lines."""
    _start()
    now = time.perf_counter()
    bar = _open_bar(name) if _bar["on"] else None
    with _lock:
        _stages.append((name, now))
        listeners = list(_listeners)
        _detail[0] = ""
        if bar is not None:
            _bar["bars"].append(bar)
    for f in listeners:
        _call(f, name, 0.0)
    try:
        yield
    finally:
        with _lock:
            if _stages and _stages[-1][0] == name:
                _stages.pop()
            else:  # unbalanced (an exception between nested stages): drop this one
                _stages[:] = [s for s in _stages if s[0] != name]
            if bar is not None and bar in _bar["bars"]:
                _bar["bars"].remove(bar)
        if bar is not None:
            bar.close()


def note(detail: str) -> None:
    """What the running stage is at (e.g. "level 57 of the backward reach"), shown on its next
    beat; cheap enough to call once per fixed-point level."""
    _detail[0] = detail


@contextlib.contextmanager
def listen(callback):
    """Call ``callback(stage, seconds)`` at every stage start and beat while inside."""
    if callback is None:
        yield
        return
    _start()
    with _lock:
        _listeners.append(callback)
    try:
        yield
    finally:
        with _lock:
            if callback in _listeners:
                _listeners.remove(callback)
