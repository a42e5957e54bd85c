"""Ctrl-C that stops a long run at a safe point instead of wherever the signal lands.

A ``KeyboardInterrupt`` raised in the middle of a SLAM step (between two appends of its state, or
inside a compiled kernel, where numba turns it into a ``SystemError``) leaves nothing consistent
to write.  :func:`graceful_interrupt` catches the first SIGINT and only sets a flag that the loop
checks between steps; a second Ctrl-C interrupts at once, as usual.  SIGTERM is treated the same.
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

__all__ = ["StopRequest", "graceful_interrupt"]

log = logging.getLogger(__name__)

#: Ctrl-C and ``kill`` (a scheduler ending the job) stop the run the same way.
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """Set by the first Ctrl-C inside :func:`graceful_interrupt`; call it to ask whether to stop."""

    def __init__(self) -> None:
        self.requested = False

    def __call__(self) -> bool:
        return self.requested


@contextmanager
def graceful_interrupt(message: str = "stopping after the current step (Ctrl-C again to abort at once)"
                       ) -> Iterator[StopRequest]:
    """Within the block, the first SIGINT or SIGTERM sets ``request.requested`` (and logs
    ``message``); the next raises ``KeyboardInterrupt``.  Outside the main thread (where handlers
    cannot be set) the block runs with the usual behaviour and the request is never set."""
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return
    previous = {sig: signal.getsignal(sig) for sig in _SIGNALS}

    def handler(signum: int, frame: FrameType | None) -> None:
        if request.requested:
            for sig, prev in previous.items():
                signal.signal(sig, prev if callable(prev) else signal.default_int_handler)
            raise KeyboardInterrupt
        request.requested = True
        log.warning(message)

    for sig in _SIGNALS:
        signal.signal(sig, handler)
    try:
        yield request
    finally:
        for sig, prev in previous.items():
            signal.signal(sig, prev)
