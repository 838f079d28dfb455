"""zenoh transport: separate processes exchange coordination records on loopback (multicast
scouting off); malformed and foreign records are dropped and counted, never delivered."""
from __future__ import annotations

import json
import math
import os
import queue
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

zenoh = pytest.importorskip("zenoh")

from comms.coordination import CoordRecord, encode  # noqa: E402
from comms.zenoh_transport import (  # noqa: E402
    CoordTransport,
    RecordKind,
    Reject,
    ZenohMode,
    coord_key,
    frp_key,
    make_config,
)

ROOT = Path(__file__).resolve().parents[1]
DEADLINE_S = 40.0  # generous: the machine is shared; every wait below is on an event


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ep(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


class Child:
    """A transport process; its stdout JSON lines are collected by a reader thread."""

    def __init__(self, args: list[str]) -> None:
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "comms.zenoh_transport", *args], cwd=ROOT, env=env,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: queue.Queue[dict | None] = queue.Queue()
        self.events: list[dict] = []
        self.stderr: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        threading.Thread(target=lambda: self.stderr.extend(self.proc.stderr), daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(json.loads(line))
        self.lines.put(None)

    def pump(self, timeout: float) -> bool:
        """Move lines into self.events, waiting up to timeout for the first; False at EOF."""
        try:
            item = self.lines.get(timeout=timeout)
        except queue.Empty:
            return True
        while True:
            if item is None:
                return False
            self.events.append(item)
            try:
                item = self.lines.get_nowait()
            except queue.Empty:
                return True

    def send(self, cmd: str) -> None:
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()

    def of(self, event: str) -> list[dict]:
        return [e for e in self.events if e["event"] == event]

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)


@pytest.fixture
def spawn():
    children: list[Child] = []

    def _spawn(*args: str) -> Child:
        c = Child(list(args))
        children.append(c)
        return c

    try:
        yield _spawn
    finally:
        for c in children:
            c.kill()


def wait_for(children, cond, what: str, deadline_s: float = DEADLINE_S) -> None:
    """Pump children's output until cond() holds; fail naming `what` at the deadline."""
    deadline = time.monotonic() + deadline_s
    ended: set[int] = set()          # children whose stdout reached EOF (all read)
    while not cond():
        if time.monotonic() > deadline:
            diag = {c.proc.args[4] if len(c.proc.args) > 4 else "?": (c.events[-3:], c.stderr[-5:])
                    for c in children}
            pytest.fail(f"timed out waiting for {what}: {diag}")
        if len(ended) == len(children):
            # every child has exited and all of its output is in: cond can no longer hold
            c = children[-1]
            pytest.fail(f"child exited early while waiting for {what}: "
                        f"rc={[c.proc.poll() for c in children]} "
                        f"stderr={''.join(c.stderr)[-2000:]}")
        for i, c in enumerate(children):
            if i not in ended and not c.pump(0.02):
                ended.add(i)   # one child done (e.g. after its final line): pump the others


def poll_until(cond, deadline_s: float = DEADLINE_S) -> bool:
    """Check cond every 10 ms until it holds (True) or the deadline passes (False)."""
    deadline = time.monotonic() + deadline_s
    pause = threading.Event()
    while not cond():
        if time.monotonic() > deadline:
            return False
        pause.wait(0.01)
    return True


def rx_from(child: Child, sender: int) -> list[dict]:
    return [e for e in child.of("rx") if e["sender"] == sender]


def quit_all(children) -> list[dict]:
    for c in children:
        c.send("quit")
    wait_for(children, lambda: all(c.of("final") for c in children), "final stats")
    for c in children:
        assert c.proc.wait(timeout=DEADLINE_S) == 0, "".join(c.stderr)
    return [c.of("final")[0] for c in children]


