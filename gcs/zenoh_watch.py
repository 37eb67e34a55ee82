"""Zenoh side of the ground station: every state message of every swarm on the router (read only)."""

from __future__ import annotations

import zenoh

from swarmctl.credentials import Login
from swarmctl.protocol import keys
from swarmctl.protocol.state import BadMessage, decode
from swarmctl.runtime.zenoh_link import TlsFiles, session_config

from .model import SwarmPicture


class ZenohWatch:
    def __init__(self, picture: SwarmPicture, endpoint: str, swarm: str = keys.ANY_SWARM, login: Login | None = None,
                 tls: TlsFiles | None = None):  # fmt: skip
        """`login`: the ground station's Zenoh user (gcs), which a secured router lets read and nothing else."""
        self.picture = picture
        self.session = zenoh.open(session_config("client", [endpoint], login=login, tls=tls))
        self._sub = self.session.declare_subscriber(keys.all_states(swarm), zenoh.handlers.RingChannel(10_000))
        self._alive = self.session.liveliness().declare_subscriber(
            keys.all_alive(swarm), zenoh.handlers.RingChannel(10_000), history=True
        )

    def poll(self) -> None:
        while (s := self._sub.try_recv()) is not None:
            try:
                rec = decode(s.payload.to_bytes())
            except BadMessage:
                self.picture.bad_zenoh += 1
                continue
            if keys.robot_id_in(str(s.key_expr)) != rec.robot_id:  # speaking for another robot: not believed
                self.picture.bad_zenoh += 1
                continue
            self.picture.zenoh_count += 1
            self.picture.robot_state(rec)
        while (s := self._alive.try_recv()) is not None:
            rid = keys.robot_id_in(str(s.key_expr))
            if rid is not None:
                self.picture.robot_alive(rid, s.kind == zenoh.SampleKind.PUT)

    def close(self) -> None:
        self._sub.undeclare()
        self._alive.undeclare()
        self.session.close()
