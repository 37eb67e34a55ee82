"""The robot's command line: the simulator's commands plug in, and the robot's own never load them."""

import subprocess
import sys

PROBE = (
    "import sys; from swarmctl.cli import main; rc = main({argv!r}); "
    "print(rc, sorted(m for m in sys.modules if m.startswith('simulated_vehicles')))"
)


def _probe(argv: list[str]) -> str:
    r = subprocess.run([sys.executable, "-c", PROBE.format(argv=argv)], capture_output=True, text=True, timeout=60)
    return r.stdout.strip().splitlines()[-1]


def test_the_robots_own_commands_never_import_the_simulator():
    assert _probe(["scenario", "robot"]) == "0 []"


def test_a_simulator_command_is_found_through_its_entry_point():
    out = subprocess.run([sys.executable, "-m", "swarmctl.cli", "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    for name in ("robot", "scenario", "simulate", "experiment", "launch"):
        assert name in out.stdout