def test_three_processes_exchange_and_reject_bad_records(spawn):
    p = [free_port() for _ in range(3)]
    fleet = "alpha"
    common = ["--fleet", fleet, "--period", "0.05", "--print-rx", "--no-gossip"]
    # explicit full mesh: each listens on its port and connects to those started before
    a = spawn("peer", "--id", "1", "--listen", ep(p[0]), "--value0", "100", "--rate", "1.0", *common)
    b = spawn("peer", "--id", "2", "--listen", ep(p[1]), "--connect", ep(p[0]),
              "--value0", "200", "--rate", "2.0", *common)
    c = spawn("peer", "--id", "3", "--listen", ep(p[2]), "--connect", ep(p[0]),
              "--connect", ep(p[1]), "--value0", "300", "--rate", "3.0", *common)
    kids = [a, b, c]
    ids = {a: 1, b: 2, c: 3}
    wait_for(kids, lambda: all(k.of("ready") for k in kids), "ready")
    wait_for(kids, lambda: all(len(rx_from(k, j)) >= 5 for k in kids for j in ids.values()
                               if j != ids[k]), "5 records from each other vehicle")

    # inject bad samples from a fourth session connected to all three
    cfg = make_config(ZenohMode.PEER, [], [ep(x) for x in p], gossip=False)
    good_foreign = encode(CoordRecord.at(9, 0, 1.0, 666.0))
    corrupted = bytearray(encode(CoordRecord.at(9, 1, 1.0, 666.0)))
    corrupted[9] ^= 0x10
    bad = {
        Reject.MALFORMED: [(coord_key(fleet, 9), b"\x01garbage"), (coord_key(fleet, 9), bytes(corrupted)),
                           (coord_key(fleet, 9), good_foreign + b"\x00")],
        Reject.FOREIGN_FLEET: [(coord_key("beta", 9), good_foreign), (frp_key("beta"), good_foreign)],
        Reject.SENDER_MISMATCH: [(coord_key(fleet, 8), good_foreign)],
        Reject.BAD_KEY: [(f"fleet/{fleet}/nine/coord", good_foreign)],
    }
    # (OWN_ID is tested in process: a record with a child's own id on its own key is, for
    # the other children, a valid record of that vehicle, as on a real shared medium)
    checked = [r for r in Reject if r is not Reject.OWN_ID]
    with zenoh.open(cfg) as inj:
        def counts_ok() -> bool:
            for k in kids:
                st = k.of("stats")
                if not st or any(st[-1]["rejected"][r.value] < 1 for r in checked):
                    return False
            return True

        deadline = time.monotonic() + DEADLINE_S
        while not counts_ok():
            assert time.monotonic() < deadline, [k.of("stats")[-1:] for k in kids]
            for samples in bad.values():
                for key, data in samples:
                    inj.put(key, data)
            for k in kids:
                k.send("stats")
            n_stats = [len(k.of("stats")) for k in kids]
            wait_for(kids, lambda: all(len(k.of("stats")) > n for k, n in zip(kids, n_stats)),
                     "stats reply")

    finals = quit_all(kids)
    for k, fin in zip(kids, finals):
        me = ids[k]
        rx = k.of("rx")
        # nothing bad was ever delivered
        assert all(e["value"] != 666.0 for e in rx)
        assert {e["sender"] for e in rx} == set(ids.values()) - {me}
        assert all(e["kind"] == RecordKind.COORD.value for e in rx)
        # bytes per message, measured at the receiver
        assert all(e["bytes"] == 16 for e in rx)
        assert fin["received"] == len(rx) and fin["received_bytes"] == 16 * len(rx)
        assert fin["published_bytes"] == 16 * fin["published"] and fin["published"] >= 5
        for r in checked:
            assert fin["rejected"][r.value] >= 1, (me, r, fin)
        assert fin["rejected"][Reject.OWN_ID.value] == 0
        # per sender: in order (reliable TCP), values are value0 + rate t to float32
        for j in set(ids.values()) - {me}:
            seqs = [e["seq"] for e in rx_from(k, j)]
            assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
            for e in rx_from(k, j):
                want = np.float32(100.0 * j + j * e["t_ms"] * 1e-3)
                assert abs(e["value"] - float(want)) <= 1e-4 * abs(float(want))
                assert e["aux"] == float(j)


