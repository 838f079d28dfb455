"""Stopping the vehicle process on SIGINT/SIGTERM without a lock in a signal handler.

A Python signal handler runs in the main thread between two bytecodes, and a second
signal can interrupt the first handler. A handler that takes a lock (``threading.Event.set``
does: it notifies a condition) then blocks on the lock its own interrupted frame holds:
``auv-sitl`` hung in 8 of 15 SIGTERM storms so (issue 11). Here the handler does one
attribute store (:class:`StopFlag`), and the interpreter's C-level handler writes the
signal number to a non-blocking pipe (:func:`signal.set_wakeup_fd`) whose read end the
vehicle's endpoint watches (:meth:`comms.mavlink.VehicleEndpoint.set_wake_fd`), so the
loop notices a stop request at once instead of at its next wake-up.
"""
from __future__ import annotations

import os
import signal

__all__ = ["STOP_SIGNALS", "StopFlag", "install_stop_handlers", "ignore_stop_signals"]

#: The signals that end the vehicle (exit status 0).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopFlag:
    """A flag that a signal handler may set: :meth:`set` is one attribute store (no lock,
    so it is reentrant); read it with :meth:`is_set` (the loop polls it)."""

    __slots__ = ("_set",)

    def __init__(self) -> None:
        self._set = False

    def set(self) -> None:
        self._set = True

    def is_set(self) -> bool:
        return self._set


def install_stop_handlers(flag: StopFlag) -> int:
    """Make SIGINT and SIGTERM set ``flag``; returns the read end of the wake-up pipe
    (non-blocking; readable after each signal). Call from the main thread."""
    r, w = os.pipe()
    os.set_blocking(r, False)
    os.set_blocking(w, False)
    signal.set_wakeup_fd(w, warn_on_full_buffer=False)

    def _handler(signum, frame) -> None:
        flag.set()

    for sig in STOP_SIGNALS:
        signal.signal(sig, _handler)
    return r


def ignore_stop_signals() -> None:
    """Once the loop has ended: ignore further SIGINT/SIGTERM, so that a storm of them
    cannot kill the process while it closes (at interpreter exit Python restores the
    default actions of the signals it handled). Call from the main thread."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
