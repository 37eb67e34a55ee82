"""An operator command to every vehicle heard (land-all, hold-all), as a step-by-step state machine.

The CLI (`swarm-gcs land-all`) and the live map's buttons run the same object: one COMMAND_LONG per
vehicle, re-sent with a raised `confirmation` field (MAVLink's COMMAND_LONG param) to those that have
not answered after `timeout_s`, `tries` times in all; each vehicle's COMMAND_ACK is recorded as it
arrives, so a caller can show it at once (the page does) or wait for the last (the CLI does).
Non-blocking, so the map keeps updating while vehicles answer.
"""

from __future__ import annotations

import socket
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from swarmctl.protocol.ardupilot import HOLD_MODE
from swarmctl.protocol.mavlink import AUTOPILOT_COMPONENT, CommandResult, ModeFlag, result_name
from swarmctl.runtime.mavlink_frames import next_frame

NO_ACK = "no COMMAND_ACK"


@dataclass(frozen=True)
class Action:
    """What an operator button or CLI action sends: a MAVLink command and its parameters."""

    name: str
    command: int
    params: tuple[float, ...]


ACTIONS: dict[str, Action] = {
    "land-all": Action("land-all", mav.MAV_CMD_NAV_LAND, ()),
    # MAV_CMD_DO_SET_MODE: custom mode BRAKE, ArduCopter's "hold here" (robots stand down on it)
    "hold-all": Action("hold-all", mav.MAV_CMD_DO_SET_MODE, (float(ModeFlag.CUSTOM_MODE_ENABLED), float(HOLD_MODE))),
}


@dataclass
class FleetCommand:
    """One action to the vehicles `targets` (system id -> address), sent with `encoder` on `sock`."""

    action: Action
    targets: dict[int, tuple[str, int]]
    sock: socket.socket
    encoder: Any  # a pymavlink MAVLink encoder (signs when the ground station has the key)
    clock: Callable[[], float]
    tries: int = 3
    timeout_s: float = 1.0
    results: dict[int, int | None] = field(default_factory=dict)  # system id -> MAV_RESULT, None: pending
    attempt: int = 0
    _sent_at: float = -1e18

    def __post_init__(self) -> None:
        self.results = {s: None for s in sorted(self.targets)}

    @property
    def done(self) -> bool:
        return all(r is not None for r in self.results.values()) or (
            self.attempt >= self.tries and self.clock() - self._sent_at >= self.timeout_s
        )

    @property
    def ok(self) -> bool:
        return all(r == CommandResult.ACCEPTED for r in self.results.values())

    def on_ack(self, sysid: int, command: int, result: int) -> None:
        """A COMMAND_ACK heard from `sysid`: the first one for our command is its answer."""
        if command == self.action.command and self.results.get(sysid, 0) is None:
            self.results[sysid] = result

    def step(self) -> None:
        """Send (or re-send, to those still silent) when it is time."""
        if self.done or self.clock() - self._sent_at < self.timeout_s:
            return
        p = list(self.action.params) + [0.0] * (7 - len(self.action.params))
        for s, r in self.results.items():
            if r is None:
                msg = mav.MAVLink_command_long_message(s, AUTOPILOT_COMPONENT, self.action.command, self.attempt, *p)
                try:
                    self.sock.sendto(next_frame(msg, self.encoder), self.targets[s])
                except OSError:  # unreachable now: stays pending, re-sent next attempt
                    pass
        self.attempt += 1
        self._sent_at = self.clock()

    def report(self) -> dict[int, str]:
        """System id -> what to show: ACCEPTED, DENIED, ..., 'pending', or NO_ACK once given up."""
        silent = NO_ACK if self.done else "pending"
        return {s: silent if r is None else result_name(r) for s, r in self.results.items()}
