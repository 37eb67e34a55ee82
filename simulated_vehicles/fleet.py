"""How a fleet of simulated vehicles is set up, as flags both `swarm-vehicles` and `swarmctl launch` take.

Light on purpose (argparse only): `swarmctl launch`'s command module imports it without the simulator.
"""

from __future__ import annotations

import argparse

HOMES = ("shared", "own")  # own: each vehicle's home (EKF origin) 200-400 m from where it stands
SENSORS = ("autopilot", "component")  # component: a separate sensor board, no SIGSEQ


def add_fleet_arguments(p: argparse.ArgumentParser) -> None:
    """--homes and --sensor."""
    p.add_argument(
        "--homes",
        choices=HOMES,
        default="shared",
        help="own: each vehicle's home (EKF origin) a few hundred metres from where it stands",
    )
    p.add_argument(
        "--sensor",
        choices=SENSORS,
        default="autopilot",
        help="component: a separate sensor board sends SIG<k> for every frequency, no SIGSEQ; autopilot: ours, "
        "with SIGSEQ",
    )
