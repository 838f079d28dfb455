"""The floor under any paced Python process on this machine: a loop that wakes 10 times a
second in ``select`` (as the SITL's paced loop does) and sends one 400-byte UDP datagram
on loopback (as its telemetry does), and nothing else. Prints its CPU share over 15 s and
the CPU per wake-up, with and without the datagram.

::

    python bench/bench_wake_floor.py [--seconds 15] [--repeats 2]

BENCHMARKS.md, "Session 8": what a coordinated vehicle's 0.5-0.6 ms per wake-up is made
of (this floor, then the refill of the vehicle's own code and data).
"""
from __future__ import annotations

import argparse
import select
import socket
import sys
import time


def run(seconds: float, send: bool) -> tuple[int, float, float]:
    """(wake-ups, CPU share, CPU s per wake-up) of ``seconds`` of the loop."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", 0))
        sink.bind(("127.0.0.1", 0))
        sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        dst, data = sink.getsockname(), b"x" * 400
        t0 = wake = time.monotonic()
        c0 = time.process_time()
        n = 0
        while time.monotonic() - t0 < seconds:
            wake += 0.1
            select.select([s], [], [], max(0.0, wake - time.monotonic()))
            if send:
                s.sendto(data, dst)
            n += 1
        c, w = time.process_time() - c0, time.monotonic() - t0
    finally:
        s.close()
        sink.close()
    return n, c / w, c / n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--repeats", type=int, default=2)
    a = ap.parse_args(argv)
    for _ in range(a.repeats):
        for send in (False, True):
            n, share, per = run(a.seconds, send)
            print(f"{'wake + sendto' if send else 'wake only':14s} {n} wake-ups: CPU "
                  f"{100 * share:.3f} % of a core, {1e6 * per:.0f} us per wake-up", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
