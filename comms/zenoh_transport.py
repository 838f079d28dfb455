"""Coordination records over zenoh: one session per process, explicit endpoints.

Each vehicle process opens one :class:`CoordTransport`. It publishes its own
coordination record on ``fleet/<fleet>/<vehicle-id>/coord`` and subscribes to the
records of the others; a centralized formation reference point, when a coordinator
runs one, goes on ``fleet/<fleet>/frp``. Payloads are the 16-byte records of
:mod:`comms.coordination`; anything else is dropped and counted, never handed on.

Session configuration (built with ``zenoh.Config()`` and ``insert_json5``; no zenoh
default is relied upon for what matters here):

- ``mode``: ``"peer"`` (default), ``"client"`` or ``"router"`` (:class:`ZenohMode`);
- ``scouting/multicast/enabled: false``: peers find each other only through the
  endpoints handed in, never by multicast on the LAN;
- ``scouting/gossip/enabled``: on by default (``gossip=True``). Gossip travels over
  the unicast sessions already open (no multicast): a peer that connected to one
  member of the fleet learns the others' listen endpoints and connects to them.
  Turn it off for a topology that is exactly the endpoints given;
- ``scouting/delay``: how long ``open`` waits for the connect endpoints (default 100 ms);
- ``listen/endpoints``, ``connect/endpoints``: as given, e.g. ``tcp/127.0.0.1:7501``;
- ``connect/timeout_ms: -1``, ``connect/exit_on_failure: false`` and ``connect/retry``
  (0.1 s doubling to 2 s): a connect endpoint that is not listening yet (processes start
  in any order) is retried in the background instead of failing ``open``;
- ``transport/link/tx/lease`` (default here 30 s, zenoh's 10 s) and
  ``transport/link/tx/keep_alive`` (3 per lease, zenoh's 4): an idle link sends a
  keep-alive every lease / keep_alive, 10 s here instead of zenoh's 2.5 s. With gossip a
  fleet is a full mesh, so every vehicle keeps N links of which all but its graph
  neighbours' are idle: at zenoh's defaults their keep-alives were half of the zenoh
  threads' CPU (0.47 -> 0.23 % of a core per vehicle at 24 vehicles with a 40 s lease,
  ``bench/bench_vehicle_cpu.py``), and it grows with N. Nothing here relies on zenoh's
  lease to notice a vanished peer: a killed process's TCP links close at once, records
  age out in :class:`comms.coordination.NeighbourTable` (``silence_s``), and the ground
  station watches MAVLink heartbeats; a stalled peer's links are dropped after 30 s
  instead of 10 s.
- ``transport/shared_memory/enabled: false``: zenoh's shared-memory transport moves
  large payloads between processes of one host without copying them; a record is 16
  bytes, and across hosts it cannot apply. When it is on (zenoh 1.x's default in the
  Python wheel) its watchdog tasks wake the session's ``net`` thread 20 times a second
  even on an idle session (a client, measured with ``/proc/<pid>/task/*/status``):
  19.4-19.8 wake-ups a second with it, none without.

In one host (the launcher's case) each vehicle listens on its own loopback port and
connects to the ports of the vehicles started before it (or to one of them, with
gossip). Across hosts, run a zenoh router (``zenohd -l tcp/0.0.0.0:7447``, or
``python -m comms.zenoh_transport router --listen tcp/0.0.0.0:7447``) and open every
transport with ``mode=ZenohMode.CLIENT, connect=["tcp/ROUTER-HOST:7447"]`` and no
listen endpoint: the same code, the same keys, records routed by the router. Nothing
here assumes one host.

Receiving: the subscriptions are ``fleet/*/*/coord`` and ``fleet/*/frp`` (other fleets
too, as an acoustic modem hears every fleet in range) or only this fleet's keys with
``hear_other_fleets=False``, or only some vehicles' (``senders``: a vehicle's graph
neighbours). Own publications are not looped back
(``allowed_origin=REMOTE``). Every sample is classified (:class:`Reject`): a payload
that does not decode (:class:`comms.coordination.RecordError`) is ``MALFORMED``, another
fleet's key ``FOREIGN_FLEET``, a key whose vehicle segment is not an id ``BAD_KEY``, a
record whose sender differs from its key's vehicle id ``SENDER_MISMATCH``, a record
carrying this vehicle's own id ``OWN_ID``. Valid records are handed to ``on_record``
(called on a zenoh thread; keep it short) or, without a callback, queued for
:meth:`CoordTransport.recv` / :meth:`CoordTransport.drain`. Ordering and staleness are
the consumer's job (:class:`comms.coordination.NeighbourTable`); the acoustic channel
model (:class:`comms.channel.AcousticChannel`) goes between the two when the link is
simulated (``Received.payload`` is the raw record for it).

``python -m comms.zenoh_transport peer|router ...`` runs a transport as a process: a
peer publishes a ramp and prints what it receives as JSON lines (used by the
integration tests and the benchmark); see :func:`main`.
"""
from __future__ import annotations

