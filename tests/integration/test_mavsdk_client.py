"""An unmodified third-party client (MAVSDK, via the mavsdk-grpc package and its bundled
mavsdk_server) connects to a simulated vehicle, reads telemetry, arms, takes off, flies on velocity
setpoints (offboard) and lands."""

from __future__ import annotations

import asyncio
import socket

import pytest

from tests.fixtures import start_host, stop_host

mavsdk = pytest.importorskip("mavsdk_grpc")
from mavsdk_grpc.offboard import VelocityNedYaw  # noqa: E402
from mavsdk_grpc.telemetry import LandedState  # noqa: E402


def _free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


async def _first(stream, pred=lambda x: True, timeout: float = 20.0):
    async def go():
        async for item in stream:
            if pred(item):
                return item

    return await asyncio.wait_for(go(), timeout)


async def _mission(port: int) -> dict:
    drone = mavsdk.System(port=_free_tcp_port())
    await drone.connect(system_address=f"udpout://127.0.0.1:{port}")
    await _first(drone.core.connection_state(), lambda s: s.is_connected)
    out = {}
    out["health"] = await _first(drone.telemetry.health(), lambda h: h.is_armable and h.is_global_position_ok)
    out["position"] = await _first(drone.telemetry.position())
    await drone.action.arm()
    await drone.action.set_takeoff_altitude(8.0)
    await drone.action.takeoff()
    out["airborne"] = await _first(drone.telemetry.position(), lambda p: p.relative_altitude_m > 7.8)
    await drone.offboard.set_velocity_ned(VelocityNedYaw(2.0, -1.5, 0.0, 0.0))
    await drone.offboard.start()
    await asyncio.sleep(2.0)
    out["velocity"] = await _first(drone.telemetry.velocity_ned())
    await drone.offboard.stop()
    await drone.action.land()
    out["landed"] = await _first(drone.telemetry.landed_state(), lambda s: s == LandedState.ON_GROUND, 30.0)
    out["armed_after"] = await _first(drone.telemetry.armed())
    return out


def test_mavsdk_connects_reads_telemetry_arms_takes_off_flies_velocity_setpoints_and_lands():
    rh = start_host(count=1, speedup=3.0)
    try:
        out = asyncio.run(asyncio.wait_for(_mission(rh.host.base_port), 90))
    finally:
        stop_host(rh)
    assert out["health"].is_home_position_ok and out["health"].is_local_position_ok
    assert abs(out["position"].relative_altitude_m) < 0.1
    assert abs(out["airborne"].relative_altitude_m - 8.0) < 0.3
    v = out["velocity"]
    assert abs(v.north_m_s - 2.0) < 0.1 and abs(v.east_m_s + 1.5) < 0.1
    assert out["armed_after"] is False  # ArduCopter disarms on touch-down
