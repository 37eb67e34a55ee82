"""The live map's operator path and feed without sockets: gcs.fleet_command (sends, retries, ACKs) and
gcs.live_map (two-step confirmation, what browsers may and may not do) against a fake server, socket
and clock."""

from __future__ import annotations

import base64
import json
import queue
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from gcs.fleet_command import ACTIONS, NO_ACK, FleetCommand
from gcs.live_map import CONFIRM_WITHIN_S, PUBLISH_EVERY_S, LiveMap
from gcs.map_state import TRACK_TAIL_POINTS, MapFrame, map_message
from gcs.model import SwarmPicture
from gcs.web import Event
from swarmctl.protocol.mavlink import CommandResult
from swarmctl.protocol.state import SearchMode, StateRecord

pytestmark = pytest.mark.unit

LAND = mav.MAV_CMD_NAV_LAND


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Sock:
    """Records what would have gone out: (system id, command, confirmation)."""

    def __init__(self) -> None:
        self.sent: list[tuple[int, int, int]] = []
        self.parser = mav.MAVLink(None)

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        m = self.parser.decode(bytearray(data))
        self.sent.append((m.target_system, m.command, m.confirmation))


def _encoder() -> Any:
    return mav.MAVLink(None, srcSystem=255, srcComponent=190)


def test_a_fleet_command_resends_to_the_silent_and_reports_each_ack_as_it_comes():
    clock, sock = Clock(), Sock()
    targets = {s: ("127.0.0.1", 14000 + s) for s in (1, 2, 3)}
    cmd = FleetCommand(ACTIONS["land-all"], targets, sock, _encoder(), clock, tries=3, timeout_s=1.0)
    cmd.step()
    assert sock.sent == [(1, LAND, 0), (2, LAND, 0), (3, LAND, 0)]
    cmd.on_ack(1, LAND, CommandResult.ACCEPTED)
    cmd.on_ack(2, mav.MAV_CMD_DO_SET_MODE, CommandResult.ACCEPTED)  # another command's ACK: not ours
    cmd.on_ack(9, LAND, CommandResult.ACCEPTED)  # a vehicle we did not command
    assert cmd.report() == {1: "ACCEPTED", 2: "pending", 3: "pending"} and not cmd.done
    cmd.step()  # too early to re-send
    assert len(sock.sent) == 3
    clock.t += 1.0
    cmd.step()
    assert sock.sent[3:] == [(2, LAND, 1), (3, LAND, 1)]  # only the silent, with a raised confirmation
    cmd.on_ack(3, LAND, CommandResult.DENIED)
    cmd.on_ack(3, LAND, CommandResult.ACCEPTED)  # the first answer stands
    clock.t += 1.0
    cmd.step()
    assert sock.sent[5:] == [(2, LAND, 2)]
    clock.t += 1.0
    cmd.step()  # three tries made: nothing more goes out
    assert len(sock.sent) == 6 and cmd.done and not cmd.ok
    assert cmd.report() == {1: "ACCEPTED", 2: NO_ACK, 3: "DENIED"}


class Server:
    """MapServer's two doors, without the server."""

    def __init__(self) -> None:
        self.inbox: queue.Queue[Event] = queue.Queue()
        self.to: dict[int, list[dict[str, Any]]] = {}
        self.published: list[dict[str, Any]] = []
        self.bad_messages = 0

    def send_to(self, cid: int, text: str, replaces_state: bool = False) -> None:
        self.to.setdefault(cid, []).append(json.loads(text))

    def publish(self, text: str) -> None:
        self.published.append(json.loads(text))

    def clients(self) -> int:
        return len(self.to)

    def last(self, cid: int, kind: str) -> dict[str, Any]:
        return [m for m in self.to[cid] if m["type"] == kind][-1]


class Watch:
    """MavlinkWatch's side the map uses: vehicles heard, the key, commands on a recording socket."""

    def __init__(self, clock: Clock, vehicles: tuple[int, ...]) -> None:
        self.addr = {s: ("127.0.0.1", 14000 + s) for s in vehicles}
        self.key: bytes | None = None
        self.sock, self.clock = Sock(), clock
        self.command: FleetCommand | None = None

    def start_command(self, action: Any, tries: int = 3, timeout_s: float = 1.0, only: Any = None) -> FleetCommand:
        targets = {s: a for s, a in self.addr.items() if only is None or s in only}
        self.command = FleetCommand(action, targets, self.sock, _encoder(), self.clock, tries, timeout_s)
        self.command.step()
        return self.command


