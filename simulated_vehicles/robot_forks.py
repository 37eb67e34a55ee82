"""Robot processes forked from a preloaded server, so that a launch of 100 robots pays for Python,
numpy, pymavlink's dialect and zenoh's bindings once instead of 100 times.

`python -m swarmctl.cli robot` run per robot costs ~1 s of CPU to import and keeps a private copy of
every module it loaded (pymavlink's generated ArduPilot dialect alone is thousands of classes). Here one
server per launch, a fresh interpreter (`python -m simulated_vehicles.robot_forks`), imports those
modules once and then forks one child per robot on request: the children share the server's pages
copy-on-write and pay only for what they write.

Every robot is still its own OS process, with its own Zenoh session and MAVLink socket: those are
opened after the fork, in `swarmctl.runtime.robot.run_robot`, because a Zenoh runtime's threads do
not survive a fork. The robots share the server's session and process group (one scheduling group:
docs/architecture.md), so the launch signals each robot by its pid, and the whole group at once
when the server is gone. The server never opens a socket and is never told the world, only each
robot's command line; a child is the same `swarmctl.cli.main(["robot", ...])` that `swarmctl robot`
run by hand runs.

The protocol is JSON lines over the server's stdin and stdout:
    launch -> server   {"argv": [...], "out": PATH}           fork one robot, its output to PATH
    server -> launch   {"started": PID} | {"exited": PID, "code": C}
C is the exit status, or -N for a robot killed by signal N, as `subprocess.Popen.returncode` has it.
The server ends when its stdin closes and the last child it forked has been reaped.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import threading
import traceback
from pathlib import Path
from typing import IO, Protocol

from swarmctl.lifeline import die_with_parent

# What a robot imports, loaded once in the server (swarmctl.cli's robot command pulls in the runtime,
# the core and the protocol; the dialect is pymavlink's biggest module).
PRELOAD = (
    "numpy", "numpy.ma", "encodings.idna", "pymavlink.dialects.v20.ardupilotmega", "zenoh", "swarmctl.cli",
    "swarmctl.runtime.robot",
)  # fmt: skip
# A robot's arithmetic is a few 2x2 matrices per step: BLAS threads would only cost memory per child.
_ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
START_TIMEOUT_S = 60.0  # the server's own start (imports) plus one fork


class Child(Protocol):
    """What a launch needs of a child process: `subprocess.Popen`'s own names."""

    @property
    def pid(self) -> int: ...

    def poll(self) -> int | None: ...

    def wait(self, timeout: float | None = None) -> int: ...


class ForkServerError(RuntimeError):
    """The fork server died or did not answer."""


class ForkedRobot:
    """A robot forked by the server, seen through `subprocess.Popen`'s interface."""

    def __init__(self, pid: int, argv: list[str]) -> None:
        self.pid = pid
        self.args = argv
        self.returncode: int | None = None
        self._done = threading.Event()

    def _exited(self, code: int) -> None:
        self.returncode = code
        self._done.set()

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if not self._done.wait(timeout):
            raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
        assert self.returncode is not None
        return self.returncode


