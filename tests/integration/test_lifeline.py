"""A launch killed before its own cleanup (SIGKILL; or SIGTERM to a test run, which kills pytest and
the launch inside it) leaves nothing behind: its vehicle host, fork server, robots and dashboard go
with it (swarmctl.lifeline), each by its own SIGTERM handling, the robots landing as they would on
Ctrl-C."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

from tests.fixtures import alive, catches_signal, free_udp_port, kill_processes_of, processes_of, wait_for

_LAUNCH = """
import sys
from pathlib import Path
from simulated_vehicles.launch import LaunchOptions, launch
from tests.fixtures import SMALL_LAUNCH
launch(SMALL_LAUNCH, LaunchOptions(seed=1, speedup=10.0, run_dir=Path(sys.argv[1]), progress=False, streams=(),
                                   dashboard=True))
"""


def test_a_killed_launch_leaves_no_vehicle_host_robot_or_dashboard_running(tmp_path):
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
        assert len(children) >= 9, children  # the host, the fork server, 6 robots and the dashboard
        dash = [p for p in children if b"gcs.cli" in Path(f"/proc/{p}/cmdline").read_bytes()]
        assert dash, children
        # and the dashboard running, not still starting: it takes SIGTERM (and then draws its map) only
        # once its Zenoh session is open (gcs/cli.py); one killed before that says so in one line
        assert wait_for(lambda: catches_signal(dash[0], signal.SIGTERM), 30.0), "the dashboard never got going"
    finally:
        launcher.kill()  # no cleanup of its own runs
        launcher.wait()
    try:
        assert wait_for(lambda: not processes_of(run), 30.0), f"left running: {processes_of(run)}"
    finally:  # a failure must not leave them to spoil the next tests' timing
        kill_processes_of(run)
    stops = [p for p in (run / "robots").glob("robot_*.jsonl") if '"landing"' in p.read_text()]
    assert len(stops) == 6  # each robot was told to stop and commanded a landing on its way out
    assert (run / "gcs_map.png").exists()  # the dashboard stopped as on Ctrl-C: its map drawn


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
    parent, or one outside the live dashboard, is a one-line error."""
    port = free_udp_port()
    plot = tmp_path / "map.png"
    gcs = [sys.executable, "-m", "gcs.cli", "--mavlink", f"udp:127.0.0.1:{port}", "--plot", str(plot)]
    spawn = (
        "import os, subprocess, sys, time\n"
        "out = open(sys.argv[2], 'w')\n"
        "p = subprocess.Popen([*sys.argv[3:], '--parent-pid', str(os.getpid())],\n"
        "                     stdout=out, stderr=subprocess.STDOUT)\n"
        "open(sys.argv[1], 'w').write(str(p.pid))\n"
        "time.sleep(120)\n"
    )
    pid_file, out = tmp_path / "gcs.pid", tmp_path / "gcs.out"

    def listening() -> bool:  # its MAVLink socket is open (the dashboard's loop comes next)
        local = f"0100007F:{port:04X}"
        return any(line.split()[1] == local for line in Path("/proc/net/udp").read_text().splitlines()[1:])

    parent = subprocess.Popen([sys.executable, "-c", spawn, str(pid_file), str(out), *gcs],
                              cwd=Path(__file__).parents[2])  # fmt: skip
    try:
        try:
            assert wait_for(lambda: pid_file.exists() and pid_file.read_text() != "", 60.0)
            dashboard = int(pid_file.read_text())
            assert wait_for(listening, 60.0), f"the dashboard never listened: {out.read_text()}"
            assert alive(dashboard), f"the dashboard stopped while its parent lives: {out.read_text()}"
            assert not plot.exists()
        finally:
            parent.kill()
            parent.wait()
        assert wait_for(lambda: not alive(dashboard), 30.0), "the dashboard outlived its parent"
        assert plot.exists(), out.read_text()  # a clean stop (SIGTERM handled), not a kill
    finally:  # a broken signal must not leave it polling beside the next tests
        kill_processes_of(plot)

    gone = str(parent.pid)  # reaped: not anyone's parent
    bad = subprocess.run([*gcs, "--parent-pid", gone], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2
    assert bad.stderr.strip() == f"swarm-gcs: error: --parent-pid {gone} is not this process's parent"
    once = subprocess.run([*gcs, "--once", "--listen", "0.1", "--parent-pid", gone], capture_output=True, text=True,
                          timeout=60)  # fmt: skip
    assert once.returncode == 2 and "--parent-pid goes with the live dashboard" in once.stderr
