"""SIGINT and SIGTERM as a request to stop: long work (a trial's loop, its update phases and
evaluations, ``etgl evaluate``) polls ``StopSignal.received`` and stops at its next safe point;
a second signal raises ``KeyboardInterrupt`` at once. Work that would take longer than
``STOP_GRACE_S`` to finish after a signal stops unfinished (``StopSignal.give_up``)."""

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


def signal_name(signum: int | None) -> str:
    return signal.Signals(signum or signal.SIGINT).name


class StopSignal:
    """The stop signal received while ``catching()`` (None: none yet). The first one is kept
    for the work to act on; a second one (either kind, named in ``received``) raises
    ``KeyboardInterrupt`` where the code is. Several sessions may share one (a population's
    members): each sees the signal whichever handler took it."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.at: float | None = None  # time.perf_counter() of the first signal

    def _handle(self, signum: int, frame: Any) -> None:
        second = self.received is not None
        self.received = signum
        if second:
            raise KeyboardInterrupt
        self.at = time.perf_counter()

    @contextmanager
    def catching(self) -> Iterator[StopSignal]:
        """Handlers can only be set in the main thread (elsewhere: none, the default ones)."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {sig: signal.signal(sig, self._handle) for sig in STOP_SIGNALS}
        try:
            yield self
        finally:
            for sig, old in previous.items():
                signal.signal(sig, old)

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
