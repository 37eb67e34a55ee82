"""The session file a launch writes for ground stations, and the per-user registry of running launches."""

from __future__ import annotations

import json
import os

import pytest

from swarmctl import sessions
from swarmctl.protocol.session import BadSession, Session, parse


def _session(pid: int, first_sysid: int = 1, robots: int = 3, started: float = 1.0) -> Session:
    return Session(pid=pid, started_unix=started, swarm=f"s{pid}", zenoh="tcp/127.0.0.1:7447",
                   mavlink="udpout:127.0.0.1:40000", vehicles=["udp:127.0.0.1:39997"], streams=[],
                   origin=[47.4, 8.5, 488.0], area_m=[1000.0, 1000.0], robots=robots, run_dir="runs/x",
                   first_sysid=first_sysid)  # fmt: skip


def test_a_session_round_trips_and_names_its_ground_station_port():
    s = _session(42)
    assert parse(s.to_json(), "f") == s and s.mavlink_address == ("127.0.0.1", 40000)


@pytest.mark.parametrize(
    "change, says",
    [({"v": 2}, "version"), ({"pid": "x"}, "'pid'"), ({"origin": [1, 2]}, "'origin'"),
     ({"origin": [95, 0, 0]}, "origin"), ({"mavlink": "udpout:host"}, "'mavlink'"), ({"streams": [1]}, "'streams'"),
     ({"robots": True}, "'robots'")],
)  # fmt: skip
def test_a_malformed_session_is_refused_in_one_line_naming_the_field(change, says):
    obj = json.loads(_session(1).to_json()) | change
    with pytest.raises(BadSession) as e:
        parse(json.dumps(obj), "x.json")
    assert says in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(BadSession, match="not JSON"):
        parse("{", "x.json")


def test_launches_registering_get_disjoint_system_ids_and_dead_ones_are_forgotten(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    me = os.getpid()
    a, _ = sessions.register_new(3, lambda first: _session(me, first, 3, started=1.0), 250)
    # another live process of ours (pid 1 exists; os.kill(1, 0) is allowed to root and refused otherwise)
    b, path_b = sessions.register_new(2, lambda first: Session(**{**a.__dict__, "pid": me + 0, "first_sysid": first,
                                                                   "robots": 2, "started_unix": 2.0}), 250)  # fmt: skip
    assert (a.first_sysid, b.first_sysid) == (1, 4)  # b's range starts after a's
    assert sessions.newest_running() == b
    dead = _session(2**22 + 12345, 20, started=3.0)  # no such pid
    sessions.register(dead)
    assert sessions.newest_running() == b and not (sessions.registry_dir() / f"{dead.pid}.json").exists()
    path_b.unlink()
