"""A launch killed before its own cleanup (SIGKILL; or SIGTERM to a test run, which kills pytest and
the launch inside it) leaves nothing behind: its vehicle host, fork server and robots go with it
(swarmctl.lifeline), the robots by their own SIGTERM handling, landing as they would on Ctrl-C."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from swarmctl.netutil import free_udp_base
from tests.fixtures import kill_processes_of, processes_of, wait_for

_LAUNCH = """
import sys
from pathlib import Path
from simulated_vehicles.launch import LaunchOptions, launch
from tests.fixtures import SMALL_LAUNCH
launch(SMALL_LAUNCH, LaunchOptions(seed=1, speedup=10.0, run_dir=Path(sys.argv[1]), progress=False, streams=()))
"""


def test_a_killed_launch_leaves_no_vehicle_host_or_robot_running(tmp_path):
    run = tmp_path / "run"
    launcher = subprocess.Popen([sys.executable, "-c", _LAUNCH, str(run)], cwd=Path(__file__).parents[2],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        # flying: every robot has logged its take-off (robot logs are robots/robot_<id>.jsonl)
        def airborne() -> bool:
            logs = list((run / "robots").glob("robot_*.jsonl"))
            return len(logs) == 6 and all('"airborne"' in p.read_text() for p in logs)

        assert wait_for(airborne, 120.0), "the launch's robots never took off"
        children = [p for p in processes_of(run) if p != launcher.pid]
        assert len(children) >= 8, children  # the host, the fork server and 6 robots
    finally:
        launcher.kill()  # no cleanup of its own runs
        launcher.wait()
    try:
        assert wait_for(lambda: not processes_of(run), 30.0), f"left running: {processes_of(run)}"
    finally:  # a failure must not leave them to spoil the next tests' timing
        kill_processes_of(run)
    stops = [p for p in (run / "robots").glob("robot_*.jsonl") if '"landing"' in p.read_text()]
    assert len(stops) == 6  # each robot was told to stop and commanded a landing on its way out


def test_a_child_is_signalled_when_its_parent_goes_and_at_once_if_it_already_has(tmp_path):
    child = (
        "import os, signal, sys, time\n"
        "from swarmctl.lifeline import die_with_parent\n"
        "signal.signal(signal.SIGTERM, lambda *a: (open(sys.argv[1] + '.term', 'w').close(), os._exit(0)))\n"
        "assert die_with_parent(int(sys.argv[2]))\n"
        "open(sys.argv[1] + '.ready', 'w').close()\n"
        "time.sleep(60)\n"
    )
    mark = tmp_path / "child"
    spawn = (
        "import os, subprocess, sys, time\n"
        "subprocess.Popen([sys.executable, '-c', *sys.argv[1:], str(os.getpid())])\n"
        "time.sleep(60)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", spawn, child, str(mark)])
    try:
        assert wait_for(Path(f"{mark}.ready").exists, 30.0)
        assert not Path(f"{mark}.term").exists()  # the parent lives: the child goes on
    finally:
        parent.kill()
        parent.wait()
    assert wait_for(Path(f"{mark}.term").exists, 10.0)  # the parent went: SIGTERM
    # a parent already gone by the time the child asks (here: a pid that is not its parent): at once
    late = tmp_path / "late"
    assert subprocess.run([sys.executable, "-c", child, str(late), "1"], timeout=30).returncode == 0
    assert Path(f"{late}.term").exists() and not Path(f"{late}.ready").exists()


def test_a_launch_dashboard_stops_cleanly_when_its_parent_goes(tmp_path):
    """`launch --gcs`'s dashboard takes the same parent-death signal: it stops as on Ctrl-C (its map is
    drawn on the way out) instead of watching on after a killed launch; a --parent-pid that is not its
    parent is a one-line error."""
    port = free_udp_base(1)
    gcs = [sys.executable, "-m", "gcs.cli", "--mavlink", f"udp:127.0.0.1:{port}", "--plot", str(tmp_path / "map.png")]
    spawn = (
        "import os, subprocess, sys, time\n"
        "out = open(sys.argv[1], 'w')\n"
        "subprocess.Popen([*sys.argv[2:], '--parent-pid', str(os.getpid())], stdout=out, stderr=subprocess.STDOUT)\n"
        "time.sleep(120)\n"
    )
    out = tmp_path / "gcs.out"
    parent = subprocess.Popen([sys.executable, "-c", spawn, str(out), *gcs], cwd=Path(__file__).parents[2])
    try:
        # up once it listens for MAVLink (after it asked for the signal); it draws to a file only on its way out
        listening = lambda: f"0100007F:{port:04X} " in Path("/proc/net/udp").read_text()  # noqa: E731
        assert wait_for(listening, 60.0), "the dashboard never listened"
        assert processes_of(tmp_path / "map.png"), "the dashboard stopped while its parent lives"
        assert not (tmp_path / "map.png").exists()
    finally:
        parent.kill()
        parent.wait()
    try:
        assert wait_for(lambda: not processes_of(tmp_path / "map.png"), 30.0), "the dashboard outlived its parent"
    finally:
        kill_processes_of(tmp_path / "map.png")
    assert (tmp_path / "map.png").exists(), out.read_text()  # a clean stop (SIGTERM handled), not a kill

    bad = subprocess.run([*gcs, "--parent-pid", "1"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and bad.stderr.strip() == "swarm-gcs: error: --parent-pid 1 is not this process's parent"
