"""What every executor of a sweep shares about signals: the handlers it installs for the length
of a sweep (main thread only), the counter of SIGINT/SIGTERM that a sweep whose trials run
elsewhere keeps, and how often its loop wakes to look (``POLL_S``).

The sweep's handler only counts the signals and passes them on, one per trial per signal: the
first makes each running trial checkpoint at its next episode boundary, a second stops them at
once (keeping their last checkpoints), a third (local) is SIGKILL; no new trial starts. A
SIGTERM again within ``signals.REPEAT_WINDOW_S`` is the same request, and is not counted."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from typing import Any

from etgl_cli.signals import Repeats

POLL_S = 1.0  # how often an executor's loop looks at its trials and the signals it counted


@contextlib.contextmanager
def signal_handlers(
    handler: Callable[[int, Any], None], signals: tuple[signal.Signals, ...]
) -> Iterator[None]:
    """Install ``handler`` for ``signals`` (main thread only; elsewhere leave them)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.signal(sig, handler) for sig in signals}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


class StopRequests:
    """SIGINT/SIGTERM handler of a sweep whose trials run elsewhere: counts the signals and
    calls ``on_signal`` (which only sends signals on), never raises, so the sweep's own
    bookkeeping is never cut in half."""

    def __init__(self, on_signal: Callable[[], None] | None = None) -> None:
        self.count = 0
        self.first: int | None = None  # the first signal's number (the sweep's exit code)
        self.announced = 0
        self.on_signal = on_signal
        self.repeats = Repeats()

    def __call__(self, signum: int, frame: Any) -> None:
        if self.repeats.is_repeat(signum):
            return
        self.count += 1
        self.first = self.first or signum
        if self.on_signal is not None:
            self.on_signal()

    def first_news(self) -> bool:
        """True once, after the first signal (for the one 'stopping' line)."""
        fresh = self.count > 0 and self.announced == 0
        self.announced = self.count
        return fresh
