"""Zenoh adapter: range-limited neighbour traffic for one robot (or a monitor).

Keys are the protocol's (swarmctl.protocol.keys): a robot publishes under its grid cell, subscribes
to the cells its Rcom disc touches (re-declared as it moves) and holds a liveliness token. Callbacks
never block: samples go into zenoh's RingChannel (newest kept) and the robot's loop drains them as
events. The session is closed explicitly (an open session can hang the process at exit).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import zenoh

from swarmctl.protocol import keys
from swarmctl.protocol.sensor import BadSensorPayload, decode_readings
from swarmctl.protocol.state import BadMessage, StateRecord, decode, encode

from .cells import cell_of, cells_touching_disc
from .events import Event, PeerBad, PeerJoined, PeerLeft, PeerState, SensorBad, SensorReading

RING_CAPACITY = 256  # per subscription; at one message per neighbour per step this is many steps


def session_config(mode: str, endpoints: list[str], listen: bool = False) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")  # loopback, explicit endpoints only
    conf.insert_json5("listen/endpoints" if listen else "connect/endpoints", json.dumps(endpoints))
    return conf


def open_router(endpoint: str) -> zenoh.Session:
    """An embedded router (the Python package is one): no daemon to install."""
    return zenoh.open(session_config("router", [endpoint], listen=True))


@dataclass
class LinkCounters:
    received: int = 0
    published: int = 0
    resubscribed: int = 0
    joins: int = 0
    leaves: int = 0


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
    counters: LinkCounters = field(default_factory=LinkCounters)

    def __post_init__(self) -> None:
        try:
            self.session = zenoh.open(session_config("client", [self.endpoint]))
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
                try:
                    out.append(PeerState(decode(s.payload.to_bytes(), self.n_targets)))
                except BadMessage as exc:
                    out.append(PeerBad(str(s.key_expr), str(exc)))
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


class Monitor:
    """Every state message of a swarm (a launcher's or a ground station's view): read only."""

    def __init__(self, swarm: str, session: zenoh.Session):
        self.swarm = swarm
        self._sub = session.declare_subscriber(keys.all_states(swarm), zenoh.handlers.FifoChannel(100_000))

    def drain(self) -> list[tuple[str, bytes]]:
        out = []
        while (s := self._sub.try_recv()) is not None:
            out.append((str(s.key_expr), s.payload.to_bytes()))
        return out

    def close(self) -> None:
        self._sub.undeclare()
