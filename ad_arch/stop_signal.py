"""Waiting for the signal that stops a process (SIGINT, SIGTERM) without waking until it comes.

A loop of ``event.wait(0.5)`` would wake an idle process twice a second; an ``event.wait()`` with
no timeout can deadlock if the handler that sets the event runs while the waiting thread holds
the event's lock. Here the signal's number is written to a pipe by the interpreter's own C
handler (``signal.set_wakeup_fd``) and the main thread blocks reading it.
"""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Iterable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def wait_for_stop_signal(signals: Iterable[signal.Signals] = STOP_SIGNALS) -> signal.Signals:
    """Block the main thread until one of ``signals`` arrives; returns it. Later ones are ignored, so
    that a second Ctrl-C does not interrupt the shutdown that follows."""
    wanted = {int(sig) for sig in signals}
    read_end, write_end = os.pipe()
    os.set_blocking(write_end, False)
    previous_fd = signal.set_wakeup_fd(write_end)
    for sig in wanted:
        signal.signal(sig, lambda *_: None)
    try:
        while True:
            for number in os.read(read_end, 64):
                if number in wanted:
                    return signal.Signals(number)
    finally:
        signal.set_wakeup_fd(previous_fd)
        for fd in (read_end, write_end):
            with contextlib.suppress(OSError):
                os.close(fd)