class RobotForks:
    """One launch's fork server: `start(argv, out)` forks a robot; `close()` lets the server go once its
    children have exited. `label` goes on the server's command line (and so on every child's): a run's
    processes can be found by their run folder."""

    def __init__(self, label: str, env: dict[str, str], nice: int = 0) -> None:
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "simulated_vehicles.robot_forks", label, str(nice), str(os.getpid())],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env | _ONE_THREAD, start_new_session=True,
        )  # fmt: skip
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._in: IO[bytes] = self._proc.stdin
        self._lock = threading.Lock()  # one request at a time: answers come back in order
        self._eof = False  # the server's answers have ended (it exited or said something unreadable)
        self._started: list[int] = []
        self._got = threading.Condition(self._lock)
        self._robots: dict[int, ForkedRobot] = {}
        self._early: dict[int, int] = {}  # exits reported before start() registered the pid
        self._reader = threading.Thread(target=self._read, args=(self._proc.stdout,), daemon=True)
        self._reader.start()

    def _read(self, out: IO[bytes]) -> None:
        try:
            for line in out:
                msg = json.loads(line)
                with self._lock:
                    if "started" in msg:
                        self._started.append(int(msg["started"]))
                        self._got.notify_all()
                    elif "exited" in msg:
                        pid, code = int(msg["exited"]), int(msg["code"])
                        robot = self._robots.get(pid)
                        if robot is None:
                            self._early[pid] = code
                        else:
                            robot._exited(code)
        except (ValueError, KeyError, TypeError):
            pass  # not the protocol: treat it as the server's end
        finally:
            self._lost()

    def _lost(self) -> None:
        """The server is gone (or unreadable): nobody would report the robots still running, so they
        are killed (their vehicles fail safe on the lost link) and reported as killed."""
        with self._lock:
            self._eof = True
            running = [r for r in self._robots.values() if r.returncode is None]
            if running:
                try:
                    os.killpg(self._proc.pid, signal.SIGKILL)  # the server's group: every robot it forked
                except (ProcessLookupError, PermissionError):
                    pass
            for robot in running:
                robot._exited(-signal.SIGKILL)
            self._got.notify_all()

    def start(self, argv: list[str], out: Path) -> ForkedRobot:
        with self._lock:
            n = len(self._started)
            try:
                self._in.write(json.dumps({"argv": argv, "out": str(out)}).encode() + b"\n")
                self._in.flush()
            except BrokenPipeError:
                raise ForkServerError(f"the robots' fork server has exited ({self._proc.poll()})") from None
            if not self._got.wait_for(lambda: len(self._started) > n or self._eof, START_TIMEOUT_S):
                raise ForkServerError(f"the robots' fork server did not fork within {START_TIMEOUT_S:.0f} s")
            if len(self._started) <= n:
                raise ForkServerError(f"the robots' fork server has exited ({self._proc.poll()})")
            pid = self._started[n]
            robot = ForkedRobot(pid, argv)
            self._robots[pid] = robot
            if pid in self._early:
                robot._exited(self._early.pop(pid))
            return robot

    def close(self) -> None:
        """No more robots: the server exits once the last one has (call after stopping them)."""
        try:
            self._in.close()
        except BrokenPipeError:
            pass
        try:
            self._proc.wait(timeout=5.0)
        except subprocess.TimeoutExpired:  # robots that outlived their stop: the whole group goes
            try:
                os.killpg(self._proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            self._proc.wait()
        self._reader.join(timeout=5.0)


def _status(code: int) -> int:
    return -os.WTERMSIG(code) if os.WIFSIGNALED(code) else os.WEXITSTATUS(code)


def _lower_priority(nice: int) -> None:
    """`nice` levels below the launch for the server and every robot it forks. Where the kernel groups
    tasks by session (autogroup), nice values only order tasks within a group: the server's session is
    the robots' one group, so it is the group's nice that is lowered."""
    if nice <= 0:
        return
    os.nice(nice)
    try:
        with open("/proc/self/autogroup", "w") as fh:
            fh.write(str(nice))
    except OSError:  # no autogroup (kernel option off, or not Linux): the tasks' own nice is all there is
        pass


def serve(requests: IO[bytes], answers: IO[bytes], nice: int = 0, parent_pid: int | None = None) -> None:
    """The server's loop: fork on each request, report each child's exit. The server and so every
    robot it forks run `nice` levels below the launch. With `parent_pid` (the launch) the server goes
    when the launch does, and each robot when the server does (it lands: swarmctl.lifeline)."""
    if parent_pid is not None:
        die_with_parent(parent_pid)
    _lower_priority(nice)
    for name in PRELOAD:
        __import__(name)
    import swarmctl.cli as cli

    children: set[int] = set()
    server = os.getpid()
    fd, open_ = requests.fileno(), True
    buf = b""

    def say(msg: dict[str, int]) -> None:
        answers.write(json.dumps(msg).encode() + b"\n")
        answers.flush()

    while open_ or children:
        ready, _, _ = select.select([fd] if open_ else [], [], [], 0.05)
        if ready:
            chunk = os.read(fd, 65536)
            if not chunk:
                open_ = False
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                req = json.loads(line)
                pid = os.fork()
                if pid == 0:  # the robot: nothing of the server's plumbing survives into it
                    code = 1
                    try:
                        os.close(fd)
                        os.close(answers.fileno())
                        code = 0
                        lifeline = [] if parent_pid is None else ["--parent-pid", str(server)]
                        cli.robot_in_fork([*req["argv"], *lifeline], str(req["out"]))
                    except SystemExit as exc:
                        code = exc.code if isinstance(exc.code, int) else 1
                    except BaseException:
                        traceback.print_exc()
                        code = 1
                    finally:
                        sys.stdout.flush()
                        sys.stderr.flush()
                        os._exit(code)
                children.add(pid)
                say({"started": pid})
        while children:
            pid, status = os.waitpid(-1, os.WNOHANG)
            if pid == 0:
                break
            children.discard(pid)
            say({"exited": pid, "code": _status(status)})


if __name__ == "__main__":  # the server: `python -m simulated_vehicles.robot_forks LABEL NICE [PARENT_PID]`
    serve(sys.stdin.buffer, sys.stdout.buffer, int(sys.argv[2]), int(sys.argv[3]) if len(sys.argv) > 3 else None)