def test_clients_through_a_router(spawn):
    port = free_port()
    r = spawn("router", "--listen", ep(port))
    wait_for([r], lambda: bool(r.of("ready")), "router ready")
    common = ["--fleet", "beta", "--mode", "client", "--connect", ep(port), "--period", "0.05",
              "--print-rx"]
    x = spawn("peer", "--id", "11", *common)
    y = spawn("peer", "--id", "12", *common)
    kids = [r, x, y]
    wait_for(kids, lambda: len(rx_from(x, 12)) >= 5 and len(rx_from(y, 11)) >= 5,
             "5 records each way through the router")
    fin = quit_all([x, y])
    assert all(f["peers"] >= 1 for f in fin)  # the router
    assert all(f["rejected"][Reject.MALFORMED.value] == 0 for f in fin)
    assert all(e["bytes"] == 16 for e in x.of("rx") + y.of("rx"))
    r.send("quit")
    wait_for([r], lambda: bool(r.of("final")), "router final")
    assert r.proc.wait(timeout=DEADLINE_S) == 0


def test_in_process_queue_overflow_scope_and_frp():
    port = free_port()
    with CoordTransport("gamma", 1, [ep(port)], queue_size=2, hear_other_fleets=False) as rx, \
            CoordTransport("gamma", 2, connect=[ep(port)]) as tx, \
            CoordTransport("delta", 3, connect=[ep(port)]) as other:
        assert rx.wait_for_peers(2, DEADLINE_S) and tx.wait_for_subscribers(DEADLINE_S)
        # Warm-up: a put issued while zenoh is still declaring routes can be dropped (seen
        # once in CI: 5 of 6 arrived), so first see one coord and one FRP record through,
        # then count from a clean baseline.
        seen = set()
        sent = [0]

        def routes_up():
            tx.publish(CoordRecord.at(2, 900, 0.0, 1.0))
            tx.publish_frp(CoordRecord.at(2, 900, 0.0, 1.0))
            sent[0] += 2
            seen.update(r.kind for r in rx.drain())
            return seen >= {RecordKind.COORD, RecordKind.FRP}

        assert poll_until(routes_up), seen
        # the last warm-up puts may still be in flight: wait for all of them (or the ones
        # lost before the routes were up to stay lost for a settle interval)
        poll_until(lambda: rx.stats().received >= sent[0], deadline_s=1.0)
        rx.drain()
        base = rx.stats()
        for k in range(5):
            assert tx.publish(CoordRecord.at(2, k, float(k), 10.0 + k)) == 16
        other.publish(CoordRecord.at(3, 0, 1.0, 666.0))  # other fleet: not subscribed to
        with zenoh.open(make_config(ZenohMode.PEER, [], [ep(port)], gossip=False)) as inj:
            # a record carrying rx's own id on its own key: an echo or an id clash
            own = encode(CoordRecord.at(1, 0, 1.0, 666.0))
            assert poll_until(lambda: (inj.put(coord_key("gamma", 1), own),
                                       rx.stats().rejected[Reject.OWN_ID] >= 1)[1])
        assert poll_until(lambda: rx.stats().received - base.received >= 5), rx.stats()
        st = rx.stats()
        kept = rx.drain()
        assert st.received - base.received == 5
        assert st.received_bytes - base.received_bytes == 80
        # hear_other_fleets=False: delta's key never arrives; only the own-id echo(es)
        assert st.rejected_total == st.rejected[Reject.OWN_ID] >= 1
        # bounded queue: the two newest records (one publisher, one key: in order) were
        # kept, the rest counted as overflow
        assert len(kept) == 2 and st.overflow - base.overflow == 3
        assert [r.record.value for r in kept] == [13.0, 14.0]
        assert all(r.record.value != 666.0 for r in kept)
        # the formation reference point's key (ordering across keys is not guaranteed,
        # hence on its own)
        tx.publish_frp(CoordRecord.at(2, 0, 5.0, 42.0, 0.5))
        frp = []
        assert poll_until(lambda: frp.extend(r for r in rx.drain()
                                              if r.kind is RecordKind.FRP) or bool(frp))
        assert len(frp) == 1 and frp[0].record.value == 42.0 and frp[0].key == "fleet/gamma/frp"
        with pytest.raises(ValueError, match="record sender 1 is not this transport's vehicle id 2"):
            tx.publish(CoordRecord.at(1, 0, 0.0, 0.0))
    assert rx.closed and tx.closed
    rx.close()  # idempotent


