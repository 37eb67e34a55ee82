"""`swarmctl router`: a Zenoh router for a swarm, on one host of several.

Robots connect to their own host's router; routers connect to each other (`--connect`) and mesh, so
a robot's state reaches every robot subscribed to its cell wherever it runs. With credentials, the
router admits only the swarm's users and enforces the swarm's ACL (swarmctl.protocol.access); with
TLS files, `tls/` endpoints encrypt links between hosts and authenticate the router connected to
(its certificate from the swarm's CA, known to the ACL by its common name, router-<name>); the
connecting router logs in with its user router-<name>. Between secured routers use tls/: over tcp/
the connecting router cannot tell who it reached, and its ACL drops what that router forwards.
"""

from __future__ import annotations

import shutil
import signal
import sys
import tempfile
import threading
from pathlib import Path
from types import FrameType

from swarmctl.credentials import Login
from swarmctl.private_files import write_private
from swarmctl.protocol import access

from .zenoh_link import RouterSecurity, TlsFiles, open_router


def security_for(swarm: str, users: dict[str, str], workdir: Path, acl: dict | None = None,
                 own: str | None = None) -> RouterSecurity:  # fmt: skip
    """The router's dictionary file (written 0600 in `workdir`) and ACL for these users; `own` is
    this router's user, for meshing with the others."""
    dictionary = workdir / "dictionary.txt"
    write_private(dictionary, access.dictionary_text(users))
    login = Login(own, users[own]) if own is not None else None
    return RouterSecurity(dictionary, acl if acl is not None else access.swarm_acl(swarm, list(users)), login)


def run_router(listen: list[str], connect: list[str], swarm: str, users: dict[str, str] | None,
               acl: dict | None, own: str | None, tls: TlsFiles | None) -> int:  # fmt: skip
    """Serve until SIGINT or SIGTERM. Returns the exit code."""
    workdir = Path(tempfile.mkdtemp(prefix="swarmctl-router-"))  # mode 0700: the dictionary's folder
    stop = threading.Event()

    def _stop(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    try:
        security = None if users is None else security_for(swarm, users, workdir, acl, own)
        try:
            session = open_router(listen, connect, security, tls)
        except Exception as exc:  # zenoh.ZError: a bad endpoint, a port in use, unreadable TLS files
            print(f"swarmctl router: error: {str(exc).split('  at ', 1)[0]}", file=sys.stderr)
            return 1
        auth = "open (no users, no ACL)" if users is None else f"{len(users)} users, ACL for swarm {swarm}"
        print(f"router: listening on {', '.join(listen)}; connecting to {', '.join(connect) or 'none'}; {auth}; "
              f"tls {'on' if tls is not None else 'off'}", flush=True)  # fmt: skip
        try:
            while not stop.wait(1.0):
                pass
        finally:
            session.close()
        print("router: stopped", flush=True)
        return 0
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
