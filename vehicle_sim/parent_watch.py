"""A vehicle process dies with the process that launched it, however that one dies.

Two mechanisms, both keyed on the launcher's pid, which the launcher hands its child in
the environment variable :data:`PARENT_ENV` (``AUV_FLEET_PARENT_PID``):

1. **The kernel's parent-death signal** (Linux). :func:`die_with_parent` sets
   ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` and then re-checks ``getppid()``: a parent that died
   before the call (the race between ``fork`` and ``prctl``) is seen as a changed parent,
   and the process kills itself. SIGKILL, not SIGTERM: a child that is stopped (SIGSTOP)
   or whose SIGTERM handler is stuck cannot act on SIGTERM, but SIGKILL ends any process,
   a stopped one included. The launcher calls it between ``fork`` and ``exec``
   (``preexec_fn``); the setting survives ``exec``. The kernel sends the signal when the
   *thread* that forked the child ends, so a launcher starts its children from a thread
   that lives as long as they should (the supervisor's main thread).
2. **The vehicle's own watch.** :func:`watch_parent`, called at the vehicle's start
   (``vehicle_sim/__main__.py``), sets the signal again (harmless), leaves at once when its
   parent is already not the launcher, and starts a daemon thread that compares
   ``getppid()`` with the launcher's pid (sleeping on a pidfd of the launcher until it
   exits, where the kernel has pidfds; else every :data:`POLL_S` seconds). When they differ
   (the launcher is gone and the vehicle was adopted by init or a sub-reaper: a platform
   without ``PR_SET_PDEATHSIG``, or the signal lost), the vehicle stops itself: SIGTERM to
   itself (its handler ends the loop, exit 0), and ``os._exit`` after :data:`GRACE_S`.

"Launcher gone" is therefore "the process that started this vehicle has ended": for
``fleet run`` that is the supervisor; for ``fleet launch``, which stays in the foreground
for as long as the fleet should live, it is that ``fleet launch`` process (Ctrl-C,
SIGTERM, SIGHUP of its terminal, ``kill -9``: the vehicles end with it). A vehicle started
by hand (no :data:`PARENT_ENV`) is nobody's child and is not watched.
"""
from __future__ import annotations

import ctypes
import os
import select
import signal
import threading
import time

__all__ = ["PARENT_ENV", "POLL_S", "GRACE_S", "die_with_parent", "watch_parent",
           "expected_parent"]

#: The environment variable that names the launcher's pid.
PARENT_ENV = "AUV_FLEET_PARENT_PID"
#: How often the watch thread compares getppid() with the launcher's pid, s (wall).
POLL_S = 0.5
#: From the SIGTERM a vehicle sends itself to its forced exit, s (wall).
GRACE_S = 5.0

_PR_SET_PDEATHSIG = 1
try:  # resolved at import, before any fork: a forked child only calls it
    _prctl = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):  # pragma: no cover - not Linux
    _prctl = None


def die_with_parent(parent_pid: int) -> bool:
    """Ask the kernel for SIGKILL when the parent dies; kill this process at once if its
    parent is already not ``parent_pid``. Safe between fork and exec (one system call and
    ``getppid``). Returns whether the kernel signal could be set."""
    ok = False
    if _prctl is not None:
        ok = _prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    if os.getppid() != parent_pid:       # the parent died before the prctl: the race
        os.kill(os.getpid(), signal.SIGKILL)
    return ok


def expected_parent(environ=None) -> int | None:
    """The launcher's pid from :data:`PARENT_ENV`, or None (not launched, or garbage)."""
    text = (os.environ if environ is None else environ).get(PARENT_ENV, "")
    try:
        pid = int(text)
    except ValueError:
        return None
    return pid if pid > 1 else None


def watch_parent(environ=None) -> threading.Thread | None:
    """The vehicle's side (see the module docstring); returns the watch thread, or None
    when the process was not started by a launcher."""
    parent = expected_parent(environ)
    if parent is None:
        return None
    die_with_parent(parent)
    th = threading.Thread(target=_watch, args=(parent,), name="parent-watch", daemon=True)
    th.start()
    return th


def _parent_exit_fd(parent: int) -> int | None:
    """A pidfd of ``parent`` (Linux 5.3+: readable once it has exited), or None. The pid
    is checked to still be this process's parent after the fd is opened, so the fd is
    the launcher's and not a later process's that reused its pid."""
    if not hasattr(os, "pidfd_open"):
        return None
    try:
        fd = os.pidfd_open(parent)
    except OSError:
        return None
    if os.getppid() != parent:
        os.close(fd)
        return None
    return fd


def _watch(parent: int) -> None:
    # Where the kernel has pidfds the thread sleeps in one select() until the launcher
    # exits: no wake-up at all while it lives (every wake-up of an idle vCPU here costs
    # a cold cache, BENCHMARKS.md session 6). Otherwise it polls getppid() in
    # time.sleep, not an Event's wait: one C call per wake-up, where
    # Event.wait(timeout) runs threading.Condition's Python code with the GIL.
    fd = _parent_exit_fd(parent)
    if fd is not None:
        try:
            select.select([fd], [], [])     # returns when the launcher has exited
        except OSError:
            pass
        finally:
            os.close(fd)
    while os.getppid() == parent:
        time.sleep(POLL_S)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(GRACE_S)
    os._exit(1)
