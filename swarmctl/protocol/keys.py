"""The Zenoh key layout of a swarm. `swarm` is a name one launch (one mission) shares.

    swarmctl/<swarm>/state/<cx>/<cy>/<robot_id>   state messages, under the sender's grid cell
    swarmctl/<swarm>/alive/<robot_id>              liveliness token: present while the robot lives
    swarmctl/<swarm>/sensor/<robot_id>             readings of a sensor on the robot's companion computer
    swarmctl-referee/<swarm>/truth/<part>          the simulator's ground truth of one host's vehicles, for
                                                   the referees of a swarm spread over several hosts (a
                                                   root of its own: the robots' ACL does not reach it)

Zenoh has no notion of radio range, so a robot publishes under its grid cell (side >= Rcom) and
subscribes to the cells its Rcom disc touches: the router forwards only nearby traffic, and the
receiver makes the exact distance check.
"""

from __future__ import annotations

ROOT = "swarmctl"
REFEREE_ROOT = "swarmctl-referee"
ANY_SWARM = "*"


def state_key(swarm: str, cell: tuple[int, int], robot_id: int) -> str:
    return f"{ROOT}/{swarm}/state/{cell[0]}/{cell[1]}/{robot_id}"


def cell_states(swarm: str, cell: tuple[int, int]) -> str:
    """Key expression: every robot's state published under one cell."""
    return f"{ROOT}/{swarm}/state/{cell[0]}/{cell[1]}/*"


def all_states(swarm: str = ANY_SWARM) -> str:
    """Key expression: every state message of a swarm (or of every swarm): a monitor's subscription."""
    return f"{ROOT}/{swarm}/state/**"


def alive_key(swarm: str, robot_id: int) -> str:
    return f"{ROOT}/{swarm}/alive/{robot_id}"


def all_alive(swarm: str = ANY_SWARM) -> str:
    return f"{ROOT}/{swarm}/alive/*"


def sensor_key(swarm: str, robot_id: int) -> str:
    return f"{ROOT}/{swarm}/sensor/{robot_id}"


def robot_id_in(key: str) -> int | None:
    """The robot id a state or liveliness key ends with, or None if it does not end with one."""
    last = key.rsplit("/", 1)[-1]
    return int(last) if last.isdigit() else None


def referee_truth_key(swarm: str, part: int) -> str:
    return f"{REFEREE_ROOT}/{swarm}/truth/{part}"


def all_referee_truth(swarm: str) -> str:
    return f"{REFEREE_ROOT}/{swarm}/truth/*"