import argparse
import enum
import json
import logging
import math
import os
import queue
import re
import secrets
import struct
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping, Sequence

import zenoh

from comms.coordination import (
    SENDER_MAX,
    SENDER_MIN,
    CoordRecord,
    RecordError,
    decode,
    encode,
    next_seq,
)

__all__ = [
    "ZenohMode",
    "RecordKind",
    "Reject",
    "Received",
    "TransportStats",
    "CoordTransport",
    "ZenohAuth",
    "FleetCredentials",
    "fleet_acl",
    "write_fleet_credentials",
    "agent_user",
    "agent_keys",
    "make_config",
    "coord_key",
    "frp_key",
    "main",
]

_log = logging.getLogger(__name__)

#: Link lease (ms) and keep-alives per lease of :func:`make_config` (module docstring).
LEASE_MS = 30000
KEEP_ALIVE = 3
_FLEET_RE = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")


class ZenohMode(enum.Enum):
    """zenoh session mode."""

    PEER = "peer"
    CLIENT = "client"
    ROUTER = "router"


class RecordKind(enum.Enum):
    """Which key a valid record came on."""

    COORD = "coord"
    FRP = "frp"


class Reject(enum.Enum):
    """Why a received sample was dropped."""

    MALFORMED = "malformed"
    FOREIGN_FLEET = "foreign_fleet"
    BAD_KEY = "bad_key"
    SENDER_MISMATCH = "sender_mismatch"
    OWN_ID = "own_id"


@dataclass(frozen=True, slots=True)
class Received:
    """A valid record as it came off zenoh.

    Attributes
    ----------
    kind : RecordKind
        COORD (a vehicle's record) or FRP (the formation reference point).
    record : CoordRecord
        The decoded record.
    key : str
        The key expression it came on.
    payload : bytes
        The raw 16 bytes (to pass through a channel model).
    t_wall : float
        ``time.monotonic()`` at reception, s.
    truth_xy : (float, float) or None
        The sender's true position when it sent (x north, y east, m) if the sender is a
        simulated vehicle that attached it (:meth:`CoordTransport.publish`
        ``truth_xy``): simulation plumbing for the receiver's channel model (range),
        not part of the record nor of its byte budget. None otherwise.
    """

    kind: RecordKind
    record: CoordRecord
    key: str
    payload: bytes
    t_wall: float
    truth_xy: tuple[float, float] | None = None


#: The truth attachment: the sender's true (x, y) at send time, two float64 LE.
_TRUTH = struct.Struct("<2d")


@dataclass(frozen=True, slots=True)
class TransportStats:
    """Counters of one transport (a snapshot).

    ``received`` counts valid records (handed on), ``rejected`` the dropped samples by
    cause, ``overflow`` valid records pushed out of a full receive queue (oldest first),
    ``bad_truth`` records whose truth attachment was not two finite float64 (handed on
    with ``truth_xy = None``).
    """

    published: int
    published_bytes: int
    received: int
    received_bytes: int
    rejected: Mapping[Reject, int]
    rejected_bytes: int
    overflow: int
    callback_errors: int
    bad_truth: int = 0

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def to_json(self) -> dict:
        return {
            "published": self.published, "published_bytes": self.published_bytes,
            "received": self.received, "received_bytes": self.received_bytes,
            "rejected": {r.value: n for r, n in self.rejected.items()},
            "rejected_bytes": self.rejected_bytes, "overflow": self.overflow,
            "callback_errors": self.callback_errors, "bad_truth": self.bad_truth,
        }


def _check_fleet(fleet: str) -> str:
    if not isinstance(fleet, str) or not _FLEET_RE.match(fleet):
        raise ValueError(f"fleet = {fleet!r}: expected 1..64 characters of A-Z a-z 0-9 _ - "
                         "(a single key-expression chunk)")
    return fleet


def _check_id(name: str, vid: object) -> int:
    if isinstance(vid, bool) or not isinstance(vid, int) or not SENDER_MIN <= vid <= SENDER_MAX:
        raise ValueError(f"{name} = {vid!r}: expected a MAVLink system id in {SENDER_MIN}..{SENDER_MAX}")
    return vid