def test_senders_subscribes_to_the_given_vehicles_only():
    """A vehicle subscribed to its neighbours (senders=[2]) gets 2's records and the FRP;
    3's records (same fleet) are not routed to it at all: nothing arrives, nothing is
    rejected."""
    port = free_port()
    with CoordTransport("nb", 1, [ep(port)], senders=[2, 1]) as rx, \
            CoordTransport("nb", 2, connect=[ep(port)]) as two, \
            CoordTransport("nb", 3, connect=[ep(port)]) as three:
        assert rx.wait_for_peers(2, DEADLINE_S)
        got = []

        def heard_two():
            two.publish(CoordRecord.at(2, 0, 0.0, 2.0))
            three.publish(CoordRecord.at(3, 0, 0.0, 3.0))
            two.publish_frp(CoordRecord.at(2, 0, 0.0, 7.0))
            got.extend(rx.drain())
            return {(r.kind, r.record.sender) for r in got} >= {
                (RecordKind.COORD, 2), (RecordKind.FRP, 2)}

        assert poll_until(heard_two), got
        for k in range(1, 6):
            three.publish(CoordRecord.at(3, k, float(k), 3.0))
            two.publish(CoordRecord.at(2, k, float(k), 2.0))
        assert poll_until(lambda: (got.extend(rx.drain()),
                                   any(r.record.seq == 5 for r in got))[1])
        time.sleep(0.1)
        got.extend(rx.drain())
        assert {r.record.sender for r in got} == {2}
        assert rx.stats().rejected_total == 0
    with pytest.raises(ValueError, match=r"senders = 0: expected a MAVLink system id"):
        CoordTransport("nb", 1, senders=[0])


def test_truth_attachment_carries_the_senders_position_outside_the_record():
    """publish(rec, truth_xy=...) attaches the true position (16 bytes, not counted in the
    record's bytes); a record without it, or with a bad one, arrives with truth None
    (the bad one counted)."""
    port = free_port()
    with CoordTransport("tr", 1, [ep(port)]) as rx, \
            CoordTransport("tr", 2, connect=[ep(port)]) as tx:
        assert rx.wait_for_peers(1, DEADLINE_S) and tx.wait_for_subscribers(DEADLINE_S)
        got = []
        assert poll_until(lambda: (tx.publish(CoordRecord.at(2, 0, 0.0, 1.0)),
                                   got.extend(rx.drain()), bool(got))[2])
        assert got[0].truth_xy is None
        base = rx.stats()
        assert tx.publish(CoordRecord.at(2, 1, 1.0, 1.0), truth_xy=(12.5, -3.25)) == 16
        with zenoh.open(make_config(ZenohMode.PEER, [], [ep(port)], gossip=False)) as inj:
            time.sleep(0.2)
            inj.put(coord_key("tr", 2), encode(CoordRecord.at(2, 2, 2.0, 1.0)),
                    attachment=b"short")
        items = []
        assert poll_until(lambda: (items.extend(rx.drain()), len(items) >= 2)[1]), items
        by_seq = {r.record.seq: r for r in items}
        assert by_seq[1].truth_xy == (12.5, -3.25)
        assert by_seq[2].truth_xy is None
        st = rx.stats()
        assert st.bad_truth - base.bad_truth == 1
        # the attachment is not in the record's bytes: 16 per record, each way
        assert st.received_bytes == 16 * st.received
        assert tx.stats().published_bytes == 16 * tx.stats().published
        with pytest.raises(ValueError, match=r"truth_xy = \(nan, 0.0\): expected two finite"):
            tx.publish(CoordRecord.at(2, 3, 3.0, 1.0), truth_xy=(math.nan, 0.0))


@pytest.mark.parametrize("make,msg", [
    (lambda: coord_key("a/b", 1), r"fleet = 'a/b': expected 1\.\.64 characters"),
    (lambda: coord_key("a*", 1), r"fleet = 'a\*'"),
    (lambda: coord_key("f", 0), r"vehicle_id = 0: expected a MAVLink system id in 1\.\.250"),
    (lambda: make_config(ZenohMode.CLIENT), r"mode CLIENT needs a connect endpoint"),
    (lambda: make_config(listen="tcp/127.0.0.1:1"), r"listen = 'tcp/127\.0\.0\.1:1': expected a list"),
    (lambda: make_config(connect=["127.0.0.1:1"]), r"connect: '127\.0\.0\.1:1': expected an endpoint"),
    (lambda: make_config("peer"), r"mode = 'peer': expected a ZenohMode"),
    (lambda: make_config(lease_ms=500), r"lease_ms = 500: expected an integer >= 1000"),
    (lambda: make_config(keep_alive=1), r"keep_alive = 1: expected an integer >= 2"),
    (lambda: CoordTransport("f", 251), r"vehicle_id = 251"),
    (lambda: CoordTransport("f", 1, queue_size=0), r"queue_size = 0: expected an integer >= 1"),
])
def test_bad_arguments(make, msg):
    with pytest.raises(ValueError, match=msg):
        make()