def _map(vehicles: tuple[int, ...] = (1, 2)) -> tuple[LiveMap, Server, Watch, Clock]:
    clock = Clock()
    server, watch = Server(), Watch(clock, vehicles)
    live = LiveMap(server, MapFrame((500.0, 500.0), 120.0, 300.0), SwarmPicture(clock), watch, clock)
    return live, server, watch, clock


def _say(live: LiveMap, server: Server, *events: Event) -> None:
    for e in events:
        server.inbox.put(e)
    live.poll()


def test_a_new_browser_gets_the_whole_picture_first_then_states_at_the_publish_rate():
    live, server, _, clock = _map()
    _say(live, server, Event("open", 1))
    assert server.to[1][0]["type"] == "full" and server.to[1][0]["area_m"] == [500.0, 500.0]
    n = len(server.published)
    clock.t += PUBLISH_EVERY_S * 0.4
    live.poll()
    assert len(server.published) == n  # not yet
    clock.t += PUBLISH_EVERY_S * 0.7
    live.poll()
    assert len(server.published) == n + 1 and server.published[-1]["type"] == "state"


def test_nothing_is_sent_until_the_same_page_confirms_and_then_exactly_the_vehicles_it_was_shown():
    live, server, watch, _ = _map((1, 2))
    _say(
        live, server, Event("open", 1), Event("open", 2), Event("message", 1, {"type": "request", "action": "land-all"})
    )
    ask = server.last(1, "confirm_needed")
    assert ask["vehicles"] == [1, 2] and ask["action"] == "land-all" and watch.sock.sent == []
    watch.addr[3] = ("127.0.0.1", 14003)  # heard after the operator was asked
    _say(live, server, Event("message", 2, {"type": "confirm", "id": ask["id"]}))  # another page
    _say(live, server, Event("message", 1, {"type": "confirm", "id": "made-up"}))
    _say(live, server, Event("message", 1, {"type": "confirm", "id": {"not": "a string"}}))
    assert server.last(2, "refused") and len([m for m in server.to[1] if m["type"] == "refused"]) == 2
    assert watch.sock.sent == []
    _say(live, server, Event("message", 1, {"type": "confirm", "id": ask["id"]}))
    assert server.last(1, "started")["vehicles"] == [1, 2]
    assert [s for s, _, _ in watch.sock.sent] == [1, 2]  # not vehicle 3
    _say(live, server, Event("message", 1, {"type": "confirm", "id": ask["id"]}))  # used up
    assert len([m for m in server.to[1] if m["type"] == "started"]) == 1


def test_each_vehicles_ack_shows_in_the_map_state_as_it_arrives():
    live, server, watch, clock = _map((1, 2))
    _say(live, server, Event("open", 1), Event("message", 1, {"type": "request", "action": "hold-all"}))
    _say(live, server, Event("message", 1, {"type": "confirm", "id": server.last(1, "confirm_needed")["id"]}))
    assert watch.command is not None
    watch.command.on_ack(1, mav.MAV_CMD_DO_SET_MODE, CommandResult.ACCEPTED)
    clock.t += PUBLISH_EVERY_S
    live.poll()
    c = server.published[-1]["command"]
    assert c["action"] == "hold-all" and c["vehicles"] == {"1": "ACCEPTED", "2": "pending"} and not c["done"]
    watch.command.on_ack(2, mav.MAV_CMD_DO_SET_MODE, CommandResult.ACCEPTED)
    clock.t += PUBLISH_EVERY_S
    live.poll()
    c = server.published[-1]["command"]
    assert c["done"] and c["ok"] and c["vehicles"] == {"1": "ACCEPTED", "2": "ACCEPTED"}
    assert any("operator hold-all: vehicle 1 ACCEPTED, vehicle 2 ACCEPTED" in a for a in server.published[-1]["alerts"])


def test_an_expired_or_cancelled_request_confirms_nothing():
    live, server, watch, clock = _map()
    _say(live, server, Event("open", 1), Event("message", 1, {"type": "request", "action": "land-all"}))
    first = server.last(1, "confirm_needed")["id"]
    clock.t += CONFIRM_WITHIN_S + 0.1
    _say(live, server, Event("message", 1, {"type": "confirm", "id": first}))
    _say(live, server, Event("message", 1, {"type": "request", "action": "land-all"}))
    second = server.last(1, "confirm_needed")["id"]
    _say(live, server, Event("message", 1, {"type": "cancel", "id": second}))
    _say(live, server, Event("message", 1, {"type": "confirm", "id": second}))
    assert len([m for m in server.to[1] if m["type"] == "refused"]) == 2 and watch.sock.sent == []