def coord_key(fleet: str, vehicle_id: int) -> str:
    """``fleet/<fleet>/<vehicle-id>/coord``."""
    return f"fleet/{_check_fleet(fleet)}/{_check_id('vehicle_id', vehicle_id)}/coord"


def frp_key(fleet: str) -> str:
    """``fleet/<fleet>/frp``."""
    return f"fleet/{_check_fleet(fleet)}/frp"


def _check_endpoints(name: str, eps: Iterable[str]) -> list[str]:
    if isinstance(eps, str):
        raise ValueError(f"{name} = {eps!r}: expected a list of endpoints, not one string")
    out = list(eps)
    for e in out:
        if not isinstance(e, str) or "/" not in e:
            raise ValueError(f"{name}: {e!r}: expected an endpoint like 'tcp/127.0.0.1:7447'")
    return out


# --------------------------------------------------------------------------------------
# Members only: user/password authentication and access control
# --------------------------------------------------------------------------------------
_USER_RE = re.compile(r"^[A-Za-z0-9_\-]{1,80}$")


@dataclass(frozen=True)
class ZenohAuth:
    """One member's zenoh credentials (zenoh's ``transport/auth/usrpwd``).

    Stored in a file of its own (``user:password``, one line, mode 0600), handed to the
    vehicle process by path (``auv-sitl --zenoh-credentials FILE``), never on a command
    line where ``ps`` would show it.
    """

    user: str
    password: str

    def __post_init__(self) -> None:
        if not _USER_RE.match(self.user):
            raise ValueError(f"zenoh user {self.user!r}: expected 1..80 of A-Z a-z 0-9 _ -")
        if not _USER_RE.match(self.password):
            raise ValueError("zenoh password: expected 1..80 of A-Z a-z 0-9 _ -")

    @classmethod
    def read(cls, path: str) -> "ZenohAuth":
        """The credentials in ``path`` (ValueError naming the file and what is wrong)."""
        try:
            with open(path, encoding="ascii") as fh:
                text = fh.read().strip()
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"zenoh credentials {path}: cannot be read: {exc}") from None
        user, sep, password = text.partition(":")
        if not sep or "\n" in text:
            raise ValueError(f"zenoh credentials {path}: expected one line USER:PASSWORD")
        try:
            return cls(user, password)
        except ValueError as exc:
            raise ValueError(f"zenoh credentials {path}: {exc}") from None

    def write(self, path: str) -> None:
        """Write ``user:password`` to ``path``, readable by its owner only."""
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w", encoding="ascii") as fh:
            fh.write(f"{self.user}:{self.password}\n")


def vehicle_user(fleet: str, vid: int) -> str:
    """The zenoh user name of vehicle ``vid`` of ``fleet``."""
    return f"{_check_fleet(fleet)}-v{_check_id('vehicle_id', vid)}"


def agent_user(name: str) -> str:
    """The zenoh user name of the launch agent ``name`` (``fleet agent``, docs/multihost.md)."""
    if not isinstance(name, str) or not _FLEET_RE.match(name):
        raise ValueError(f"agent name {name!r}: expected 1..64 of A-Z a-z 0-9 _ -")
    return f"agent-{name}"


def agent_keys(fleet: str, name: str) -> tuple[str, str]:
    """The launch agent ``name``'s request and reply keys: ``fleet/<fleet>/agent/<name>/req``
    (the supervisor's launch, heartbeat and stop requests) and ``.../rep`` (its answers)."""
    agent_user(name)
    base = f"fleet/{_check_fleet(fleet)}/agent/{name}"
    return base + "/req", base + "/rep"


