"""SIGINT and SIGTERM as a request to stop: long work (a trial's loop, its update phases and
evaluations, ``etgl evaluate``) polls ``StopSignal.received`` and stops at its next safe point;
a second signal raises ``KeyboardInterrupt`` at once, and any further one is ignored, so the
stop under way (each run's status, its files closed) is never cut short. A SIGTERM again within
``REPEAT_WINDOW_S`` is the same request (``Repeats``), not a second one. Work that
would take longer than ``STOP_GRACE_S`` to finish after a signal stops unfinished
(``StopSignal.give_up``). In the ``etgl`` process (``ignore_after_stop``), signals after a stop
are ignored until it exits."""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
STOP_GRACE_S = 2.0
"""After a signal, work (an update phase) is finished only if the rest takes under this."""
REPEAT_WINDOW_S = 1.0
"""A SIGTERM again within this long is the same request delivered twice, not a second one:
``timeout 120 make train`` sends one SIGTERM to make's whole process group, and make passes
the one it got on to its child, so ``etgl`` gets two within milliseconds (a batch scheduler's
cancel can do the same). A SIGINT is a key pressed: each press is a request, however quick."""
DELIVERED_TWICE = (signal.SIGTERM,)  # the signals ``REPEAT_WINDOW_S`` applies to
_ignore_after_stop = False


def ignore_after_stop() -> None:
    """The console entry point's choice: this process ends once a signal has stopped its work,
    so signals after that are ignored until it exits (the default handler would turn its exit,
    already under way, into a traceback) instead of the handlers before ``catching()``."""
    global _ignore_after_stop
    _ignore_after_stop = True


def signal_name(signum: int | None) -> str:
    return signal.Signals(signum or signal.SIGINT).name


OUTPUT_CLOSED = "its output was closed (broken pipe)"
"""Why a run stopped with ``SIGPIPE``: stdout's reader went away (``etgl train ... | head``).
No signal comes (Python ignores SIGPIPE); etgl stops itself as on one, and exits 141
(128 + SIGPIPE) as a program that SIGPIPE ended does."""


class OutputClosed(Exception):
    """Printing to stdout found its reader gone: a request to stop (``StopSignal.request``)."""


def stop_reason(signum: int | None) -> str:
    """What stopped the work, for its message: the signal, and why where etgl sent none."""
    name = signal_name(signum)
    return f"{name}, a broken pipe: its output was closed" if signum == signal.SIGPIPE else name


class Repeats:
    """Tells a SIGTERM that repeats the last signal counted within ``REPEAT_WINDOW_S`` (the
    same request, delivered twice) from a new request."""

    def __init__(self) -> None:
        self.last: tuple[int, float] | None = None  # the last signal counted, and when

    def is_repeat(self, signum: int) -> bool:
        """Whether ``signum`` repeats the last one counted; if not, it is counted now."""
        now = time.monotonic()
        last_signum, last_at = self.last or (None, 0.0)
        repeated = signum in DELIVERED_TWICE and last_signum == signum
        if repeated and now - last_at < REPEAT_WINDOW_S:
            return True
        self.last = (signum, now)
        return False


class StopSignal:
    """The stop signal received while ``catching()`` (None: none yet). The first one is kept
    for the work to act on; a second one (either kind, named in ``received``) raises
    ``KeyboardInterrupt`` where the code is; later ones are ignored. Several sessions may share
    one (a population's members) under one ``catching()``: the first signal reaches all."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.at: float | None = None  # time.perf_counter() of the first signal
        self.stopping_at_once = False  # a second signal raised KeyboardInterrupt
        self.repeats = Repeats()
        self._catching = False

    def _handle(self, signum: int, frame: Any) -> None:
        if self.stopping_at_once:  # the stop at once is writing what it must: let it finish
            return
        if self.repeats.is_repeat(signum):
            return
        second = self.received is not None
        self.received = signum
        if second:
            self.stopping_at_once = True
            raise KeyboardInterrupt
        self.at = time.perf_counter()

    @contextmanager
    def catching(self) -> Iterator[StopSignal]:
        """This object handles SIGINT and SIGTERM while inside; inside one already (the
        population around its members' sessions), nothing changes: one handler for all.
        Handlers can only be set in the main thread (elsewhere: none, the default ones)."""
        if self._catching or threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {sig: signal.signal(sig, self._handle) for sig in STOP_SIGNALS}
        self._catching = True
        try:
            yield self
        finally:
            self._catching = False
            stopped = _ignore_after_stop and self.received is not None
            for sig, old in previous.items():
                signal.signal(sig, signal.SIG_IGN if stopped else old)

    def request(self, signum: int) -> None:
        """A stop etgl asks of itself (``SIGPIPE``: its output closed), as a first signal
        would; after a signal, the stop under way goes on."""
        if self.received is None:
            self.received, self.at = signum, time.perf_counter()

    def give_up(self, started: float, done: int, total: int) -> bool:
        """Whether work of ``total`` steps, ``done`` of them since ``started`` (perf_counter),
        should stop unfinished: a signal came and the rest, at the rate so far, would take
        longer than ``STOP_GRACE_S`` (or the grace since the signal is already spent)."""
        if self.received is None:
            return False
        now = time.perf_counter()
        if self.at is not None and now - self.at > STOP_GRACE_S:
            return True
        rate = (now - started) / max(done, 1)
        return rate * (total - done) > STOP_GRACE_S
