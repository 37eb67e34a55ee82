"""Zenoh adapter: range-limited neighbour traffic for one robot (or a monitor).

Keys are the protocol's (swarmctl.protocol.keys): a robot publishes under its grid cell, subscribes
to the cells its Rcom disc touches (re-declared as it moves) and holds a liveliness token. Callbacks
never block: samples go into zenoh's RingChannel (newest kept) and the robot's loop drains them as
events. The session is closed explicitly (an open session can hang the process at exit).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from swarmctl.credentials import Login
from swarmctl.protocol import keys
from swarmctl.protocol.sensor import BadSensorPayload, decode_readings
from swarmctl.protocol.state import BadMessage, StateRecord, decode, encode

from .cells import cell_of, cells_touching_disc
from .events import Event, PeerBad, PeerJoined, PeerLeft, PeerState, SensorBad, SensorReading

RING_CAPACITY = 256  # per subscription; at one message per neighbour per step this is many steps


@dataclass(frozen=True)
class TlsFiles:
    """PEM files for `tls/` endpoints: the swarm's CA (to check the router connected to), and, for a
    router, its own certificate and key (presented to whoever connects to it)."""

    ca: Path
    cert: Path | None = None
    key: Path | None = None


def session_config(
    mode: str, endpoints: list[str], listen: bool = False, login: Login | None = None, tls: TlsFiles | None = None,
    connect: list[str] | None = None,
) -> zenoh.Config:  # fmt: skip
    """A session's configuration: `endpoints` to connect to (or, with `listen`, to listen on, and
    then `connect` for other routers), user/password authentication, TLS files."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")  # explicit endpoints only
    conf.insert_json5("listen/endpoints" if listen else "connect/endpoints", json.dumps(endpoints))
    if listen and connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if login is not None:
        conf.insert_json5("transport/auth/usrpwd", json.dumps({"user": login.user, "password": login.password}))
    if tls is not None:
        t = {"root_ca_certificate": str(tls.ca)}
        if tls.cert is not None and tls.key is not None:
            # A router's own certificate, for its listener (clients and the routers that connect to it
            # check it against the swarm's CA, and the connecting router's ACL knows it by its common
            # name). Not mutual TLS: that would turn away robots, which have no certificate; a router
            # connecting to this one proves itself with its user and password instead.
            t |= {"listen_certificate": str(tls.cert), "listen_private_key": str(tls.key)}
        conf.insert_json5("transport/link/tls", json.dumps(t))
    return conf


@dataclass(frozen=True)
class RouterSecurity:
    """What a router enforces: who may connect (a Zenoh usrpwd dictionary file) and what each may do
    (an `access_control` section, swarmctl.protocol.access); `login` for meshing with other routers."""

    dictionary_file: Path
    acl: dict[str, Any]
    login: Login | None = None


def open_router(
    endpoint: str | list[str], connect: list[str] | None = None, security: RouterSecurity | None = None,
    tls: TlsFiles | None = None,
) -> zenoh.Session:  # fmt: skip
    """A router (the Python package is one: no daemon to install), listening on `endpoint`(s)."""
    listen = [endpoint] if isinstance(endpoint, str) else list(endpoint)
    conf = session_config("router", listen, listen=True, login=None if security is None else security.login,
                          tls=tls, connect=connect)  # fmt: skip
    if security is not None:
        usrpwd: dict[str, str] = {"dictionary_file": str(security.dictionary_file)}
        if security.login is not None:
            usrpwd |= {"user": security.login.user, "password": security.login.password}
        conf.insert_json5("transport/auth/usrpwd", json.dumps(usrpwd))
        conf.insert_json5("access_control", json.dumps(security.acl))
    return zenoh.open(conf)


@dataclass
class LinkCounters:
    received: int = 0
    published: int = 0
    resubscribed: int = 0
    joins: int = 0
    leaves: int = 0
    impersonations: int = 0  # state messages whose robot_id is not their key's (dropped, also a PeerBad)


class RouterUnreachable(RuntimeError):
    """The session could not be opened (no router listening at the endpoint yet)."""


