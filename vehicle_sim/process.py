"""A SITL vehicle as a child process (tests, benchmarks): :class:`SitlProcess` runs
``python -m vehicle_sim`` on a loopback port (:func:`free_udp_port`) and always stops it,
and the child dies with the process that started it even when that one is killed
(:mod:`vehicle_sim.parent_watch`).
"""
from __future__ import annotations

import functools
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time

from .parent_watch import PARENT_ENV, die_with_parent

__all__ = ["free_port", "free_udp_port", "free_tcp_port", "SitlProcess"]


def free_port(kind: int = socket.SOCK_DGRAM, host: str = "127.0.0.1") -> int:
    """A port of ``kind`` (``socket.SOCK_DGRAM``, ``SOCK_STREAM``) that was free a moment
    ago (bind to port 0, read it, release it)."""
    s = socket.socket(socket.AF_INET, kind)
    try:
        s.bind((host, 0))
        return s.getsockname()[1]
    finally:
        s.close()


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port that was free a moment ago (MAVLink endpoints)."""
    return free_port(socket.SOCK_DGRAM, host)


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (zenoh endpoints)."""
    return free_port(socket.SOCK_STREAM, host)


class SitlProcess:
    """``python -m vehicle_sim`` as a child process (a context manager).

    The process is started on ``__enter__`` (listening on ``udpin:127.0.0.1:port``, a free
    port unless given) and is always gone after ``__exit__``: SIGTERM, then SIGKILL after
    ``grace_s``. Its stderr goes to a temporary file (:attr:`stderr_text`).

    Parameters
    ----------
    vehicle_id : int
    extra_args : sequence of str
        More ``auv-sitl`` arguments (``--mission``, ``--gcs``, ...).
    speedup : float
    port : int, optional
    """

    def __init__(self, vehicle_id: int, *extra_args: str, speedup: float = 1.0,
                 port: int | None = None, grace_s: float = 5.0, cwd: str | None = None) -> None:
        self.vehicle_id = vehicle_id
        self.port = port or free_udp_port()
        self.args = ["--id", str(vehicle_id), "--mavlink", f"udpin:127.0.0.1:{self.port}",
                     "--speedup", repr(float(speedup)), *extra_args]
        self.grace_s = grace_s
        self.cwd = cwd
        self.proc = None
        self._err = None
        self.started_at = None

    @property
    def addr(self) -> tuple[str, int]:
        return ("127.0.0.1", self.port)

    def start(self) -> "SitlProcess":
        self._err = tempfile.TemporaryFile()
        env = dict(os.environ)
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        env[PARENT_ENV] = str(os.getpid())
        self.started_at = time.monotonic()
        self.proc = subprocess.Popen([sys.executable, "-m", "vehicle_sim", *self.args],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=self._err, cwd=self.cwd or root, env=env,
                                     preexec_fn=functools.partial(die_with_parent, os.getpid()))
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, sig: int = signal.SIGTERM, timeout: float | None = None) -> int:
        """Signal the process and wait for it; SIGKILL after the grace period. Returns its
        exit status (negative: killed by that signal)."""
        p = self.proc
        if p is None:
            return 0
        if p.poll() is None:
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                pass
            try:
                p.wait(self.grace_s if timeout is None else timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        return p.returncode

    @property
    def stderr_text(self) -> str:
        if self._err is None:
            return ""
        self._err.seek(0)
        return self._err.read().decode("utf-8", "replace")

    def __enter__(self) -> "SitlProcess":
        return self.start()

    def __exit__(self, *exc) -> None:
        try:
            self.stop()
        finally:
            if self.proc is not None and self.proc.poll() is None:  # pragma: no cover
                self.proc.kill()
                self.proc.wait()
