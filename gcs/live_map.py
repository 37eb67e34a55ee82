"""The live map's side of the ground station loop: feeds the browsers, and runs their operator actions.

Runs in the ground station's own thread (which owns the picture and the MAVLink socket); the web
server (gcs.web) only carries messages. Every browser gets the whole picture when it connects, then
the map state PUBLISH_EVERY_S. An operator action is two messages from the page, so a stray click
never lands a swarm:

    page -> {"type": "request", "action": "land-all"}      ground station -> {"type": "confirm_needed",
                                                              "id": ..., "action": ..., "vehicles": [...]}
    page -> {"type": "confirm", "id": ...}  (within CONFIRM_WITHIN_S, from the same browser)
            ... or {"type": "cancel", "id": ...}

and then the very path `swarm-gcs land-all` takes (gcs.fleet_command, signed when the ground station
holds the swarm's key), with each vehicle's COMMAND_ACK shown in the map state as it arrives.
"""

from __future__ import annotations

import json
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .fleet_command import ACTIONS, FleetCommand
from .map_state import MapFrame, map_message
from .mavlink_watch import MavlinkWatch
from .model import SwarmPicture
from .web import Event, MapServer

PUBLISH_EVERY_S = 0.2  # 5 map states a second: smooth enough to watch a 5 m/s robot move
CONFIRM_WITHIN_S = 30.0
MAX_PENDING = 4  # unconfirmed requests one page may hold


@dataclass
class _Pending:
    action: str
    client: int
    expires: float
    vehicles: list[int]