def fleet_acl(fleet: str, ids: Iterable[int], agents: Iterable[str] = ()) -> dict:
    """zenoh's ``access_control`` for a fleet whose router is the coordinator (the
    supervisor's session): default deny; each vehicle may publish only its own key
    ``fleet/<fleet>/<id>/coord`` and subscribe to the fleet's records and FRP. The FRP
    and the supervisor's subscriptions are the router's own (local, not filtered), so
    nobody else can publish the FRP. A session without the fleet's credentials cannot
    even open a link to the router (``transport/auth/usrpwd``)."""
    f = _check_fleet(fleet)
    ids = sorted({_check_id("ids", v) for v in ids})
    both = ["ingress", "egress"]
    rules = [
        # declaring interest in the fleet's records and its FRP (router ingress), and
        # being sent them (router egress)
        {"id": "subscribe", "messages": ["declare_subscriber"], "flows": both,
         "permission": "allow", "key_exprs": [f"fleet/{f}/*/coord", f"fleet/{f}/frp"]},
        {"id": "deliver", "messages": ["put"], "flows": ["egress"], "permission": "allow",
         "key_exprs": [f"fleet/{f}/*/coord", f"fleet/{f}/frp"]},
    ]
    subjects = []
    policies = []
    for vid in ids:
        rules.append({"id": f"own-{vid}", "messages": ["put"], "flows": ["ingress"],
                      "permission": "allow", "key_exprs": [coord_key(f, vid)]})
        subjects.append({"id": f"v{vid}", "usernames": [vehicle_user(f, vid)]})
        policies.append({"rules": ["subscribe", "deliver", f"own-{vid}"],
                         "subjects": [f"v{vid}"]})
    for name in sorted(set(agents)):
        # a launch agent: hears its own requests, answers on its own reply key, nothing else
        req, rep = agent_keys(f, name)
        rules += [
            {"id": f"agent-sub-{name}", "messages": ["declare_subscriber"], "flows": both,
             "permission": "allow", "key_exprs": [req, rep]},
            {"id": f"agent-req-{name}", "messages": ["put"], "flows": ["egress"],
             "permission": "allow", "key_exprs": [req]},
            {"id": f"agent-rep-{name}", "messages": ["put"], "flows": ["ingress"],
             "permission": "allow", "key_exprs": [rep]}]
        subjects.append({"id": f"agent-{name}", "usernames": [agent_user(name)]})
        policies.append({"rules": [f"agent-sub-{name}", f"agent-req-{name}",
                                   f"agent-rep-{name}"], "subjects": [f"agent-{name}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


@dataclass(frozen=True)
class FleetCredentials:
    """What :func:`write_fleet_credentials` made: the router's password dictionary, one
    credentials file per vehicle, and the ACL."""

    directory: str
    dictionary: str
    vehicle_files: Mapping[int, str]
    acl: dict


def write_fleet_credentials(directory: str, fleet: str, ids: Iterable[int],
                            agents: Mapping[str, ZenohAuth] | None = None) -> FleetCredentials:
    """Fresh random credentials for every vehicle of ``fleet`` (``secrets``, 32 bytes
    each), written under ``directory`` (created 0700): ``zenoh-users.txt`` (the router's
    ``user:password`` dictionary, 0600) and ``zenoh-v<ID>.cred`` per vehicle (0600).
    ``agents``: the launch agents' own credentials (``{name: ZenohAuth}``, made by
    ``fleet agent --make-credentials``), added to the dictionary and the ACL."""
    ids = sorted({_check_id("ids", v) for v in ids})
    os.makedirs(directory, mode=0o700, exist_ok=True)
    os.chmod(directory, 0o700)
    lines = []
    files = {}
    for vid in ids:
        auth = ZenohAuth(vehicle_user(fleet, vid), secrets.token_urlsafe(32))
        path = os.path.join(directory, f"zenoh-v{vid}.cred")
        auth.write(path)
        files[vid] = path
        lines.append(f"{auth.user}:{auth.password}")
    for name, auth in sorted((agents or {}).items()):
        if auth.user != agent_user(name):
            raise ValueError(f"agent {name}: its credentials are for user {auth.user!r}, "
                             f"expected {agent_user(name)!r}")
        lines.append(f"{auth.user}:{auth.password}")
    dictionary = os.path.join(directory, "zenoh-users.txt")
    fd = os.open(dictionary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write("\n".join(lines) + "\n")
    return FleetCredentials(directory, dictionary, files, fleet_acl(fleet, ids, agents or ()))


def make_config(mode: ZenohMode = ZenohMode.PEER, listen: Sequence[str] = (),
                connect: Sequence[str] = (), *, gossip: bool = True,
                scouting_delay_ms: int = 100, lease_ms: int = LEASE_MS,
                keep_alive: int = KEEP_ALIVE, auth: ZenohAuth | None = None,
                auth_dictionary: str | None = None, acl: dict | None = None
                ) -> zenoh.Config:
    """The zenoh configuration described in the module docstring.

    Parameters
    ----------
    mode : ZenohMode
        Session mode.
    listen, connect : sequence of str
        zenoh endpoints, e.g. ``["tcp/127.0.0.1:7501"]``.
    gossip : bool
        Unicast gossip scouting (peers learn each other over open sessions).
    scouting_delay_ms : int
        How long ``zenoh.open`` waits for connections, ms (>= 0).
    lease_ms, keep_alive : int
        Link lease, ms (>= 1000), and keep-alives per lease on an idle link (>= 2).
    auth : ZenohAuth, optional
        This session's user and password (``transport/auth/usrpwd``).
    auth_dictionary : str, optional
        A router's (or listening peer's) ``user:password`` file: only sessions with one
        of its entries get a link.
    acl : dict, optional
        ``access_control`` (:func:`fleet_acl`).
    """
    if not isinstance(mode, ZenohMode):
        raise ValueError(f"mode = {mode!r}: expected a ZenohMode")
    listen = _check_endpoints("listen", listen)
    connect = _check_endpoints("connect", connect)
    if isinstance(scouting_delay_ms, bool) or not isinstance(scouting_delay_ms, int) or scouting_delay_ms < 0:
        raise ValueError(f"scouting_delay_ms = {scouting_delay_ms!r}: expected an integer >= 0")
    if isinstance(lease_ms, bool) or not isinstance(lease_ms, int) or lease_ms < 1000:
        raise ValueError(f"lease_ms = {lease_ms!r}: expected an integer >= 1000")
    if isinstance(keep_alive, bool) or not isinstance(keep_alive, int) or keep_alive < 2:
        raise ValueError(f"keep_alive = {keep_alive!r}: expected an integer >= 2")
    if mode is ZenohMode.CLIENT and not connect:
        raise ValueError("mode CLIENT needs a connect endpoint (the router), e.g. ['tcp/HOST:7447']")
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode.value))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled", json.dumps(bool(gossip)))
    c.insert_json5("scouting/delay", json.dumps(scouting_delay_ms))
    c.insert_json5("listen/endpoints", json.dumps(listen))
    c.insert_json5("connect/endpoints", json.dumps(connect))
    c.insert_json5("connect/timeout_ms", "-1")
    c.insert_json5("connect/exit_on_failure", "false")
    c.insert_json5("connect/retry", json.dumps(
        {"period_init_ms": 100, "period_max_ms": 2000, "period_increase_factor": 2}))
    c.insert_json5("transport/link/tx/lease", json.dumps(lease_ms))
    c.insert_json5("transport/link/tx/keep_alive", json.dumps(keep_alive))
    c.insert_json5("transport/shared_memory/enabled", "false")
    if auth is not None:
        c.insert_json5("transport/auth/usrpwd/user", json.dumps(auth.user))
        c.insert_json5("transport/auth/usrpwd/password", json.dumps(auth.password))
    if auth_dictionary is not None:
        c.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(auth_dictionary))
    if acl is not None:
        c.insert_json5("access_control", json.dumps(acl))
    return c


class CoordTransport:
    """One vehicle's zenoh session: publish own records, receive the others' (validated).

    Parameters
    ----------
    fleet : str
        Fleet name (one key chunk: letters, digits, ``_``, ``-``).
    vehicle_id : int
        This vehicle's MAVLink system id (1..250); it publishes on
        ``fleet/<fleet>/<vehicle_id>/coord``. A coordinator that only publishes the FRP
        uses its own (ground-station side) id.
    listen, connect : sequence of str
        zenoh endpoints (see the module docstring).
    mode : ZenohMode
        PEER (default) or CLIENT (through a router); ROUTER makes this session a router.
    on_record : callable(Received) -> None, optional
        Called on a zenoh thread for each valid record. Without it, records are queued
        for :meth:`recv` / :meth:`drain`.
    queue_size : int
        Receive queue bound; when full the oldest record is dropped (counted as
        overflow).
    hear_other_fleets : bool
        Subscribe to every fleet's keys (and count the others' as FOREIGN_FLEET), as a
        shared acoustic medium would; False subscribes to this fleet's keys only.
    senders : iterable of int, optional
        Subscribe to the records of these vehicles of this fleet only (one subscription
        each, ``fleet/<fleet>/<id>/coord``; plus the FRP), e.g. a vehicle's neighbours in
        the communication graph. zenoh then routes nobody else's records to this session,
        which keeps a large fleet's traffic at N x degree instead of N x N. None (default):
        every vehicle's, as ``hear_other_fleets`` says.
    gossip, scouting_delay_ms, auth, auth_dictionary, acl
        See :func:`make_config` (members only: :func:`write_fleet_credentials`).

    The session opens in the constructor; use the object as a context manager (or call
    :meth:`close`) so that it closes on every exit path.
    """

    def __init__(self, fleet: str, vehicle_id: int, listen: Sequence[str] = (),
                 connect: Sequence[str] = (), *, mode: ZenohMode = ZenohMode.PEER,
                 on_record: Callable[[Received], None] | None = None,
                 queue_size: int = 1024, hear_other_fleets: bool = True,
                 gossip: bool = True, scouting_delay_ms: int = 100,
                 senders: Iterable[int] | None = None, auth: ZenohAuth | None = None,
                 auth_dictionary: str | None = None, acl: dict | None = None) -> None:
        self.fleet = _check_fleet(fleet)
        self.vehicle_id = _check_id("vehicle_id", vehicle_id)
        if senders is not None:
            senders = sorted({_check_id("senders", j) for j in senders})
        if isinstance(queue_size, bool) or not isinstance(queue_size, int) or queue_size < 1:
            raise ValueError(f"queue_size = {queue_size!r}: expected an integer >= 1")
        if on_record is not None and not callable(on_record):
            raise ValueError(f"on_record = {on_record!r}: expected a callable or None")
        self.key = coord_key(fleet, vehicle_id)
        self.frp_key = frp_key(fleet)
        self._on_record = on_record
        self._queue: queue.Queue[Received] = queue.Queue(maxsize=queue_size)
        self._lock = threading.Lock()
        self._published = self._published_bytes = 0
        self._received = self._received_bytes = 0
        self._rejected = {r: 0 for r in Reject}
        self._rejected_bytes = 0
        self._overflow = 0
        self._callback_errors = 0
        self._bad_truth = 0
        self._closed = False
        self._frp_pub = None
        config = make_config(mode, listen, connect, gossip=gossip,
                             scouting_delay_ms=scouting_delay_ms, auth=auth,
                             auth_dictionary=auth_dictionary, acl=acl)
        self._session = zenoh.open(config)
        try:
            self._pub = self._session.declare_publisher(
                self.key, congestion_control=zenoh.CongestionControl.DROP, express=True)
            scope = "*" if hear_other_fleets and senders is None else self.fleet
            keys = ([f"fleet/{scope}/*/coord"] if senders is None else
                    [coord_key(self.fleet, j) for j in senders if j != self.vehicle_id])
            self._subs = [
                self._session.declare_subscriber(k, self._on_sample,
                                                 allowed_origin=zenoh.Locality.REMOTE)
                for k in keys + [f"fleet/{scope}/frp"]]
        except BaseException:
            self._session.close()
            raise

    # ------------------------------------------------------------------ lifecycle

    def __enter__(self) -> "CoordTransport":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Close the session (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            for s in self._subs:
                s.undeclare()
            self._pub.undeclare()
            if self._frp_pub is not None:
                self._frp_pub.undeclare()
        finally:
            self._session.close()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def session(self) -> zenoh.Session:
        """The zenoh session (for the supervisor's agent requests, :mod:`fleet.agent`)."""
        return self._session

    # ------------------------------------------------------------------ sending

    def publish(self, rec: CoordRecord, *,
                truth_xy: tuple[float, float] | None = None) -> int:
        """Publish this vehicle's record on its coord key; return the payload size (16).

        ``truth_xy``: a simulated vehicle's true position at send time (m), attached to
        the sample (zenoh attachment, 16 bytes) for the receivers' channel model, which
        needs the true sender-receiver distance for its range limit, as the in-process
        runner supplies it. It is simulation truth, never read by a control law, and not
        counted in the record's bytes.

        Raises
        ------
        ValueError
            If ``rec.sender`` is not this transport's vehicle id, or ``truth_xy`` is not
            two finite numbers.
        RecordError
            If the record cannot be encoded.
        """
        if rec.sender != self.vehicle_id:
            raise ValueError(f"record sender {rec.sender} is not this transport's vehicle id "
                             f"{self.vehicle_id}")
        data = encode(rec)
        if truth_xy is None:
            self._pub.put(data)
        else:
            x, y = (float(v) for v in truth_xy)
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(f"truth_xy = {truth_xy!r}: expected two finite numbers (m)")
            self._pub.put(data, attachment=_TRUTH.pack(x, y))
        with self._lock:
            self._published += 1
            self._published_bytes += len(data)
        return len(data)

    def publish_frp(self, rec: CoordRecord) -> int:
        """Publish a formation-reference record on ``fleet/<fleet>/frp`` (sender = this id)."""
        if rec.sender != self.vehicle_id:
            raise ValueError(f"record sender {rec.sender} is not this transport's vehicle id "
                             f"{self.vehicle_id}")
        data = encode(rec)
        if self._frp_pub is None:
            self._frp_pub = self._session.declare_publisher(
                self.frp_key, congestion_control=zenoh.CongestionControl.DROP, express=True)
        self._frp_pub.put(data)
        with self._lock:
            self._published += 1
            self._published_bytes += len(data)
        return len(data)

    # ------------------------------------------------------------------ receiving

    def _reject(self, why: Reject, n: int) -> None:
        with self._lock:
            self._rejected[why] += 1
            self._rejected_bytes += n

    def _on_sample(self, sample: zenoh.Sample) -> None:
        try:
            data = sample.payload.to_bytes()
        except Exception:  # noqa: BLE001 - a payload we cannot even read is malformed
            self._reject(Reject.MALFORMED, 0)
            return
        n = len(data)
        key = str(sample.key_expr)
        parts = key.split("/")
        if len(parts) == 4 and parts[0] == "fleet" and parts[3] == "coord":
            kind = RecordKind.COORD
        elif len(parts) == 3 and parts[0] == "fleet" and parts[2] == "frp":
            kind = RecordKind.FRP
        else:
            self._reject(Reject.BAD_KEY, n)
            return
        if parts[1] != self.fleet:
            self._reject(Reject.FOREIGN_FLEET, n)
            return
        key_id = None
        if kind is RecordKind.COORD:
            s = parts[2]
            if not (s.isdigit() and s == str(int(s)) and SENDER_MIN <= int(s) <= SENDER_MAX):
                self._reject(Reject.BAD_KEY, n)
                return
            key_id = int(s)
        try:
            rec = decode(data)
        except RecordError:
            self._reject(Reject.MALFORMED, n)
            return
        if key_id is not None and rec.sender != key_id:
            self._reject(Reject.SENDER_MISMATCH, n)
            return
        if kind is RecordKind.COORD and rec.sender == self.vehicle_id:
            self._reject(Reject.OWN_ID, n)
            return
        truth = None
        att = sample.attachment
        if att is not None and kind is RecordKind.COORD:
            raw = att.to_bytes()
            if len(raw) == _TRUTH.size:
                x, y = _TRUTH.unpack(raw)
                if math.isfinite(x) and math.isfinite(y):
                    truth = (x, y)
            if truth is None:
                with self._lock:
                    self._bad_truth += 1
        item = Received(kind, rec, key, data, time.monotonic(), truth)
        with self._lock:
            self._received += 1
            self._received_bytes += n
        if self._on_record is not None:
            try:
                self._on_record(item)
            except Exception:  # noqa: BLE001 - never let a consumer bug kill the zenoh thread
                with self._lock:
                    self._callback_errors += 1
                _log.exception("on_record callback failed for %s", key)
            return
        while True:
            try:
                self._queue.put_nowait(item)
                return
            except queue.Full:
                try:
                    self._queue.get_nowait()
                    with self._lock:
                        self._overflow += 1
                except queue.Empty:
                    pass

    def recv(self, timeout: float | None = None) -> Received | None:
        """Next queued record, waiting up to ``timeout`` s (None: forever); None on timeout."""
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def drain(self) -> list[Received]:
        """All queued records, without waiting."""
        out = []
        while True:
            try:
                out.append(self._queue.get_nowait())
            except queue.Empty:
                return out

    def stats(self) -> TransportStats:
        """Counters so far."""
        with self._lock:
            return TransportStats(self._published, self._published_bytes, self._received,
                                  self._received_bytes, dict(self._rejected),
                                  self._rejected_bytes, self._overflow, self._callback_errors,
                                  self._bad_truth)

    # ------------------------------------------------------------------ network state

    def zid(self) -> str:
        """This session's zenoh id."""
        return str(self._session.zid())

    def peers(self) -> list[str]:
        """zenoh ids of the peers and routers this session is connected to."""
        info = self._session.info
        return sorted(str(z) for z in list(info.peers_zid()) + list(info.routers_zid()))

    def has_subscribers(self) -> bool:
        """Whether some remote subscriber matches this vehicle's coord key."""
        return bool(self._pub.matching_status.matching)

    def wait_for_peers(self, n: int, timeout: float) -> bool:
        """Wait until at least ``n`` peers/routers are connected or ``timeout`` s pass."""
        return _wait_until(lambda: len(self.peers()) >= n, timeout)

    def wait_for_subscribers(self, timeout: float) -> bool:
        """Wait until a remote subscriber matches the coord key or ``timeout`` s pass."""
        return _wait_until(self.has_subscribers, timeout)


def _wait_until(cond: Callable[[], bool], timeout: float, poll_s: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout
    ev = threading.Event()  # never set: its wait() is an interruptible pause
    while True:
        if cond():
            return True
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        ev.wait(min(poll_s, left))


# ---------------------------------------------------------------------- process entry


class _Out:
    """JSON lines on stdout, one writer at a time."""

    def __init__(self, stream) -> None:
        self._s = stream
        self._lock = threading.Lock()

    def __call__(self, **obj) -> None:
        line = json.dumps(obj, separators=(",", ":"))
        with self._lock:
            self._s.write(line + "\n")
            self._s.flush()


def _stdin_lines(q: "queue.Queue[str | None]") -> None:
    for line in sys.stdin:
        q.put(line.strip())
    q.put(None)


def _run_peer(args: argparse.Namespace, out: _Out) -> int:
    cmds: queue.Queue[str | None] = queue.Queue()
    threading.Thread(target=_stdin_lines, args=(cmds,), daemon=True).start()

    def on_record(item: Received) -> None:
        if args.print_rx:
            r = item.record
            out(event="rx", kind=item.kind.value, key=item.key, sender=r.sender, seq=r.seq,
                t_ms=r.t_ms, value=r.value, aux=r.aux, bytes=len(item.payload),
                t_wall=item.t_wall)

    with CoordTransport(args.fleet, args.id, args.listen, args.connect,
                        mode=ZenohMode(args.mode), on_record=on_record,
                        gossip=not args.no_gossip) as tr:
        out(event="ready", id=args.id, zid=tr.zid())
        t0 = time.monotonic()
        seq = 0
        next_t = t0
        deadline = t0 + args.duration
        while True:
            now = time.monotonic()
            if now >= deadline:
                break
            if args.period > 0 and now >= next_t:
                t = now - t0
                tr.publish(CoordRecord.at(args.id, seq, t, args.value0 + args.rate * t, args.rate))
                seq = next_seq(seq)
                next_t += args.period
                if next_t < now:
                    next_t = now + args.period
            wait = min(deadline, next_t if args.period > 0 else deadline) - time.monotonic()
            try:
                cmd = cmds.get(timeout=max(wait, 0.0))
            except queue.Empty:
                continue
            if cmd is None or cmd == "quit":
                break
            if cmd == "stats":
                out(event="stats", id=args.id, peers=len(tr.peers()), **tr.stats().to_json())
            elif cmd.startswith("echo "):
                out(event="echo", text=cmd[5:])
        out(event="final", id=args.id, peers=len(tr.peers()), **tr.stats().to_json())
    return 0


def _run_router(args: argparse.Namespace, out: _Out) -> int:
    cfg = make_config(ZenohMode.ROUTER, args.listen, args.connect, gossip=not args.no_gossip)
    with zenoh.open(cfg) as session:
        out(event="ready", zid=str(session.zid()))
        cmds: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=_stdin_lines, args=(cmds,), daemon=True).start()
        deadline = time.monotonic() + args.duration
        while True:
            try:
                cmd = cmds.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                break
            if cmd is None or cmd == "quit":
                break
        out(event="final")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run a transport as a process.

    ``peer``: open a :class:`CoordTransport`, print ``{"event":"ready",...}``, publish
    ``value0 + rate * t`` (t = seconds since start) every ``--period`` s, print each
    received record as ``{"event":"rx",...}`` with ``--print-rx``; the stdin line
    ``stats`` prints the counters, ``quit`` (or end of stdin, or ``--duration``) prints
    ``{"event":"final",...}`` and exits 0.

    ``router``: a zenoh router on ``--listen`` until stdin ends (for clients on other
    hosts; ``zenohd`` does the same job).
    """
    p = argparse.ArgumentParser(prog="python -m comms.zenoh_transport",
                                description="coordination records over zenoh")
    sub = p.add_subparsers(dest="role", required=True)
    for name in ("peer", "router"):
        s = sub.add_parser(name)
        s.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
        s.add_argument("--connect", action="append", default=[], metavar="ENDPOINT")
        s.add_argument("--no-gossip", action="store_true")
        s.add_argument("--duration", type=float, default=600.0, help="exit after this many s")
    s = sub.choices["peer"]
    s.add_argument("--fleet", required=True)
    s.add_argument("--id", type=int, required=True)
    s.add_argument("--mode", choices=[m.value for m in ZenohMode], default="peer")
    s.add_argument("--period", type=float, default=0.05, help="publish period in s (0: never)")
    s.add_argument("--value0", type=float, default=0.0)
    s.add_argument("--rate", type=float, default=1.0)
    s.add_argument("--print-rx", action="store_true")
    args = p.parse_args(argv)
    out = _Out(sys.stdout)
    try:
        return _run_peer(args, out) if args.role == "peer" else _run_router(args, out)
    except (ValueError, zenoh.ZError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
