"""Zenoh side of the ground station: every state message of every swarm on the router."""

from __future__ import annotations

import json

import zenoh

from swarmctl.runtime import messages
from swarmctl.runtime.zenoh_link import session_config

from .model import SwarmPicture


class ZenohWatch:
    def __init__(self, picture: SwarmPicture, endpoint: str, swarm: str = "*"):
        self.picture = picture
        self.session = zenoh.open(session_config("client", [endpoint]))
        self._sub = self.session.declare_subscriber(f"swarmctl/{swarm}/state/**", zenoh.handlers.RingChannel(10_000))
        self._alive = self.session.liveliness().declare_subscriber(
            f"swarmctl/{swarm}/alive/*", zenoh.handlers.RingChannel(10_000), history=True
        )

    def poll(self) -> None:
        while (s := self._sub.try_recv()) is not None:
            data = s.payload.to_bytes()
            try:
                m = len(json.loads(data).get("I", []))
                step, row = messages.decode(data, m)
            except (messages.BadMessage, ValueError, AttributeError):
                self.picture.bad_zenoh += 1
                continue
            self.picture.zenoh_count += 1
            tgt = int(row.target[0])
            est = None
            if tgt >= 0 and row.estimate_m[0, tgt, 0] == row.estimate_m[0, tgt, 0]:  # not NaN
                est = (float(row.estimate_m[0, tgt, 0]), float(row.estimate_m[0, tgt, 1]))
            self.picture.robot_state(
                step,
                int(row.robot_id[0]),
                int(row.mode[0]),
                tgt,
                (float(row.pos_m[0, 0]), float(row.pos_m[0, 1])),
                est,
                [bool(c) for c in row.captured[0]],
            )
        while (s := self._alive.try_recv()) is not None:
            rid = str(s.key_expr).rsplit("/", 1)[-1]
            if rid.isdigit():
                alive = s.kind == zenoh.SampleKind.PUT
                r = self.picture.robots.get(int(rid))
                if r is not None:
                    r.alive = alive
                if not alive:
                    self.picture.alert(f"robot {rid} left the swarm")

    def close(self) -> None:
        self._sub.undeclare()
        self._alive.undeclare()
        self.session.close()