def test_config_disables_multicast_scouting():
    cfg = make_config(ZenohMode.PEER, [ep(7501)], [ep(7502)], gossip=False)
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("scouting/gossip/enabled")) is False
    assert json.loads(cfg.get_json("mode")) == "peer"
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7501"]
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7502"]
    # idle links of the full mesh: one keep-alive every 10 s, a 30 s lease
    assert json.loads(cfg.get_json("transport/link/tx/lease")) == 30000
    assert json.loads(cfg.get_json("transport/link/tx/keep_alive")) == 3
    cfg = make_config(ZenohMode.PEER, lease_ms=10000, keep_alive=4)
    assert json.loads(cfg.get_json("transport/link/tx/lease")) == 10000


def test_gossip_star_connects_leaves_without_multicast():
    """With unicast gossip on, two vehicles that both connect only to a third reach each other."""
    pa, pb, pc = free_port(), free_port(), free_port()
    with CoordTransport("eps", 1, [ep(pa)]) as hub, \
            CoordTransport("eps", 2, [ep(pb)], connect=[ep(pa)]) as b, \
            CoordTransport("eps", 3, [ep(pc)], connect=[ep(pa)]) as c:
        assert b.wait_for_peers(2, DEADLINE_S) and c.wait_for_peers(2, DEADLINE_S)
        assert hub.zid() in b.peers() and c.zid() in b.peers()
        seq = [0]

        def heard() -> bool:
            c.publish(CoordRecord.at(3, seq[0], seq[0] * 0.1, 7.0))
            seq[0] += 1
            return b.recv(timeout=0.05) is not None

        assert poll_until(heard)
        assert b.stats().received >= 1 and b.stats().rejected_total == 0


_WAKES = r"""
import json, os, socket, sys, time, zenoh
from comms.zenoh_transport import ZenohMode, make_config
with socket.socket() as s:
    s.bind(("127.0.0.1", 0)); port = s.getsockname()[1]
ep = f"tcp/127.0.0.1:{port}"
shm = sys.argv[1]
cfgs = [make_config(ZenohMode.ROUTER, [ep]), make_config(ZenohMode.CLIENT, [], [ep])]
if shm != "default":
    for c in cfgs:
        c.insert_json5("transport/shared_memory/enabled", shm)
router = zenoh.open(cfgs[0])
client = zenoh.open(cfgs[1])
time.sleep(1.0)
def wakes():
    n = 0
    for tid in os.listdir("/proc/self/task"):
        with open(f"/proc/self/task/{tid}/comm") as f:
            if not f.read().startswith("net-"):
                continue
        with open(f"/proc/self/task/{tid}/status") as f:
            n += int(f.read().split("voluntary_ctxt_switches:")[1].split()[0])
    return n
a = wakes(); time.sleep(3.0); b = wakes()
print(json.dumps({"per_s": (b - a) / 3.0}))
client.close(); router.close()
"""


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs Linux /proc")
def test_idle_session_threads_sleep_shared_memory_off():
    """An idle router and client (this module's config) leave zenoh's ``net`` threads
    asleep: shared memory is off, whose watchdogs woke them ~20 times a second."""
    def per_s(shm: str) -> float:
        out = subprocess.run([sys.executable, "-c", _WAKES, shm], cwd=ROOT, text=True,
                             capture_output=True, timeout=60,
                             env=dict(os.environ, PYTHONPATH=str(ROOT)))
        assert out.returncode == 0, out.stderr
        return json.loads(out.stdout.splitlines()[-1])["per_s"]

    assert per_s("default") < 3.0          # make_config's own setting
    assert per_s("true") > 10.0            # the measurement sees the watchdogs when on
