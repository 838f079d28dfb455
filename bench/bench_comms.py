"""Costs of the coordination communication layer.

Usage::

    python bench/bench_comms.py [--repeat 9] [--number 20000] [--pings 400] [--no-zenoh]

Figures (time.perf_counter; per-call costs are the median over ``--repeat`` batches of
the mean over ``--number`` calls, with the min .. max of the batch means):

- ``encode`` / ``decode`` of one 16-byte record, ``NeighbourTable.update``;
- the acoustic channel per message: ``offer`` + its share of ``deliver``, on a ring of
  100 vehicles each broadcasting to its 2 neighbours, with Gilbert-Elliott loss, delay,
  jitter, a range limit and the 80 bit/s rate budget; and the whole receive pipeline
  (encode, offer, deliver, decode, table update) per message, with what it means for
  100 vehicles at one record per vehicle every 2 s at 20x real time;
- zenoh loopback round trip: two sessions in this process on tcp/127.0.0.1 (multicast
  off), one echoing every record back from its callback; median and 90th percentile.

The machine may be shared: run it alone and read the spread.
"""
from __future__ import annotations

import argparse
import os
import platform
import socket
import statistics
import sys
import threading
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from comms.channel import (  # noqa: E402
    MICROMODEM_FSK_BPS,
    AcousticChannel,
    ChannelConfig,
    GilbertElliott,
    LinkConfig,
)
from comms.coordination import CoordRecord, NeighbourTable, decode, encode  # noqa: E402


from _timing import time_calls as _time  # noqa: E402


def _line(name: str, fig: tuple[float, float, float], unit: str = "us") -> None:
    med, lo, hi = fig
    print(f"  {name:<62s} {med:9.2f} {unit}  ({lo:.2f} .. {hi:.2f})")


def _ring_channel(n_veh: int, n_rounds: int, seed: int, pipeline: bool) -> tuple[float, int]:
    """Wall time per offered message on a ring; returns (us per message, messages)."""
    cfg = ChannelConfig(LinkConfig(loss=GilbertElliott.from_mean(0.3, 3.0), delay_s=1.0,
                                   jitter_s=0.5, range_m=2000.0, rate_bps=MICROMODEM_FSK_BPS))
    ch = AcousticChannel(cfg, seed)
    tables = {i: NeighbourTable(i, [(i - 2) % n_veh + 1, i % n_veh + 1]) for i in range(1, n_veh + 1)}
    period = 2.0
    msgs = 0
    t0 = time.perf_counter()
    for k in range(n_rounds):
        t = k * period
        for i in range(1, n_veh + 1):
            if pipeline:
                payload = encode(CoordRecord.at(i, k, t, 0.5 * t + i, 0.5))
            else:
                payload = b"\x00" * 16
            for j in ((i - 2) % n_veh + 1, i % n_veh + 1):
                ch.offer(t, i, j, payload, 150.0)
                msgs += 1
        for d in ch.deliver(t + period):
            if pipeline:
                tables[d.receiver].update(decode(d.payload), d.t_delivered)
    wall = time.perf_counter() - t0
    return wall / msgs * 1e6, msgs


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _zenoh_rtt(pings: int) -> list[float]:
    from comms.zenoh_transport import CoordTransport

    port = _free_port()
    got = threading.Event()
    rtts: list[float] = []
    with CoordTransport("bench", 1, [f"tcp/127.0.0.1:{port}"], on_record=lambda r: got.set()) as a:
        def echo(item) -> None:
            rec = item.record
            b.publish(CoordRecord(2, rec.seq, rec.t_ms, rec.value, rec.aux))

        with CoordTransport("bench", 2, connect=[f"tcp/127.0.0.1:{port}"], on_record=echo) as b:
            if not (a.wait_for_subscribers(20.0) and b.wait_for_subscribers(20.0)):
                raise RuntimeError("zenoh sessions did not match within 20 s")
            for k in range(pings + 20):
                got.clear()
                t0 = time.perf_counter()
                a.publish(CoordRecord(1, k & 0xFFFF, k, float(k), 0.0))
                if not got.wait(5.0):
                    raise RuntimeError(f"ping {k} not echoed within 5 s")
                if k >= 20:  # warm-up
                    rtts.append((time.perf_counter() - t0) * 1e6)
    return rtts


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=9, help="batches (median taken)")
    p.add_argument("--number", type=int, default=20000, help="calls per batch")
    p.add_argument("--pings", type=int, default=400, help="zenoh round trips")
    p.add_argument("--no-zenoh", action="store_true", help="skip the zenoh round trip")
    args = p.parse_args(argv)
    print(f"$ python bench/bench_comms.py {' '.join(argv if argv is not None else sys.argv[1:])}")
    print(f"python {platform.python_version()} on {platform.machine()}, {os.cpu_count()} cpus")

    rec = CoordRecord.at(7, 123, 456.789, 1234.5678, 0.75)
    data = encode(rec)
    assert len(data) == 16 and decode(data).seq == 123
    print("record codec (16 bytes):")
    _line("encode", _time(lambda: encode(rec), args.repeat, args.number))
    _line("decode", _time(lambda: decode(data), args.repeat, args.number))
    _line("CoordRecord.at (construct + validate)",
          _time(lambda: CoordRecord.at(7, 123, 456.789, 1234.5678, 0.75), args.repeat, args.number))
    tab = NeighbourTable(1)
    state = [0]

    def upd() -> None:
        state[0] += 1
        tab.update(CoordRecord(2, state[0] & 0xFFFF, state[0], 1.0, 0.0), state[0] * 1e-3)

    _line("NeighbourTable.update (accepted, incl. record construction)",
          _time(upd, args.repeat, args.number))

    print("acoustic channel, ring of 100 vehicles, 2 links each, GE loss 30%/burst 3, "
          "delay 1 s, jitter 0.5 s, 80 bit/s:")
    rounds = max(args.number // 200, 10)
    figs = [_ring_channel(100, rounds, s, False)[0] for s in range(args.repeat)]
    per_msg = statistics.median(figs)
    _line("offer + deliver, per message", (per_msg, min(figs), max(figs)))
    figs = [_ring_channel(100, rounds, s, True)[0] for s in range(args.repeat)]
    per_pipe = statistics.median(figs)
    _line("encode + offer + deliver + decode + table update, per message",
          (per_pipe, min(figs), max(figs)))
    rate = 100 * 2 / 2.0 * 20.0  # messages per wall second: 100 vehicles, 2 links, 1 per 2 s, 20x
    print(f"  100 vehicles, 1 record / 2 s each, 20x real time: {rate:.0f} messages per wall s "
          f"-> {rate * per_pipe * 1e-6 * 100:.2f} % of one core for the whole pipeline")

    if not args.no_zenoh:
        rtts = _zenoh_rtt(args.pings)
        rtts.sort()
        p90 = rtts[int(0.9 * (len(rtts) - 1))]
        print(f"zenoh loopback round trip (2 sessions in one process, tcp/127.0.0.1, "
              f"{len(rtts)} pings, 16-byte payloads):")
        print(f"  {'median':<62s} {statistics.median(rtts):9.1f} us  (p90 {p90:.1f}, "
              f"min {rtts[0]:.1f}, max {rtts[-1]:.1f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
