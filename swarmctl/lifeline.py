"""A child process that goes when its parent does: `launch`'s vehicle host and robots must not fly on
after the launch that started them was killed before its own cleanup (SIGKILL, or SIGTERM to a test
run): left running they hold ports and cores, and the vehicles never land. Its `--gcs` dashboard
goes too, rather than watch on.

Linux's parent-death signal (prctl PR_SET_PDEATHSIG) sends the child SIGTERM the moment its parent
exits; each process's own SIGTERM handling then stops it cleanly (a robot lands, the vehicle host
writes its counters). Elsewhere it is a no-op, and the process lives on as before.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys

_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def parent_problem(parent_pid: int | None) -> str | None:
    """Why `--parent-pid` cannot be this process's lifeline (it is not our parent), or None: checked by
    every command that takes the option, before it starts anything."""
    if parent_pid is None or parent_pid == os.getppid():
        return None
    return f"--parent-pid {parent_pid} is not this process's parent"


def die_with_parent(parent_pid: int) -> bool:
    """SIGTERM to this process once `parent_pid`, its parent, has exited (at once if it already has).
    The signal comes when the thread that started us exits: start children from a thread that lives
    as long as they should. Returns whether the kernel took the request."""
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
        return False
    if os.getppid() != parent_pid:  # it went before the request was in place
        os.kill(os.getpid(), signal.SIGTERM)
    return True