class LiveMap:
    def __init__(self, server: MapServer, frame: MapFrame, picture: SwarmPicture, watch: MavlinkWatch,
                 clock: Callable[[], float] = time.monotonic):  # fmt: skip
        self.server, self.frame, self.picture, self.watch, self.clock = server, frame, picture, watch, clock
        self.pending: dict[str, _Pending] = {}
        self.command: FleetCommand | None = None
        self.command_by = 0  # the browser that confirmed it
        self._reported = True  # the running command's outcome has gone to the alert log
        self._last_publish = -1e9
        self.published = 0
        self.bad_messages = 0
        self._bad_noted: set[int] = set()
        self._clients: set[int] = set()  # browsers connected now

    # ---- the loop's one call
    def poll(self) -> None:
        now = self.clock()
        self._events(now)
        if self.command is not None:
            self.command.step()
            if self.command.done and not self._reported:
                self._reported = True
                results = self.command.report()
                said = ", ".join(f"vehicle {s} {r}" for s, r in results.items())
                self.picture.alert(f"operator {self.command.action.name}: {said}")
        if now - self._last_publish >= PUBLISH_EVERY_S:
            self._last_publish = now  # (rates and links are the loop's: it updates them for the dashboard too)
            self.server.publish(self._message(full=False))
            self.published += 1

    def _message(self, full: bool) -> str:
        return json.dumps(map_message(self.picture, self.frame, full=full, extra=self._extra()), separators=(",", ":"))

    def _extra(self) -> dict[str, Any]:
        cmd = None
        if self.command is not None:
            c = self.command
            cmd = {"action": c.action.name, "from_browser": self.command_by, "done": c.done, "ok": c.ok,
                   "vehicles": {str(s): r for s, r in c.report().items()}}  # fmt: skip
        return {
            "command": cmd,
            "signed": self.watch.key is not None,
            "browsers": self.server.clients(),
            "bad_web_messages": self.bad_messages + self.server.bad_messages,
        }

    def resync(self, frame: MapFrame) -> None:
        """Another launch (or the first one found): its geometry, and the whole picture to every browser."""
        self.frame = frame
        # what was asked of the last launch's vehicles is void: its system ids are the new launch's too
        self.pending.clear()
        self.command, self._reported = None, True
        text = self._message(full=True)
        for cid in self._clients:
            self.server.send_to(cid, text, replaces_state=True)

    # ---- what browsers said
    def _events(self, now: float) -> None:
        while True:
            try:
                ev = self.server.inbox.get_nowait()
            except Exception:  # queue.Empty
                return
            self._event(ev, now)

    def _event(self, ev: Event, now: float) -> None:
        try:
            self._handle(ev, now)
        except Exception as exc:  # whatever a browser sent, the ground station keeps running
            self.bad_messages += 1
            self._note_bad(ev.client, f"could not handle it: {type(exc).__name__}")

    def _note_bad(self, client: int, why: str) -> None:
        """The first bad message of each browser goes to the alert log; the rest are only counted, so that
        a misbehaving page cannot push the vehicles' alerts out of the log."""
        if client not in self._bad_noted:
            self._bad_noted.add(client)
            self.picture.alert(f"map: dropped a bad message from browser {client} ({why}); more are only counted")

    def _handle(self, ev: Event, now: float) -> None:
        if ev.kind == "open":  # the whole picture first: a browser that reconnects misses nothing
            self._clients.add(ev.client)
            self.server.send_to(ev.client, self._message(full=True), replaces_state=True)
        elif ev.kind == "close":
            self.pending = {k: p for k, p in self.pending.items() if p.client != ev.client}
            self._bad_noted.discard(ev.client)
            self._clients.discard(ev.client)
        elif ev.kind == "bad":  # counted by the server
            self._note_bad(ev.client, str(ev.body))
        elif ev.kind == "message":
            self._message_from(ev.client, ev.body, now)

    def _reply(self, client: int, **body: Any) -> None:
        self.server.send_to(client, json.dumps(body, separators=(",", ":")))

    def _message_from(self, client: int, msg: dict[str, Any], now: float) -> None:
        kind = msg["type"]
        if kind == "request":
            self._request(client, msg.get("action"), now)
        elif kind == "confirm":
            self._confirm(client, msg.get("id"), now)
        elif kind == "cancel":
            nonce = msg.get("id")
            if isinstance(nonce, str) and (p := self.pending.get(nonce)) is not None and p.client == client:
                del self.pending[nonce]
        else:
            self.bad_messages += 1
            self._note_bad(client, "unknown type")

    def _request(self, client: int, action: Any, now: float) -> None:
        if not isinstance(action, str) or action not in ACTIONS:
            self.bad_messages += 1
            self._note_bad(client, "no such action")
            self._reply(client, type="refused", action=None, reason="no such action")
            return
        if self.command is not None and not self.command.done:
            self._reply(client, type="refused", action=action,
                        reason=f"{self.command.action.name} is still waiting for its ACKs")  # fmt: skip
            return
        vehicles = sorted(self.watch.addr)
        if not vehicles:
            self._reply(client, type="refused", action=action, reason="no vehicle heard yet")
            return
        # expired requests go, and a page keeps only its newest few
        mine = [k for k, p in self.pending.items() if p.client == client]
        self.pending = {k: p for k, p in self.pending.items()
                        if p.expires > now and k not in mine[: max(0, len(mine) - MAX_PENDING + 1)]}  # fmt: skip
        nonce = secrets.token_urlsafe(12)
        self.pending[nonce] = _Pending(action, client, now + CONFIRM_WITHIN_S, vehicles)
        self._reply(client, type="confirm_needed", id=nonce, action=action, vehicles=vehicles,
                    signed=self.watch.key is not None, expires_s=CONFIRM_WITHIN_S)  # fmt: skip

    def _confirm(self, client: int, nonce: Any, now: float) -> None:
        p = self.pending.get(nonce) if isinstance(nonce, str) else None
        if p is None or p.client != client or p.expires < now:  # another page's request stays its own
            self._reply(client, type="refused", action=None,
                        reason="no such request from this page, or it expired: ask again")  # fmt: skip
            return
        del self.pending[nonce]
        if self.command is not None and not self.command.done:
            self._reply(client, type="refused", action=p.action,
                        reason=f"{self.command.action.name} is still waiting for its ACKs")  # fmt: skip
            return
        # exactly the vehicles the operator was shown (one first heard since then is not commanded)
        self.command = self.watch.start_command(ACTIONS[p.action], only=p.vehicles)
        self.command_by, self._reported = client, False
        signed = "signed" if self.watch.key is not None else "unsigned"
        self.picture.alert(f"operator {p.action} from the map (browser {client}) to {len(self.command.results)} "
                           f"vehicles, {signed}")  # fmt: skip
        self._reply(client, type="started", action=p.action, vehicles=sorted(self.command.results))
