"""Running vehicle hosts for protocol tests: real UDP on loopback, real MAVLink 2."""

from __future__ import annotations

import random
import threading
from collections.abc import Iterator

import pytest

from simulated_vehicles.host import HostError, VehicleHost
from swarmctl.config import WorldConfig
from tests.mavclient import MavClient


class RunningHost:
    def __init__(self, host: VehicleHost):
        self.host = host
        self.thread = threading.Thread(target=host.run, daemon=True)
        self.clients: list[MavClient] = []

    def client(self, vehicle: int = 0, sysid: int = 245, heartbeat_every_s: float | None = 0.05) -> MavClient:
        c = MavClient(self.host.base_port + vehicle, sysid, heartbeat_every_s=heartbeat_every_s)
        c.heartbeat()  # the vehicle streams to whoever has spoken to it
        self.clients.append(c)
        return c

    def vehicle(self, k: int = 0):
        return self.host.vehicles[k].ap


def start_host(
    world: WorldConfig | None = None,
    count: int = 2,
    speedup: float = 10.0,
    gcs_port: int | None = None,
    seed: int = 1,
    first_sysid: int = 1,
) -> RunningHost:
    for _ in range(50):
        base = random.randint(20000, 60000)
        gcs = ("127.0.0.1", gcs_port) if gcs_port else None
        h = VehicleHost(world or WorldConfig(), count, base_port=base, seed=seed, speedup=speedup, gcs=gcs,
                        first_sysid=first_sysid)  # fmt: skip
        try:
            h.open()
        except HostError:
            continue
        rh = RunningHost(h)
        rh.thread.start()
        return rh
    raise RuntimeError("no free UDP ports")


def stop_host(rh: RunningHost) -> None:
    rh.host.stop()
    rh.thread.join(timeout=5)
    for c in rh.clients:
        c.close()
    rh.host.close()


@pytest.fixture
def vehicles() -> Iterator[RunningHost]:
    rh = start_host()
    yield rh
    stop_host(rh)