@dataclass
class ZenohLink:
    swarm: str
    robot_id: int
    endpoint: str
    cell_m: float
    radius_m: float
    n_targets: int  # every state message must list this many frequencies
    sensor: bool = False  # also read this robot's sensor from keys.sensor_key (a companion-computer sensor)
    login: Login | None = None  # the robot's Zenoh user (robot-<id>) and password
    tls: TlsFiles | None = None  # for tls/ endpoints
    counters: LinkCounters = field(default_factory=LinkCounters)

    def __post_init__(self) -> None:
        try:
            self.session = zenoh.open(session_config("client", [self.endpoint], login=self.login, tls=self.tls))
        except zenoh.ZError as exc:
            raise RouterUnreachable(str(exc).split("  at ", 1)[0]) from None
        self._subs: dict[tuple[int, int], zenoh.Subscriber] = {}
        self._token = self.session.liveliness().declare_token(keys.alive_key(self.swarm, self.robot_id))
        self._alive = self.session.liveliness().declare_subscriber(
            keys.all_alive(self.swarm), zenoh.handlers.RingChannel(RING_CAPACITY), history=True
        )
        self._sensor = (
            self.session.declare_subscriber(
                keys.sensor_key(self.swarm, self.robot_id), zenoh.handlers.RingChannel(RING_CAPACITY)
            )  # fmt: skip
            if self.sensor
            else None
        )

    def router_connected(self) -> bool:
        """A wrong endpoint or password still opens a session, with nobody on it: check."""
        return any(True for _ in self.session.info.routers_zid())

    def follow(self, x_m: float, y_m: float) -> None:
        """Subscribe to exactly the cells the Rcom disc around (x, y) touches."""
        want = cells_touching_disc(x_m, y_m, self.radius_m, self.cell_m)
        if want == set(self._subs):
            return
        for c in set(self._subs) - want:
            self._subs.pop(c).undeclare()
        for c in want - set(self._subs):
            self._subs[c] = self.session.declare_subscriber(
                keys.cell_states(self.swarm, c), zenoh.handlers.RingChannel(RING_CAPACITY)
            )
        self.counters.resubscribed += 1

    def publish(self, x_m: float, y_m: float, record: StateRecord) -> None:
        self.session.put(keys.state_key(self.swarm, cell_of(x_m, y_m, self.cell_m), self.robot_id), encode(record))
        self.counters.published += 1

    def events(self) -> list[Event]:
        """Joins and leaves (liveliness), then every state message that arrived, as events: decoded and
        checked here, at the edge (a payload that does not fit schema v1 becomes a PeerBad)."""
        out: list[Event] = []
        while (s := self._alive.try_recv()) is not None:
            rid = keys.robot_id_in(str(s.key_expr))
            if rid is None:
                continue
            if s.kind == zenoh.SampleKind.PUT:
                self.counters.joins += 1
                out.append(PeerJoined(rid))
            else:
                self.counters.leaves += 1
                out.append(PeerLeft(rid))
        n = len(out)
        for sub in self._subs.values():
            while (s := sub.try_recv()) is not None:
                key = str(s.key_expr)
                try:
                    rec = decode(s.payload.to_bytes(), self.n_targets)
                except BadMessage as exc:
                    out.append(PeerBad(key, str(exc)))
                    continue
                if keys.robot_id_in(key) != rec.robot_id:  # a sender speaking for another robot
                    out.append(PeerBad(key, f"robot_id {rec.robot_id} under another robot's key"))
                    self.counters.impersonations += 1
                    continue
                out.append(PeerState(rec))
        self.counters.received += len(out) - n
        if self._sensor is not None:
            while (s := self._sensor.try_recv()) is not None:
                try:
                    out.append(SensorReading(decode_readings(s.payload.to_bytes(), self.n_targets)))
                except BadSensorPayload as exc:
                    out.append(SensorBad(f"zenoh {s.key_expr}", str(exc)))
        return out

    def close(self) -> None:
        for s in self._subs.values():
            s.undeclare()
        self._subs.clear()
        try:
            self._token.undeclare()
            self._alive.undeclare()
            if self._sensor is not None:
                self._sensor.undeclare()
        finally:
            self.session.close()


class _Inbox:
    """A subscription drained on demand: (key, payload) of every sample since the last drain."""

    def __init__(self, session: zenoh.Session, key_expr: str, capacity: int):
        self._sub = session.declare_subscriber(key_expr, zenoh.handlers.FifoChannel(capacity))

    def drain(self) -> list[tuple[str, bytes]]:
        out = []
        while (s := self._sub.try_recv()) is not None:
            out.append((str(s.key_expr), s.payload.to_bytes()))
        return out

    def close(self) -> None:
        self._sub.undeclare()


class Monitor(_Inbox):
    """Every state message of a swarm (a launcher's or a ground station's view): read only."""

    def __init__(self, swarm: str, session: zenoh.Session):
        self.swarm = swarm
        super().__init__(session, keys.all_states(swarm), 100_000)


class Relay(_Inbox):
    """Puts on one key and a subscription to a key expression, on an existing session (a launch's
    router): the referees of a swarm on several hosts exchange their ground truth this way."""

    def __init__(self, session: zenoh.Session, publish_key: str, subscribe: str):
        self.session, self.publish_key = session, publish_key
        super().__init__(session, subscribe, 10_000)

    def publish(self, payload: bytes) -> None:
        self.session.put(self.publish_key, payload)
