"""The launch's fork server (simulated_vehicles/robot_forks.py): robots forked from it are real
`swarmctl robot` processes, their exits reach the launch with Popen's codes, and nothing outlives it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from simulated_vehicles.robot_forks import RobotForks
from tests.fixtures import alive, wait_for

# A robot that cannot start: its router does not exist, and it says so in one line and exits 1.
NO_ROUTER = ["--id", "0", "--vehicle", "udpout:127.0.0.1:9", "--zenoh", "tcp/127.0.0.1:9"]


@pytest.fixture
def forks(tmp_path):
    f = RobotForks(str(tmp_path), dict(os.environ))
    yield f
    f.close()


def test_a_forked_robot_is_swarmctl_robot_with_its_exit_status_and_its_one_line(forks, tmp_path):
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[runtime]\nrouter_wait_s = 0.5\n")
    robot = forks.start([*NO_ROUTER, "--config", str(cfg), "--log-dir", str(tmp_path)], tmp_path / "r0.out")
    assert robot.wait(timeout=60) == 1
    lines = (tmp_path / "r0.out").read_text().strip().splitlines()
    assert len(lines) == 1 and "no Zenoh router at tcp/127.0.0.1:9" in lines[0], lines
    bad = forks.start(["--id", "nope", "--vehicle", "udpout:127.0.0.1:9"], tmp_path / "r1.out")
    assert bad.wait(timeout=60) == 2  # a bad argument: argparse's one line, exit 2, as by hand
    assert "--id" in (tmp_path / "r1.out").read_text()


def test_a_killed_robot_reports_minus_the_signal_and_close_leaves_nothing_running(forks, tmp_path):
    cfg = tmp_path / "robot.toml"
    cfg.write_text("[runtime]\nrouter_wait_s = 60.0\n")  # waits for its router: alive until killed
    robot = forks.start([*NO_ROUTER, "--config", str(cfg), "--log-dir", str(tmp_path)], tmp_path / "r0.out")
    assert robot.poll() is None and alive(robot.pid)
    with pytest.raises(subprocess.TimeoutExpired):
        robot.wait(timeout=0.2)
    os.kill(robot.pid, signal.SIGKILL)
    assert robot.wait(timeout=30) == -signal.SIGKILL
    survivor = forks.start([*NO_ROUTER, "--config", str(cfg), "--log-dir", str(tmp_path)], tmp_path / "r1.out")
    assert alive(survivor.pid)
    forks._proc.kill()  # the server dies under a running robot: the robot must not be left behind
    assert survivor.wait(timeout=30) == -signal.SIGKILL
    assert wait_for(lambda: not alive(survivor.pid), 10.0)


def test_a_robot_imports_neither_scipy_nor_matplotlib():
    """What a robot loads (the fork server preloads the same): no scipy, no matplotlib, no filterpy."""
    code = (
        "import sys, simulated_vehicles.robot_forks as f\n"
        "for m in f.PRELOAD: __import__(m)\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'matplotlib', 'filterpy', 'numba'}))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert r.stdout.strip() == "[]"
