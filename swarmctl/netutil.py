"""Free loopback ports for launches, tests and benchmarks."""

from __future__ import annotations

import random
import socket


def free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def free_udp_base(count: int) -> int:
    """A base port with `count` consecutive free UDP ports on 127.0.0.1 after it."""
    for _ in range(200):
        base = random.randint(20000, 60000 - count)
        socks = []
        try:
            for k in range(count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise OSError(f"no {count} consecutive free UDP ports on 127.0.0.1")