@pytest.mark.parametrize(
    "body",
    [
        {"type": "request", "action": []},  # unhashable: must not reach a dict lookup
        {"type": "request", "action": {"a": 1}},
        {"type": "request"},
        {"type": "request", "action": "self-destruct"},
        {"type": "confirm"},
        {"type": "cancel", "id": [1]},
        {"type": "what"},
    ],
)
def test_a_bad_message_is_counted_and_dropped_and_the_map_goes_on(body):
    live, server, watch, clock = _map()
    _say(live, server, Event("open", 1), Event("message", 1, body), Event("bad", 1, "not JSON"))
    _say(live, server, Event("message", 1, body))
    clock.t += PUBLISH_EVERY_S
    live.poll()
    assert watch.sock.sent == [] and server.published[-1]["type"] == "state"
    noted = [a for a in server.published[-1]["alerts"] if "map: dropped a bad message from browser 1" in a]
    assert len(noted) == 1  # said once; the rest only counted
    if body.get("type") in ("request", "what"):
        assert server.published[-1]["bad_web_messages"] >= 2


def test_a_page_holds_only_its_newest_few_requests():
    live, server, _, _ = _map()
    _say(live, server, Event("open", 1))
    for _ in range(10):
        _say(live, server, Event("message", 1, {"type": "request", "action": "hold-all"}))
    assert len(live.pending) <= 4
    newest = server.last(1, "confirm_needed")["id"]
    assert newest in live.pending


def test_another_launch_voids_what_was_asked_of_the_last_ones_vehicles():
    live, server, watch, _ = _map((1, 2, 3))
    _say(live, server, Event("open", 1), Event("message", 1, {"type": "request", "action": "land-all"}))
    ask = server.last(1, "confirm_needed")
    live.resync(MapFrame((800.0, 800.0), 100.0, 300.0))  # the watched launch ended; another started
    full = server.to[1][-1]
    assert full["type"] == "full" and full["area_m"] == [800.0, 800.0]
    _say(live, server, Event("message", 1, {"type": "confirm", "id": ask["id"]}))  # the same system ids now
    assert server.last(1, "refused") and watch.sock.sent == []  # fly other vehicles: nothing is sent


def _state(rid: int, swept: bytes, n: int = 1) -> StateRecord:
    return StateRecord(robot_id=rid, step=10, pos_m=(1.0, 2.0), vel_mps=(0.0, 0.0), mode=SearchMode.ROAMING,
                       target=None, intensity=(None,) * n, best_pos_m=(None,) * n, best_intensity=(None,) * n,
                       estimate_m=(None,) * n, estimate_step=(0,) * n, captured=(False,) * n, swept=swept)  # fmt: skip


def test_the_map_draws_every_robots_swept_grid_ored_and_ignores_a_grid_of_another_size():
    frame = MapFrame((200.0, 100.0), 100.0, 300.0)  # cells of 50 m: 4 x 2 = 8 bits, one byte
    assert frame.grid() == (4, 2, 50.0)
    p = SwarmPicture(Clock())
    p.robot_state(_state(0, bytes([0b0000_0011])))
    p.robot_state(_state(1, bytes([0b1000_0001])))
    p.robot_state(_state(2, bytes([0xFF, 0xFF])))  # another mission's grid: not drawn
    msg = map_message(p, frame, full=False)
    assert base64.b64decode(msg["swept"]) == bytes([0b1000_0011])
    assert msg["grid"] == {"nx": 4, "ny": 2, "cell_m": 50.0} and "tracks" not in msg
    assert map_message(p, MapFrame(), full=False)["swept"] is None  # no area known: no grid to draw


def test_a_full_message_carries_each_track_tail_newest_points_last():
    p = SwarmPicture(Clock())
    p.robot_state(_state(0, b""))
    v = p.vehicle(1)  # robot 0 flies system id 1
    v.track.extend((float(i), 0.0) for i in range(TRACK_TAIL_POINTS + 50))
    full = map_message(p, MapFrame(), full=True)
    tail = full["tracks"]["0"]
    assert len(tail) == TRACK_TAIL_POINTS and tail[0] == [50.0, 0.0] and tail[-1] == [TRACK_TAIL_POINTS + 49.0, 0.0]
    assert full["type"] == "full" and full["track_tail_points"] == TRACK_TAIL_POINTS
